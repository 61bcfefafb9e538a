"""Terminal tables in the style of the paper's Table II."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

__all__ = ['metrics_table', 'convergence_table', 'crash_table', 'print_report', 'write_json']


def _f(value: Any, fmt: str) -> str:
    return '-' if value is None else format(value, fmt)


def metrics_table(records: Sequence[dict[str, Any]]) -> str:
    """Format one row per controller.

    Columns: steady-state error (m), rise time (s), max / RMS swing (deg), swing settle time (s),
    minimum altitude (m), real-time factor.
    """
    head1 = (f'{"":<10} {"steady-state error (m)":^26} {"rise time (s)":^17} '
             f'{"max swing (deg)":^15} {"rms swing (deg)":^15} {"settle":>7} {"min z":>6} '
             f'{"speed":>6}')
    head2 = (f'{"controller":<10} {"e_x":>8} {"e_y":>8} {"e_z":>8} {"t_x":>5} {"t_y":>5} '
             f'{"t_z":>5} {"th_x":>7} {"th_y":>7} {"th_x":>7} {"th_y":>7} {"(s)":>7} {"(m)":>6} '
             f'{"(x RT)":>6}')
    lines = [head1, head2, '-' * len(head2)]
    for r in records:
        sse, rise = r['steady_state_error_m'], r['rise_time_s']
        mx, rms = r['max_swing_deg'], r['rms_swing_deg']
        lines.append(
            f'{r["controller"]:<10} {sse[0]:8.4f} {sse[1]:8.4f} {sse[2]:8.4f} '
            f'{_f(rise[0], "5.2f"):>5} {_f(rise[1], "5.2f"):>5} {_f(rise[2], "5.2f"):>5} '
            f'{mx[0]:7.3f} {mx[1]:7.3f} {rms[0]:7.3f} {rms[1]:7.3f} '
            f'{_f(r["swing_settle_s"], "7.2f"):>7} {r["min_altitude_m"]:6.2f} '
            f'{_f(r["realtime_factor"], "6.1f"):>6}')
    return '\n'.join(lines)


def convergence_table(records: Sequence[dict[str, Any]]) -> str:
    """Observer convergence after each damage event (s), per controller with an observer."""
    lines = [f'{"controller":<10} {"event":<22} {"thrust":>7} {"tau_1":>7} {"tau_2":>7} '
             f'{"tau_3":>7}']
    lines.append('-' * len(lines[0]))
    any_rows = False
    for r in records:
        if r['controller'] == 'ec':
            continue
        for e in r['observer_convergence_s']:
            any_rows = True
            label = f'rotor {e["rotor"]} -{e["fraction"] * 100:.0f}% @ {e["time_s"]:.1f} s'
            tq = e['torque_s']
            lines.append(f'{r["controller"]:<10} {label:<22} {_f(e["thrust_s"], "7.2f"):>7} '
                         f'{_f(tq[0], "7.2f"):>7} {_f(tq[1], "7.2f"):>7} '
                         f'{_f(tq[2], "7.2f"):>7}')
    return '\n'.join(lines) if any_rows else ''


def crash_table(records: Sequence[dict[str, Any]]) -> str:
    """The runs that crashed into the floor: when, and the impact speed (total, downwards)."""
    lines = [f'{"controller":<10} {"at (s)":>8} {"speed (m/s)":>12} {"down (m/s)":>11}']
    lines.append('-' * len(lines[0]))
    crashed = [r for r in records if r.get('crashed')]
    for r in crashed:
        lines.append(f'{r["controller"]:<10} {r["crash_time_s"]:8.3f} '
                     f'{r["impact_speed_m_s"]:12.2f} {r["impact_vertical_speed_m_s"]:11.2f}')
    return '\n'.join(lines) if crashed else ''


def print_report(records: Sequence[dict[str, Any]], title: str | None = None) -> None:
    """Print the metrics table, the crashes into the floor and the observer table if any."""
    if title:
        print(title)
    print(metrics_table(records))
    crashes = crash_table(records)
    if crashes:
        print('\nCrashed into the floor (the run ends there; impact speed as it met the floor):')
        print(crashes)
    conv = convergence_table(records)
    if conv:
        print('\nFTDO convergence after each damage event (s, error < 10% of the jump):')
        print(conv)


def write_json(records: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Write the records (one object for one record, else a list) as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(records[0] if len(records) == 1 else list(records), indent=2)
                    + '\n')
    return path
