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

import numpy as np

from fts_aerial.core.params import VehicleParams

__all__ = ['blade_damage_coefficients', 'mixer_matrix', 'Mixer', 'MixerOutput']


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
                 zeta_tau: np.ndarray | None = None) -> np.ndarray:
    """The 4x4 map from squared motor speeds [(rad/s)^2] to (f [N], tau [N m]) of Remark 2."""
    zf = np.ones(4) if zeta_f is None else np.asarray(zeta_f, dtype=float)
    zt = np.ones(4) if zeta_tau is None else np.asarray(zeta_tau, dtype=float)
    ct, cq, s = vehicle.thrust_coeff, vehicle.torque_coeff, math.sqrt(2.0) / 2.0
    arm = s * vehicle.arm_length_m
    return np.array([
        zf * ct,
        np.array([1.0, -1.0, -1.0, 1.0]) * arm * zf * ct,
        np.array([1.0, 1.0, -1.0, -1.0]) * arm * zf * ct,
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
    limits -> actual (f, tau) through the damaged coefficients of each rotor.
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self._nominal = mixer_matrix(vehicle)
        self._nominal_inv = np.linalg.inv(self._nominal)
        self._nominal_rows = tuple(tuple(row) for row in self._nominal.tolist())
        self._nominal_inv_rows = tuple(tuple(row) for row in self._nominal_inv.tolist())
        self._sq_min = vehicle.motor_speed_min_rad_s ** 2
        self._sq_max = vehicle.motor_speed_max_rad_s ** 2
        self.damage_fraction = np.zeros(4)
        self._actual = self._nominal.copy()

    @property
    def zeta_f(self) -> np.ndarray:
        """Per-rotor lift coefficient zeta_f (1 = healthy)."""
        return (1.0 - self.damage_fraction) ** 3

    @property
    def zeta_tau(self) -> np.ndarray:
        """Per-rotor torque coefficient zeta_tau (1 = healthy)."""
        return (1.0 - self.damage_fraction) ** 4

    def set_damage(self, rotor: int, fraction: float) -> None:
        """Rotor ``rotor`` (1..4) now has blades cut by ``fraction`` = Delta H / H."""
        if rotor not in (1, 2, 3, 4):
            raise ValueError(f'rotor must be 1..4, got {rotor}')
        blade_damage_coefficients(fraction)  # validates
        self.damage_fraction[rotor - 1] = fraction
        self._actual = mixer_matrix(self.vehicle, self.zeta_f, self.zeta_tau)

    def set_all_damage(self, fractions: np.ndarray) -> None:
        """Set the damage fraction of all four rotors at once."""
        fractions = np.asarray(fractions, dtype=float)
        if fractions.shape != (4,):
            raise ValueError(f'expected four damage fractions, got shape {fractions.shape}')
        for i, frac in enumerate(fractions):
            blade_damage_coefficients(float(frac))
        self.damage_fraction = fractions.copy()
        self._actual = mixer_matrix(self.vehicle, self.zeta_f, self.zeta_tau)

    def speeds_for(self, thrust: float, torque: np.ndarray) -> tuple[np.ndarray, bool]:
        """Nominal inverse of Remark 2, clipped: motor speeds [rad/s] and whether clipped."""
        sq = self._nominal_inv @ np.array([thrust, torque[0], torque[1], torque[2]])
        clipped = np.clip(sq, self._sq_min, self._sq_max)
        return np.sqrt(clipped), bool(np.any(np.abs(clipped - sq) > 1e-9 * self._sq_max))

    def apply(self, thrust: float, torque: np.ndarray) -> MixerOutput:
        """Run a wrench command through the rotors."""
        speeds, saturated = self.speeds_for(thrust, torque)
        sq = speeds * speeds
        nominal = self._nominal @ sq
        actual = self._actual @ sq
        return MixerOutput(motor_speeds_rad_s=speeds, nominal_thrust_n=float(nominal[0]),
                           nominal_torque_nm=nominal[1:].copy(), thrust_n=float(actual[0]),
                           torque_nm=actual[1:].copy(), saturated=saturated)

    def nominal_feasible(self, thrust: float, torque: np.ndarray) -> tuple[float, np.ndarray]:
        """The nominal wrench at the clipped speeds for a command: what healthy rotors give."""
        f, tau = self.nominal_feasible_vec3(thrust, (float(torque[0]), float(torque[1]),
                                                     float(torque[2])))
        return f, np.array(tau)

    def nominal_feasible_vec3(self, thrust: float, torque: tuple[float, float, float]
                              ) -> tuple[float, tuple[float, float, float]]:
        """:meth:`nominal_feasible` on floats (f [N], tau [N m] body), as the 100 Hz loop calls it.

        The same steps as :meth:`speeds_for` then the nominal matrix, on four numbers.
        """
        wrench = (thrust, torque[0], torque[1], torque[2])
        lo, hi = self._sq_min, self._sq_max
        squares = []
        for row in self._nominal_inv_rows:
            sq = row[0] * wrench[0] + row[1] * wrench[1] + row[2] * wrench[2] + row[3] * wrench[3]
            speed = math.sqrt(min(max(sq, lo), hi))
            squares.append(speed * speed)
        f, t0, t1, t2 = (row[0] * squares[0] + row[1] * squares[1] + row[2] * squares[2]
                         + row[3] * squares[3] for row in self._nominal_rows)
        return f, (t0, t1, t2)
