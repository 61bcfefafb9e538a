"""The rough world: the effects a lab's vehicle meets beyond the paper's model (1)-(8).

Each effect is a key of the scenario's world (``scenario.<key>``, strict; omitted: the ideal
world of (1)-(8), exactly as before). docs/world.md gives every equation with the source of its
default numbers. All are advanced by :func:`world_advance`, one substep (at most 1 ms) at a
time, which the offline runner, the live plant node and the compiled campaign kernel all call:

- ``motors``: each rotor's speed follows its command through a first-order lag,
  w' = (w_cmd - w) / tau, tau = ``time_constant_up_s`` while it speeds up and
  ``time_constant_down_s`` while it slows down (exact exponential over a substep), and, with
  ``speed_noise_std_rad_s``, a speed noise on top: each rotor's Gauss-Markov process
  (:class:`MotorNoise`);
- ``drag``: the rotor-plane drag of each rotor F_i = -k_r |w_i| v_perp,i (body, the air-relative
  velocity of its hub in the rotor plane), the thrust the axial inflow takes,
  F_i,z = -k_z |w_i| v_z,i (the hub's air-relative velocity along the rotor axis), the
  blade-flapping moment M_i = k_m |w_i| (v_perp,i x e3) that tilts the disc away from the air,
  and quadratic body drag F_b = -k_b |v_rel| v_rel (world);
- ``payload_drag``: F_p = -k_p |v_p,rel| v_p,rel on the payload (k_p = 1/2 rho C_d A), through
  the payload's generalised force of (1) (J_p^T F_p);
- ``wind``: moving air v_air(t) (world): a constant velocity, discrete gusts
  v_g (1 - cos(2 pi (t - t_0) / T)) / 2, and turbulence (Dryden, MIL-F-8785C low altitude, or
  the ``indoor`` form for a lab's recirculation), drawn from the scenario's seed; sampled on a
  grid (``sample_rate_hz``) and interpolated linearly;
- ``ground_effect``: each rotor's thrust times 1 / (1 - (R / 4 z_i)^2) (Cheeseman and Bennett)
  at its hub height z_i above the floor, z_i >= R / 2;
- ``blade_imbalance``: a cut that is not symmetric leaves the mass m at radius r on one blade: a
  force m r w^2 rotating with the rotor's phase in its plane (the substep's mean, so its
  impulse is exact), and the yaw moment of that force at the hub;
- ``battery``: the speed a command reaches falls with the pack's voltage, w = w_cmd V(t)/V(0)
  (so the thrust per command falls as (V(t)/V(0))^2), V linear from full to empty over an
  endurance or a measured curve.

State: e = (w_1..w_4 [rad/s], phase_1..phase_4 [rad]); constants ``ec`` (a float tuple, see
:func:`effects_constants`) and three arrays (air samples, imbalance, battery curve).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import Fields, ParamsError, VehicleParams
from fts_aerial.core.plant import (GroundParams, MAX_SUBSTEP_S, Plant, hybrid_advance,
                                   payload_state, plant_deriv)
from fts_aerial.core.damage import mixer_wrench

__all__ = ['MotorModel', 'DragModel', 'PayloadDrag', 'Gust', 'Turbulence', 'WindModel',
           'GroundEffect', 'BladeImbalance', 'Battery', 'WorldEffects', 'effects_from_fields',
           'EffectsPack', 'effects_pack', 'AirField', 'world_advance', 'effects_state',
           'ROTOR_POSITIONS_UNIT', 'ROTOR_SPIN', 'dryden_parameters', 'WORLD_EFFECT_KEYS',
           'air_velocity', 'motor_lag', 'ground_effect_ratio', 'battery_scale', 'RotorWorld',
           'effects_mapping', 'specific_force', 'dryden_run', 'MotorNoise', 'gauss_markov_run',
           'motor_noise_at', 'MOTOR_NOISE_PERIOD_S']

#: the scenario keys of the effects (the world's, beside ``mocap``, ``ground`` and ``damage``)
WORLD_EFFECT_KEYS = ('motors', 'drag', 'payload_drag', 'wind', 'ground_effect',
                     'blade_imbalance', 'battery')

#: rotor i's hub in the body frame (FLU) in units of the arm length d: Remark 2's mixer puts
#: the roll torque +-s d f_i and the pitch torque +-s d f_i of rotor i there (s = sqrt(2)/2)
_S = math.sqrt(2.0) / 2.0
ROTOR_POSITIONS_UNIT = ((-_S, _S), (-_S, -_S), (_S, -_S), (_S, _S))
#: each rotor's spin about body +z (+1 counter-clockwise seen from above): the opposite sign of
#: its reaction torque in Remark 2's yaw row (+, -, +, -)
ROTOR_SPIN = (-1.0, 1.0, -1.0, 1.0)

_FT_PER_M = 1.0 / 0.3048


# ------------------------------------------------------------------------------------------
# the models (a scenario's keys)


@dataclass(frozen=True)
class MotorModel:
    """First-order motor lag [s] up and down (PX4 Gazebo iris, RotorS, CTU MRS F450).

    ``speed_noise_std_rad_s``: the rotors' speed noise, each rotor's own Gauss-Markov process
    of that stationary std [rad/s] and correlation time ``speed_noise_time_constant_s``
    (rotorpy's ``motor_noise_std``, 0 by default there and here; its correlation by default
    the motor's own time constant up).
    """

    time_constant_up_s: float = 0.0125
    time_constant_down_s: float = 0.025
    speed_noise_std_rad_s: float = 0.0
    speed_noise_time_constant_s: float = 0.0125


@dataclass(frozen=True)
class DragModel:
    """Rotor drag k_r [N/(m/s)/(rad/s)], flapping moment k_m [N m/(m/s)/(rad/s)], body k_b.

    k_r: PX4 Gazebo's ``rotorDragCoefficient`` (8.06428e-5 iris; 1e-4 to 1.75e-4 in its
    models); k_m: its ``rollingMomentCoefficient`` (1e-6); k_b = 1/2 rho C_d A [N/(m/s)^2].
    """

    rotor_drag_coefficient: float = 1.75e-4
    rolling_moment_coefficient: float = 1e-6
    body_drag_n_s2_m2: float = 0.0
    #: k_z [N/(m/s)/(rad/s)]: the thrust lost per axial air speed (rotorpy's induced inflow
    #: coefficient; 0: the thrust does not feel the axial air)
    axial_drag_coefficient: float = 0.0


@dataclass(frozen=True)
class PayloadDrag:
    """The payload's k_p = 1/2 rho C_d A [N/(m/s)^2] (``drag_area_m2`` C_d A, ``air_density``)."""

    drag_area_m2: float
    air_density_kg_m3: float = 1.204

    @property
    def coefficient(self) -> float:
        """k_p [N/(m/s)^2]."""
        return 0.5 * self.air_density_kg_m3 * self.drag_area_m2


