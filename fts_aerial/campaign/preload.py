"""Imported by the local engine's fork server: the compiled kernel, loaded there once.

The pool's workers fork from that server, so each starts with the kernel's machine code in
memory instead of loading it from numba's cache (or compiling it) on its first chunk.
"""

from fts_aerial.campaign.batch import warm_up

warm_up()
