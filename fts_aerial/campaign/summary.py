"""summary.json of a campaign: totals, throughput and, per (case, controller), the statistics.

Top-level keys, exactly: ``campaign``, ``runs``, ``scenario_seconds``, ``wall_s``,
``throughput_scenario_s_per_s`` (scenario seconds flown per wall-clock second), ``engine``
(``local`` or ``dask``), ``workers``, ``kernel`` (``compiled`` or ``scalar``),
``attitude_chain`` (what stands between the controller and the rotors: ``px4: ...``, the PX4
attitude loop of ``scenario.attitude_loop``, or ``direct: ...``), ``world`` (the effects
the world has beyond (1)-(8), :meth:`~fts_aerial.core.effects.WorldEffects.describe`) and
``cases``:
``cases[case][controller]`` holds ``runs``,
``recovered_fraction``, ``recovered_alt_mae_fraction``, ``diverged_fraction``,
``crashed_fraction`` (the runs that ended in a crash into the floor) and the
``median`` and ``p95`` (95th percentile, linear interpolation) of every metric column of
runs.parquet, over the runs where it is defined (null where it never is).

A campaign that lists ``estimators`` groups its runs by controller and estimator:
``cases[case]["CONTROLLER/ESTIMATOR"]`` (e.g. ``proposed/fusing``).

Three additions inside ``cases``:

- ``paper_experiment`` (and ``paper_experiment_*``, the same runs in another world): for the
  comparison test (case ``fig7d_one``), ``table_ii`` puts each of
  the paper's Table II values next to the campaign's median (``{metric: {paper, median}}``).
- a damage grid (a case whose runs have more than one damage vector):
  ``max_damage_recovered_every_seed``, the largest damage d of the grid such that every run
  whose largest rotor damage fraction is at most d recovered, in every seed (null if the
  smallest damage already fails); ``damage_levels`` lists the levels and the recovered
  fraction at each.
- a feedback grid (a case whose runs fly more than one mocap rate or latency):
  ``feedback`` lists, per (``mocap_rate_hz``, ``mocap_latency_s``) point, the runs, the
  recovered fraction, the medians over the runs that did not diverge of the maximum swing
  (the larger axis) [deg] and of the steady-state error's norm [m] (null if all diverged),
  and ``slowest_rate_recovered_every_seed`` gives, per latency [ms], the lowest rate [Hz] at
  which every run of every seed recovered (null at none; ``feedback`` shows the rates between).
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fts_aerial.campaign.store import write_json_atomic

__all__ = ['SUMMARY_KEYS', 'TABLE_II', 'TABLE_II_CASE', 'PAPER_CAMPAIGN', 'summarize',
           'is_paper_campaign',
           'write_summary', 'metric_columns', 'damage_columns', 'damage_level',
           'scenario_seconds', 'attitude_chain']

SUMMARY_KEYS = ('campaign', 'runs', 'scenario_seconds', 'wall_s', 'throughput_scenario_s_per_s',
                'engine', 'workers', 'kernel', 'attitude_chain', 'world', 'cases')

PAPER_CAMPAIGN = 'paper_experiment'


def is_paper_campaign(name: str) -> bool:
    """Whether ``name`` is the paper's experiment (in any world: ``paper_experiment*``)."""
    return name == PAPER_CAMPAIGN or name.startswith(PAPER_CAMPAIGN + '_')


TABLE_II_CASE = 'fig7d_one'

#: the paper's Table II (comparison test, one propeller cut 2 cm): steady-state error [m],
#: rise time [s], maximum swing [deg], per controller
TABLE_II: dict[str, dict[str, float]] = {
    'proposed': {
        'steady_state_error_m_x': 0.0175, 'steady_state_error_m_y': 0.0184,
        'steady_state_error_m_z': 0.0109,
        'rise_time_s_x': 3.7, 'rise_time_s_y': 3.7, 'rise_time_s_z': 2.3,
        'max_swing_deg_x': 8.7739, 'max_swing_deg_y': 10.0986},
    'pd_ftdo': {
        'steady_state_error_m_x': 0.0191, 'steady_state_error_m_y': 0.0174,
        'steady_state_error_m_z': 0.0134,
        'rise_time_s_x': 3.7, 'rise_time_s_y': 3.9, 'rise_time_s_z': 2.4,
        'max_swing_deg_x': 14.8995, 'max_swing_deg_y': 16.0612},
    'ec': {
        'steady_state_error_m_x': 0.0874, 'steady_state_error_m_y': 0.2078,
        'steady_state_error_m_z': 0.4956,
        'rise_time_s_x': 3.9, 'rise_time_s_y': 4.2, 'rise_time_s_z': 2.3,
        'max_swing_deg_x': 9.5731, 'max_swing_deg_y': 9.1735},
}

