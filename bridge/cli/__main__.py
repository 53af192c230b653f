"""``python -m bridge.cli``: the ``qlk-sumo`` command line."""

import sys

try:
    from bridge.cli.main import main
except KeyboardInterrupt:  # a Ctrl-C while the command line itself is imported
    from bridge.cli.main import _interrupted_at_start

    sys.exit(_interrupted_at_start(sys.argv[1:]))

sys.exit(main())
