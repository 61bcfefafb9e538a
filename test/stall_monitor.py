"""How late this machine wakes a sleeping process.

The evidence that tells a host stall from a product failure in a live test.

A monitor is a small process that sleeps ``PERIOD_NS`` at a time and records how late each
wake-up came, the worst of each ``BUCKET_NS`` of CLOCK_MONOTONIC (which every process of the
machine shares) in a memory-mapped file: slot ``b mod SLOTS`` holds (bucket ``b``, worst
lateness [ns]). A reader asks for the worst lateness over any window of monotonic time.

Two monitors run beside the live tests:

- ``normal``: under the normal scheduler, like the recorder, fts-bringup's pre-flight check,
  the test's own probe and the command-line tools: it sees every stall such a process sees
  (another process taking the cores, the hypervisor taking the machine);
- ``fifo``: under SCHED_FIFO above the control path's nodes (fts-bringup runs them at 50-60),
  like those nodes: it sees only what takes the machine from a real-time process (the
  hypervisor's steal, the kernel). Where SCHED_FIFO is refused it does not run, and the nodes
  run under the normal scheduler too.

Run as a script (``python stall_monitor.py FILE normal|fifo``) it is the monitor itself, and it
ends when its parent does.
"""

from __future__ import annotations

import mmap
import os
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

PERIOD_NS = 2_000_000  # the monitor's sleep [ns]
BUCKET_NS = 50_000_000  # the worst lateness is kept per 50 ms of monotonic time
SLOTS = 1 << 17  # 109 minutes of buckets, then the ring wraps
_SLOT = struct.Struct('<qq')  # (bucket, worst lateness [ns])
FIFO_PRIORITY = 70  # above the plant's 60 and the nodes' 50 (fts_aerial.bringup.RT_PRIORITY)
KINDS = ('normal', 'fifo')


def _bucket(t_ns: int) -> int:
    return t_ns // BUCKET_NS


def run_monitor(path: Path, kind: str) -> int:
    """The monitor's loop: sleep, measure the lateness, keep each bucket's worst; for ever."""
    if kind == 'fifo':
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
        except (OSError, AttributeError) as exc:
            print(f'stall monitor: SCHED_FIFO refused ({exc})', file=sys.stderr)
            return 3
    parent = os.getppid()
    with open(path, 'r+b') as f:
        mem = mmap.mmap(f.fileno(), SLOTS * _SLOT.size)
    print('ready', flush=True)
    due = time.monotonic_ns() + PERIOD_NS
    checks = 0
    while True:
        time.sleep(max(0, due - time.monotonic_ns()) * 1e-9)
        now = time.monotonic_ns()
        late = max(0, now - due)
        b = _bucket(now)
        offset = (b % SLOTS) * _SLOT.size
        bucket, worst = _SLOT.unpack_from(mem, offset)
        if bucket != b or late > worst:
            _SLOT.pack_into(mem, offset, b, late if bucket != b else max(late, worst))
        due = max(due + PERIOD_NS, now + PERIOD_NS // 2)
        checks += 1
        if checks % 500 == 0 and os.getppid() != parent:
            return 0  # the test session is gone


@dataclass(frozen=True)
class Stall:
    """The worst lateness of a monitor over a window: how much [s] and when [monotonic s]."""

    kind: str
    worst_s: float
    at_s: float | None


class StallMonitors:
    """The two monitors of a test session, started on :meth:`start`, read by :meth:`worst`."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._maps: dict[str, mmap.mmap] = {}
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self.refused: dict[str, str] = {}  # kind -> why it does not run

    def start(self) -> 'StallMonitors':
        """Start both monitors and wait until each has mapped its file (or refused)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for kind in KINDS:
            path = self.folder / f'stalls_{kind}.bin'
            with open(path, 'wb') as f:
                f.truncate(SLOTS * _SLOT.size)
            proc = subprocess.Popen([sys.executable, __file__, str(path), kind],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            assert proc.stdout is not None and proc.stderr is not None
            line = proc.stdout.readline()  # blocks until it is ready or has ended
            if line.strip() != b'ready':
                proc.wait()
                self.refused[kind] = proc.stderr.read().decode(errors='replace').strip() or \
                    f'exit {proc.returncode}'
                continue
            with open(path, 'rb') as f:
                self._maps[kind] = mmap.mmap(f.fileno(), SLOTS * _SLOT.size,
                                             access=mmap.ACCESS_READ)
            self._procs[kind] = proc
        return self

    @property
    def kinds(self) -> list[str]:
        """The monitors that run."""
        return list(self._maps)

    def alive(self, kind: str) -> bool:
        """Whether the monitor ``kind`` still runs (a dead one would show no stall at all)."""
        proc = self._procs.get(kind)
        return proc is not None and proc.poll() is None

    def worst(self, kind: str, t0_ns: int, t1_ns: int) -> Stall:
        """The worst lateness of monitor ``kind`` woken within [t0_ns, t1_ns] (monotonic)."""
        mem = self._maps[kind]
        worst, at = 0, None
        for b in range(_bucket(t0_ns), _bucket(t1_ns) + 1):
            bucket, late = _SLOT.unpack_from(mem, (b % SLOTS) * _SLOT.size)
            if bucket == b and late > worst:
                worst, at = late, b * BUCKET_NS
        return Stall(kind, worst * 1e-9, None if at is None else at * 1e-9)

    def stop(self) -> None:
        """Stop the monitors."""
        for proc in self._procs.values():
            proc.kill()
            proc.wait()
        for mem in self._maps.values():
            mem.close()
        self._procs.clear()
        self._maps.clear()


if __name__ == '__main__':
    if len(sys.argv) != 3 or sys.argv[2] not in KINDS:
        sys.exit(f'usage: {sys.argv[0]} FILE normal|fifo')
    sys.exit(run_monitor(Path(sys.argv[1]), sys.argv[2]))