@dataclass(frozen=True)
class Gust:
    """A 1 - cos gust: from ``start_s`` for ``duration_s``, peak velocity (world ENU, m/s)."""

    start_s: float
    duration_s: float
    velocity_m_s: tuple[float, float, float]


@dataclass(frozen=True)
class Turbulence:
    """Dryden turbulence: per axis (world x, y, z) intensity sigma [m/s] and scale length [m].

    The x axis takes the first-order (longitudinal) Dryden form, y and z the second-order
    (lateral, vertical) forms; ``airspeed_m_s`` V turns lengths into time constants L / V.
    """

    sigma_m_s: tuple[float, float, float]
    length_m: tuple[float, float, float]
    airspeed_m_s: float
    model: str = 'dryden'
    #: the Dryden form's inputs (W20 [m/s], altitude [m]) that gave sigma and L
    wind_speed_20ft_m_s: float | None = None
    altitude_m: float | None = None


@dataclass(frozen=True)
class WindModel:
    """Moving air: constant velocity (world ENU, m/s), gusts, turbulence, its sampling rate."""

    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: tuple[Gust, ...] = ()
    turbulence: Turbulence | None = None
    sample_rate_hz: float = 100.0


@dataclass(frozen=True)
class GroundEffect:
    """Thrust near the floor of ``scenario.ground`` (none without a floor); rotor radius R [m]."""

    rotor_radius_m: float


@dataclass(frozen=True)
class BladeImbalance:
    """Per rotor (1..4): the unbalanced mass [kg] at its radius [m], from ``time_s`` on."""

    rotor: tuple[int, ...]
    mass_kg: tuple[float, ...]
    radius_m: tuple[float, ...]
    time_s: tuple[float, ...]


@dataclass(frozen=True)
class Battery:
    """The pack's voltage over the flight: (time [s], voltage [V]) points, linear between."""

    time_s: tuple[float, ...]
    voltage_v: tuple[float, ...]


@dataclass(frozen=True)
class WorldEffects:
    """The effects a scenario's world has (None: that effect is absent, as in (1)-(8))."""

    motors: MotorModel | None = None
    drag: DragModel | None = None
    payload_drag: PayloadDrag | None = None
    wind: WindModel | None = None
    ground_effect: GroundEffect | None = None
    blade_imbalance: BladeImbalance | None = None
    battery: Battery | None = None

    @property
    def ideal(self) -> bool:
        """Whether none is present: the world of (1)-(8)."""
        return all(getattr(self, k) is None for k in WORLD_EFFECT_KEYS)

    def describe(self) -> str:
        """One line for a summary: which effects fly."""
        names = [k for k in WORLD_EFFECT_KEYS if getattr(self, k) is not None]
        return 'world: ' + (', '.join(names) if names else 'ideal (the model (1)-(8))')


# ------------------------------------------------------------------------------------------
# strict loaders


