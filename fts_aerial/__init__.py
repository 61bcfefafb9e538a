"""fts_aerial: fault-tolerant control of a quadrotor with a cable-suspended payload."""

import os as _os

# The maths here is 3-vectors and 3x3 matrices: a BLAS thread pool gains nothing on them, and
# its idle threads spinning after each call take cores from the 100 Hz loop. Set before numpy
# is first imported; an explicit setting in the environment wins.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
