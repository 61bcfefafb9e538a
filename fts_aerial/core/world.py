"""The simulated world around the controller, one implementation offline and live.

Blade-damage events, motion capture, the IMU and the true disturbance, for the offline runner
and the live plant node alike.

Times are int nanoseconds of simulation time from take-off (t = 0 of the scenario); positions
world ENU [m]; quaternions (w, x, y, z) body FLU to world.

The mocap model: frames at ``rate_hz`` on an exact grid, each with white noise on the two
positions [m] and on the orientation (rotation vector, rad), delivered ``latency_s`` after their
capture. A frame is lost as a whole inside a ``dropouts_s`` window or, independently, with
``dropout_probability``; inside a ``payload_occlusions_s`` window the payload marker is missing
from the frame. The random draws of one frame come in a fixed order (orientation, quad position,
payload position, loss) so that a seed gives the same frames wherever the model runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from fts_aerial.core.damage import MixerOutput
from fts_aerial.core.params import ParamsError, Fields
from fts_aerial.core.so3 import exp_so3, rot_to_quat
from fts_aerial.core.timing import NS

__all__ = ['DamageEvent', 'MocapModel', 'MocapFrame', 'ImuSample', 'MocapSimulator',
           'DamageSchedule', 'true_disturbance', 'damage_events_from_fields',
           'mocap_model_from_fields']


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


def _in_windows(t_ns: int, windows: Sequence[tuple[int, int]]) -> bool:
    return any(a <= t_ns < b for a, b in windows)


class MocapSimulator:
    """Frames of a :class:`MocapModel` from the plant's true state (one RNG stream per run)."""

    def __init__(self, model: MocapModel) -> None:
        self.model = model
        self._rng = np.random.default_rng(model.seed)
        self._dropouts = [(int(round(a * NS)), int(round(b * NS))) for a, b in model.dropouts_s]
        self._occlusions = [(int(round(a * NS)), int(round(b * NS)))
                            for a, b in model.payload_occlusions_s]
        self.frames_lost = 0

    def capture(self, t_ns: int, stamp_ns: int, position_m: np.ndarray, rotation: np.ndarray,
                payload_position_m: np.ndarray) -> MocapFrame | None:
        """The frame captured at sim time ``t_ns`` (stamped ``stamp_ns``), or None if lost."""
        m = self.model
        rng = self._rng
        if m.orientation_noise_std_rad > 0:
            rotation = rotation @ exp_so3(rng.normal(0.0, m.orientation_noise_std_rad, 3))
        quad = np.array(position_m, dtype=float)
        payload = np.array(payload_position_m, dtype=float)
        if m.position_noise_std_m > 0:
            quad = quad + rng.normal(0.0, m.position_noise_std_m, 3)
            payload = payload + rng.normal(0.0, m.position_noise_std_m, 3)
        lost = _in_windows(t_ns, self._dropouts)
        if m.dropout_probability > 0 and rng.random() < m.dropout_probability:
            lost = True
        if lost:
            self.frames_lost += 1
            return None
        return MocapFrame(stamp_ns, quad, rot_to_quat(rotation),
                          None if _in_windows(t_ns, self._occlusions) else payload)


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