def dryden_parameters(wind_speed_20ft_m_s: float, altitude_m: float
                      ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """MIL-F-8785C low altitude: (sigma_u, sigma_v, sigma_w) [m/s], (L_u, L_v, L_w) [m].

    h in ft (at least 10 ft, the form's lower end): L_w = h, L_u = L_v = h / (0.177 +
    0.000823 h)^1.2; sigma_w = 0.1 W_20, sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4,
    W_20 the wind speed at 20 ft (light 15 kt = 7.7 m/s, moderate 30 kt, severe 45 kt).
    """
    h = max(10.0, altitude_m * _FT_PER_M)
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * wind_speed_20ft_m_s
    sigma_u = sigma_w / k ** 0.4
    l_w = h / _FT_PER_M
    l_u = h / k ** 1.2 / _FT_PER_M
    return (sigma_u, sigma_u, sigma_w), (l_u, l_u, l_w)


def _lists(f: Fields, names: tuple[str, ...]) -> list[list[Any]]:
    values = [f.raw(n) for n in names]
    if not all(isinstance(v, list) for v in values) or len({len(v) for v in values}) != 1:
        raise ParamsError(f.source, f.key('').rstrip('.'),
                          f'{", ".join(names)} must be lists of the same length')
    return values


def _finite(f: Fields, name: str, i: int, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or not lo <= value <= hi:
        raise ParamsError(f.source, f'{f.key(name)}[{i}]',
                          f'expected a number in [{lo:g}, {hi:g}], got {value!r}')
    return float(value)


def _turbulence(t: Fields, mean_speed_m_s: float) -> Turbulence:
    model = t.string('model', ('dryden', 'indoor'))
    airspeed = t.number('airspeed_m_s', positive=True, maximum=100.0) \
        if t.has('airspeed_m_s') else max(mean_speed_m_s, 1.0)
    w20 = altitude = None
    if model == 'dryden':
        w20 = t.number('wind_speed_20ft_m_s', minimum=0.0, maximum=50.0)
        altitude = t.number('altitude_m', minimum=0.0, maximum=300.0)
        sigma, length = dryden_parameters(w20, altitude)
    else:
        s = t.number('intensity_m_s', minimum=0.0, maximum=10.0)
        ell = t.number('length_m', positive=True, maximum=100.0)
        sigma, length = (s, s, s), (ell, ell, ell)
    t.finish()
    return Turbulence(sigma_m_s=sigma, length_m=length, airspeed_m_s=airspeed, model=model,
                      wind_speed_20ft_m_s=w20, altitude_m=altitude)


def _wind(f: Fields) -> WindModel:
    velocity = f.vector('velocity_m_s', 3) if f.has('velocity_m_s') else (0.0, 0.0, 0.0)
    gusts: list[Gust] = []
    if f.has('gusts'):
        g = f.sub('gusts')
        starts, durations = _lists(g, ('start_s', 'duration_s'))
        peaks = g.raw('velocity_m_s')
        if not isinstance(peaks, list) or len(peaks) != 3 * len(starts):
            # velocity_m_s is flat: three numbers (x, y, z) per gust
            raise ParamsError(g.source, g.key('velocity_m_s'),
                              'needs three numbers (x, y, z [m/s]) per gust, flat')
        for i, (t0, dur) in enumerate(zip(starts, durations)):
            v = tuple(_finite(g, 'velocity_m_s', 3 * i + k, peaks[3 * i + k], -50.0, 50.0)
                      for k in range(3))
            gusts.append(Gust(_finite(g, 'start_s', i, t0, 0.0, 1e6),
                              _finite(g, 'duration_s', i, dur, 1e-3, 1e4), v))  # type: ignore
        g.finish()
    turbulence = _turbulence(f.sub('turbulence'), math.hypot(*velocity)) \
        if f.has('turbulence') else None
    rate = f.number('sample_rate_hz', minimum=10.0, maximum=1000.0) \
        if f.has('sample_rate_hz') else 100.0
    f.finish()
    return WindModel(velocity_m_s=velocity, gusts=tuple(gusts),  # type: ignore[arg-type]
                     turbulence=turbulence, sample_rate_hz=rate)


def effects_from_fields(f: Fields, vehicle_rotor_radius_m: float | None = None,
                        ground: GroundParams | None = None) -> WorldEffects:
    """The effect keys of a ``scenario`` mapping (each optional, each strict).

    ``ground_effect`` acts near the scenario's floor (``ground``; without one it has none to act
    near and is left out); its ``rotor_radius_m`` defaults to the vehicle's
    ``propeller_radius_m``.
    """
    motors = drag = payload = wind = ge = imbalance = battery = None
    if f.has('motors'):
        m = f.sub('motors')
        d = MotorModel()
        motors = MotorModel(
            m.number('time_constant_up_s', positive=True, maximum=1.0)
            if m.has('time_constant_up_s') else d.time_constant_up_s,
            m.number('time_constant_down_s', positive=True, maximum=1.0)
            if m.has('time_constant_down_s') else d.time_constant_down_s,
            m.number('speed_noise_std_rad_s', minimum=0.0, maximum=500.0)
            if m.has('speed_noise_std_rad_s') else d.speed_noise_std_rad_s,
            m.number('speed_noise_time_constant_s', minimum=0.002, maximum=10.0)
            if m.has('speed_noise_time_constant_s') else d.speed_noise_time_constant_s)
        m.finish()
    if f.has('drag'):
        m = f.sub('drag')
        d2 = DragModel()
        drag = DragModel(
            m.number('rotor_drag_coefficient', minimum=0.0, maximum=0.01)
            if m.has('rotor_drag_coefficient') else d2.rotor_drag_coefficient,
            m.number('rolling_moment_coefficient', minimum=0.0, maximum=1e-3)
            if m.has('rolling_moment_coefficient') else d2.rolling_moment_coefficient,
            m.number('body_drag_n_s2_m2', minimum=0.0, maximum=10.0)
            if m.has('body_drag_n_s2_m2') else d2.body_drag_n_s2_m2,
            m.number('axial_drag_coefficient', minimum=0.0, maximum=0.01)
            if m.has('axial_drag_coefficient') else d2.axial_drag_coefficient)
        m.finish()
    if f.has('payload_drag'):
        m = f.sub('payload_drag')
        payload = PayloadDrag(m.number('drag_area_m2', minimum=0.0, maximum=1.0),
                              m.number('air_density_kg_m3', positive=True, maximum=2.0)
                              if m.has('air_density_kg_m3') else 1.204)
        m.finish()
    if f.has('wind'):
        wind = _wind(f.sub('wind'))
    if f.has('ground_effect'):
        m = f.sub('ground_effect')
        radius = m.number('rotor_radius_m', positive=True, maximum=1.0) \
            if m.has('rotor_radius_m') else vehicle_rotor_radius_m
        if radius is None and ground is not None:
            raise ParamsError(f.source, f.key('ground_effect.rotor_radius_m'),
                              "missing (the vehicle file gives no propeller_radius_m)")
        ge = None if ground is None or radius is None else GroundEffect(radius)
        m.finish()
    if f.has('blade_imbalance'):
        m = f.sub('blade_imbalance')
        rotors, masses, radii, times = _lists(m, ('rotor', 'mass_kg', 'radius_m', 'time_s'))
        for i, r in enumerate(rotors):
            if isinstance(r, bool) or r not in (1, 2, 3, 4):
                raise ParamsError(m.source, f'{m.key("rotor")}[{i}]',
                                  f'must be a rotor number 1..4, got {r!r}')
        if len(set(rotors)) != len(rotors):
            raise ParamsError(m.source, m.key('rotor'), f'names a rotor twice: {rotors}')
        imbalance = BladeImbalance(
            tuple(rotors), tuple(_finite(m, 'mass_kg', i, v, 0.0, 0.1)
                                 for i, v in enumerate(masses)),
            tuple(_finite(m, 'radius_m', i, v, 0.0, 1.0) for i, v in enumerate(radii)),
            tuple(_finite(m, 'time_s', i, v, 0.0, 1e6) for i, v in enumerate(times)))
        m.finish()
    if f.has('battery'):
        m = f.sub('battery')
        if m.has('curve_time_s'):
            ts, vs = _lists(m, ('curve_time_s', 'curve_voltage_v'))
            times_ = tuple(_finite(m, 'curve_time_s', i, v, 0.0, 1e6) for i, v in enumerate(ts))
            volts = tuple(_finite(m, 'curve_voltage_v', i, v, 0.1, 100.0)
                          for i, v in enumerate(vs))
            if len(ts) < 2 or any(b <= a for a, b in zip(times_, times_[1:])) or times_[0] != 0:
                raise ParamsError(m.source, m.key('curve_time_s'),
                                  'needs two or more increasing times from 0 [s]')
        else:
            full = m.number('voltage_full_v', positive=True, maximum=100.0)
            empty = m.number('voltage_empty_v', positive=True, maximum=full)
            endurance = m.number('endurance_s', positive=True, maximum=1e5)
            times_, volts = (0.0, endurance), (full, empty)
        battery = Battery(times_, volts)
        m.finish()
    return WorldEffects(motors, drag, payload, wind, ge, imbalance, battery)


def effects_mapping(effects: WorldEffects) -> dict[str, Any]:
    """The scenario keys that :func:`effects_from_fields` reads back as ``effects``."""
    e, out = effects, {}  # type: ignore[var-annotated]
    if e.motors is not None:
        out['motors'] = {'time_constant_up_s': e.motors.time_constant_up_s,
                         'time_constant_down_s': e.motors.time_constant_down_s}
        if e.motors.speed_noise_std_rad_s > 0.0:
            out['motors']['speed_noise_std_rad_s'] = e.motors.speed_noise_std_rad_s
            out['motors']['speed_noise_time_constant_s'] = \
                e.motors.speed_noise_time_constant_s
    if e.drag is not None:
        out['drag'] = {'rotor_drag_coefficient': e.drag.rotor_drag_coefficient,
                       'rolling_moment_coefficient': e.drag.rolling_moment_coefficient,
                       'body_drag_n_s2_m2': e.drag.body_drag_n_s2_m2,
                       'axial_drag_coefficient': e.drag.axial_drag_coefficient}
    if e.payload_drag is not None:
        out['payload_drag'] = {'drag_area_m2': e.payload_drag.drag_area_m2,
                               'air_density_kg_m3': e.payload_drag.air_density_kg_m3}
    if e.wind is not None:
        w = e.wind
        wind: dict[str, Any] = {'velocity_m_s': list(w.velocity_m_s),
                                'sample_rate_hz': w.sample_rate_hz}
        if w.gusts:
            wind['gusts'] = {'start_s': [g.start_s for g in w.gusts],
                             'duration_s': [g.duration_s for g in w.gusts],
                             'velocity_m_s': [v for g in w.gusts for v in g.velocity_m_s]}
        if w.turbulence is not None:
            t = w.turbulence
            if t.model == 'indoor':
                wind['turbulence'] = {'model': 'indoor', 'intensity_m_s': t.sigma_m_s[0],
                                      'length_m': t.length_m[0], 'airspeed_m_s': t.airspeed_m_s}
            else:
                wind['turbulence'] = {'model': 'dryden',
                                      'wind_speed_20ft_m_s': t.wind_speed_20ft_m_s,
                                      'altitude_m': t.altitude_m, 'airspeed_m_s': t.airspeed_m_s}
        out['wind'] = wind
    if e.ground_effect is not None:
        out['ground_effect'] = {'rotor_radius_m': e.ground_effect.rotor_radius_m}
    if e.blade_imbalance is not None:
        b = e.blade_imbalance
        out['blade_imbalance'] = {'rotor': list(b.rotor), 'mass_kg': list(b.mass_kg),
                                  'radius_m': list(b.radius_m), 'time_s': list(b.time_s)}
    if e.battery is not None:
        out['battery'] = {'curve_time_s': list(e.battery.time_s),
                          'curve_voltage_v': list(e.battery.voltage_v)}
    return out


# ------------------------------------------------------------------------------------------
# the air


class AirField:
    """The air's velocity samples v_air(k / rate) (world ENU, m/s) of a :class:`WindModel`.

    Turbulence is drawn from the world's seed (its own stream); samples are made in blocks as
    time goes on, and blocks or one long draw give the same samples.
    """

    BLOCK = 1024

    def __init__(self, wind: WindModel | None, seed: int) -> None:
        self.wind = wind
        self.period_s = 1.0 / (wind.sample_rate_hz if wind is not None else 100.0)
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[2])
        self._x = np.zeros(5)  # the turbulence filters' state (u; v, v'; w, w')
        self.samples = np.zeros((0, 3))
        self._filters = None if wind is None or wind.turbulence is None else \
            _dryden_filters(wind.turbulence, self.period_s)

    def cover(self, t_end_s: float, run: Any = None) -> np.ndarray:
        """The samples up to at least ``t_end_s`` (and one beyond, for the interpolation).

        ``run``: :func:`dryden_run` compiled (the campaign's batch passes it); the same samples.
        """
        need = int(math.ceil(t_end_s / self.period_s)) + 2
        while self.samples.shape[0] < need:
            self.samples = np.vstack([self.samples,
                                      self._block(self.samples.shape[0], run or dryden_run)])
        return self.samples

    def _block(self, k0: int, run: Any) -> np.ndarray:
        n = self.BLOCK
        t = (k0 + np.arange(n)) * self.period_s
        out = np.zeros((n, 3))
        if self.wind is None:
            return out
        out += np.asarray(self.wind.velocity_m_s)
        for g in self.wind.gusts:
            s = (t - g.start_s) / g.duration_s
            shape = np.where((s >= 0.0) & (s <= 1.0), 0.5 * (1.0 - np.cos(2.0 * np.pi * s)), 0.0)
            out += shape[:, None] * np.asarray(g.velocity_m_s)
        if self._filters is not None:
            run(self._filters, self._x, self._rng.standard_normal((n, 5)), out)
        return out


#: the motors' speed noise sample period [s]
MOTOR_NOISE_PERIOD_S = 1e-3


class MotorNoise:
    """The rotors' speed noise n_i(k / 1 kHz) [rad/s] of a :class:`MotorModel`, (n, 4).

    Each rotor's a first-order Gauss-Markov process, exact on the 1 ms grid:
    n(k+1) = a n(k) + sigma sqrt(1 - a^2) xi, a = e^(-dt / tau), from its stationary state; drawn
    from the world's seed (its own stream) in blocks as time goes on (blocks or one long draw
    give the same samples), interpolated linearly between samples.
    """

    BLOCK = 4096
    PERIOD_S = MOTOR_NOISE_PERIOD_S

    def __init__(self, motors: MotorModel | None, seed: int) -> None:
        on = motors is not None and motors.speed_noise_std_rad_s > 0.0
        self.motors = motors if on else None
        self.period_s = self.PERIOD_S
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(6)[5])
        self.coef = np.zeros(2)
        self._x = np.zeros(4)
        if self.motors is not None:
            a = math.exp(-self.period_s / self.motors.speed_noise_time_constant_s)
            sigma = self.motors.speed_noise_std_rad_s
            self.coef = np.array([a, sigma * math.sqrt(1.0 - a * a)])
            self._x = sigma * self._rng.standard_normal(4)  # stationary at t = 0
        self.samples = np.zeros((0, 4))

    def cover(self, t_end_s: float, run: Any = None) -> np.ndarray:
        """The samples up to at least ``t_end_s`` (and one beyond, for the interpolation).

        ``run``: :func:`gauss_markov_run` compiled (the campaign's batch passes it).
        """
        need = int(math.ceil(t_end_s / self.period_s)) + 2
        while self.samples.shape[0] < need:
            out = np.zeros((self.BLOCK, 4))
            if self.motors is not None:
                (run or gauss_markov_run)(self.coef, self._x,
                                          self._rng.standard_normal((self.BLOCK, 4)), out)
            self.samples = np.vstack([self.samples, out])
        return self.samples


