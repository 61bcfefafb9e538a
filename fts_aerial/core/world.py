"""The simulated world around the controller, one implementation offline and live.

Blade-damage events, motion capture, the IMU and the true disturbance, for the offline runner
and the live plant node alike.

Times are int nanoseconds of simulation time from take-off (t = 0 of the scenario); positions
world ENU [m]; quaternions (w, x, y, z) body FLU to world.

The mocap model: frames at ``rate_hz`` on an exact grid, each with white noise on the two
positions [m] and on the orientation (rotation vector, rad), delivered ``latency_s`` after their
capture. A frame is lost as a whole inside a ``dropouts_s`` window or, independently, with
``dropout_probability``; inside a ``payload_occlusions_s`` window the payload marker is missing
from the frame. Frame k of a run takes row k of two streams of the seed, nine standard normals
(orientation, quad position, payload position) and one uniform (loss), drawn in blocks
(:meth:`MocapSimulator.frame_draws`), so that a seed gives the same frames wherever the model
runs: the live plant, ``fts-sim`` and the campaign engine, which draws a whole run's rows at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

import numpy as np

from fts_aerial.core import vec3
from fts_aerial.core.damage import MixerOutput
from fts_aerial.core.jit import jitable
from fts_aerial.core.params import ParamsError, Fields
from fts_aerial.core.plant import GroundParams
from fts_aerial.core.timing import NS

__all__ = ['DamageEvent', 'MocapModel', 'MocapFrame', 'ImuSample', 'MocapSimulator', 'ImuModel',
           'ImuSimulator', 'imu_gyro', 'imu_specific_force', 'imu_model_from_fields',
           'DamageSchedule', 'true_disturbance', 'damage_events_from_fields',
           'mocap_model_from_fields', 'mocap_pose', 'DRAW_BLOCK', 'ground_params_from_fields',
           'left_box']

#: frames' random rows drawn at a time by the scalar path
DRAW_BLOCK = 256


@dataclass(frozen=True)
class DamageEvent:
    """At ``time_s`` the blades of rotor ``rotor`` (1..4) are cut by ``fraction`` = Delta H/H."""

    time_s: float
    rotor: int
    fraction: float

    @property
    def time_ns(self) -> int:
        """The event's instant [ns from take-off]."""
        return int(round(self.time_s * NS))


@dataclass(frozen=True)
class MocapModel:
    """Simulated motion capture (see the module docstring).

    Rate [Hz]; white noise on positions [m] and on the orientation (rotation-vector std, rad);
    capture-to-delivery latency [s]; RNG seed; the chance that a frame is lost; windows
    (start, end) [s from take-off] in which every frame is lost, or only the payload marker.
    """

    rate_hz: float = 100.0
    position_noise_std_m: float = 0.0
    orientation_noise_std_rad: float = 0.0
    latency_s: float = 0.0
    seed: int = 0
    dropout_probability: float = 0.0
    dropouts_s: tuple[tuple[float, float], ...] = ()
    payload_occlusions_s: tuple[tuple[float, float], ...] = ()

    @property
    def period_ns(self) -> int:
        """Frame period [ns]."""
        return int(round(NS / self.rate_hz))

    @property
    def latency_ns(self) -> int:
        """Capture-to-delivery latency [ns]."""
        return int(round(self.latency_s * NS))


class MocapFrame(NamedTuple):
    """One captured frame: quad pose, payload marker (None: occluded), stamp = capture [ns]."""

    stamp_ns: int
    quad_position_m: np.ndarray
    quad_quaternion_wxyz: np.ndarray
    payload_position_m: np.ndarray | None


class ImuSample(NamedTuple):
    """The flight controller's report at a frame instant: body rate [rad/s], attitude (w,x,y,z).

    Not affected by mocap losses (the IMU is on board).
    """

    stamp_ns: int
    angular_velocity_rad_s: np.ndarray
    quaternion_wxyz: np.ndarray


@dataclass(frozen=True)
class ImuModel:
    """The gyro of the flight controller's report (a scenario's ``imu``; default: exact).

    White noise of density ``gyro_noise_density`` [rad/s/sqrt(Hz)], a bias that starts at a
    draw of std ``gyro_turn_on_bias_sigma_rad_s`` and walks with density
    ``gyro_random_walk`` [rad/s^2/sqrt(Hz)]: at a report rate r (the frame rate),
    omega_meas,k = omega_k + b_k + sigma_d sqrt(r) n_k,  b_(k+1) = b_k + sigma_w sqrt(1/r) n'_k;
    the accelerometer's specific force with white noise of density
    ``accel_noise_density`` [m/s^2/sqrt(Hz)]. Defaults: RotorS' ADIS16448 (0.0003394,
    3.8785e-5, 0.0087; 0.004).
    """

    gyro_noise_density: float = 0.0003394
    gyro_random_walk: float = 3.8785e-5
    gyro_turn_on_bias_sigma_rad_s: float = 0.0087
    accel_noise_density: float = 0.004