#: columns that name a run or flag its outcome rather than measure it
_NOT_METRICS = {'run_id', 'case', 'controller', 'estimator', 'seed', 'recovered',
                'recovered_alt_mae', 'diverged', 'crashed', 'wall_s'}
_DAMAGE_PREFIX = 'damage_fraction_'


def damage_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The per-rotor damage fraction columns, by rotor number."""
    if not rows:
        return []
    names = [k for k in rows[0] if k.startswith(_DAMAGE_PREFIX)]
    return sorted(names, key=lambda k: int(k[len(_DAMAGE_PREFIX):])
                  if k[len(_DAMAGE_PREFIX):].isdigit() else k)


def damage_level(row: Mapping[str, Any], columns: Sequence[str]) -> float:
    """A run's damage: its largest rotor damage fraction (0 when no rotor is cut)."""
    return max([float(row[c]) for c in columns] or [0.0])


def metric_columns(rows: Sequence[Mapping[str, Any]], params: Sequence[str] = ()) -> list[str]:
    """The numeric columns that measure a flight, in column order."""
    if not rows:
        return []
    skip = _NOT_METRICS | set(params)
    out = []
    for key in rows[0]:
        if key in skip:
            continue
        values = [row[key] for row in rows]
        if all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
               for v in values):
            out.append(key)
    return out


def _finite(values: Sequence[Any]) -> np.ndarray:
    arr = np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    return arr[np.isfinite(arr)]


def _stat(arr: np.ndarray, q: float) -> float | None:
    return float(np.percentile(arr, q)) if arr.size else None


def _fraction(rows: Sequence[Mapping[str, Any]], key: str) -> float | None:
    flags = [bool(row[key]) for row in rows if key in row and row[key] is not None]
    return sum(flags) / len(flags) if flags else None


def _damage_envelope(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]
                     ) -> dict[str, Any] | None:
    """The largest damage recovered in every seed, for a case with a damage grid."""
    points = {tuple(float(row[c]) for c in columns) for row in rows}
    if len(points) < 2:
        return None
    by_level: dict[float, list[bool]] = defaultdict(list)
    for row in rows:
        by_level[round(damage_level(row, columns), 9)].append(bool(row['recovered']))
    levels = sorted(by_level)
    envelope = None
    for level in levels:
        if not all(by_level[level]):
            break
        envelope = level
    return {'max_damage_recovered_every_seed': envelope,
            'damage_levels': [{'damage': level, 'runs': len(by_level[level]),
                               'recovered_fraction': sum(by_level[level]) / len(by_level[level])}
                              for level in levels]}


def _norm(row: Mapping[str, Any], prefix: str, axes: str) -> float:
    values = [row.get(prefix + a) for a in axes]
    if any(v is None for v in values):
        return math.nan
    return float(math.sqrt(sum(float(v) ** 2 for v in values)))


