"""Figures in the style of the paper's Figs. 4-5.

(a) position and swing angles, (b) control inputs, (c) FTDO estimates against the true lumped
disturbance; one colour per controller.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from fts_aerial.analysis.series import RunSeries

__all__ = ['plot_runs']

COLOURS = {'proposed': 'tab:red', 'pd_ftdo': 'tab:blue', 'ec': 'tab:green'}


def plot_runs(runs: Sequence[RunSeries], path: str | Path, *, title: str | None = None) -> Path:
    """Draw ``runs`` into one PNG (or any format matplotlib knows by the suffix)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(6, 3, figsize=(15, 13), sharex=True)
    col_titles = ['(a) position and swing', '(b) control inputs',
                  '(c) disturbance: estimate (solid) vs truth (dashed)']
    for c, text in enumerate(col_titles):
        axes[0, c].set_title(text)
    for run in runs:
        colour = COLOURS.get(run.controller, None)
        t = run.t_s
        lab = run.controller
        for i, name in enumerate('xyz'):
            ax = axes[i, 0]
            ax.plot(t, run.position_m[:, i], color=colour, label=lab, lw=1.2)
            ax.plot(t, run.goal_m[:, i], color='k', ls=':', lw=0.8)
            ax.set_ylabel(f'{name} (m)')
        for i, name in enumerate(['theta_x', 'theta_y']):
            axes[3 + i, 0].plot(t, np.degrees(run.swing_rad[:, i]), color=colour, lw=1.0)
            axes[3 + i, 0].set_ylabel(f'{name} (deg)')
        if run.thrust_n is not None and run.torque_nm is not None:
            axes[0, 1].plot(t, run.thrust_n, color=colour, lw=1.0)
            axes[0, 1].set_ylabel('f (N)')
            for i in range(3):
                axes[1 + i, 1].plot(t, run.torque_nm[:, i], color=colour, lw=0.8)
                axes[1 + i, 1].set_ylabel(f'tau_{i + 1} (N m)')
        if run.motor_speeds_rad_s is not None:
            axes[4, 1].plot(t, run.motor_speeds_rad_s.max(axis=1), color=colour, lw=0.8)
            axes[4, 1].set_ylabel('max motor (rad/s)')
        for i, name in enumerate(['d_x (N)', 'd_y (N)', 'd_z (N)']):
            ax = axes[i, 2]
            if run.force_hat_n is not None and run.controller != 'ec':
                ax.plot(t, run.force_hat_n[:, i], color=colour, lw=1.0)
            if run.force_true_n is not None:
                ax.plot(t, run.force_true_n[:, i], color=colour, ls='--', lw=0.8, alpha=0.7)
            ax.set_ylabel(name)
        for i in range(3):
            ax = axes[3 + i, 2]
            if run.torque_hat_nm is not None and run.controller != 'ec':
                ax.plot(t, run.torque_hat_nm[:, i], color=colour, lw=1.0)
            if run.torque_true_nm is not None:
                ax.plot(t, run.torque_true_nm[:, i], color=colour, ls='--', lw=0.8, alpha=0.7)
            ax.set_ylabel(f'd_Omega{i + 1} (N m)')
        for mark in run.damage:
            for ax in axes.ravel():
                ax.axvline(mark.time_s, color='grey', lw=0.6, alpha=0.4)
    axes[5, 0].set_visible(False)
    axes[5, 1].set_visible(False)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    for ax in (axes[4, 0], axes[4, 1], axes[5, 2]):
        ax.set_xlabel('time (s)')
        ax.xaxis.set_tick_params(labelbottom=True)
    axes[0, 0].legend(loc='best', fontsize=8)
    name = title or (runs[0].scenario if runs else '')
    fig.suptitle(f'{name}: dotted = goal, grey lines = blade damage')
    # a fixed layout: tight_layout measured every tick label again (a third of the figure's time)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.05, top=0.94, wspace=0.28, hspace=0.12)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