class ImuSimulator:
    """The gyro reports of an :class:`ImuModel`, one per frame (the seed's fourth stream).

    Report k takes row k of the draws (nine standard normals: the gyro's white noise and bias
    walk, the accelerometer's white noise); the turn-on bias is the stream's first three
    normals. Blocks or one draw give the same rows.
    """

    def __init__(self, model: ImuModel | None, seed: int, rate_hz: float) -> None:
        self.model = model
        self._rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[3])
        sigma0 = 0.0 if model is None else model.gyro_turn_on_bias_sigma_rad_s
        b = self._rng.standard_normal(3) * sigma0
        self.bias: vec3.Vec3 = (float(b[0]), float(b[1]), float(b[2]))
        self.white_std = 0.0 if model is None else model.gyro_noise_density * math.sqrt(rate_hz)
        self.walk_std = 0.0 if model is None else model.gyro_random_walk / math.sqrt(rate_hz)
        self.accel_std = 0.0 if model is None else \
            model.accel_noise_density * math.sqrt(rate_hz)
        self._rows: list[list[float]] = []
        self._next = 0
        # the autopilot's own reads of the same gyro, one per period (the seed's fifth stream)
        self._ap_rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(5)[4])
        self._ap_rows: list[list[float]] = []
        self._ap_next = 0

    def autopilot_draws(self, periods: int) -> np.ndarray:
        """The next ``periods`` rows of the autopilot's gyro noise, (periods, 3)."""
        return self._ap_rng.standard_normal((periods, 3))

    def autopilot_rate(self, omega: Sequence[float], period_s: float) -> np.ndarray:
        """The body rate [rad/s] the autopilot's rate loop reads in its next period.

        The same gyro as the reports (their bias) with the white noise of the loop's rate,
        sigma_d / sqrt(period); exact without a model.
        """
        if self.model is None:
            return np.asarray(omega, dtype=float)
        if self._ap_next >= len(self._ap_rows):
            self._ap_rows, self._ap_next = self.autopilot_draws(DRAW_BLOCK).tolist(), 0
        row = self._ap_rows[self._ap_next]
        self._ap_next += 1
        return np.array(autopilot_gyro(vec3.vec(omega), self.bias, row,
                                       self.model.gyro_noise_density / math.sqrt(period_s)))

    def draws(self, reports: int) -> np.ndarray:
        """The next ``reports`` rows of standard normals, (reports, 9)."""
        return self._rng.standard_normal((reports, 9))

    def measure(self, omega: Sequence[float], specific_force: Sequence[float] | None = None
                ) -> tuple[np.ndarray, np.ndarray | None]:
        """The next report: (body rate [rad/s], specific force [m/s^2] or None), body FLU.

        For the true ``omega`` and ``specific_force``; exact without a model.
        """
        acc = None if specific_force is None else np.asarray(specific_force, dtype=float)
        if self.model is None:
            return np.asarray(omega, dtype=float), acc
        if self._next >= len(self._rows):
            self._rows, self._next = self.draws(DRAW_BLOCK).tolist(), 0
        row = self._rows[self._next]
        self._next += 1
        out, self.bias = imu_gyro(vec3.vec(omega), self.bias, row, self.white_std,
                                  self.walk_std)
        if acc is not None:
            acc = acc + self.accel_std * np.array(row[6:9])
        return np.array(out), acc


@jitable
def imu_gyro(omega: vec3.Vec3, bias: vec3.Vec3, normals: Sequence[float], white_std: float,
             walk_std: float) -> tuple[vec3.Vec3, vec3.Vec3]:
    """(measured body rate [rad/s], next bias): omega + b + sigma n[0:3]; b + sigma' n[3:6]."""
    out = (omega[0] + bias[0] + white_std * normals[0],
           omega[1] + bias[1] + white_std * normals[1],
           omega[2] + bias[2] + white_std * normals[2])
    return out, (bias[0] + walk_std * normals[3], bias[1] + walk_std * normals[4],
                 bias[2] + walk_std * normals[5])


