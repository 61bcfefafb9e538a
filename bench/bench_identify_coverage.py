"""Benchmark: how often ``fts-analyze --identify``'s 95 % intervals hold the world's value.

Each world flies ``flight_blade_damage`` (rotor 2 cut by 0.1, 20 s, the proposed controller)
with ``fts-sim --mcap`` once per seed (``scenario.mocap.seed``: the mocap's, the IMU's and the
air's draws), and each bag is identified as a lab would (:func:`identify` of
:func:`read_log`, the bag's vehicle). For every parameter the table gives how many flights
identified it, how many of those intervals hold the world's value (the coverage; a 95 %
interval should hold it in about 95 % of them, the issue asks at least 90 %), the median
estimate and the median interval's width against the truth. The worlds:

- ``lab``: params/world_lab_f450.yaml (indoor turbulence 0.8 m/s over 1 m, PX4's loop, the
  IMU, the mocap's noise and latency, motors, drags);
- ``calm``: the same world in still air (its turbulence's intensity 0).

    python bench/bench_identify_coverage.py [--flights 40] [--worlds lab calm]
        [--workdir DIR]   (keep the bags there; a second run with the same DIR reuses them)

The figures go into docs/identification.md.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tempfile
import time
from pathlib import Path
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCENARIO = 'flight_blade_damage'
LAB = ROOT / 'params' / 'world_lab_f450.yaml'
#: each world's overlay over the lab's file, with the seed's place
WORLDS = {
    'lab': '',
    'calm': '      wind:\n        turbulence: {intensity_m_s: 0.0}\n',
}


#: the fits' figures the table gives the range of, per parameter
FIGURES = {'motors.time_constant_up_s': ('feedback_share',),
           'drag.rotor_drag_coefficient': ('slow_force_n',)}


def _reason(why_not: str | None) -> str:
    """A reason without its figures, so that the flights' reasons add up."""
    text = re.sub(r'-?\d+(\.\d+)?(e-?\d+)?', '#', why_not or '')
    return text.split(' (')[0].split(': ')[0]


def overlay(world: str, seed: int) -> str:
    """The parameter overlay of one flight of ``world``: its seed, and the world's change."""
    return ('/fts/plant:\n  ros__parameters:\n    scenario:\n'
            f'      mocap: {{seed: {seed}}}\n' + WORLDS[world])


def fly(world: str, seed: int, folder: Path) -> tuple[Path, dict[str, float]]:
    """The bag of one seeded flight of ``world`` (flown unless ``folder`` has it), the truths."""
    from fts_aerial.analysis.identify import world_values
    from fts_aerial.core.scenario import load_scenario
    from fts_aerial.sim.cli import simulate
    extra = folder / f'{world}_{seed}.yaml'
    extra.write_text(overlay(world, seed))
    overlays = [str(LAB), str(extra)]
    bag = folder / f'{world}_{seed}.mcap'
    if not bag.exists():
        partial = bag.with_suffix('.partial.mcap')
        simulate(SCENARIO, ['proposed'], mcap=str(partial), overlays=overlays)
        partial.rename(bag)
    return bag, world_values(load_scenario(SCENARIO, overlays))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--flights', type=int, default=40, help='seeds 0 .. N-1 per world')
    p.add_argument('--worlds', nargs='+', default=list(WORLDS), choices=list(WORLDS))
    p.add_argument('--workdir', help='keep the bags here (and reuse those already there)')
    p.add_argument('--verbose', action='store_true', help='print every interval that misses')
    args = p.parse_args()
    from fts_aerial.analysis.identify import identify, read_log
    from fts_aerial.core.scenario import load_scenario
    vehicle = load_scenario(SCENARIO).vehicle
    tmp = None
    if args.workdir:
        folder = Path(args.workdir)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix='identify_coverage_')
        folder = Path(tmp.name)
    print(f'{SCENARIO}, proposed, {args.flights} seeded flights per world; '
          '95 % intervals against the world\'s values')
    for world in args.worlds:
        rows: dict[str, list[tuple[float, float, float, float]]] = {}
        reasons: dict[str, dict[str, int]] = {}
        figures: dict[str, dict[str, list[float]]] = {}
        keys: list[str] = []
        t0 = time.monotonic()
        for seed in range(args.flights):
            bag, truth = fly(world, seed, folder)
            for e in identify(read_log(bag, vehicle)):
                if e.key not in keys:
                    keys.append(e.key)
                for name, value in e.figures.items():
                    figures.setdefault(e.key, {}).setdefault(name, []).append(value)
                if e.identified and e.key in truth:
                    rows.setdefault(e.key, []).append(
                        (truth[e.key], float(e.value), float(e.low), float(e.high)))
                    if args.verbose and not e.low <= truth[e.key] <= e.high:
                        print(f'  {world} seed {seed}: {e.key} {e.value:.4g} '
                              f'({e.low:.4g} .. {e.high:.4g}) misses {truth[e.key]:.4g}; '
                              f'{e.quality}')
                elif not e.identified:
                    reasons.setdefault(e.key, {}).setdefault(_reason(e.why_not), 0)
                    reasons[e.key][_reason(e.why_not)] += 1
        print(f'\nworld {world} ({time.monotonic() - t0:.0f} s)')
        print(f'  {"parameter":32s} {"truth":>10s} {"identified":>10s} {"holds":>10s} '
              f'{"median":>10s} {"width/truth":>11s}')
        for key in keys:
            got = rows.get(key, [])
            truth_text = ''
            if got:
                a = np.array(got)
                truth_value = a[0, 0]
                holds = int(np.sum((a[:, 2] <= a[:, 0]) & (a[:, 0] <= a[:, 3])))
                width = np.median(a[:, 3] - a[:, 2]) / truth_value if truth_value else math.nan
                truth_text = f'{truth_value:10.4g} {len(got):4d}/{args.flights:<5d} ' \
                    f'{holds:4d} {100.0 * holds / len(got):4.0f}% {np.median(a[:, 1]):10.4g} ' \
                    f'{width:11.3f}'
                print(f'  {key:32s} {truth_text}')
            else:
                print(f'  {key:32s} {"":10s} {0:4d}/{args.flights:<5d}')
            for why, count in reasons.get(key, {}).items():
                print(f'  {"":32s}   not identified {count}x: {why}')
            for name in FIGURES.get(key, ()):
                values = figures.get(key, {}).get(name)
                if values:
                    print(f'  {"":32s}   {name} {min(values):.3g} .. {max(values):.3g}')
    if tmp is not None:
        tmp.cleanup()


if __name__ == '__main__':
    main()