@jitable
def gauss_markov_run(coef: Any, x: Any, normals: Any, out: Any) -> None:
    """Write the first-order Gauss-Markov processes ``x`` (m,) into ``out`` (n, m), advancing x.

    ``coef`` = (a, b): x(k+1) = a x(k) + b n(k); sample k is x before update k.
    """
    for k in range(out.shape[0]):
        for i in range(out.shape[1]):
            out[k, i] = x[i]
            x[i] = coef[0] * x[i] + coef[1] * normals[k, i]


@jitable
def motor_noise_at(noise: Any, t_s: float) -> tuple[float, float, float, float]:
    """n(t) [rad/s] of the four rotors: the samples ``noise`` (n, 4) on the 1 ms grid, linear."""
    n = noise.shape[0]
    x = t_s / MOTOR_NOISE_PERIOD_S
    k = int(math.floor(x))
    if k < 0:
        k, x = 0, 0.0
    if k >= n - 1:
        return noise[n - 1, 0], noise[n - 1, 1], noise[n - 1, 2], noise[n - 1, 3]
    a = x - k
    return ((1.0 - a) * noise[k, 0] + a * noise[k + 1, 0],
            (1.0 - a) * noise[k, 1] + a * noise[k + 1, 1],
            (1.0 - a) * noise[k, 2] + a * noise[k + 1, 2],
            (1.0 - a) * noise[k, 3] + a * noise[k + 1, 3])


