"""The pre-flight check's rows: what was seen on the live topics, the verdict, what to fix.

``fts-preflight`` (:mod:`fts_aerial.preflight`) watches the graph for a few seconds and hands the
samples it collected to the functions here; each returns :class:`Row` objects whose verdict is
``go``, ``warn`` (flyable, but look), ``no-go`` (do not arm) or ``n/a`` (not checked: nothing
to check, or a row it depends on failed). The check as a whole is go when no row is no-go
(:func:`overall`). Everything here is pure (no rclpy), so each row's thresholds and texts are
unit-tested without DDS.

Rows (docs/preflight.md has the table of a good run and of each injected failure):

- per mocap stream (/mocap/quad/pose, /mocap/payload/pose): *rate* (present at
  ``mocap_rate_hz`` within ``rate_tolerance``, no gap longer than ``max_gap_periods`` frame
  periods, still streaming at the end), *latency* (receive time minus stamp: its 95th
  percentile at most ``max_latency_s``, no stamp more than ``max_clock_skew_s`` in the future)
  and *stamps* (every stamp later than the one before);
- frames: *quaternion* (| |q| - 1 | at most ``quaternion_tolerance``, finite), *vehicle
  height* (z above ``floor_z_m`` - ``height_tolerance_m``, world ENU, z up), *payload*
  (hanging: | |gamma_p - gamma| - l | at most ``cable_tolerance_m``, below the vehicle; or
  resting on the floor, z within ``rest_height_m`` of it, within l + ``cable_tolerance_m``);
- *mocap noise*: the white noise on the quad's positions (third differences,
  :func:`~fts_aerial.core.estimator.position_noise_std_m`) against the estimator's tracker (its
  /diagnostics): a warning where plain differences meet noise above
  :data:`~fts_aerial.core.estimator.NOISE_FREE_LIMIT_M`;
- the estimator and the controller on /diagnostics (present, level ok or warn, no input
  rejected and no non-finite command during the check);
- for a graph with the MAVLink bridge, from the bridge's /diagnostics: *MAVLink link*
  (HEARTBEATs heard), *MAVLink ids* (from ``target_system``/``target_component``), *vehicle
  state* (armed, mode) and *battery* (SYS_STATUS, when the vehicle sends it);
- *thrust model* (from the parameter files, cross-checked with the running bridge):
  hover throttle in (0, 1) and not below (M + m) g / f_max, f_max = 4 c_T w_max^2 and the
  bridge's thrust clamp above the weight (M + m) g.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any, Mapping, NamedTuple, Sequence

from fts_aerial.core.estimator import (EstimatorParams, differences_plainly, noise_advice,
                                       position_noise_std_m)
from fts_aerial.core.params import Fields, ParamsError
from fts_aerial.core.timing import NS

__all__ = ['Verdict', 'Row', 'PreflightParams', 'preflight_params_from_mapping', 'PoseSample',
           'NodeReport', 'LinkSettings', 'ThrustInputs', 'stream_rows', 'frame_rows',
           'noise_row', 'estimator_row', 'controller_row', 'link_rows', 'thrust_row', 'overall',
           'table', 'report_json']


class Verdict(StrEnum):
    """One row's outcome."""

    GO = 'go'
    WARN = 'warn'  #: flyable; the row says what to look at
    NO_GO = 'no-go'  #: do not arm; the row says what to fix
    NOT_CHECKED = 'n/a'  #: nothing to check, or a row it depends on failed


@dataclass(frozen=True)
class Row:
    """One line of the table: the check, its verdict, what was seen, what to do."""

    check: str
    verdict: Verdict
    seen: str
    fix: str = ''


@dataclass(frozen=True)
class PreflightParams:
    """Thresholds of the check (``preflight.*`` in a ``/fts/preflight`` section; units in names).

    Attributes:
        mocap_rate_hz: the rate each mocap stream must have (default: the scenario's
            ``mocap.rate_hz``).
        cable_length_m: l (``vehicle.cable_length_m``).
        quaternion_tolerance: largest | |q| - 1 | (default: the estimator's).
        rate_tolerance: largest relative rate error (0.1: +-10 %).
        max_gap_periods: longest gap between two frames, in frame periods.
        max_latency_s: largest 95th percentile of receive time minus stamp [s].
        max_clock_skew_s: a stamp at most this far after its receive time [s].
        floor_z_m: the floor's height in the world frame [m].
        height_tolerance_m: the vehicle's marker may be this far below the floor [m].
        cable_tolerance_m: largest | |gamma_p - gamma| - l | of a hanging payload [m].
        rest_height_m: a payload this close to the floor rests on it [m].
        min_battery_pct: least battery remaining (SYS_STATUS) [%].
        heartbeat_timeout_s: the vehicle's last HEARTBEAT at most this old [s].
        max_failsafe_commands: stale-state failsafe commands the controller may send during
            the check (a loaded test host's stalls; 0 in the lab) before it is no-go.
    """

    mocap_rate_hz: float
    cable_length_m: float
    quaternion_tolerance: float = 1e-3
    rate_tolerance: float = 0.1
    max_gap_periods: float = 5.0
    max_latency_s: float = 0.03
    max_clock_skew_s: float = 0.005
    floor_z_m: float = 0.0
    height_tolerance_m: float = 0.02
    cable_tolerance_m: float = 0.05
    rest_height_m: float = 0.1
    min_battery_pct: float = 30.0
    heartbeat_timeout_s: float = 2.0
    max_failsafe_commands: float = 0.0


