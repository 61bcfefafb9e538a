"""One campaign run flown and reduced to a row of runs.parquet.

A row is flat and JSON-able: the run's identity and values, every metric of ``fts-sim --json``
(docs/design.md section 6) with vectors split per axis (``steady_state_error_m_x``, ...), the
recovery window's values, the recovery flags, ``diverged`` and ``crashed`` (the run ended in
a crash into the floor; its ``crash_time_s`` and impact speeds ``impact_speed_m_s``,
``impact_vertical_speed_m_s`` are columns, NaN without a crash), and the wall time. Undefined
metrics are NaN.
:func:`fly` is pure (it reads no global state and writes nothing), so an engine may run it
anywhere and again; a run that diverges or produces a non-finite state is a row with
``diverged`` set, never an exception.
"""

from __future__ import annotations

import math
import time
from typing import Any, Sequence

import numpy as np

from fts_aerial.campaign.spec import PARAM_KEYS, Campaign, Recovery, RunSpec
from fts_aerial.core.metrics import METRIC_KEYS, DamageMark, compute_metrics

__all__ = ['ROW_KEYS', 'METRIC_COLUMNS', 'fly', 'fly_chunk', 'flatten_metrics',
           'recovery_values', 'columns_from_series', 'row_of', 'damage_marks']

#: vector metrics and the names of their components
_AXES = {'steady_state_error_m': 'xyz', 'rise_time_s': 'xyz', 'max_swing_deg': 'xy',
         'rms_swing_deg': 'xy', 'final_position_m': 'xyz'}

#: metrics of a record that are not columns: the row has its own names, wall time and flags
_NOT_COLUMNS = ('scenario', 'controller', 'wall_time_s', 'realtime_factor', 'crashed')

#: the observer's convergence after the damage (the first damage instant of the run)
_OBSERVER = ('observer_convergence_thrust_s', 'observer_convergence_torque_s_x',
             'observer_convergence_torque_s_y', 'observer_convergence_torque_s_z')

#: what the recovery criteria look at (see :func:`recovery_values`)
WINDOW_COLUMNS = ('window_position_error_m', 'window_swing_deg', 'altitude_drop_m',
                  'window_altitude_mae_m')


def _metric_columns() -> tuple[str, ...]:
    out: list[str] = []
    for key in METRIC_KEYS:
        if key in _NOT_COLUMNS:
            continue
        if key in _AXES:
            out += [f'{key}_{axis}' for axis in _AXES[key]]
        elif key == 'observer_convergence_s':
            out += list(_OBSERVER)
        else:
            out.append(key)
    return tuple(out)


#: the metric columns of a row, in order
METRIC_COLUMNS = _metric_columns() + WINDOW_COLUMNS

#: the columns of runs.parquet, in order (the same for every campaign)
ROW_KEYS = ('run_id', 'case', 'controller', 'estimator', 'seed', *PARAM_KEYS, *METRIC_COLUMNS,
            'recovered', 'recovered_alt_mae', 'diverged', 'crashed', 'wall_s')

NAN = float('nan')


def _float(value: Any) -> float:
    return NAN if value is None else float(value)


def flatten_metrics(record: dict[str, Any]) -> dict[str, float]:
    """A ``fts-sim --json`` record as flat columns (:data:`METRIC_COLUMNS` but the window's)."""
    out: dict[str, float] = {}
    for key in METRIC_KEYS:
        if key in _NOT_COLUMNS:
            continue
        value = record[key]
        if key in _AXES:
            for axis, component in zip(_AXES[key], value):
                out[f'{key}_{axis}'] = _float(component)
        elif key == 'observer_convergence_s':
            first = value[0] if value else {'thrust_s': None, 'torque_s': [None] * 3}
            out.update(zip(_OBSERVER, map(_float, [first['thrust_s'], *first['torque_s']])))
        else:
            out[key] = _float(value)
    return out