def _dryden_filters(t: Turbulence, dt: float) -> tuple:
    """The turbulence filters discretised exactly on the sample period ``dt`` [s].

    x (longitudinal): sigma sqrt(2 L / (pi V)) / (1 + T s), T = L / V: AR(1) with a = e^(-dt/T)
    and stationary std sigma. y, z (lateral, vertical): sigma sqrt(L / (pi V)) (1 + sqrt(3) T s)
    / (1 + T s)^2: the state x'' + 2p x' + p^2 x = n (p = 1/T) with output
    sigma (x + sqrt(3) T x') / T^(3/2), whose stationary variance is sigma^2 (the state's is
    diag(1/(4 p^3), 1/(4 p))); its transition e^(A dt) in closed form and the noise covariance
    integrated numerically, the lateral and vertical filters starting each from its own
    stationary state at zero.
    """
    sig, length, v = t.sigma_m_s, t.length_m, t.airspeed_m_s
    tu = length[0] / v
    a_u = math.exp(-dt / tu)
    b_u = sig[0] * math.sqrt(1.0 - a_u * a_u)
    phis, chols, cs = [], [], []
    for axis in (1, 2):
        tt = length[axis] / v
        p = 1.0 / tt
        e = math.exp(-p * dt)
        phi = e * np.array([[1.0 + p * dt, dt], [-p * p * dt, 1.0 - p * dt]])
        s = np.linspace(0.0, dt, 2001)
        g = np.exp(-p * s)[None, :] * np.vstack([s, 1.0 - p * s])
        prod = g[:, None, :] * g[None, :, :]
        q = ((prod[:, :, 1:] + prod[:, :, :-1]) * 0.5 * np.diff(s)).sum(axis=2)  # trapezoid
        chols.append(np.linalg.cholesky(q))
        phis.append(phi)
        cs.append(sig[axis] * np.array([1.0, math.sqrt(3.0) * tt]) / tt ** 1.5)
    return np.array([a_u, b_u] + [float(v) for axis in range(2) for v in (
        *phis[axis].ravel(), chols[axis][0, 0], chols[axis][1, 0], chols[axis][1, 1],
        *cs[axis])])


@jitable
def dryden_run(coef: Any, x: Any, normals: Any, out: Any) -> None:
    """Add the turbulence of the filters ``coef`` to ``out`` (n, 3), advancing ``x`` (5,).

    ``coef`` (20,) of :func:`_dryden_filters`: a_u, b_u, then per axis y, z the transition
    (4, row by row), the noise's Cholesky factor (l11, l21, l22) and the output row (2);
    ``normals`` (n, 5) the block's draws. Sample k is the filters' output before update k.
    """
    for k in range(out.shape[0]):
        out[k, 0] += x[0]
        x[0] = coef[0] * x[0] + coef[1] * normals[k, 0]
        for axis in range(2):
            o = 2 + 9 * axis
            s = 1 + 2 * axis
            x1, x2 = x[s], x[s + 1]
            out[k, 1 + axis] += coef[o + 7] * x1 + coef[o + 8] * x2
            n1, n2 = normals[k, s], normals[k, s + 1]
            x[s] = coef[o] * x1 + coef[o + 1] * x2 + coef[o + 4] * n1
            x[s + 1] = coef[o + 2] * x1 + coef[o + 3] * x2 + coef[o + 5] * n1 + coef[o + 6] * n2


# ------------------------------------------------------------------------------------------
# packing for world_advance


@dataclass
class EffectsPack:
    """What :func:`world_advance` takes besides the plant's state: ``ec``, the arrays, the air."""

    ec: tuple[float, ...]
    imbalance: np.ndarray  # (4, 3): m r [kg m], start [s], on
    battery: np.ndarray  # (K, 2): time [s], V(t)/V(0)
    air: AirField
    noise: MotorNoise


#: indices of ``ec``
EC_ON, EC_MOTORS, EC_TAU_UP, EC_TAU_DOWN, EC_K_ROTOR, EC_K_ROLL, EC_K_BODY, EC_K_PAYLOAD, \
    EC_GROUND_EFFECT, EC_ROTOR_RADIUS, EC_FLOOR_Z, EC_IMBALANCE, EC_BATTERY, EC_AIR, \
    EC_AIR_PERIOD, EC_ARM, EC_K_AXIAL, EC_MOTOR_NOISE = range(18)
EC_LENGTH = 18