def _feedback_envelope(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """Recovery and medians over the mocap rate x latency grid of one group of runs."""
    if not rows or any(k not in rows[0] for k in ('mocap_rate_hz', 'mocap_latency_s')):
        return None
    points = sorted({(float(r['mocap_rate_hz']), float(r['mocap_latency_s'])) for r in rows})
    if len(points) < 2:
        return None
    cells = []
    ok: dict[tuple[float, float], bool] = {}
    for rate, latency in points:
        group = [r for r in rows if float(r['mocap_rate_hz']) == rate and
                 float(r['mocap_latency_s']) == latency]
        flew = [r for r in group if not r['diverged']]
        swing = _finite([max(_num(r.get('max_swing_deg_x')), _num(r.get('max_swing_deg_y')))
                         for r in flew])
        error = _finite([_norm(r, 'steady_state_error_m_', 'xyz') for r in flew])
        ok[(rate, latency)] = all(bool(r['recovered']) for r in group)
        cells.append({'mocap_rate_hz': rate, 'mocap_latency_s': latency, 'runs': len(group),
                      'recovered_fraction': _fraction(group, 'recovered'),
                      'median_max_swing_deg': _stat(swing, 50.0),
                      'median_steady_state_error_m': _stat(error, 50.0)})
    slowest: dict[str, float | None] = {}
    for latency in sorted({p[1] for p in points}):
        good = [p[0] for p in points if p[1] == latency and ok[p]]
        slowest[f'{latency * 1e3:g}'] = min(good) if good else None
    return {'feedback': cells, 'slowest_rate_recovered_every_seed': slowest}


def _num(value: Any) -> float:
    return math.nan if value is None else float(value)


def attitude_chain(campaign: Any) -> str:
    """What flies between the controller and the rotors in every run of ``campaign``."""
    from fts_aerial.core.autopilot import DIRECT_CHAIN
    loop = campaign.base.attitude_loop
    return DIRECT_CHAIN if loop is None else loop.describe()


def scenario_seconds(campaign: Any, runs: Sequence[Any]) -> float:
    """Scenario time of ``runs`` as the campaign sets it (a diverged run counts in full) [s]."""
    return float(sum(campaign.scenario(run).duration_s for run in runs))


def summarize(campaign: Any, rows: Sequence[Mapping[str, Any]], *, scenario_s: float,
              wall_s: float, engine: str, workers: int, kernel: str = 'compiled'
              ) -> dict[str, Any]:
    """The summary of a campaign's rows (keys :data:`SUMMARY_KEYS`).

    ``kernel``: what flew the runs, ``compiled`` (:mod:`fts_aerial.campaign.kernel`) or
    ``scalar`` (the runner of ``fts-sim``).
    """
    params = list(campaign.runs[0].params) if campaign.runs else []
    metrics = metric_columns(rows, params)
    damage = damage_columns(rows)
    groups: dict[str, dict[str, list[Mapping[str, Any]]]] = {}
    by_estimator = bool(getattr(campaign, 'estimators', ()))
    for row in rows:
        name = f'{row["controller"]}/{row["estimator"]}' if by_estimator else row['controller']
        groups.setdefault(row['case'], {}).setdefault(name, []).append(row)
    cases: dict[str, dict[str, Any]] = {}
    for case, by_controller in groups.items():
        cases[case] = {}
        for controller, group in by_controller.items():
            columns = {key: _finite([row[key] for row in group]) for key in metrics}
            entry: dict[str, Any] = {
                'runs': len(group),
                'recovered_fraction': _fraction(group, 'recovered'),
                'recovered_alt_mae_fraction': _fraction(group, 'recovered_alt_mae'),
                'diverged_fraction': _fraction(group, 'diverged'),
                'crashed_fraction': _fraction(group, 'crashed'),
                'median': {key: _stat(arr, 50.0) for key, arr in columns.items()},
                'p95': {key: _stat(arr, 95.0) for key, arr in columns.items()},
            }
            if is_paper_campaign(campaign.name) and case == TABLE_II_CASE \
                    and controller in TABLE_II:
                entry['table_ii'] = {key: {'paper': value, 'median': entry['median'].get(key)}
                                     for key, value in TABLE_II[controller].items()}
            envelope = _damage_envelope(group, damage) if damage else None
            if envelope is not None:
                entry.update(envelope)
            feedback = _feedback_envelope(group)
            if feedback is not None:
                entry.update(feedback)
            cases[case][controller] = entry
    throughput = scenario_s / wall_s if wall_s > 0 and math.isfinite(wall_s) else None
    return {
        'campaign': campaign.name,
        'runs': len(rows),
        'scenario_seconds': float(scenario_s),
        'wall_s': float(wall_s),
        'throughput_scenario_s_per_s': throughput,
        'engine': str(engine),
        'workers': int(workers),
        'kernel': str(kernel),
        'attitude_chain': attitude_chain(campaign),
        'world': campaign.base.effects.describe(),
        'cases': cases,
    }


def write_summary(summary: Mapping[str, Any], path: str | Path) -> Path:
    """Write summary.json atomically (undefined values as null)."""
    return write_json_atomic(path, summary)