@jitable
def imu_specific_force(v_prev: vec3.Vec3, v_now: vec3.Vec3, dt_s: float, rot: vec3.Mat3,
                       g: float) -> vec3.Vec3:
    """What an accelerometer reports over one IMU period: R^T (dv / dt + g e3), body FLU.

    The mean of the specific force over the period (a sensor's delta velocity over its
    interval, as the flight controller's IMU driver integrates it), from the vehicle's world
    velocity [m/s] at the period's start and end, ``dt_s`` apart, and its attitude ``rot``
    (body -> world) at the end; not one instant's sample, which the attitude loop's torque
    steps (and a cut rotor's thrust with them) would alias into a bias.
    """
    ax = (v_now[0] - v_prev[0]) / dt_s
    ay = (v_now[1] - v_prev[1]) / dt_s
    az = (v_now[2] - v_prev[2]) / dt_s + g
    return (rot[0] * ax + rot[3] * ay + rot[6] * az, rot[1] * ax + rot[4] * ay + rot[7] * az,
            rot[2] * ax + rot[5] * ay + rot[8] * az)


@jitable
def autopilot_gyro(omega: vec3.Vec3, bias: vec3.Vec3, normals: Sequence[float], std: float
                   ) -> vec3.Vec3:
    """The autopilot's read of the gyro: omega + b + std n [rad/s]."""
    return (omega[0] + bias[0] + std * normals[0], omega[1] + bias[1] + std * normals[1],
            omega[2] + bias[2] + std * normals[2])


def imu_model_from_fields(f: Fields) -> ImuModel:
    """The ``scenario.imu`` mapping -> :class:`ImuModel` (checked).

    Keys ``gyro_noise_density``, ``gyro_random_walk``, ``gyro_turn_on_bias_sigma_rad_s``,
    ``accel_noise_density``. Every key is optional (the ADIS16448 defaults of :class:`ImuModel`).
    """
    d = ImuModel()

    def num(name: str, default: float) -> float:
        return f.number(name, minimum=0.0, maximum=1.0) if f.has(name) else default

    model = ImuModel(num('gyro_noise_density', d.gyro_noise_density),
                     num('gyro_random_walk', d.gyro_random_walk),
                     num('gyro_turn_on_bias_sigma_rad_s', d.gyro_turn_on_bias_sigma_rad_s),
                     num('accel_noise_density', d.accel_noise_density))
    f.finish()
    return model


@jitable
def in_windows(t_ns: int, windows: Any) -> bool:
    """Whether ``t_ns`` lies in one of the (start, end) [ns] rows of ``windows`` (k, 2)."""
    for i in range(len(windows)):
        if windows[i][0] <= t_ns < windows[i][1]:
            return True
    return False


@jitable
def frame_lost(t_ns: int, dropouts_ns: Any, uniform: float, dropout_probability: float) -> bool:
    """Whether the frame captured at ``t_ns`` is lost: in a dropout, or by its uniform draw."""
    return in_windows(t_ns, dropouts_ns) or uniform < dropout_probability


@jitable
def mocap_pose(position_m: vec3.Vec3, rotation: vec3.Mat3, payload_position_m: vec3.Vec3,
               normals: Sequence[float], orientation_std_rad: float, position_std_m: float
               ) -> tuple[vec3.Vec3, tuple[float, float, float, float], vec3.Vec3]:
    """The measured (quad position [m], quaternion (w, x, y, z), payload position [m]).

    ``normals``: a frame's nine standard normals; R exp(sk(sigma_R n[0:3])), gamma +
    sigma_p n[3:6], gamma_p + sigma_p n[6:9] (no noise where a sigma is 0).
    """
    if orientation_std_rad > 0.0:
        rotation = vec3.matmul(rotation, vec3.exp_so3(
            (orientation_std_rad * normals[0], orientation_std_rad * normals[1],
             orientation_std_rad * normals[2])))
    if position_std_m > 0.0:
        position_m = (position_m[0] + position_std_m * normals[3],
                      position_m[1] + position_std_m * normals[4],
                      position_m[2] + position_std_m * normals[5])
        payload_position_m = (payload_position_m[0] + position_std_m * normals[6],
                              payload_position_m[1] + position_std_m * normals[7],
                              payload_position_m[2] + position_std_m * normals[8])
    return position_m, vec3.rot_to_quat(rotation), payload_position_m


