"""The two estimators on slow, late feedback, and what a step of each costs.

``python bench/bench_estimation.py [--seeds N] [--duration S]``

1. flight_blade_damage in the lab's world (params/world_lab_f450.yaml: motors, drags, the
   lab's turbulence, the gyro's noise, 0.5 mm / 0.1 deg mocap noise, PX4's attitude loop), the
   proposed controller, the IMU at 100 Hz, mocap at 100 / 30 / 10 Hz with 6 / 40 / 80 ms from
   capture to delivery: per estimator (``alpha_beta`` with params/estimator_lab.yaml's
   trackers, ``fusing``) the median over seeds of the steady-state error (|gamma - gamma_d|
   over the last 5 s), of the maximum swing, and of the rms velocity estimate error, and how
   many seeds stayed in the air (fts-sim's interpreted loop, the one the campaign compiles).
2. The cost of one step of each, interpreted (the live node's and fts-sim's way): the
   alpha-beta estimator's quad pose, the fusing one's IMU report and its frame (fused 40 ms
   late: three rows propagated again), best of five blocks, as a ratio.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fts_aerial.core import estimator as ab, fusion  # noqa: E402
from fts_aerial.core.estimator import EstimatorParams, fusion_settings  # noqa: E402
from fts_aerial.core.scenario import load_scenario  # noqa: E402
from fts_aerial.sim.runner import run_closed_loop  # noqa: E402

CASES = ((100.0, 0.006), (30.0, 0.040), (10.0, 0.080))


def _overlay(folder: Path, rate_hz: float, latency_s: float, seed: int, kind: str) -> list[str]:
    mocap = folder / f'mocap_{rate_hz:g}_{latency_s:g}_{seed}.yaml'
    mocap.write_text(f"""/fts/plant:
  ros__parameters:
    scenario:
      imu_rate_hz: 100.0
      mocap: {{rate_hz: {rate_hz}, latency_s: {latency_s}, seed: {seed},
              position_noise_std_m: 0.0005, orientation_noise_std_rad: 0.001745}}
""")
    est = folder / f'estimator_{kind}.yaml'
    est.write_text(f"""/fts/estimator:
  ros__parameters:
    estimator:
      kind: {kind}
""")
    return [str(ROOT / 'params' / 'world_lab_f450.yaml'), str(mocap),
            str(ROOT / 'params' / 'estimator_lab.yaml'), str(est)]


def flights(seeds: int, duration_s: float) -> None:
    import warnings
    warnings.simplefilter('ignore', RuntimeWarning)  # a diverging flight's overflow, counted
    print(f'flight_blade_damage, lab world, proposed, IMU 100 Hz, {seeds} seeds, '
          f'{duration_s:g} s (medians)')
    print(f'{"mocap":>14} {"estimator":>10} {"in air":>7} {"error (cm)":>11} '
          f'{"max swing (deg)":>16} {"vel. est. rms (mm/s)":>21}')
    with tempfile.TemporaryDirectory() as tmp:
        for rate_hz, latency_s in CASES:
            for kind in ('alpha_beta', 'fusing'):
                errors, swings, vel, flew = [], [], [], 0
                for seed in range(seeds):
                    sc = load_scenario('flight_blade_damage',
                                       _overlay(Path(tmp), rate_hz, latency_s, seed, kind))
                    try:
                        log = run_closed_loop(sc, 'proposed', duration_s=duration_s)
                    except FloatingPointError:
                        continue
                    a = log.arrays()
                    if log.diverged or len(a['t_s']) == 0 or a['t_s'][-1] < duration_s - 0.5:
                        continue
                    flew += 1
                    last = a['t_s'] > duration_s - 5.0
                    errors.append(np.median(np.linalg.norm(
                        a['position_m'][last] - a['goal_m'][last], axis=1)))
                    swings.append(np.degrees(np.abs(a['swing_rad'][a['t_s'] > 2.0]).max()))
                    dv = a['est_velocity_m_s'] - a['velocity_m_s']
                    vel.append(np.sqrt((dv[a['t_s'] > 2.0] ** 2).mean()))
                med = (lambda v, k: f'{np.median(v) * k:.2f}' if v else '-')
                print(f'{rate_hz:5.0f} Hz {latency_s * 1e3:3.0f} ms {kind:>10} '
                      f'{flew:>3}/{seeds:<3} {med(errors, 100):>11} {med(swings, 1):>16} '
                      f'{med(vel, 1e3):>21}', flush=True)


def _best(fn, n: int) -> float:
    best = float('inf')
    for _ in range(5):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def step_costs() -> None:
    params = EstimatorParams(cable_length_m=0.98, kind='fusing')
    s_ab = ab.estimator_settings(params)
    s_f = fusion_settings(params)
    q = (1.0, 0.0, 0.0, 0.0)

    def alpha_beta(n: int) -> None:
        m = ab.estimator_memory(0.98)
        for k in range(n):
            t = k * 10_000_000
            m, _ = ab.estimator_payload_step(m, t, (0.0, 0.0, 0.02))
            m, *_ = ab.estimator_pose_step(m, s_ab, t, (0.0, 0.0, 1.0), q)

    mem = fusion.fusion_memory()
    fusion.fusion_frame_step(mem, s_f, 0, (0.0, 0.0, 1.0), q, (0.0, 0.0, 0.02), True)
    clock = [0]

    def imu(n: int) -> None:
        for _ in range(n):
            clock[0] += 10_000_000
            fusion.fusion_imu_step(mem, s_f, clock[0], (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), True)
            fusion.fusion_output(mem, s_f, clock[0])

    def frame(n: int) -> None:
        for _ in range(n):
            for _k in range(3):  # 30 ms of IMU reports, then the frame of 40 ms ago
                clock[0] += 10_000_000
                fusion.fusion_imu_step(mem, s_f, clock[0], (0.0, 0.0, 0.0), (0.0, 0.0, 9.81),
                                       True)
            fusion.fusion_frame_step(mem, s_f, clock[0] - 40_000_000, (0.0, 0.0, 1.0), q,
                                     (0.0, 0.0, 0.02), True)

    t_ab = _best(alpha_beta, 2000)
    t_imu = _best(imu, 2000)
    t_frame = _best(frame, 500) - 3 * t_imu
    print('\none step, interpreted (best of 5 blocks):')
    print(f'  alpha-beta quad pose (with its payload)  {t_ab * 1e6:7.1f} us  1.00x')
    print(f'  fusing IMU report (with its output)      {t_imu * 1e6:7.1f} us  '
          f'{t_imu / t_ab:.2f}x')
    print(f'  fusing frame, 40 ms late (3 rows again)  {t_frame * 1e6:7.1f} us  '
          f'{t_frame / t_ab:.2f}x')


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--seeds', type=int, default=3)
    p.add_argument('--duration', type=float, default=20.0)
    p.add_argument('--costs-only', action='store_true')
    args = p.parse_args()
    if not args.costs_only:
        flights(args.seeds, args.duration)
    step_costs()


if __name__ == '__main__':
    main()
