"""Blade-damage model and the X-quadrotor mixer (paper Remark 2).

A blade whose radius shrinks by Delta H keeps, at the same motor speed, the fraction
zeta_f = ((H - Delta H)/H)^3 of its thrust and zeta_tau = ((H - Delta H)/H)^4 of its drag
torque (blade-element theory). "Broken by 30%" means Delta H / H = 0.3.

The mixer of Remark 2 maps squared motor speeds [v1^2, v2^2, v3^2, v4^2] to (f, tau_1..3):

    [f   ]   [ zf1 cT        zf2 cT        zf3 cT        zf4 cT       ]
    [tau1] = [ s d zf1 cT   -s d zf2 cT   -s d zf3 cT    s d zf4 cT   ] v^2,   s = sqrt(2)/2
    [tau2]   [ s d zf1 cT    s d zf2 cT   -s d zf3 cT   -s d zf4 cT   ]
    [tau3]   [ zt1 ctau     -zt2 ctau      zt3 ctau     -zt4 ctau     ]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from fts_aerial.core.jit import jitable
from fts_aerial.core.params import VehicleParams

__all__ = ['blade_damage_coefficients', 'mixer_matrix', 'Mixer', 'MixerOutput', 'mixer_speeds',
           'mixer_wrench', 'nominal_feasible']


def blade_damage_coefficients(fraction: float) -> tuple[float, float]:
    """(zeta_f, zeta_tau) for a blade radius reduced by ``fraction`` = Delta H / H (Remark 2).

    >>> [round(1 - z, 4) for z in blade_damage_coefficients(0.3)]
    [0.657, 0.7599]
    """
    if not 0.0 <= fraction < 1.0 or not math.isfinite(fraction):
        raise ValueError(f'blade damage fraction must lie in [0, 1), got {fraction}')
    keep = 1.0 - fraction
    return keep ** 3, keep ** 4


def mixer_matrix(vehicle: VehicleParams, zeta_f: np.ndarray | None = None,
                 zeta_tau: np.ndarray | None = None,
                 com_offset_m: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The 4x4 map from squared motor speeds [(rad/s)^2] to (f [N], tau [N m]) of Remark 2.

    ``com_offset_m``: the centre of mass (x, y) [m] body FLU away from the rotors' centre; the
    thrust of rotor i at (x_i, y_i) then rolls by (y_i - y_c) f_i and pitches by
    -(x_i - x_c) f_i (Remark 2's matrix at (0, 0)).
    """
    zf = np.ones(4) if zeta_f is None else np.asarray(zeta_f, dtype=float)
    zt = np.ones(4) if zeta_tau is None else np.asarray(zeta_tau, dtype=float)
    ct, cq, s = vehicle.thrust_coeff, vehicle.torque_coeff, math.sqrt(2.0) / 2.0
    arm = s * vehicle.arm_length_m
    cx, cy = com_offset_m
    return np.array([
        zf * ct,
        (np.array([1.0, -1.0, -1.0, 1.0]) * arm - cy) * zf * ct,
        (np.array([1.0, 1.0, -1.0, -1.0]) * arm + cx) * zf * ct,
        np.array([1.0, -1.0, 1.0, -1.0]) * zt * cq,
    ])


@dataclass(frozen=True)
class MixerOutput:
    """What the rotors do for one wrench command.

    Attributes:
        motor_speeds_rad_s: the four commanded speeds after clipping [rad/s].
        nominal_thrust_n, nominal_torque_nm: the wrench healthy rotors would give at those
            speeds (what the controller believes it applies; the FTDO's nominal input).
        thrust_n, torque_nm: the wrench the (possibly damaged) rotors actually give [N, N m].
        saturated: whether any speed was clipped.
    """

    motor_speeds_rad_s: np.ndarray
    nominal_thrust_n: float
    nominal_torque_nm: np.ndarray
    thrust_n: float
    torque_nm: np.ndarray
    saturated: bool