def recovery_values(t_s: np.ndarray, position_m: np.ndarray, goal_m: np.ndarray,
                    swing_rad: np.ndarray, start_altitude_m: float, window_s: float
                    ) -> dict[str, float]:
    """What the recovery criteria compare, from one run's samples.

    Over the last ``window_s`` (t >= t_end - window_s): the largest |gamma - gamma_d| [m]
    and the largest max(|theta_x|, |theta_y|) [deg], and the mean |z - z_d| [m]; over the
    run, how far the altitude fell below ``start_altitude_m`` at most [m].
    """
    t = np.asarray(t_s, dtype=float)
    pos = np.asarray(position_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    swing_deg = np.degrees(np.abs(np.asarray(swing_rad, dtype=float)))
    last = t >= t[-1] - window_s
    return {
        'window_position_error_m': float(np.max(np.linalg.norm(pos[last] - goal[last], axis=1))),
        'window_swing_deg': float(np.max(swing_deg[last])),
        'altitude_drop_m': float(start_altitude_m - np.min(pos[:, 2])),
        'window_altitude_mae_m': float(np.mean(np.abs(pos[last, 2] - goal[last, 2]))),
    }


def recovered(values: dict[str, float], criteria: Recovery, diverged: bool) -> tuple[bool, bool]:
    """(recovered, recovered_alt_mae) of a run's :func:`recovery_values` (NaN: not recovered)."""
    if diverged:
        return False, False
    ok = (values['window_position_error_m'] < criteria.position_error_m
          and values['window_swing_deg'] < criteria.swing_deg
          and values['altitude_drop_m'] <= criteria.altitude_drop_m)
    return bool(ok), bool(values['window_altitude_mae_m'] <= criteria.altitude_mae_m)


def damage_marks(scenario: Any) -> list[DamageMark]:
    """One mark per damage instant: the rotors cut together are one jump of the disturbance."""
    marks, seen = [], set()
    for event in scenario.damage:
        if event.time_s not in seen:
            seen.add(event.time_s)
            marks.append(DamageMark(event.time_s, event.rotor, event.fraction))
    return marks


def columns_from_series(campaign: Campaign, scenario: Any, controller: str, series: Any,
                        diverged: bool) -> tuple[dict[str, float], bool]:
    """(metric columns, diverged) of a flown run's :class:`~fts_aerial.analysis.series.RunSeries`.

    The one reduction of a run to its columns, whichever engine flew it.
    """
    if len(series.t_s) < 2:
        return dict.fromkeys(METRIC_COLUMNS, NAN), True
    with np.errstate(invalid='ignore', over='ignore'):
        record = compute_metrics(series.flight(), scenario=scenario.name,
                                 controller=controller, wall_time_s=series.wall_time_s)
        values = recovery_values(series.t_s, series.position_m, series.goal_m, series.swing_rad,
                                 scenario.initial_position_m[2], campaign.recovery.window_s)
    columns = flatten_metrics(record)
    columns.update(values)
    return columns, diverged or not all(map(math.isfinite, series.position_m[-1]))


def _flight(campaign: Campaign, run: RunSpec) -> tuple[dict[str, float], bool]:
    """(metric columns, diverged) of one run by the scalar runner."""
    from fts_aerial.analysis.series import series_from_log
    from fts_aerial.sim.runner import run_closed_loop
    scenario = campaign.scenario(run)
    try:
        log = run_closed_loop(scenario, run.controller)
    except (ArithmeticError, ValueError):  # the plant's non-finite state, singular maths
        return dict.fromkeys(METRIC_COLUMNS, NAN), True
    if len(log.stamp_ns) < 2:
        return dict.fromkeys(METRIC_COLUMNS, NAN), True
    series = series_from_log(log, damage_marks(scenario))
    return columns_from_series(campaign, scenario, run.controller, series, log.diverged)


def row_of(campaign: Campaign, run: RunSpec, columns: dict[str, float], diverged: bool,
           wall_s: float) -> dict[str, Any]:
    """The row of ``run``, keyed by :data:`ROW_KEYS` in that order."""
    ok, ok_mae = recovered(columns, campaign.recovery, diverged)
    row: dict[str, Any] = {'run_id': run.run_id, 'case': run.case, 'controller': run.controller,
                           'estimator': run.estimator, 'seed': int(run.seed)}
    row.update((key, float(run.params[key])) for key in PARAM_KEYS)
    row.update((key, columns[key]) for key in METRIC_COLUMNS)
    row.update(recovered=ok, recovered_alt_mae=ok_mae, diverged=bool(diverged),
               crashed=math.isfinite(columns['crash_time_s']), wall_s=wall_s)
    return row


def fly(campaign: Campaign, run: RunSpec) -> dict[str, Any]:
    """Fly ``run`` and return its row, keyed by :data:`ROW_KEYS` in that order.

    Pure: the same row (but ``wall_s``) wherever and however often it runs.
    """
    wall0 = time.perf_counter()
    columns, diverged = _flight(campaign, run)
    return row_of(campaign, run, columns, diverged, time.perf_counter() - wall0)


def fly_chunk(campaign: Campaign, runs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """The rows of ``runs``, in order (one engine task)."""
    return [fly(campaign, run) for run in runs]