def effects_pack(effects: WorldEffects, vehicle: VehicleParams, ground: GroundParams | None,
                 seed: int) -> EffectsPack:
    """The constants and arrays of ``effects`` for ``vehicle`` (``seed``: the world's)."""
    e = effects
    ec = [0.0] * EC_LENGTH
    ec[EC_ON] = 0.0 if e.ideal else 1.0
    if e.motors is not None:
        ec[EC_MOTORS], ec[EC_TAU_UP], ec[EC_TAU_DOWN] = \
            1.0, e.motors.time_constant_up_s, e.motors.time_constant_down_s
    if e.drag is not None:
        ec[EC_K_ROTOR] = e.drag.rotor_drag_coefficient
        ec[EC_K_ROLL] = e.drag.rolling_moment_coefficient
        ec[EC_K_BODY] = e.drag.body_drag_n_s2_m2
        ec[EC_K_AXIAL] = e.drag.axial_drag_coefficient
    if e.payload_drag is not None:
        ec[EC_K_PAYLOAD] = e.payload_drag.coefficient
    if e.ground_effect is not None and ground is not None:
        ec[EC_GROUND_EFFECT], ec[EC_ROTOR_RADIUS] = 1.0, e.ground_effect.rotor_radius_m
        ec[EC_FLOOR_Z] = ground.floor_z_m if ground is not None else 0.0
    imbalance = np.zeros((4, 3))
    if e.blade_imbalance is not None:
        ec[EC_IMBALANCE] = 1.0
        b = e.blade_imbalance
        for rotor, m, r, t in zip(b.rotor, b.mass_kg, b.radius_m, b.time_s):
            imbalance[rotor - 1] = (m * r, t, 1.0)
    battery = np.array([[0.0, 1.0], [1.0, 1.0]])
    if e.battery is not None:
        ec[EC_BATTERY] = 1.0
        v0 = e.battery.voltage_v[0]
        battery = np.array([[t, v / v0] for t, v in zip(e.battery.time_s, e.battery.voltage_v)])
    air = AirField(e.wind, seed)
    if e.wind is not None:
        ec[EC_AIR], ec[EC_AIR_PERIOD] = 1.0, air.period_s
    else:
        ec[EC_AIR_PERIOD] = air.period_s
    ec[EC_ARM] = vehicle.arm_length_m
    noise = MotorNoise(e.motors, seed)
    if noise.motors is not None:
        ec[EC_MOTOR_NOISE] = 1.0
    return EffectsPack(tuple(ec), imbalance, battery, air, noise)


