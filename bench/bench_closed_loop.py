"""Benchmark: real-time factor and peak memory of one offline closed-loop run.

Prints, for the hover scenario (plant at 1 kHz, controller at 100 Hz): the real-time factor of a
whole run per controller, the peak resident memory, and where the time goes (plant RK4 per 1 ms,
one controller update, one estimator update), all measured in this one run so the ratios can be
compared even when the shared machine's absolute speed drifts.

It also prints what a live node pays: the controller step of the live graph (decode the
Odometry CDR, update, encode the /fts/cmd CDR) and the estimator's (the two mocap poses'
CDR in, update, odometry and swing CDR out, including the plant's encoding of the poses),
back to back, and after sleeping one control period first, as a node does between frames. On
a virtual machine the second is several times the first: while the node sleeps, its code and
data leave the CPU caches.

    python bench/bench_closed_loop.py [--scenario NAME] [--repeat N]
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from fts_aerial.core.controllers import make_controller
from fts_aerial.core.estimator import Estimator, EstimatorParams
from fts_aerial.core.plant import Plant
from fts_aerial.sim.runner import initial_state, run_closed_loop
from fts_aerial.core.scenario import load_scenario


def _per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--scenario', default='hover_blade_damage')
    p.add_argument('--repeat', type=int, default=3)
    args = p.parse_args()
    sc = load_scenario(args.scenario)
    print(f'scenario {sc.name}: {sc.duration_s:.0f} s, plant RK4 at 1 kHz, controller at '
          f'{sc.gains.rate_hz:.0f} Hz')
    for name in ('proposed', 'pd_ftdo', 'ec'):
        walls = [run_closed_loop(sc, name).wall_time_s for _ in range(args.repeat)]
        best = min(walls)
        print(f'  {name:<9} wall {best:6.2f} s (best of {args.repeat})  real-time factor '
              f'{sc.duration_s / best:6.1f}x')
    # where the time goes
    plant = Plant(sc.vehicle, initial_state(sc))
    f = sc.vehicle.hover_thrust_n
    t_plant = _per_call(lambda: plant.step(f, np.zeros(3), 1e-3), 3000)
    ctrl = make_controller('proposed', sc.vehicle, sc.gains)
    st = plant.state
    goal = np.array(sc.goal_m)
    t_ctrl = _per_call(lambda: ctrl.update(st, goal, 0.01), 1000)
    est = Estimator(EstimatorParams(cable_length_m=sc.vehicle.cable_length_m))
    stamp = [0]
    q = np.array([1.0, 0, 0, 0])

    def est_step() -> None:
        stamp[0] += 10_000_000
        est.add_payload(stamp[0], [0, 0, 0.5])
        est.add_quad_pose(stamp[0], [0, 0, 1.0], q)
    t_est = _per_call(est_step, 1000)
    per_second = 1000 * t_plant + sc.gains.rate_hz * (t_ctrl + t_est)
    print(f'  plant RK4 step of 1 ms   {t_plant * 1e6:7.1f} us  '
          f'({100 * 1000 * t_plant / per_second:4.1f}% of a simulated second)')
    print(f'  controller update        {t_ctrl * 1e6:7.1f} us  '
          f'({100 * sc.gains.rate_hz * t_ctrl / per_second:4.1f}%)')
    print(f'  estimator update         {t_est * 1e6:7.1f} us  '
          f'({100 * sc.gains.rate_hz * t_est / per_second:4.1f}%)')
    print(f'  bound from these parts: {1.0 / per_second:5.1f}x real time')
    # the offline run's memory, before rclpy is loaded for the CDR codec below
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    # what a live node pays: its step warm (back to back) and after sleeping one period
    from msg_adapters import cdr
    payload = cdr.odom_cdr(0, st)
    goal3 = tuple(goal.tolist())
    swing = (0.0, 0.0)

    def controller_step() -> None:  # as nodes/controller.py does it
        stamp, s = cdr.odom_parts_from_cdr(payload)
        cdr.cmd_cdr(stamp, ctrl.step(s.position, s.velocity, s.rotation, s.angular_velocity,
                                     swing, swing, goal3, 0.01))
    live_est = Estimator(EstimatorParams(cable_length_m=sc.vehicle.cable_length_m))
    frame = [0]
    q_level = (1.0, 0.0, 0.0, 0.0)

    def estimator_step() -> None:  # as nodes/estimator.py does it, for one mocap frame
        frame[0] += 10_000_000
        _, p, _ = cdr.pose_from_cdr(cdr.pose_cdr(frame[0], (0.0, 0.1, 0.5), q_level))
        live_est.add_payload(frame[0], p)
        stamp, p, q = cdr.pose_from_cdr(cdr.pose_cdr(frame[0], (0.0, 0.0, 1.5), q_level))
        out = live_est.add_quad_pose(stamp, p, q)
        if out is not None:
            cdr.swing_cdr(stamp, out.floats.swing, out.floats.swing_rate)
            cdr.odom_cdr(stamp, out.floats)
    period = 1.0 / sc.gains.rate_hz
    for name, step in (('controller', controller_step), ('estimator', estimator_step)):
        for label, pause in (('back to back', 0.0),
                             (f'after sleeping {period * 1e3:.0f} ms', period)):
            times = []
            for _ in range(300):
                if pause:
                    time.sleep(pause)
                t0 = time.perf_counter()
                step()
                times.append(time.perf_counter() - t0)
            us = np.array(times[20:]) * 1e6
            print(f'  live {name:<10} step {label:<20} p50 {np.percentile(us, 50):6.0f}  '
                  f'p99 {np.percentile(us, 99):6.0f} us')
    print(f'  peak resident memory of the offline run {peak_mib:.0f} MiB')


if __name__ == '__main__':
    main()
