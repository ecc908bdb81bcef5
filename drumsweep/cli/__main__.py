"""``python -m drumsweep.cli``: the ``drumsweep`` command line."""

import sys

from . import main

sys.exit(main())