_KNOBS = ('mocap_rate_hz', 'quaternion_tolerance', 'rate_tolerance', 'max_gap_periods',
          'max_latency_s', 'max_clock_skew_s', 'floor_z_m', 'height_tolerance_m',
          'cable_tolerance_m', 'rest_height_m', 'min_battery_pct', 'heartbeat_timeout_s',
          'max_failsafe_commands')


def preflight_params_from_mapping(mapping: Mapping[str, Any], source: str, *,
                                  mocap_rate_hz: float | None, cable_length_m: float,
                                  quaternion_tolerance: float) -> PreflightParams:
    """:class:`PreflightParams` from the ``preflight`` mapping (strict: unknown keys refused).

    ``mocap_rate_hz`` is required when the scenario gives none (None).
    """
    f = Fields(mapping, source, 'preflight.')
    values: dict[str, float] = {}
    for name in _KNOBS:
        if not f.has(name):
            continue
        if name == 'floor_z_m':
            values[name] = f.number(name, minimum=-100.0, maximum=100.0)
        elif name in ('rate_tolerance',):
            values[name] = f.number(name, positive=True, maximum=1.0)
        elif name == 'min_battery_pct':
            values[name] = f.number(name, minimum=0.0, maximum=100.0)
        elif name in ('height_tolerance_m', 'max_failsafe_commands'):
            values[name] = f.number(name, minimum=0.0)
        else:
            values[name] = f.number(name, positive=True)
    f.finish()
    rate = values.pop('mocap_rate_hz', mocap_rate_hz)
    if rate is None:
        raise ParamsError(source, 'preflight.mocap_rate_hz',
                          'missing (the scenario gives no mocap.rate_hz)')
    values.setdefault('quaternion_tolerance', quaternion_tolerance)
    return PreflightParams(mocap_rate_hz=float(rate), cable_length_m=cable_length_m,
                           **values)  # type: ignore[arg-type]


class PoseSample(NamedTuple):
    """One mocap message: receive time and stamp [ns], position [m], quaternion (w, x, y, z)."""

    receive_ns: int
    stamp_ns: int
    position_m: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]


class NodeReport(NamedTuple):
    """One node's /diagnostics status: receive time [ns], level, message, key/values (text)."""

    receive_ns: int
    level: int
    message: str
    values: Mapping[str, str]


# --------------------------------------------------------------------------------------------
# helpers


