"""Marks the core's per-step maths that the campaign engine also runs compiled.

A function decorated with :func:`jitable` stays the plain Python function it is: the live nodes
and ``fts-sim`` call it interpreted, with no import of a compiler. The campaign's compiled engine
(:mod:`fts_aerial.campaign.kernel`) hands every marked function to numba before it compiles its
loop, so that loop runs these very functions, not copies (one implementation of each equation).
A marked function therefore keeps to what numba compiles: floats, ints, bools and fixed-length
tuples of floats, the ``math`` module, no keyword-only arguments, no exceptions with formatted
messages, no containers built at run time.
"""

from __future__ import annotations

from typing import Callable, TypeVar

__all__ = ['jitable', 'JITABLE']

F = TypeVar('F', bound=Callable)

#: every function marked so far, in the order the modules defined them, and whether the
#: compiler should inline it into its callers (the small ones of the 1 kHz plant step)
JITABLE: list[tuple[Callable, bool]] = []


def jitable(fn: F | None = None, *, inline: bool = False) -> F | Callable[[F], F]:
    """Mark ``fn`` as compilable by the campaign engine; returns ``fn`` itself.

    ``@jitable`` or ``@jitable(inline=True)``.
    """
    def mark(f: F) -> F:
        JITABLE.append((f, inline))
        return f
    return mark(fn) if fn is not None else mark
