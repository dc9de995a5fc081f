"""``python -m qgmm``: the same as the ``qgmm`` command (see :mod:`qgmm.cli`)."""

import sys

from .cli import main

sys.exit(main())