def _number(values: Mapping[str, str], key: str) -> float | None:
    """A diagnostics value as a finite float, None if absent, 'None' or not a number."""
    try:
        x = float(values[key])
    except (KeyError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _flag(values: Mapping[str, str], key: str) -> bool | None:
    text = values.get(key)
    return None if text is None else text.strip().lower() == 'true'


def _percentile(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def _delta(reports: Sequence[NodeReport], key: str) -> int:
    """How much a counter grew from the first report to the last (0 without two values)."""
    first = next((v for r in reports if (v := _number(r.values, key)) is not None), None)
    last = next((v for r in reversed(reports) if (v := _number(r.values, key)) is not None),
                None)
    return 0 if first is None or last is None else int(last - first)


# --------------------------------------------------------------------------------------------
# mocap streams


def stream_rows(label: str, topic: str, samples: Sequence[PoseSample], window_s: float,
                params: PreflightParams) -> list[Row]:
    """Rate, latency and stamps of one mocap stream watched for ``window_s`` seconds.

    ``samples`` are in receive order. The stream's frame rate is 1 / the median interval
    between two receive times (off: the wrong rate); the rate over the window is (n - 1) /
    (last - first receive time), which lost frames lower, and the longest gap is between two
    stamps (frames lost at the source; off: drop-outs).
    """
    rate_check, latency_check, stamps_check = (f'{label} rate', f'{label} latency',
                                               f'{label} stamps')
    expected = params.mocap_rate_hz
    n = len(samples)
    if n < 3:
        seen = f'{n} message{"" if n == 1 else "s"} on {topic} in {window_s:.1f} s'
        fix = (f'start the mocap driver (e.g. vrpn_mocap) and check that it publishes {topic} '
               '(rigid body name, topic remapping), on this ROS_DOMAIN_ID and reachable '
               '(ROS_AUTOMATIC_DISCOVERY_RANGE / ROS_STATIC_PEERS)')
        skip = Row(latency_check, Verdict.NOT_CHECKED, f'not checked: {rate_check} failed')
        return [Row(rate_check, Verdict.NO_GO, seen, fix), skip,
                Row(stamps_check, Verdict.NOT_CHECKED, f'not checked: {rate_check} failed')]
    rx = [s.receive_ns for s in samples]
    span_s = (rx[-1] - rx[0]) / NS
    rate = (n - 1) / span_s if span_s > 0 else math.inf
    intervals = [(b - a) / NS for a, b in zip(rx, rx[1:])]
    # frames missing at the source show as gaps between stamps; this machine's scheduling
    # delays show in the latency row instead
    gap_s = max((b.stamp_ns - a.stamp_ns) / NS for a, b in zip(samples, samples[1:]))
    median = _percentile(intervals, 0.5)
    frame_rate = 1.0 / median if median > 0 else math.inf  # the stream's own, without losses
    max_gap_s = params.max_gap_periods / expected
    tolerance = params.rate_tolerance * expected
    seen = (f'{rate:.1f} Hz over {span_s:.1f} s (expected {expected:g} Hz +-'
            f'{params.rate_tolerance * 100:.0f} %), longest gap {gap_s * 1e3:.0f} ms')
    if abs(frame_rate - expected) > tolerance:
        rows = [Row(rate_check, Verdict.NO_GO, seen,
                    f'the mocap system streams {topic} at {frame_rate:.0f} Hz, the parameters '
                    f'expect {expected:g} Hz: set the mocap frame rate (or the driver\'s update '
                    f'rate) to {expected:g} Hz, or preflight.mocap_rate_hz to the rate it has')]
    elif gap_s > max_gap_s or span_s < 0.5 * window_s or abs(rate - expected) > tolerance:
        rows = [Row(rate_check, Verdict.NO_GO, seen + (f', only {span_s:.1f} of {window_s:.1f} s'
                                                       if span_s < 0.5 * window_s else ''),
                    f'{topic} drops out (gaps over {max_gap_s * 1e3:.0f} ms): check the markers\' '
                    'visibility (occlusion, reflections) and the network from the mocap PC')]
    else:
        rows = [Row(rate_check, Verdict.GO, seen)]
    latency_ms = [(s.receive_ns - s.stamp_ns) / 1e6 for s in samples]
    p95, low = _percentile(latency_ms, 0.95), min(latency_ms)
    seen = f'p95 {p95:.1f} ms, min {low:.1f} ms (limit {params.max_latency_s * 1e3:.0f} ms)'
    if low < -params.max_clock_skew_s * 1e3:
        rows.append(Row(latency_check, Verdict.NO_GO, seen,
                        f'stamps up to {-low:.0f} ms in the future: the mocap PC\'s clock is '
                        'ahead of this machine\'s; synchronise them (chrony or PTP)'))
    elif p95 > params.max_latency_s * 1e3:
        rows.append(Row(latency_check, Verdict.NO_GO, seen,
                        f'{topic} arrives {p95:.0f} ms after its stamps: stale frames, or the '
                        'mocap PC\'s clock behind this one; synchronise the clocks (chrony or '
                        'PTP), check that the driver stamps at capture and the network load'))
    else:
        rows.append(Row(latency_check, Verdict.GO, seen))
    stamps = [s.stamp_ns for s in samples]
    bad = sum(1 for a, b in zip(stamps, stamps[1:]) if b <= a)
    seen = f'{bad} of {n - 1} stamps not later than the one before'
    if bad:
        rows.append(Row(stamps_check, Verdict.NO_GO, seen,
                        f'{topic} repeats or reorders its stamps (stale frames): the estimator '
                        'drops them; check that the driver stamps each frame at capture and '
                        'that only one driver publishes the topic'))
    else:
        rows.append(Row(stamps_check, Verdict.GO, seen))
    return rows


# --------------------------------------------------------------------------------------------
# frames


def _pairs(quad: Sequence[PoseSample], payload: Sequence[PoseSample]
           ) -> list[tuple[PoseSample, PoseSample]]:
    """Quad and payload samples of the same frame (equal stamps).

    Streams that never share a stamp (two drivers) pair by receive order: each quad sample with
    the payload sample received last before it.
    """
    by_stamp = {p.stamp_ns: p for p in payload}
    out = [(q, by_stamp[q.stamp_ns]) for q in quad if q.stamp_ns in by_stamp]
    if out or not payload:
        return out
    i = 0
    for q in quad:
        while i + 1 < len(payload) and payload[i + 1].receive_ns <= q.receive_ns:
            i += 1
        if payload[i].receive_ns <= q.receive_ns:
            out.append((q, payload[i]))
    return out


def frame_rows(quad: Sequence[PoseSample], payload: Sequence[PoseSample],
               params: PreflightParams) -> list[Row]:
    """Quaternion, vehicle height and payload position of the frames seen (world ENU, z up)."""
    rows: list[Row] = []
    if not quad:
        skip = 'not checked: no quad pose'
        return [Row('quaternion', Verdict.NOT_CHECKED, skip),
                Row('vehicle height', Verdict.NOT_CHECKED, skip),
                Row('payload', Verdict.NOT_CHECKED, skip)]
    norms = [math.sqrt(sum(c * c for c in s.quaternion_wxyz)) for s in quad]
    finite = all(math.isfinite(v) for s in quad for v in (*s.position_m, *s.quaternion_wxyz))
    worst = max(norms, key=lambda v: abs(v - 1.0) if math.isfinite(v) else math.inf)
    seen = f'|q| {worst:.4f} at worst (tolerance {params.quaternion_tolerance:g})'
    if not finite:
        rows.append(Row('quaternion', Verdict.NO_GO, 'non-finite pose values',
                        'the mocap driver publishes NaN or inf (rigid body lost?): re-track the '
                        'vehicle\'s rigid body'))
    elif abs(worst - 1.0) > params.quaternion_tolerance:
        rows.append(Row('quaternion', Verdict.NO_GO, seen,
                        'the quad pose\'s quaternion is not a unit quaternion (the estimator '
                        'rejects such poses): check the mocap driver\'s orientation output '
                        '(x, y, z, w order, a normalised rigid body orientation)'))
    else:
        rows.append(Row('quaternion', Verdict.GO, seen))
    low = min(s.position_m[2] for s in quad)
    floor = params.floor_z_m
    seen = f'z {low:.3f} m at lowest (floor {floor:g} m)'
    if not low >= floor - params.height_tolerance_m:
        rows.append(Row('vehicle height', Verdict.NO_GO, seen,
                        f'the vehicle is {floor - low:.2f} m below the floor: check the mocap '
                        'world frame (ENU, z up: a y-up frame needs the driver\'s conversion) '
                        'and its ground plane, or preflight.floor_z_m'))
    else:
        rows.append(Row('vehicle height', Verdict.GO, seen))
    rows.append(_payload_row(_pairs(quad, payload), params))
    return rows


def _payload_row(pairs: Sequence[tuple[PoseSample, PoseSample]],
                 params: PreflightParams) -> Row:
    if not pairs:
        return Row('payload', Verdict.NO_GO, 'no payload frame to pair with a quad pose',
                   'start the payload marker\'s stream /mocap/payload/pose (rigid body '
                   'tracked, same mocap frames as the vehicle)')
    length, tol = params.cable_length_m, params.cable_tolerance_m
    hanging_err, resting_far, above = 0.0, 0.0, 0.0  # worst |gamma_p - gamma| - l [m]
    n_hanging = n_resting = 0
    distances = []
    for q, p in pairs:
        d = math.dist(q.position_m, p.position_m)
        distances.append(d)
        above = max(above, p.position_m[2] - q.position_m[2])
        if p.position_m[2] - params.floor_z_m <= params.rest_height_m:
            n_resting += 1
            resting_far = max(resting_far, d - length)
        else:
            n_hanging += 1
            if abs(d - length) > abs(hanging_err):
                hanging_err = d - length
    state = 'hanging' if n_hanging and not n_resting else \
        'resting on the floor' if n_resting and not n_hanging else 'hanging and resting'
    seen = (f'{state}, {min(distances):.3f}..{max(distances):.3f} m from the vehicle '
            f'(cable {length:g} m +-{tol:g})')
    if above > 0.0:
        return Row('payload', Verdict.NO_GO, seen + f', up to {above:.2f} m above it',
                   'the payload is above the vehicle: are the two rigid bodies swapped '
                   '(/mocap/quad/pose and /mocap/payload/pose)? or the world frame is not z up')
    if n_hanging and abs(hanging_err) > tol:
        return Row('payload', Verdict.NO_GO, seen,
                   f'a hanging payload should be l = {length:g} m from the vehicle, it is '
                   f'{length + hanging_err:.3f} m: check vehicle.cable_length_m, that the '
                   'payload marker is the payload\'s (not another body) and that the cable is '
                   'free (not caught, not slack)')
    if n_resting and resting_far > tol:
        return Row('payload', Verdict.NO_GO, seen,
                   f'the payload rests {length + resting_far:.3f} m from the vehicle, farther '
                   f'than the cable ({length:g} m): check vehicle.cable_length_m and the '
                   'payload marker')
    return Row('payload', Verdict.GO, seen)


# --------------------------------------------------------------------------------------------
# nodes on /diagnostics


def _node_missing(check: str, node: str, window_s: float) -> Row:
    return Row(check, Verdict.NO_GO, f'no /diagnostics from {node} in {window_s:.1f} s',
               f'start the {node.rsplit("/", 1)[-1]} node (fts-bringup starts it) and read its '
               'log; check ROS_DOMAIN_ID and discovery')


def _level_verdict(level: int) -> Verdict:
    return Verdict.GO if level == 0 else Verdict.WARN if level == 1 else Verdict.NO_GO


def noise_row(quad: Sequence[PoseSample], reports: Sequence[NodeReport]) -> Row:
    """The quad's position noise against the estimator's tracker.

    The tracker is the last report's ``position_alpha`` and ``position_beta``: warn where plain
    differences meet real noise. A fusing estimator (``estimator_kind``) takes noise by its
    ``fusion_position_std_m``: warn where the noise is three times that.
    """
    check = 'mocap noise'
    noise = position_noise_std_m([s.stamp_ns for s in quad], [s.position_m for s in quad])
    if noise is None:
        return Row(check, Verdict.NOT_CHECKED, 'too few consecutive quad poses to measure it')
    seen = f'position noise {noise * 1e3:.3f} mm'
    values = reports[-1].values if reports else {}
    if values.get('estimator_kind') == 'fusing':
        assumed = _number(values, 'fusion_position_std_m')
        if assumed is not None and noise > 3.0 * assumed:
            return Row(check, Verdict.WARN, f'{seen}, fusing estimator assuming '
                       f'{assumed * 1e3:.3f} mm',
                       'the fixes are noisier than the fusing estimator takes them to be: set '
                       'estimator.fusion.position_std_m to the measured noise')
        return Row(check, Verdict.GO, f'{seen}, fusing estimator' +
                   ('' if assumed is None else f' assuming {assumed * 1e3:.3f} mm'))
    alpha, beta = _number(values, 'position_alpha'), _number(values, 'position_beta')
    if alpha is None or beta is None:
        return Row(check, Verdict.NOT_CHECKED, f'{seen}; the estimator did not report its '
                   'tracker (see the estimator row)')
    params = EstimatorParams(cable_length_m=1.0, position_alpha=alpha, position_beta=beta)
    tracker = 'plain differences (alpha = beta = 1)' if differences_plainly(params) else \
        f'smoothing tracker (alpha {alpha:g}, beta {beta:g})'
    advice = noise_advice(noise, params)
    if advice is not None:
        return Row(check, Verdict.WARN, f'{seen}, {tracker}', advice)
    return Row(check, Verdict.GO, f'{seen}, {tracker}')


#: the fusing estimator's position standard deviation above which its state is doubtful [m]:
#: ten times a lab mocap's noise; on 30 Hz frames 40 ms late it stays near 1 mm between frames
FUSED_POSITION_STD_LIMIT_M = 0.005


def estimator_row(reports: Sequence[NodeReport], window_s: float) -> Row:
    """The estimator's health: reports, level, inputs rejected during the check."""
    node = '/fts/estimator'
    if not reports:
        return _node_missing('estimator', node, window_s)
    last = reports[-1]
    rate = _number(last.values, 'state_rate_hz')
    rejected = {key: _delta(reports, f'rejected_{key}') for key in
                ('non_finite', 'non_unit_quaternion', 'stamp_not_increasing', 'malformed')}
    seen = f'{last.message}, states {rate if rate is not None else float("nan"):.0f} Hz'
    bad = {k: v for k, v in rejected.items() if v > 0}
    if bad:
        what = ', '.join(f'{v} {k.replace("_", " ")}' for k, v in bad.items())
        return Row('estimator', Verdict.NO_GO, seen + f', rejected {what}',
                   'the estimator drops these mocap samples: fix the mocap rows above (a '
                   'non-unit quaternion, repeated stamps, NaN)')
    verdict = _level_verdict(last.level)
    fusing = last.values.get('estimator_kind') == 'fusing'
    if fusing:
        too_old, gated = _delta(reports, 'dropped_too_old'), _delta(reports, 'gated_position')
        imu = _number(last.values, 'imu_rate_hz')
        seen += f', fusing: IMU {imu if imu is not None else float("nan"):.0f} Hz, ' \
            f'{too_old} frames too old, {gated} position fixes gated'
    if verdict is Verdict.NO_GO:
        return Row('estimator', verdict, seen,
                   'no state reaches the controller: the quad pose is missing or stale (see '
                   'the mocap rows); read the estimator\'s log')
    if fusing and (imu is None or imu < 1.0):
        return Row('estimator', Verdict.WARN, seen,
                   'the fusing estimator has no /fts/imu stream: it propagates at each frame '
                   'without it (a constant velocity); check the bridge or the plant')
    if fusing and too_old > 0:
        return Row('estimator', Verdict.WARN, seen,
                   'frames arrive later than the estimator keeps its history: raise '
                   'estimator.fusion.history_s above the mocap latency')
    std = _number(last.values, 'position_std_max_m') if fusing else None
    if std is not None and std > FUSED_POSITION_STD_LIMIT_M:
        return Row('estimator', Verdict.WARN, seen + f', position std {std * 1e3:.1f} mm',
                   f'the fused position is uncertain (above {FUSED_POSITION_STD_LIMIT_M * 1e3:g}'
                   ' mm): frames too few, too noisy or gated as outliers; see the mocap rows '
                   'and the estimator\'s gated counts')
    if verdict is Verdict.WARN:
        return Row('estimator', verdict, seen,
                   'the swing is not measured (payload lost or cable slack): fine on the '
                   'ground before take-off, else see the payload row')
    return Row('estimator', verdict, seen)


def controller_row(reports: Sequence[NodeReport], window_s: float,
                   max_failsafe_commands: float = 0.0) -> Row:
    """The controller's health: reports, its mode's level, non-finite or failsafe commands.

    Failsafe commands beyond ``max_failsafe_commands`` are no-go; fewer than that, from a
    controller that is back in its normal mode by the last report, a warning.
    """
    node = '/fts/controller'
    if not reports:
        return _node_missing('controller', node, window_s)
    last = reports[-1]
    seen = f'{last.message} ({last.values.get("controller_type", "?")})'
    non_finite = _delta(reports, 'non_finite_outputs')
    failsafe = _delta(reports, 'failsafe_commands')
    if non_finite:
        return Row('controller', Verdict.NO_GO, seen + f', {non_finite} non-finite commands',
                   'the control law produced NaN: check the gains file and the state input; '
                   'read the controller\'s log')
    verdict = _level_verdict(last.level)
    if failsafe and verdict is Verdict.GO and failsafe <= max_failsafe_commands:
        return Row('controller', Verdict.WARN, seen + f', {failsafe} failsafe commands',
                   'the state input stalled during the check (within '
                   'preflight.max_failsafe_commands): a loaded ground station')
    if verdict is Verdict.NO_GO or failsafe:
        return Row('controller', Verdict.NO_GO,
                   seen + (f', {failsafe} failsafe commands' if failsafe else ''),
                   'the controller is in its failsafe: its state input is stale (see the '
                   'estimator and mocap rows)')
    if verdict is Verdict.WARN:
        return Row('controller', verdict, seen,
                   'the controller has not taken over yet (no state, or no goal while it '
                   'waits for one)')
    return Row('controller', verdict, seen)


# --------------------------------------------------------------------------------------------
# the MAVLink link, as the bridge reports it


@dataclass(frozen=True)
class LinkSettings:
    """What the bridge is configured with (from the parameter files).

    Attributes:
        url: the MAVLink URL.
        target_system, target_component: the flight controller's ids.
        battery_required: a missing SYS_STATUS is a warning (a real vehicle sends it).
    """

    url: str
    target_system: int
    target_component: int
    battery_required: bool = False


def link_rows(reports: Sequence[NodeReport], link: LinkSettings, window_s: float,
              params: PreflightParams) -> list[Row]:
    """MAVLink link, ids, vehicle state and battery from the bridge's /diagnostics."""
    checks = ('MAVLink link', 'MAVLink ids', 'vehicle state', 'battery')
    if not reports:
        missing = _node_missing('MAVLink link', '/fts/mavlink_bridge', window_s)
        return [missing] + [Row(c, Verdict.NOT_CHECKED, 'not checked: no bridge report')
                            for c in checks[1:]]
    v = reports[-1].values
    target = f'{link.target_system}/{link.target_component}'
    heard = [h for h in v.get('heard_heartbeats', '').split(',') if h]
    beats = _number(v, 'heartbeats') or 0.0
    age = _number(v, 'last_heartbeat_s')
    running = (_number(v, 'target_system'), _number(v, 'target_component'))
    rows: list[Row] = []
    if not heard and not (beats and age is not None and age <= params.heartbeat_timeout_s):
        rows.append(Row(checks[0], Verdict.NO_GO,
                        f'no HEARTBEAT on {link.url} (last {age:.1f} s ago)' if age is not None
                        else f'no HEARTBEAT on {link.url}',
                        'the vehicle does not answer: check the bridge\'s url (the flight '
                        'controller\'s MAVLink port, e.g. PX4\'s onboard link, mavlink-router), '
                        'the cable or radio and the baud rate; is the flight controller on?'))
        rows += [Row(c, Verdict.NOT_CHECKED, f'not checked: {checks[0]} failed')
                 for c in checks[1:]]
        return rows
    rows.append(Row(checks[0], Verdict.GO, f'HEARTBEAT from {", ".join(heard) or target} '
                    f'on {link.url}'))
    if running != (link.target_system, link.target_component) and None not in running:
        rows.append(Row(checks[1], Verdict.NO_GO,
                        f'the running bridge targets {running[0]:.0f}/{running[1]:.0f}, the '
                        f'parameter files say {target}',
                        'restart the bridge with these parameter files (or give the check '
                        'those the bridge was started with)'))
    elif not (beats and age is not None and age <= params.heartbeat_timeout_s):
        rows.append(Row(checks[1], Verdict.NO_GO,
                        f'HEARTBEAT from {", ".join(heard)}, none from target {target}',
                        'set the bridge\'s target_system (and target_component) to the '
                        f'vehicle\'s ids ({heard[0]} is heard), or the vehicle\'s MAV_SYS_ID '
                        f'to {link.target_system}'))
    else:
        compid = _number(v, 'vehicle_component_id')
        if link.target_component and compid is not None and int(compid) != \
                link.target_component:
            rows.append(Row(checks[1], Verdict.NO_GO,
                            f'system {link.target_system} sends HEARTBEAT as component '
                            f'{compid:.0f}, target_component is {link.target_component}',
                            f'set the bridge\'s target_component to {compid:.0f} (or 0)'))
        else:
            rows.append(Row(checks[1], Verdict.GO, f'vehicle {target}, '
                            f'{beats:.0f} HEARTBEATs, last {age:.1f} s ago'))
    if rows[-1].verdict is Verdict.NO_GO:
        rows += [Row(c, Verdict.NOT_CHECKED, f'not checked: {checks[1]} failed')
                 for c in checks[2:]]
        return rows
    armed, mode = _flag(v, 'armed'), v.get('mode', '?')
    if armed:
        rows.append(Row(checks[2], Verdict.WARN, f'armed, mode {mode}',
                        'the vehicle is armed already: fts-bringup arms it itself'))
    else:
        rows.append(Row(checks[2], Verdict.GO, f'disarmed, mode {mode}'))
    remaining, voltage = _number(v, 'battery_remaining_pct'), _number(v, 'battery_voltage_v')
    if remaining is None and voltage is None:
        verdict = Verdict.WARN if link.battery_required else Verdict.NOT_CHECKED
        rows.append(Row(checks[3], verdict, 'not reported (no SYS_STATUS from the vehicle)',
                        'stream SYS_STATUS on this link (PX4: the onboard MAVLink instance\'s '
                        'mode, MAV_x_MODE)' if link.battery_required else ''))
    else:
        text = ', '.join(t for t in (f'{voltage:.2f} V' if voltage is not None else '',
                                     f'{remaining:.0f} %' if remaining is not None else '') if t)
        if remaining is not None and remaining < params.min_battery_pct:
            rows.append(Row(checks[3], Verdict.NO_GO, text + f' (least '
                            f'{params.min_battery_pct:.0f} %)', 'charge or swap the battery'))
        else:
            rows.append(Row(checks[3], Verdict.GO, text))
    return rows


# --------------------------------------------------------------------------------------------
# the thrust model


@dataclass(frozen=True)
class ThrustInputs:
    """The bridge's thrust model as the parameter files give it, and what it is checked with.

    Attributes:
        kind: ``thrust_model`` (hover or quadratic).
        hover_throttle: ``hover_throttle`` (None: not given, the bridge's default is used).
        default_hover_throttle: the bridge's default.
        weight_n: (M + m) g [N].
        max_thrust_n: f_max = 4 c_T w_max^2 [N].
        thrust_clamp_n: the bridge's ``thrust_max_n`` (None: its default 0.9 f_max).
        running: (thrust_model, hover_throttle) the running bridge reports, None if unknown.
        emulator: (thrust_model, hover_throttle) of the emulated PX4 (sitl), None elsewhere.
        warn_missing: a hover throttle left at the default is a warning (a real vehicle).
    """

    kind: str
    hover_throttle: float | None
    default_hover_throttle: float
    weight_n: float
    max_thrust_n: float
    thrust_clamp_n: float | None = None
    running: tuple[str, float] | None = None
    emulator: tuple[str, float] | None = None
    warn_missing: bool = False


def thrust_row(t: ThrustInputs) -> Row:
    """The thrust model present and plausible.

    No-go: f_max or the thrust clamp not above (M + m) g, a hover throttle outside (0, 1) or
    below (M + m) g / f_max (full throttle would then exceed f_max), or a running bridge with
    another model. Warn: another model than the emulated PX4's (sitl), the default hover
    throttle on a real vehicle, a hover throttle above 0.8 (PX4's MPC_THR_HOVER range).
    """
    check = 'thrust model'
    h = t.default_hover_throttle if t.hover_throttle is None else t.hover_throttle
    w, f_max = t.weight_n, t.max_thrust_n
    seen = (f'{t.kind}, hover_throttle {h:g}{" (default)" if t.hover_throttle is None else ""}, '
            f'f_max {f_max:.1f} N, weight {w:.1f} N')
    if not f_max > w:
        return Row(check, Verdict.NO_GO, seen,
                   'four rotors at full speed lift less than the vehicle: check vehicle.'
                   'thrust_coeff, motor_speed_max_rad_s and the masses')
    clamp = 0.9 * f_max if t.thrust_clamp_n is None else t.thrust_clamp_n
    if not clamp > w:
        return Row(check, Verdict.NO_GO, seen + f', thrust clamp {clamp:.1f} N',
                   f'the bridge\'s thrust_max_n ({clamp:.1f} N) is below the weight: raise it '
                   f'above {w:.1f} N (default 0.9 f_max)')
    if t.kind == 'hover':
        if not (math.isfinite(h) and 0.0 < h < 1.0):
            return Row(check, Verdict.NO_GO, seen,
                       'hover_throttle must be in (0, 1): set it to the vehicle\'s hover '
                       'throttle (PX4 MPC_THR_HOVER, or fts-analyze --calibrate-thrust on a '
                       'log)')
        floor = w / f_max
        if h < floor:
            return Row(check, Verdict.NO_GO, seen + f', below (M+m)g/f_max = {floor:.2f}',
                       f'at hover_throttle {h:g} full throttle would mean {w / h:.0f} N, more '
                       f'than the rotors\' {f_max:.0f} N: set hover_throttle to the vehicle\'s '
                       'hover throttle (PX4 MPC_THR_HOVER, or fts-analyze --calibrate-thrust '
                       'on a log)')
    if t.running is not None and (t.running[0] != t.kind or
                                  not math.isclose(t.running[1], h, abs_tol=1e-6)):
        return Row(check, Verdict.NO_GO, seen + f'; the running bridge uses {t.running[0]}, '
                   f'{t.running[1]:g}', 'restart the bridge with these parameter files (or '
                   'give the check those it was started with)')
    if t.emulator is not None and (t.emulator[0] != t.kind or
                                   not math.isclose(t.emulator[1], h, abs_tol=1e-6)):
        return Row(check, Verdict.WARN, seen + f'; the emulated PX4 has {t.emulator[0]}, '
                   f'{t.emulator[1]:g}', 'the bridge\'s model differs from the emulator\'s: '
                   'the FTDO will see a steady thrust disturbance (intended for a calibration '
                   'run only)')
    if t.kind == 'hover' and t.hover_throttle is None and t.warn_missing:
        return Row(check, Verdict.WARN, seen,
                   'hover_throttle is the bridge\'s default: set it to the vehicle\'s '
                   '(PX4 MPC_THR_HOVER, or fts-analyze --calibrate-thrust on a log)')
    if t.kind == 'hover' and h > 0.8:
        return Row(check, Verdict.WARN, seen,
                   'a hover throttle above 0.8 leaves little thrust to climb or to make up '
                   'for a damaged blade')
    return Row(check, Verdict.GO, seen)


# --------------------------------------------------------------------------------------------
# the verdict and the table


def overall(rows: Sequence[Row]) -> Verdict:
    """GO unless a row is no-go (warnings and rows not checked do not stop a flight)."""
    return Verdict.NO_GO if any(r.verdict is Verdict.NO_GO for r in rows) else Verdict.GO


def table(rows: Sequence[Row], title: str) -> str:
    """The go/no-go table as printed: one line per row, its fix below a failed or warned one."""
    width = max(len(r.check) for r in rows) if rows else 5
    lines = [title, f'  {"check":<{width}}  {"result":<6}  seen']
    for r in rows:
        mark = r.verdict.value.upper() if r.verdict in (Verdict.NO_GO, Verdict.WARN) \
            else r.verdict.value
        lines.append(f'  {r.check:<{width}}  {mark:<6}  {r.seen}')
        if r.fix and r.verdict in (Verdict.NO_GO, Verdict.WARN):
            lines.append(f'  {"":<{width}}  {"":<6}  fix: {r.fix}')
    failed = [r.check for r in rows if r.verdict is Verdict.NO_GO]
    warned = [r.check for r in rows if r.verdict is Verdict.WARN]
    tail = f'NO-GO ({", ".join(failed)})' if failed else 'GO'
    if warned:
        tail += f', warnings: {", ".join(warned)}'
    lines.append(f'pre-flight: {tail}')
    return '\n'.join(lines)


def report_json(rows: Sequence[Row], **meta: Any) -> str:
    """The table as JSON: ``verdict``, the ``meta`` keys, ``rows`` (check, verdict, seen, fix)."""
    return json.dumps({'verdict': overall(rows).value, **meta,
                       'rows': [{**asdict(r), 'verdict': r.verdict.value} for r in rows]},
                      indent=2)
