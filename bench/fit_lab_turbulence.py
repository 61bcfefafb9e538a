"""Fit the lab world's one unsourced number: the indoor turbulence intensity.

The discipline of docs/world.md: every number of params/world_lab_f450.yaml comes from a
source but the intensity of the lab's recirculation; that one is fitted on the proposed
method's row of Table II (case ``fig7d_one``) only, and every other row is then validation.

For each intensity given, the campaign ``fig7d_one`` x ``proposed`` x 20 seeds is flown in the
lab world (compiled kernel) with that intensity; the objective is the geometric mean over
the axes (default x, y, z) of (median steady-state error / Table II's). The fit interpolates
log(objective) against log(intensity) between the two intensities around 1 and prints the table.
(The vertical error follows the turbulence through the rotors' axial inflow drag; without
``drag.axial_drag_coefficient`` it stays at 0.16 cm whatever the air does.)

    python bench/fit_lab_turbulence.py [--intensities 0.5 0.7 0.9] [--axes xyz] [--seeds 20]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / 'params'
TABLE_II_PROPOSED = {'x': 0.0175, 'y': 0.0184, 'z': 0.0109}  # m, the paper's proposed row


def campaign_file(folder: Path, intensity: float, seeds: int) -> Path:
    """The fit's campaign: fig7d_one, proposed, in the lab world at ``intensity`` [m/s]."""
    overlay = folder / f'turbulence_{intensity:g}.yaml'
    overlay.write_text(f"""/fts/plant:
  ros__parameters:
    scenario:
      wind:
        turbulence: {{model: indoor, intensity_m_s: {intensity!r}, length_m: 1.0}}
""")
    path = folder / f'fit_{intensity:g}.yaml'
    path.write_text(f"""/**:
  ros__parameters:
    campaign:
      name: fit_{str(intensity).replace('.', '_')}
      scenario_file: {PARAMS / 'flight_blade_damage.yaml'}
      params_files: [{PARAMS / 'world_lab_f450.yaml'}, {overlay}]
      duration_s: 20.0
      controllers: [proposed]
      seeds: {seeds}
      parameters:
        mocap_latency_s: 0.006
      cases:
        fig7d_one:
          time_s: 0.0
          cut_m: {{rotor_2: 0.02}}
""")
    return path


def fly(path: Path, out: Path) -> dict:
    """Run the campaign (compiled, two workers) and return its summary."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, '-m', 'fts_aerial.campaign.cli', str(path), '--out',
                    str(out), '--workers', '2', '--quiet'], check=True, env=env, cwd=ROOT)
    return json.loads((out / 'summary.json').read_text())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--intensities', type=float, nargs='+', default=[0.5, 0.7, 0.9])
    p.add_argument('--seeds', type=int, default=20)
    p.add_argument('--axes', default='xyz', help='the steady-state errors the fit matches')
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for intensity in sorted(args.intensities):
            summary = fly(campaign_file(Path(tmp), intensity, args.seeds),
                          Path(tmp) / f'out_{intensity:g}')
            stats = summary['cases']['fig7d_one']['proposed']
            med = {a: stats['median'][f'steady_state_error_m_{a}'] for a in 'xyz'}
            objective = math.exp(sum(math.log(med[a] / TABLE_II_PROPOSED[a]) for a in args.axes)
                                 / len(args.axes))
            rows.append((intensity, med, objective, stats['median']['max_swing_deg_x'],
                         stats['median']['max_swing_deg_y'], stats['recovered_fraction']))
            print(f'intensity {intensity:6.3f} m/s: e = {med["x"] * 100:.2f} / '
                  f'{med["y"] * 100:.2f} / {med["z"] * 100:.2f} cm, objective {objective:.3f}, '
                  f'swing {rows[-1][3]:.1f} / {rows[-1][4]:.1f} deg, recovered '
                  f'{rows[-1][5]:.0%}', flush=True)
    for (i0, _, o0, *_), (i1, _, o1, *_) in zip(rows, rows[1:]):
        if (o0 - 1.0) * (o1 - 1.0) <= 0.0:
            a = math.log(1.0 / o0) / math.log(o1 / o0)
            fit = math.exp(math.log(i0) + a * (math.log(i1) - math.log(i0)))
            print(f'fit: intensity_m_s {fit:.3f} (between {i0:g} and {i1:g} m/s)')
            return 0
    print('fit: the objective does not cross 1 over the intensities given; widen them')
    return 1


if __name__ == '__main__':
    sys.exit(main())
