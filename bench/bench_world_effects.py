"""Benchmark: what each effect of the world costs the compiled kernel and fts-sim's runner.

One run of the lab's damage envelope (``damage_envelope_lab``: the F450 hovering, one rotor cut
by 0.3 at 5 s, 20 s, its seed's vehicle as built) is flown in the ideal world, with each effect
of params/world_lab_f450.yaml alone, and with all of them (the lab's world), through PX4's loop
in every case. The configurations are flown round-robin (every one once per round), so the
ratios to the ideal world hold however fast the shared machine is while it runs; the median of
the rounds is printed, per configuration, for the compiled kernel (in process) and, over fewer
rounds, for fts-sim's runner.

    python bench/bench_world_effects.py [--rounds 9] [--scalar-rounds 2]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--rounds', type=int, default=9)
    p.add_argument('--scalar-rounds', type=int, default=2)
    args = p.parse_args()
    from fts_aerial.campaign.batch import fly_scenario_compiled, warm_up
    from fts_aerial.campaign.spec import load_campaign
    from fts_aerial.core.effects import WorldEffects
    from fts_aerial.sim.runner import run_closed_loop
    print(f'kernel ready in {warm_up():.1f} s')
    campaign = load_campaign('damage_envelope_lab')
    run = next(r for r in campaign.runs if r.case == 'one_rotor' and r.controller == 'proposed'
               and abs(r.params['damage_fraction_1'] - 0.3) < 1e-9 and r.seed == 0)
    lab = campaign.scenario(run)
    ideal = replace(lab, effects=WorldEffects(), imu=None, true_vehicle=None,
                    com_offset_m=(0.0, 0.0))
    configs = {'ideal (1)-(8)': ideal}
    for key in ('motors', 'drag', 'payload_drag', 'wind'):
        alone = WorldEffects(**{key: getattr(lab.effects, key)})
        configs[f'+ {key}'] = replace(ideal, effects=alone)
    configs['+ imu'] = replace(ideal, imu=lab.imu)
    configs['+ true_vehicle'] = replace(ideal, true_vehicle=lab.true_vehicle,
                                        com_offset_m=lab.com_offset_m)
    configs['lab world (all)'] = lab
    compiled: dict[str, list[float]] = {name: [] for name in configs}
    scalar: dict[str, list[float]] = {name: [] for name in configs}
    for _ in range(args.rounds):
        for name, sc in configs.items():
            t0 = time.perf_counter()
            fly_scenario_compiled(sc, 'proposed')
            compiled[name].append(time.perf_counter() - t0)
    for _ in range(args.scalar_rounds):
        for name, sc in configs.items():
            t0 = time.perf_counter()
            run_closed_loop(sc, 'proposed')
            scalar[name].append(time.perf_counter() - t0)
    base_c = statistics.median(compiled['ideal (1)-(8)'])
    base_s = statistics.median(scalar['ideal (1)-(8)'])
    duration = lab.duration_s
    print(f'\n{run.run_id} ({duration:.0f} s), {args.rounds} compiled and '
          f'{args.scalar_rounds} scalar rounds, round-robin')
    print(f'{"world":18s} {"kernel ms":>10s} {"x ideal":>8s} {"runner s":>9s} {"x ideal":>8s} '
          f'{"x RT":>6s} {"kernel / runner":>16s}')
    for name in configs:
        c, s = statistics.median(compiled[name]), statistics.median(scalar[name])
        print(f'{name:18s} {c * 1e3:10.1f} {c / base_c:8.2f} {s:9.2f} {s / base_s:8.2f} '
              f'{duration / s:6.1f} {s / c:16.0f}')


if __name__ == '__main__':
    main()
