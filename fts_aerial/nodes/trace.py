"""Stage trace: when each message of the control path passed each stage, for latency analysis.

Off unless ``FTS_TRACE_DIR`` is set. Then a node records ``(stage, stamp, wall time)`` for every
message at the stages it marks (e.g. the estimator: ``quad_rx``, ``state_published``), in memory
(a few bytes per mark, at most ``limit`` marks), and writes ``$FTS_TRACE_DIR/<node>.npz`` when
it closes. The stamp is the mocap frame's, which every stage carries (DESIGN.md section 4), so
the files of all nodes join into one timeline per frame: ``bench/bench_live_latency.py`` reads
them to give exact percentiles for every hop.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ['ENV_TRACE_DIR', 'StageTrace', 'load_trace']

ENV_TRACE_DIR = 'FTS_TRACE_DIR'


class StageTrace:
    """Marks of one process; :meth:`mark` costs well under a microsecond when tracing is off."""

    def __init__(self, name: str, limit: int = 500_000) -> None:
        directory = os.environ.get(ENV_TRACE_DIR, '')
        self.path: Optional[Path] = Path(directory) / f'{name}.npz' if directory else None
        self.enabled = self.path is not None
        self._stages: dict[str, int] = {}
        self._marks: list[tuple[int, int, int]] = []
        self._limit = limit

    def mark(self, stage: str, stamp_ns: int) -> None:
        """Message with stamp ``stamp_ns`` [ns] passed ``stage`` now (wall clock)."""
        if not self.enabled or len(self._marks) >= self._limit:
            return
        index = self._stages.setdefault(stage, len(self._stages))
        self._marks.append((index, stamp_ns, time.time_ns()))

    def close(self) -> None:
        """Write the file (once)."""
        if self.path is None:
            return
        marks = np.array(self._marks, dtype=np.int64).reshape(-1, 3)
        names = sorted(self._stages, key=self._stages.__getitem__)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(self.path, stages=np.array(names), marks=marks)
        self.path = None


def load_trace(path: Path) -> dict[str, dict[int, int]]:
    """``{stage: {stamp_ns: wall_ns}}`` from a trace file (the first mark of a stamp wins)."""
    with np.load(path) as data:
        names = [str(n) for n in data['stages']]
        marks = data['marks']
    out: dict[str, dict[int, int]] = {n: {} for n in names}
    for index, stamp, wall in marks.tolist():
        out[names[index]].setdefault(stamp, wall)
    return out
