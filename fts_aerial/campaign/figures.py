"""Figures of a campaign (PNG, matplotlib's Agg backend).

- ``recovery_vs_damage.png``: the fraction of runs recovered against the damage (a run's
  largest rotor damage fraction), one curve per controller, one panel per case with a damage
  grid;
- ``survivability_<case>.png``: for a case that cuts two rotors on a grid, a map per
  controller of the fraction of seeds recovered at each pair of damage fractions;
- ``table_ii.png`` for ``paper_experiment``: the comparison test's medians (bars, with the
  95th percentile as whisker) next to the paper's Table II values (black marks);
- ``feedback_<case>.png``: for a case flown over a grid of mocap rates and latencies, a map
  per controller and estimator of the fraction of seeds recovered at each (rate, latency),
  each cell marked with the median of the maximum swing [deg] of its runs that did not
  diverge.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fts_aerial.campaign.summary import (TABLE_II, TABLE_II_CASE, damage_columns, damage_level,
                                         is_paper_campaign)

__all__ = ['write_figures', 'recovery_vs_damage', 'survivability_map', 'table_ii_figure',
           'feedback_map']

_COLORS = {'proposed': 'tab:blue', 'pd_ftdo': 'tab:orange', 'ec': 'tab:green'}
#: marker and line style per controller: equal curves stay visible on top of each other
_STYLES = {'proposed': ('o', '-'), 'pd_ftdo': ('s', '--'), 'ec': ('^', ':')}
_LABELS = {'proposed': 'proposed', 'pd_ftdo': 'saturated PD + FTDO',
           'ec': 'enhanced coupling, no FTDO'}


def _pyplot() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _by(rows: Sequence[Mapping[str, Any]], *keys: str) -> dict[Any, list[Mapping[str, Any]]]:
    out: dict[Any, list[Mapping[str, Any]]] = {}
    for row in rows:
        out.setdefault(tuple(row[k] for k in keys) if len(keys) > 1 else row[keys[0]],
                       []).append(row)
    return out


def _grid_cases(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[str]:
    """Cases whose runs have more than one damage level, in row order."""
    cases = []
    for case, group in _by(rows, 'case').items():
        if len({round(damage_level(r, columns), 9) for r in group}) > 1:
            cases.append(case)
    return cases


def _varying(group: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[str]:
    return [c for c in columns if len({float(r[c]) for r in group}) > 1]


def recovery_vs_damage(rows: Sequence[Mapping[str, Any]], path: str | Path,
                       title: str = '') -> Path | None:
    """Recovered fraction against damage, a curve per controller; None without a grid."""
    columns = damage_columns(rows)
    cases = _grid_cases(rows, columns)
    if not cases:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases) + 0.8, 3.8),
                             squeeze=False, sharey=True)
    for ax, case in zip(axes[0], cases):
        for controller, group in _by([r for r in rows if r['case'] == case],
                                     'controller').items():
            levels: dict[float, list[bool]] = defaultdict(list)
            for row in group:
                levels[round(damage_level(row, columns), 9)].append(bool(row['recovered']))
            x = sorted(levels)
            y = [np.mean(levels[v]) for v in x]
            marker, line = _STYLES.get(controller, ('o', '-'))
            ax.plot(x, y, marker=marker, ls=line, ms=5, mfc='none', lw=1.6,
                    color=_COLORS.get(controller), label=_LABELS.get(controller, controller))
        ax.set_title(case)
        ax.set_xlabel('damage fraction (largest rotor cut)')
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel('runs recovered')
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc='lower center', ncol=max(len(labels), 1),
               frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def survivability_map(rows: Sequence[Mapping[str, Any]], case: str, path: str | Path
                      ) -> Path | None:
    """Map of the recovered fraction over a two-rotor damage grid, one panel per controller."""
    group = [r for r in rows if r['case'] == case]
    columns = damage_columns(group)
    varying = _varying(group, columns)
    if len(varying) != 2:
        return None
    a_key, b_key = varying
    a_values = sorted({float(r[a_key]) for r in group})
    b_values = sorted({float(r[b_key]) for r in group})
    controllers = list(_by(group, 'controller'))
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(controllers), figsize=(3.6 * len(controllers) + 1.2, 3.9),
                             squeeze=False, sharey=True, layout='constrained')
    image = None
    for ax, controller in zip(axes[0], controllers):
        grid = np.full((len(b_values), len(a_values)), np.nan)
        cells = _by([r for r in group if r['controller'] == controller], a_key, b_key)
        for (a, b), cell in cells.items():
            grid[b_values.index(float(b)), a_values.index(float(a))] = \
                np.mean([bool(r['recovered']) for r in cell])
        image = ax.pcolormesh(_edges(a_values), _edges(b_values), grid, cmap='RdYlGn',
                              vmin=0.0, vmax=1.0, shading='flat')
        ax.set_title(_LABELS.get(controller, controller), fontsize=10)
        ax.set_xlabel(f'rotor {a_key[len("damage_fraction_"):]} damage fraction')
        ax.set_aspect('equal')
    axes[0][0].set_ylabel(f'rotor {b_key[len("damage_fraction_"):]} damage fraction')
    fig.suptitle(f'{case}: fraction of seeds recovered')
    fig.colorbar(image, ax=list(axes[0]), shrink=0.85, label='recovered')
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _feedback_cases(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Cases flown over more than one (mocap rate, latency), in row order."""
    return [case for case, group in _by(rows, 'case').items()
            if len({(float(r['mocap_rate_hz']), float(r['mocap_latency_s'])) for r in group}) > 1]