class MocapSimulator:
    """Frames of a :class:`MocapModel` from the plant's true state (the seed's streams per run)."""

    def __init__(self, model: MocapModel) -> None:
        self.model = model
        noise, loss = np.random.SeedSequence(model.seed).spawn(2)
        self._noise_rng = np.random.default_rng(noise)
        self._loss_rng = np.random.default_rng(loss)
        self._normals: list[list[float]] = []
        self._uniforms: list[float] = []
        self._next = 0
        #: the loss windows (k, 2) [ns]
        self.dropouts_ns = np.array([(int(round(a * NS)), int(round(b * NS)))
                                     for a, b in model.dropouts_s], dtype=np.int64).reshape(-1, 2)
        self.occlusions_ns = np.array([(int(round(a * NS)), int(round(b * NS)))
                                       for a, b in model.payload_occlusions_s],
                                      dtype=np.int64).reshape(-1, 2)
        self.frames_lost = 0

    def frame_draws(self, frames: int) -> tuple[np.ndarray, np.ndarray]:
        """The random rows of the next ``frames`` frames: normals (frames, 9), uniforms (frames,).

        Drawing in blocks or all at once gives the same rows.
        """
        return self._noise_rng.standard_normal((frames, 9)), self._loss_rng.random(frames)

    def capture(self, t_ns: int, stamp_ns: int, position_m: np.ndarray, rotation: np.ndarray,
                payload_position_m: np.ndarray) -> MocapFrame | None:
        """The frame captured at sim time ``t_ns`` (stamped ``stamp_ns``), or None if lost.

        Each call is the next frame of the grid (it takes the next row of the draws).
        """
        m = self.model
        if self._next >= len(self._uniforms):
            normals, uniforms = self.frame_draws(DRAW_BLOCK)
            self._normals, self._uniforms = normals.tolist(), uniforms.tolist()
            self._next = 0
        k = self._next
        self._next += 1
        lost = frame_lost(t_ns, self.dropouts_ns, self._uniforms[k], m.dropout_probability)
        if lost:
            self.frames_lost += 1
            return None
        quad, quat, payload = mocap_pose(
            vec3.vec(position_m), vec3.mat(rotation), vec3.vec(payload_position_m),
            self._normals[k], m.orientation_noise_std_rad, m.position_noise_std_m)
        return MocapFrame(stamp_ns, np.array(quad), np.array(quat),
                          None if in_windows(t_ns, self.occlusions_ns) else np.array(payload))


class DamageSchedule:
    """The scenario's damage events, handed out as the simulation reaches them."""

    def __init__(self, events: Sequence[DamageEvent]) -> None:
        self._events = sorted(events, key=lambda e: e.time_s)

    def next_ns(self) -> int | None:
        """The instant of the next event [ns], None when there is none left."""
        return self._events[0].time_ns if self._events else None

    def due(self, t_ns: int) -> list[DamageEvent]:
        """The events at or before ``t_ns`` not yet handed out, in time order."""
        out = []
        while self._events and self._events[0].time_ns <= t_ns:
            out.append(self._events.pop(0))
        return out