def effects_state(speeds_rad_s: tuple[float, float, float, float]
                  ) -> tuple[float, float, float, float, float, float, float, float]:
    """e at rest in the given motor speeds, every phase 0."""
    return (speeds_rad_s[0], speeds_rad_s[1], speeds_rad_s[2], speeds_rad_s[3],
            0.0, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------
# the effects' maths (compiled by the campaign engine as well)


@jitable
def air_velocity(air: Any, period_s: float, t_s: float) -> tuple[float, float, float]:
    """v_air(t) [m/s] world: the samples ``air`` (n, 3) interpolated linearly."""
    n = air.shape[0]
    x = t_s / period_s
    k = int(math.floor(x))
    if k < 0:
        return air[0, 0], air[0, 1], air[0, 2]
    if k >= n - 1:
        return air[n - 1, 0], air[n - 1, 1], air[n - 1, 2]
    a = x - k
    return ((1.0 - a) * air[k, 0] + a * air[k + 1, 0], (1.0 - a) * air[k, 1] + a * air[k + 1, 1],
            (1.0 - a) * air[k, 2] + a * air[k + 1, 2])


@jitable
def battery_scale(curve: Any, t_s: float) -> float:
    """V(t)/V(0) of the curve (K, 2) of (time [s], V/V(0)), held past its end."""
    n = curve.shape[0]
    if t_s <= curve[0, 0]:
        return curve[0, 1]
    for k in range(n - 1):
        if t_s < curve[k + 1, 0]:
            a = (t_s - curve[k, 0]) / (curve[k + 1, 0] - curve[k, 0])
            return (1.0 - a) * curve[k, 1] + a * curve[k + 1, 1]
    return curve[n - 1, 1]


@jitable
def motor_lag(speed: float, target: float, tau_up: float, tau_down: float, h: float) -> float:
    """The speed [rad/s] after ``h`` [s] of w' = (target - w) / tau (exact; tau up or down)."""
    tau = tau_up if target > speed else tau_down
    return target + (speed - target) * math.exp(-h / tau)


@jitable
def ground_effect_ratio(radius_m: float, height_m: float) -> float:
    """T_IGE / T_OGE = 1 / (1 - (R / 4 z)^2) (Cheeseman and Bennett), z held >= R / 2."""
    z = max(height_m, 0.5 * radius_m)
    r = radius_m / (4.0 * z)
    return 1.0 / (1.0 - r * r)


@jitable
def world_advance(c: tuple[float, ...], gc: tuple[float, ...], ec: tuple[float, ...],
                  air: Any, noise: Any, imb: Any, batt: Any, y: tuple[float, ...],
                  w: tuple[float, ...],
                  e: tuple[float, ...], speeds: tuple[float, float, float, float],
                  rows: tuple[float, ...], t_s: float, dt: float
                  ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], int,
                             tuple[float, ...]]:
    """(y, w, e, events, u) after ``dt`` [s] with the rotors commanded to ``speeds`` [rad/s].

    u: the plant's input of the last substep (:func:`plant_deriv`'s), for the accelerometer.

    ``rows``: the rotors' actual mixer matrix (Remark 2, damaged; 16 entries row by row),
    mapping squared speeds to (f, tau); c, gc, y, w as :func:`~fts_aerial.core.plant.
    hybrid_advance`; ``ec``, ``air``, ``noise`` (the motors' speed noise samples), ``imb``,
    ``batt`` of :func:`effects_pack`; e the effects' state (:func:`effects_state`); t_s the time
    at the start [s].

    The ideal world (``ec`` all off) is exactly :func:`hybrid_advance` with the wrench of the
    commanded speeds held. Otherwise each substep of at most 1 ms: the battery scales the
    targets, the motors lag towards them (their speed noise on top, outside the lag's state),
    the wrench of their mean speed over the substep (ground effect on the thrust), the drags and
    the imbalance, then one
    :func:`hybrid_advance` substep with that input held.
    """
    if ec[EC_ON] < 0.5:
        s1, s2, s3, s4 = (speeds[0] * speeds[0], speeds[1] * speeds[1], speeds[2] * speeds[2],
                          speeds[3] * speeds[3])
        f, t1, t2, t3 = mixer_wrench(rows, s1, s2, s3, s4)
        u = (f, t1, t2, t3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        y, w, events = hybrid_advance(c, gc, y, w, u, dt)
        return y, w, (speeds[0], speeds[1], speeds[2], speeds[3], e[4], e[5], e[6], e[7]), \
            events, u
    n = max(1, math.ceil(dt / MAX_SUBSTEP_S - 1e-9))
    h = dt / n
    events = 0
    arm = ec[EC_ARM]
    u = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(n):
        t = t_s + k * h
        scale = battery_scale(batt, t) if ec[EC_BATTERY] > 0.5 else 1.0
        w_old = (e[0], e[1], e[2], e[3])
        if ec[EC_MOTORS] > 0.5:
            w_new = (motor_lag(e[0], scale * speeds[0], ec[EC_TAU_UP], ec[EC_TAU_DOWN], h),
                     motor_lag(e[1], scale * speeds[1], ec[EC_TAU_UP], ec[EC_TAU_DOWN], h),
                     motor_lag(e[2], scale * speeds[2], ec[EC_TAU_UP], ec[EC_TAU_DOWN], h),
                     motor_lag(e[3], scale * speeds[3], ec[EC_TAU_UP], ec[EC_TAU_DOWN], h))
        else:
            w_new = (scale * speeds[0], scale * speeds[1], scale * speeds[2], scale * speeds[3])
        if ec[EC_MOTOR_NOISE] > 0.5:
            n0, n1 = motor_noise_at(noise, t), motor_noise_at(noise, t + h)
            u, ph = _effects_input(c, ec, air, imb, y, w, e,
                                   (w_old[0] + n0[0], w_old[1] + n0[1], w_old[2] + n0[2],
                                    w_old[3] + n0[3]),
                                   (w_new[0] + n1[0], w_new[1] + n1[1], w_new[2] + n1[2],
                                    w_new[3] + n1[3]), rows, arm, t, h)
        else:
            u, ph = _effects_input(c, ec, air, imb, y, w, e, w_old, w_new, rows, arm, t, h)
        y, w, ev = hybrid_advance(c, gc, y, w, u, h)
        events |= ev
        e = (w_new[0], w_new[1], w_new[2], w_new[3], ph[0], ph[1], ph[2], ph[3])
    return y, w, e, events, u


@jitable
def specific_force(c: tuple[float, ...], y: tuple[float, ...], w: tuple[float, ...],
                   u: tuple[float, ...]) -> tuple[float, float, float]:
    """What an accelerometer on the vehicle reads: R^T (gamma'' + g e3), body FLU [m/s^2].

    gamma'' of (1)-(8) under u with the cable taut, of the vehicle alone under thrust and F_dis
    with it slack; g e3 (the floor's push) standing on the floor.
    """
    qw, qx, qy, qz = y[10], y[11], y[12], y[13]
    g = c[3]
    if w[7] != 0.0:  # on the floor (landed or crashed): at rest on it
        ax, ay, az = 0.0, 0.0, 0.0
    elif w[0] == 0.0:  # taut, airborne
        d = plant_deriv(c, y, y, 0.0, u)
        ax, ay, az = d[3], d[4], d[5]
    else:
        f, big_m = u[0], c[0]
        ax = (f * 2.0 * (qx * qz + qw * qy) + u[4]) / big_m
        ay = (f * 2.0 * (qy * qz - qw * qx) + u[5]) / big_m
        az = (f * (1.0 - 2.0 * (qx * qx + qy * qy)) + u[6]) / big_m - g
    az += g
    # R^T a
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = vec3.quat_to_rot((qw, qx, qy, qz))
    return (r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az,
            r02 * ax + r12 * ay + r22 * az)


@jitable
def _effects_input(c: tuple[float, ...], ec: tuple[float, ...], air: Any, imb: Any,
                   y: tuple[float, ...], w: tuple[float, ...], e: tuple[float, ...],
                   w_old: tuple[float, float, float, float],
                   w_new: tuple[float, float, float, float], rows: tuple[float, ...],
                   arm: float, t: float, h: float
                   ) -> tuple[tuple[float, ...], tuple[float, float, float, float]]:
    """The plant's input u (:func:`plant_deriv`) over one substep and the rotors' new phases."""
    qw, qx, qy, qz = y[10], y[11], y[12], y[13]
    # R (body -> world), row by row
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = vec3.quat_to_rot((qw, qx, qy, qz))
    wind = air_velocity(air, ec[EC_AIR_PERIOD], t + 0.5 * h) if ec[EC_AIR] > 0.5 else \
        (0.0, 0.0, 0.0)
    vrx, vry, vrz = y[3] - wind[0], y[4] - wind[1], y[5] - wind[2]
    # body-frame air-relative velocity of the centre of mass
    bx = r00 * vrx + r10 * vry + r20 * vrz
    by = r01 * vrx + r11 * vry + r21 * vrz
    bz = r02 * vrx + r12 * vry + r22 * vrz
    v = (bx, by, bz)
    a = _rotor_input(0, ec, imb, rows, arm, y, r20, r21, v, w_old[0], w_new[0], e[4], t, h)
    b = _rotor_input(1, ec, imb, rows, arm, y, r20, r21, v, w_old[1], w_new[1], e[5], t, h)
    d = _rotor_input(2, ec, imb, rows, arm, y, r20, r21, v, w_old[2], w_new[2], e[6], t, h)
    g = _rotor_input(3, ec, imb, rows, arm, y, r20, r21, v, w_old[3], w_new[3], e[7], t, h)
    f, t1, t2, t3 = a[0] + b[0] + d[0] + g[0], a[1] + b[1] + d[1] + g[1], \
        a[2] + b[2] + d[2] + g[2], a[3] + b[3] + d[3] + g[3]
    fbx, fby, fbz = a[4] + b[4] + d[4] + g[4], a[5] + b[5] + d[5] + g[5], \
        a[10] + b[10] + d[10] + g[10]
    m1, m2, m3 = a[6] + b[6] + d[6] + g[6], a[7] + b[7] + d[7] + g[7], \
        a[8] + b[8] + d[8] + g[8]
    # rotor forces to world; body drag; the payload's drag
    fdx = r00 * fbx + r01 * fby + r02 * fbz
    fdy = r10 * fbx + r11 * fby + r12 * fbz
    fdz = r20 * fbx + r21 * fby + r22 * fbz
    kb = ec[EC_K_BODY]
    if kb > 0.0:
        vr = math.sqrt(vrx * vrx + vry * vry + vrz * vrz)
        fdx -= kb * vr * vrx
        fdy -= kb * vr * vry
        fdz -= kb * vr * vrz
    fpx, fpy, fpz = 0.0, 0.0, 0.0
    kp = ec[EC_K_PAYLOAD]
    if kp > 0.0:
        vp = payload_state(c, y, w)[1]
        ux, uy, uz = vp[0] - wind[0], vp[1] - wind[1], vp[2] - wind[2]
        vr = math.sqrt(ux * ux + uy * uy + uz * uz)
        fpx, fpy, fpz = -kp * vr * ux, -kp * vr * uy, -kp * vr * uz
    u = (f, t1, t2, t3, fdx, fdy, fdz, m1, m2, m3, fpx, fpy, fpz)
    return u, (a[9], b[9], d[9], g[9])


@jitable
def _rotor_input(i: int, ec: tuple[float, ...], imb: Any, rows: tuple[float, ...], arm: float,
                 y: tuple[float, ...], r20: float, r21: float, v: tuple[float, float, float],
                 w_old: float, w_new: float, phase: float, t: float, h: float
                 ) -> tuple[float, float, float, float, float, float, float, float, float,
                            float, float]:
    """Rotor i's share over a substep: (f, tau (3), F body x, y, M body (3), phase, F body z).

    At its mean speed over the substep: the thrust and torque of its column of the actual
    mixer matrix (thrust times the ground effect at its hub), its rotor-plane drag, axial
    inflow drag and flapping moment at the hub's air-relative velocity (the body's ``v`` plus
    Omega x r_i), the imbalance's mean force over the substep's turn, and the moments of
    those forces at the hub.
    """
    wm = 0.5 * (w_old + w_new)
    sq = wm * wm
    px, py = ROTOR_POSITIONS_UNIT[i][0] * arm, ROTOR_POSITIONS_UNIT[i][1] * arm
    ratio = 1.0
    if ec[EC_GROUND_EFFECT] > 0.5:  # the hub's height above the floor
        ratio = ground_effect_ratio(ec[EC_ROTOR_RADIUS],
                                    y[2] + r20 * px + r21 * py - ec[EC_FLOOR_Z])
    hx = v[0] - y[16] * py
    hy = v[1] + y[16] * px
    hz = v[2] + y[14] * py - y[15] * px
    kr = ec[EC_K_ROTOR] * abs(wm)
    fx, fy = -kr * hx, -kr * hy
    fz = -ec[EC_K_AXIAL] * abs(wm) * hz
    km = ec[EC_K_ROLL] * abs(wm)
    dphi = ROTOR_SPIN[i] * wm * h
    if ec[EC_IMBALANCE] > 0.5 and imb[i, 2] > 0.5 and t >= imb[i, 1] and abs(dphi) > 1e-12:
        amp = imb[i, 0] * sq
        fx += amp * (math.sin(phase + dphi) - math.sin(phase)) / dphi
        fy += amp * (math.cos(phase) - math.cos(phase + dphi)) / dphi
    return (rows[i] * ratio * sq, rows[4 + i] * ratio * sq, rows[8 + i] * ratio * sq,
            rows[12 + i] * sq, fx, fy, km * hy + py * fz, -km * hx - px * fz, px * fy - py * fx,
            _wrap(phase + dphi), fz)


@jitable
def _wrap(angle: float) -> float:
    """``angle`` [rad] into [0, 2 pi)."""
    return angle - 2.0 * math.pi * math.floor(angle / (2.0 * math.pi))


# ------------------------------------------------------------------------------------------
# the plant with its world, driven by rotor speeds (what fts-sim and the plant node fly)


class RotorWorld:
    """The :class:`~fts_aerial.core.plant.Plant` in the world's effects, driven by rotor speeds.

    :meth:`advance` is :func:`world_advance` on the plant's state; the motors start at the
    hover speed when the vehicle starts in the air, at rest on the floor.
    """

    def __init__(self, plant: Plant, effects: WorldEffects, seed: int) -> None:
        self.plant = plant
        self.effects = effects
        self.pack = effects_pack(effects, plant.vehicle, plant.ground, seed)
        v = plant.vehicle
        hover = math.sqrt(v.hover_thrust_n / (4.0 * v.thrust_coeff))
        start = 0.0 if plant.vehicle_mode != 'airborne' else hover
        self.e = effects_state((start, start, start, start))
        self._still_air = np.zeros((2, 3))
        self._no_noise = np.zeros((2, 4))

    @property
    def motor_speeds_rad_s(self) -> np.ndarray:
        """The rotors' actual speeds [rad/s] (their commands, without ``motors``)."""
        return np.array(self.e[:4])

    def advance(self, t_s: float, speeds_rad_s: tuple[float, float, float, float],
                rows: tuple[float, ...], dt: float) -> None:
        """Advance the plant by ``dt`` [s] from ``t_s`` with the rotors commanded to ``speeds``.

        ``rows``: the rotors' actual mixer matrix (16 entries, :attr:`Mixer.actual_rows`).
        """
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f'dt must be a positive finite duration, got {dt}')
        p = self.pack
        air = p.air.cover(t_s + dt) if p.ec[EC_AIR] > 0.5 else self._still_air
        noise = p.noise.cover(t_s + dt) if p.ec[EC_MOTOR_NOISE] > 0.5 else self._no_noise
        speeds = (float(speeds_rad_s[0]), float(speeds_rad_s[1]), float(speeds_rad_s[2]),
                  float(speeds_rad_s[3]))
        y, w = self.plant.hybrid_state
        y, w, self.e, events, u = world_advance(self.plant.constants, self.plant.ground_consts,
                                                p.ec, air, noise, p.imbalance, p.battery, y, w,
                                                self.e,
                                                speeds, rows, t_s, dt)
        self.plant.commit(y, w, u, dt, events)

    def specific_force(self) -> np.ndarray:
        """What the accelerometer reads now, body FLU [m/s^2] (:func:`specific_force`)."""
        y, w = self.plant.hybrid_state
        return np.array(specific_force(self.plant.constants, y, w, self.plant.last_input))