def feedback_map(rows: Sequence[Mapping[str, Any]], case: str, path: str | Path) -> Path | None:
    """Recovered fraction over mocap rate x latency, a panel per controller and estimator.

    Each cell carries the median maximum swing [deg].
    """
    group = [r for r in rows if r['case'] == case]
    rates = sorted({float(r['mocap_rate_hz']) for r in group}, reverse=True)
    latencies = sorted({float(r['mocap_latency_s']) for r in group})
    if len(rates) * len(latencies) < 2:
        return None
    panels = list(_by(group, 'controller', 'estimator'))
    plt = _pyplot()
    cols = min(len(panels), 4)
    rows_n = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows_n, cols, figsize=(3.3 * cols + 1.2, 3.0 * rows_n + 0.6),
                             squeeze=False, layout='constrained')
    image = None
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (controller, estimator) in zip(axes.flat, panels):
        grid = np.full((len(latencies), len(rates)), np.nan)
        mine = [r for r in group if r['controller'] == controller and
                r['estimator'] == estimator]
        for (rate, latency), cell in _by(mine, 'mocap_rate_hz', 'mocap_latency_s').items():
            i, j = latencies.index(float(latency)), rates.index(float(rate))
            grid[i, j] = np.mean([bool(r['recovered']) for r in cell])
            swing = [max(_num(r['max_swing_deg_x']), _num(r['max_swing_deg_y'])) for r in cell
                     if not r['diverged']]
            swing = [v for v in swing if np.isfinite(v)]
            if swing:
                ax.text(j, i, f'{np.median(swing):.0f}', ha='center', va='center', fontsize=8)
        image = ax.imshow(grid, cmap='RdYlGn', vmin=0.0, vmax=1.0, aspect='auto',
                          origin='lower')
        ax.set_xticks(range(len(rates)), [f'{r:g}' for r in rates])
        ax.set_yticks(range(len(latencies)), [f'{v * 1e3:g}' for v in latencies])
        ax.set_title(f'{_LABELS.get(controller, controller)}\n{estimator}', fontsize=9)
        ax.set_xlabel('mocap rate [Hz]')
        ax.set_ylabel('latency [ms]')
    fig.suptitle(f'{case}: fraction of seeds recovered (cells: median max swing of the runs '
                 'that did not diverge, deg)')
    fig.colorbar(image, ax=list(axes.flat[:len(panels)]), shrink=0.85, label='recovered')
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _edges(values: Sequence[float]) -> np.ndarray:
    """Cell edges around grid values (half-way between neighbours)."""
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.025, v[0] + 0.025])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def table_ii_figure(summary: Mapping[str, Any], path: str | Path) -> Path | None:
    """The comparison test's medians next to the paper's Table II values."""
    entries = summary.get('cases', {}).get(TABLE_II_CASE, {})
    controllers = [c for c in TABLE_II if c in entries]
    if not controllers:
        return None
    panels = [('steady-state error (m)', ['steady_state_error_m_x', 'steady_state_error_m_y',
                                          'steady_state_error_m_z'], ['e_x', 'e_y', 'e_z']),
              ('rise time (s)', ['rise_time_s_x', 'rise_time_s_y', 'rise_time_s_z'],
               ['t_x', 't_y', 't_z']),
              ('maximum swing (deg)', ['max_swing_deg_x', 'max_swing_deg_y'],
               ['theta_x', 'theta_y'])]
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(13.5, 4.0))
    width = 0.8 / len(controllers)
    for ax, (label, keys, ticks) in zip(axes, panels):
        x = np.arange(len(keys))
        for k, controller in enumerate(controllers):
            entry = entries[controller]
            median = np.array([_num(entry['median'].get(key)) for key in keys])
            p95 = np.array([_num(entry['p95'].get(key)) for key in keys])
            offset = x - 0.4 + width * (k + 0.5)
            whisker = np.vstack([np.zeros_like(median), np.clip(p95 - median, 0.0, None)])
            for xi, value in zip(offset, median):
                if not np.isfinite(value):  # never reached: no bar, say so
                    ax.text(xi, 0.02, 'n/a', ha='center', va='bottom', fontsize=7,
                            transform=ax.get_xaxis_transform())
            ax.bar(offset, median, width * 0.9, color=_COLORS.get(controller),
                   label=f'{_LABELS.get(controller, controller)} (median, p95)',
                   yerr=np.nan_to_num(whisker), capsize=2, ecolor='0.3')
            paper = [TABLE_II[controller][key] for key in keys]
            ax.scatter(offset, paper, marker='D', s=22, color='black', zorder=3,
                       label='paper Table II' if k == 0 else None)
        ax.set_xticks(x, ticks)
        if keys[0].startswith('steady_state_error'):
            ax.set_yscale('log')  # a controller that sinks is metres off, the others mm
        ax.set_title(label, fontsize=10)
        ax.grid(axis='y', alpha=0.3)
    runs = sum(entries[c]['runs'] for c in controllers)
    fig.suptitle(f'{TABLE_II_CASE}: this campaign ({runs} runs) against the paper\'s Table II')
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc='lower center', ncol=len(labels), frameon=False)
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _num(value: Any) -> float:
    return float('nan') if value is None else float(value)


def write_figures(campaign_name: str, rows: Sequence[Mapping[str, Any]],
                  summary: Mapping[str, Any], directory: str | Path) -> list[Path]:
    """Every figure that fits the campaign, into ``directory``; returns their paths."""
    directory = Path(directory)
    made = [recovery_vs_damage(rows, directory / 'recovery_vs_damage.png', campaign_name)]
    columns = damage_columns(rows)
    for case in _grid_cases(rows, columns):
        made.append(survivability_map(rows, case, directory / f'survivability_{case}.png'))
    if is_paper_campaign(campaign_name):
        made.append(table_ii_figure(summary, directory / 'table_ii.png'))
    if rows and 'mocap_rate_hz' in rows[0]:
        for case in _feedback_cases(rows):
            made.append(feedback_map(rows, case, directory / f'feedback_{case}.png'))
    return [p for p in made if p is not None]
