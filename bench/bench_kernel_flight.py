"""Benchmark: one compiled 20 s flight, the kernel's own cost without pool or files.

Compiles (or loads) the kernel, then flies ``flight_blade_damage`` with ``proposed`` through
:func:`fts_aerial.campaign.batch.fly_scenario_compiled` 15 times and prints the median. To
compare two versions, run it in both checkouts in turn (A B A B ...) and take the ratio pair by
pair: the shared machine's speed drifts between runs.

    python bench/bench_kernel_flight.py [LABEL]
"""

from __future__ import annotations

import statistics
import sys
import time

from fts_aerial.campaign.batch import fly_scenario_compiled, warm_up
from fts_aerial.core.scenario import load_scenario


def main() -> None:
    """Print the median wall time of one compiled flight [ms]."""
    label = sys.argv[1] if len(sys.argv) > 1 else 'kernel'
    warm_up()
    scenario = load_scenario('flight_blade_damage')
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        fly_scenario_compiled(scenario, 'proposed')
        times.append(time.perf_counter() - t0)
    print(f'{label}: {statistics.median(times) * 1e3:.2f} ms per 20 s flight (median of 15)')


if __name__ == '__main__':
    main()
