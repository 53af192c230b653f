"""The ``qlk-sumo`` command line: one sub-command module per concern.

Each module listed in :data:`COMMAND_MODULES` exposes ``register(subparsers)``,
which adds its sub-commands with ``set_defaults(func=handler)``. Modules import
their heavy dependencies (SUMO, numba, pandas) inside the handlers, so that
``qlk-sumo --help`` stays fast and nothing looks for SUMO at import time.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["build_parser", "main"]

COMMAND_MODULES: tuple[str, ...] = (
    "bridge.cli.net",  # net build / net check            (sumo_scenarios)
    "bridge.cli.learn",  # learn, synth                     (qlk)
    "bridge.cli.data",  # extract, record                  (bridge.data)
    "bridge.cli.sim",  # simulate, analyse                (bridge.sim)
    "bridge.cli.pipeline",  # run, batch, report, demo      (bridge.pipeline)
    "bridge.cli.model",  # model new, recovery             (qlk.model, bridge.recovery)
)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="qlk-sumo",
        description="Quantal level-k inverse reinforcement learning coupled to SUMO.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a command group not written yet
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``qlk-sumo`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"qlk-sumo {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"qlk-sumo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
