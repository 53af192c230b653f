"""``python -m bridge.cli``: the ``qlk-sumo`` command line."""

import sys

from bridge.cli.main import main

sys.exit(main())
