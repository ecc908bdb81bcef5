"""``python -m drumsweep``: the command line of :mod:`drumsweep.cli`."""

import sys

from .cli import main

sys.exit(main())
