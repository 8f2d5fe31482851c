"""``python -m quadsim``: the command line."""

import sys

from quadsim.cli.app import main

sys.exit(main())