def true_disturbance(rotor: MixerOutput, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lumped disturbance the damage causes: (force world [N], torque body [N m]).

    Actual minus nominal rotor wrench at the commanded motor speeds: (f - f_nom) R e3 and
    tau - tau_nom, what the FTDO estimates as (M+m) a_dis and tau_dis.
    """
    return ((rotor.thrust_n - rotor.nominal_thrust_n) * np.asarray(rotation)[:, 2],
            np.asarray(rotor.torque_nm) - np.asarray(rotor.nominal_torque_nm))


# ------------------------------------------------------------------------------------------
# strict loaders of the scenario's world keys (shared by fts-sim and the plant node)


def left_box(position_m: Sequence[float], velocity_m_s: Sequence[float],
             start_m: Sequence[float], half_width_m: float) -> bool:
    """Whether a simulated flight has diverged.

    Its state is not finite, or the vehicle is farther than ``half_width_m`` from its start
    ``start_m`` along an axis (world, m).
    """
    for p, v, s in zip(position_m, velocity_m_s, start_m):
        if not (math.isfinite(p) and math.isfinite(v) and abs(p - s) <= half_width_m):
            return True
    return False


def damage_events_from_fields(d: Fields) -> tuple[DamageEvent, ...]:
    """``damage: {time_s: [...], rotor: [...], fraction: [...]}`` -> events (checked).

    Empty lists mean no damage; rotors are 1..4, fractions in [0, 1), times >= 0.
    """
    source = d.source
    times = d.raw('time_s')
    rotors = d.raw('rotor')
    fractions = d.raw('fraction')
    if not all(isinstance(v, list) for v in (times, rotors, fractions)) or \
            not len(times) == len(rotors) == len(fractions):
        raise ParamsError(source, d.key('').rstrip('.'),
                          'time_s, rotor and fraction must be lists of the same length')
    events = []
    for i, (t, rotor, frac) in enumerate(zip(times, rotors, fractions)):
        for name, value in (('time_s', t), ('fraction', frac)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value):
                raise ParamsError(source, d.key(f'{name}[{i}]'),
                                  f'expected a finite number, got {value!r}')
        if t < 0.0:
            raise ParamsError(source, d.key(f'time_s[{i}]'), f'must be >= 0, got {t}')
        if isinstance(rotor, bool) or not isinstance(rotor, int) or rotor not in (1, 2, 3, 4):
            raise ParamsError(source, d.key(f'rotor[{i}]'),
                              f'must be a rotor number 1..4, got {rotor!r}')
        if not 0.0 <= frac < 1.0:
            raise ParamsError(source, d.key(f'fraction[{i}]'),
                              f'must lie in [0, 1), got {frac}')
        events.append(DamageEvent(time_s=float(t), rotor=rotor, fraction=float(frac)))
    d.finish()
    return tuple(sorted(events, key=lambda e: e.time_s))


def _windows(f: Fields, name: str) -> tuple[tuple[float, float], ...]:
    """Flat [start, end, start, end, ...] [s] -> ((start, end), ...); [] for none."""
    if not f.has(name):
        return ()
    values = f.raw(name)
    if not isinstance(values, list) or len(values) % 2 or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise ParamsError(f.source, f.key(name),
                          'needs a list of pairs of start and end times [s], e.g. [3.0, 3.3]')
    out = []
    for i in range(0, len(values), 2):
        start, end = float(values[i]), float(values[i + 1])
        if not (math.isfinite(start) and math.isfinite(end)) or end <= start or start < 0:
            raise ParamsError(f.source, f'{f.key(name)}[{i}]',
                              f'window {start}..{end} s is not valid')
        out.append((start, end))
    return tuple(out)


def mocap_model_from_fields(mc: Fields) -> MocapModel:
    """The ``scenario.mocap`` mapping -> :class:`MocapModel` (checked; see its fields).

    ``rate_hz``, the two noise levels, ``latency_s`` and ``seed`` are required; the losses
    (``dropout_probability``, ``dropouts_s``, ``payload_occlusions_s``) default to none.
    """
    seed = mc.raw('seed')
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ParamsError(mc.source, mc.key('seed'), f'expected an integer, got {seed!r}')
    model = MocapModel(
        rate_hz=mc.number('rate_hz', positive=True, maximum=1000.0),
        position_noise_std_m=mc.number('position_noise_std_m', minimum=0.0, maximum=1.0),
        orientation_noise_std_rad=mc.number('orientation_noise_std_rad', minimum=0.0,
                                            maximum=1.0),
        latency_s=mc.number('latency_s', minimum=0.0, maximum=1.0),
        seed=seed,
        dropout_probability=mc.number('dropout_probability', minimum=0.0, maximum=1.0)
        if mc.has('dropout_probability') else 0.0,
        dropouts_s=_windows(mc, 'dropouts_s'),
        payload_occlusions_s=_windows(mc, 'payload_occlusions_s'))
    mc.finish()
    return model


def ground_params_from_fields(gf: Fields) -> GroundParams:
    """The ``scenario.ground`` mapping -> :class:`~fts_aerial.core.plant.GroundParams`.

    Every key is optional (the defaults of :class:`GroundParams`): ``floor_z_m``,
    ``vehicle_contact_height_m``, ``crash_speed_m_s``, ``crash_tilt_deg``,
    ``payload_friction``, ``payload_lift_speed_m_s``. A scenario without ``ground`` has the
    default floor (z = 0): every world has a floor, and a flight that hits it too fast or too
    tilted ends there as a crash.
    """
    d = GroundParams()

    def num(name: str, default: float, lo: float, hi: float) -> float:
        return gf.number(name, minimum=lo, maximum=hi) if gf.has(name) else default

    ground = GroundParams(
        floor_z_m=num('floor_z_m', d.floor_z_m, -100.0, 100.0),
        vehicle_contact_height_m=num('vehicle_contact_height_m', d.vehicle_contact_height_m,
                                     0.0, 2.0),
        crash_speed_m_s=num('crash_speed_m_s', d.crash_speed_m_s, 0.0, 100.0),
        crash_tilt_rad=math.radians(num('crash_tilt_deg', math.degrees(d.crash_tilt_rad), 0.0,
                                        90.0)),
        payload_friction=num('payload_friction', d.payload_friction, 0.0, 10.0),
        payload_lift_speed_m_s=num('payload_lift_speed_m_s', d.payload_lift_speed_m_s, 0.0,
                                   10.0))
    gf.finish()
    return ground
