"""Command-line interface of qlk-sumo (``qlk-sumo COMMAND ...``).

The names are imported on first use (:mod:`bridge._lazy`): ``python -m bridge.cli`` imports
this package before :mod:`bridge.cli.__main__`, which is where a Ctrl-C during the imports
becomes exit 130 and one line.
"""

from bridge._lazy import lazy_face

TYPE_CHECKING = False  # as typing's, without importing typing before a Ctrl-C can be caught

if TYPE_CHECKING:
    from bridge.cli.main import build_parser, main

__all__ = ["build_parser", "main"]

__getattr__, __dir__ = lazy_face(__name__, {"build_parser": "bridge.cli.main",
                                            "main": "bridge.cli.main"})
