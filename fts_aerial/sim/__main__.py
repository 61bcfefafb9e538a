"""``python -m fts_aerial.sim`` is ``fts-sim``."""

import sys

from fts_aerial.sim.cli import main

sys.exit(main())