class Mixer:
    """X-quad mixer with per-rotor blade damage.

    Commanded (f, tau) -> motor speeds by the nominal inverse, clipped to the vehicle's motor
    limits -> actual (f, tau) through the damaged coefficients of each rotor. The arithmetic
    runs on floats (four numbers each way); :meth:`apply` and :meth:`speeds_for` give arrays.
    """

    def __init__(self, vehicle: VehicleParams, actual: VehicleParams | None = None,
                 com_offset_m: tuple[float, float] = (0.0, 0.0)) -> None:
        self.vehicle = vehicle
        #: the rotors as they are (a campaign's vehicle spread): their coefficients, arm and
        #: the centre of mass's offset; the nominal inverse is the vehicle file's
        self.actual_vehicle = actual if actual is not None else vehicle
        self.com_offset_m = (float(com_offset_m[0]), float(com_offset_m[1]))
        nominal = mixer_matrix(vehicle)
        self._nominal_rows = _rows(nominal)
        self._nominal_inv_rows = _rows(np.linalg.inv(nominal))
        self._actual_rows = self._nominal_rows if actual is None and com_offset_m == (0.0, 0.0) \
            else _rows(mixer_matrix(self.actual_vehicle, com_offset_m=self.com_offset_m))
        self._sq_min = vehicle.motor_speed_min_rad_s ** 2
        self._sq_max = vehicle.motor_speed_max_rad_s ** 2
        self.damage_fraction = np.zeros(4)
        self._zeta_f = np.ones(4)
        self._zeta_tau = np.ones(4)

    @property
    def zeta_f(self) -> np.ndarray:
        """Per-rotor lift coefficient zeta_f (1 = healthy)."""
        return self._zeta_f.copy()

    @property
    def zeta_tau(self) -> np.ndarray:
        """Per-rotor torque coefficient zeta_tau (1 = healthy)."""
        return self._zeta_tau.copy()

    @property
    def actual_rows(self) -> tuple[float, ...]:
        """The damaged rotors' mixer matrix (16 entries, row by row) of squared speeds."""
        return self._actual_rows

    def set_damage(self, rotor: int, fraction: float) -> None:
        """Rotor ``rotor`` (1..4) now has blades cut by ``fraction`` = Delta H / H."""
        if rotor not in (1, 2, 3, 4):
            raise ValueError(f'rotor must be 1..4, got {rotor}')
        zeta_f, zeta_tau = blade_damage_coefficients(fraction)
        self.damage_fraction[rotor - 1] = fraction
        self._zeta_f[rotor - 1] = zeta_f
        self._zeta_tau[rotor - 1] = zeta_tau
        self._actual_rows = _rows(mixer_matrix(self.actual_vehicle, self._zeta_f, self._zeta_tau,
                                               self.com_offset_m))

    def _speeds(self, thrust: float, torque: Sequence[float]) -> tuple[list[float], bool]:
        """Nominal inverse of Remark 2, clipped: motor speeds [rad/s] and whether any clipped."""
        w1, w2, w3, w4, saturated = mixer_speeds(self._nominal_inv_rows, self._sq_min,
                                                 self._sq_max, thrust, torque[0], torque[1],
                                                 torque[2])
        return [w1, w2, w3, w4], saturated

    def speeds_for(self, thrust: float, torque: Sequence[float]) -> tuple[np.ndarray, bool]:
        """Nominal inverse of Remark 2, clipped: motor speeds [rad/s] and whether clipped."""
        speeds, saturated = self._speeds(thrust, torque)
        return np.array(speeds), saturated

    def apply(self, thrust: float, torque: Sequence[float]) -> MixerOutput:
        """Run a wrench command through the rotors."""
        speeds, saturated = self._speeds(thrust, torque)
        squares = [w * w for w in speeds]
        f, t1, t2, t3 = mixer_wrench(self._nominal_rows, *squares)
        f_actual, a1, a2, a3 = mixer_wrench(self._actual_rows, *squares)
        return MixerOutput(motor_speeds_rad_s=np.array(speeds), nominal_thrust_n=f,
                           nominal_torque_nm=np.array((t1, t2, t3)), thrust_n=f_actual,
                           torque_nm=np.array((a1, a2, a3)), saturated=saturated)

    def nominal_feasible(self, thrust: float, torque: np.ndarray) -> tuple[float, np.ndarray]:
        """The nominal wrench at the clipped speeds for a command: what healthy rotors give."""
        f, tau = self.nominal_feasible_vec3(thrust, (float(torque[0]), float(torque[1]),
                                                     float(torque[2])))
        return f, np.array(tau)

    def nominal_feasible_vec3(self, thrust: float, torque: tuple[float, float, float]
                              ) -> tuple[float, tuple[float, float, float]]:
        """:meth:`nominal_feasible` on floats (f [N], tau [N m] body), for the 100 Hz loop."""
        return nominal_feasible(self._nominal_inv_rows, self._nominal_rows, self._sq_min,
                                self._sq_max, thrust, torque)


def _rows(matrix: np.ndarray) -> tuple[float, ...]:
    """A 4x4 matrix as its 16 entries, row by row."""
    return tuple(float(v) for v in matrix.ravel())


@jitable
def mixer_speeds(inv: tuple[float, ...], sq_min: float, sq_max: float, thrust: float,
                 t1: float, t2: float, t3: float) -> tuple[float, float, float, float, bool]:
    """Motor speeds [rad/s] for (f [N], tau [N m]), and whether any was clipped.

    By the nominal inverse ``inv`` of Remark 2 (16 entries, row by row), the squares clipped
    to [sq_min, sq_max].
    """
    tolerance = 1e-9 * sq_max
    saturated = False
    out = [0.0, 0.0, 0.0, 0.0]
    for i in range(4):
        sq = inv[4 * i] * thrust + inv[4 * i + 1] * t1 + inv[4 * i + 2] * t2 + inv[4 * i + 3] * t3
        clipped = min(max(sq, sq_min), sq_max)
        saturated = saturated or abs(clipped - sq) > tolerance
        out[i] = math.sqrt(clipped)
    return out[0], out[1], out[2], out[3], saturated


@jitable
def mixer_wrench(rows: tuple[float, ...], w1: float, w2: float, w3: float, w4: float
                 ) -> tuple[float, float, float, float]:
    """(f, tau_1, tau_2, tau_3) = the mixer matrix ``rows`` (16 entries) times w1..w4.

    ``w1..w4`` are the squared motor speeds [(rad/s)^2].
    """
    return (rows[0] * w1 + rows[1] * w2 + rows[2] * w3 + rows[3] * w4,
            rows[4] * w1 + rows[5] * w2 + rows[6] * w3 + rows[7] * w4,
            rows[8] * w1 + rows[9] * w2 + rows[10] * w3 + rows[11] * w4,
            rows[12] * w1 + rows[13] * w2 + rows[14] * w3 + rows[15] * w4)


@jitable
def nominal_feasible(inv: tuple[float, ...], rows: tuple[float, ...], sq_min: float,
                     sq_max: float, thrust: float, torque: tuple[float, float, float]
                     ) -> tuple[float, tuple[float, float, float]]:
    """The nominal wrench (f [N], tau [N m] body) at the clipped speeds of a command."""
    w1, w2, w3, w4, _ = mixer_speeds(inv, sq_min, sq_max, thrust, torque[0], torque[1],
                                     torque[2])
    f, t1, t2, t3 = mixer_wrench(rows, w1 * w1, w2 * w2, w3 * w3, w4 * w4)
    return f, (t1, t2, t3)
