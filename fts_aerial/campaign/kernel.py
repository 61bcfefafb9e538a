"""The compiled flight: one campaign run of the offline closed loop, compiled by numba.

:func:`fly_compiled` is :func:`fts_aerial.core.closed_loop.fly_closed_loop`, the loop
``fts-sim``'s runner runs interpreted, compiled with no hooks: the same event loop, the same
step functions of the core (the plant in the world's effects, mocap, IMU, estimator,
supervisor, controller with its FTDO, mixer, autopilot, link; a sortie's flight phases and
plan), recording only the rows
(:data:`ROW_FIELDS`) the campaign's metrics read. Every function the loop calls is marked
``@jitable`` (:mod:`fts_aerial.core.jit`) and compiled here, not copied; nothing of the loop
is written here. ``test/test_campaign_kernel.py`` holds the compiled and the interpreted runs
together sample by sample.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

import numba
from numba.core import config as numba_config
from numba.extending import register_jitable

from fts_aerial.core import (autopilot, closed_loop, controllers, damage, effects, estimator,
                             fence, flight, ftdo, fusion, jit, loop, plant, supervisor, vec3,
                             world, world_loop)
from fts_aerial.core.closed_loop import (ROW_FIELDS, STATUS_CRASHED, STATUS_LEFT_BOX,
                                         STATUS_NON_FINITE, STATUS_OK)
from fts_aerial.core.jit import JITABLE

__all__ = ['fly_compiled', 'air_filter', 'noise_filter', 'ROW_FIELDS', 'STATUS_OK',
           'STATUS_LEFT_BOX', 'STATUS_NON_FINITE', 'STATUS_CRASHED', 'cache_dir', 'kernel_sources',
           'compile_lock_path']

for _fn, _inline in JITABLE:
    register_jitable(inline='always' if _inline else 'never')(_fn)
del _fn, _inline

# the modules whose functions the kernel calls (imported for their @jitable marks)
_MODULES = (autopilot, closed_loop, controllers, damage, effects, estimator, fence, flight, ftdo,
            fusion, jit, loop, plant, supervisor, vec3, world, world_loop)


def kernel_sources() -> list[Path]:
    """The source files whose code the kernel compiles (its own and the core's)."""
    return [Path(m.__file__) for m in (*_MODULES, sys.modules[__name__])]


def cache_dir(sources: list[Path], parent: str | None = None) -> str | None:
    """Where numba keeps this kernel's machine code: a directory per version of ``sources``.

    numba's own cache checks only the decorated function's file, not the core functions it
    compiles in, so a cache beside this module could serve code of an older core. The
    directory name is a hash of every source involved (and numba's version) instead, under
    ``parent`` (default ``$FTS_NUMBA_CACHE``, else ``~/.cache/fts_aerial/numba``). None (no
    caching, a compile per process) when it cannot be created.
    """
    digest = hashlib.sha256(numba.__version__.encode())
    for source in sources:
        digest.update(source.read_bytes())
    parent = parent or os.environ.get('FTS_NUMBA_CACHE') or os.path.join(
        os.path.expanduser('~'), '.cache', 'fts_aerial', 'numba')
    path = os.path.join(parent, digest.hexdigest()[:16])
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None
    return path if os.access(path, os.W_OK) else None


_CACHE_DIR = cache_dir(kernel_sources())


def compile_lock_path() -> str | None:
    """The file whose lock the processes of this machine take to compile the kernel once."""
    return None if _CACHE_DIR is None else os.path.join(_CACHE_DIR, '.compile.lock')


_USER_CACHE_DIR = numba_config.CACHE_DIR
numba_config.CACHE_DIR = _CACHE_DIR or ''  # read as each function below is decorated
_njit = numba.njit(cache=_CACHE_DIR is not None)


@_njit
def air_filter(coef, x, normals, out):
    """:func:`~fts_aerial.core.effects.dryden_run` compiled (the batch's air samples)."""
    effects.dryden_run(coef, x, normals, out)


@_njit
def noise_filter(coef, x, normals, out):
    """:func:`~fts_aerial.core.effects.gauss_markov_run` compiled (the motors' noise samples)."""
    effects.gauss_markov_run(coef, x, normals, out)


@_njit
def fly_compiled(world, control, duration_ns, out):
    """Fly one run; returns (rows recorded into ``out``, status, frames lost, touchdown).

    The arguments of :func:`~fts_aerial.core.closed_loop.pack` (a
    :class:`~fts_aerial.core.closed_loop.LoopArgs`), as
    :func:`~fts_aerial.core.closed_loop.fly_closed_loop` takes them (without hooks).
    """
    return closed_loop.fly_closed_loop(world, control, duration_ns, out, None)


numba_config.CACHE_DIR = _USER_CACHE_DIR
