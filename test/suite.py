"""``make test``: the whole suite as two tiers side by side, and one verdict.

- The live tier (``-m live``: nodes over real DDS and UDP, simulated flights in lockstep, the
  failsafes in real time) runs at the normal priority, its output on the terminal as it goes.
- The fast tier (``-m "not live"``: the core maths, the offline simulator, bags, campaigns,
  the command lines; bound by the CPU) runs beside it under ``nice 19``, in the time the live
  tier leaves idle. The scheduler gives a nice-19 process the CPU only when no normal one wants
  it and takes it back at once when one wakes: the flights' nodes (SCHED_FIFO under bringup)
  and the live tests' normal processes come first. Its output is kept and printed at the end.

- The campaign kernel is compiled beside them from the start, at the normal priority, by one
  process (a cold compile is over a minute of CPU, too much for the fast tier's share of a
  loaded machine); the tests that fly it wait for it (the cache's compile lock,
  :mod:`fts_aerial.campaign.batch`) and load it.

Extra arguments go to both tiers (``python test/suite.py -x -k sortie``). The exit code is 0
when both tiers passed; else the failing tier's pytest code. A tier that collects nothing is a
failure (exit 5), unless the arguments select tests of the other tier only.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NO_TESTS = 5  # pytest's exit code when nothing was collected
#: the fast tier's niceness (``FTS_FAST_TIER_NICE`` overrides)
FAST_NICE = int(os.environ.get('FTS_FAST_TIER_NICE', '19'))


def main(argv: list[str]) -> int:
    """Run both tiers with ``argv`` added to each; the suite's exit code."""
    python = sys.executable
    base = [python, '-m', 'pytest', 'test', *argv]
    with tempfile.TemporaryDirectory(prefix='fts_fast_tier_') as tmp:
        fast_out = Path(tmp) / 'fast.txt'
        t0 = time.monotonic()
        kernel = subprocess.Popen([python, '-c', 'from fts_aerial.campaign.batch import warm_up; '
                                   'print(f"campaign kernel ready in {warm_up():.0f} s")'],
                                  cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True)
        with open(fast_out, 'wb') as out:
            fast = subprocess.Popen(['nice', '-n', str(FAST_NICE), *base, '-m', 'not live',
                                     '-p', 'no:cacheprovider'], cwd=ROOT, stdout=out,
                                    stderr=subprocess.STDOUT)
            print(f'live tier (-m live), the fast tier (-m "not live") beside it under nice '
                  f'{FAST_NICE}', flush=True)
            live = subprocess.Popen([*base, '-m', 'live'], cwd=ROOT)
            ended: dict[str, tuple[int, float]] = {}  # tier -> (exit code, wall time [s])
            try:
                while len(ended) < 2:
                    for tier, proc in (('live', live), ('fast', fast)):
                        if tier not in ended and proc.poll() is not None:
                            ended[tier] = (proc.returncode, time.monotonic() - t0)
                    time.sleep(0.2)
            except KeyboardInterrupt:
                for proc in (live, fast, kernel):
                    proc.terminate()
                    proc.wait()
                raise
        (live_code, live_s), (fast_code, fast_s) = ended['live'], ended['fast']
        kernel_out = kernel.communicate()[0].strip().splitlines()
        print(f'\n==== fast tier (-m "not live", nice {FAST_NICE}): its output ====', flush=True)
        sys.stdout.write(fast_out.read_text(errors='replace'))
    print(f'\nsuite: live tier {live_s:.0f} s (exit {live_code}), fast tier {fast_s:.0f} s '
          f'(exit {fast_code}) beside it; {max(live_s, fast_s):.0f} s in all; '
          f'{kernel_out[-1] if kernel_out else "no word from the kernel compile"}', flush=True)
    codes = {'live': live_code, 'fast': fast_code}
    empty = [tier for tier, code in codes.items() if code == NO_TESTS]
    if empty and (not argv or len(empty) == 2):
        print(f'suite: no tests collected in the {" and ".join(empty)} tier', file=sys.stderr)
        return NO_TESTS
    failed = [code for code in codes.values() if code not in (0, NO_TESTS)]
    return failed[0] if failed else 0


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main(sys.argv[1:]))
