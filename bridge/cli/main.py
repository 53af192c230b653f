"""The ``qlk-sumo`` command line: one sub-command module per concern.

Each module listed in :data:`COMMAND_MODULES` exposes ``register(subparsers)``,
which adds its sub-commands with ``set_defaults(func=handler)``. Modules import
their heavy dependencies (SUMO, numba, pandas) inside the handlers, so that
``qlk-sumo --help`` stays fast and nothing looks for SUMO at import time.

Every handler runs inside :func:`bridge.cli.errors.run_command`, the one place where failures
become one line and an exit code (listed by ``--help``; no traceback reaches a user).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

__all__ = ["HelpFormatter", "build_parser", "main"]

COMMAND_MODULES: tuple[str, ...] = (
    "bridge.cli.net",  # net build / net check            (sumo_scenarios)
    "bridge.cli.scenario",  # scenario new                  (sumo_scenarios)
    "bridge.cli.learn",  # learn, synth                     (qlk)
    "bridge.cli.data",  # extract, record                  (bridge.data)
    "bridge.cli.sim",  # simulate, analyse                (bridge.sim)
    "bridge.cli.pipeline",  # run, batch, report, demo      (bridge.pipeline)
    "bridge.cli.truth",  # model new, recovery             (qlk.model, bridge.recovery)
)


class HelpFormatter(argparse.HelpFormatter):
    """Fills paragraphs as usual, but keeps indented lines (the exit-code table) as written."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        out = []
        for para in text.split("\n\n"):
            if para.startswith("  ") or "\n  " in para:
                out.append("\n".join(indent + ln for ln in para.splitlines()))
            else:
                out.append(super()._fill_text(para, width, indent))
        return "\n\n".join(out)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available sub-command."""
    from bridge.cli.errors import exit_code_help

    epilog = exit_code_help()
    parser = argparse.ArgumentParser(
        prog="qlk-sumo",
        description="Quantal level-k inverse reinforcement learning coupled to SUMO.",
        epilog=epilog, formatter_class=HelpFormatter,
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
    _add_epilog(sub, epilog)
    return parser


def _add_epilog(sub: Any, epilog: str) -> None:
    """Give every sub-command's ``--help`` the exit codes (keeping its own text's layout)."""
    for p in sub.choices.values():
        p.epilog = f"{p.epilog}\n\n{epilog}" if p.epilog else epilog
        p.formatter_class = HelpFormatter
        for action in p._actions:  # nested groups (net build, ...)
            if isinstance(action, argparse._SubParsersAction):
                _add_epilog(action, epilog)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``qlk-sumo`` console script.

    Building the parser imports every command module, which takes seconds on a loaded
    machine; it runs inside :func:`bridge.cli.errors.run_command` too, so a Ctrl-C then is
    exit 130 and one line, as later. Run as a program (``argv`` unset), a Ctrl-C after the
    command ended is ignored: it leaves the exit code as it is.
    """
    words = list(sys.argv[1:] if argv is None else argv)
    try:
        from bridge.cli.errors import run_command
    except KeyboardInterrupt:  # a Ctrl-C while the error handler itself is imported
        return _interrupted_at_start(words)
    parsed: list[argparse.Namespace] = []

    def parse() -> int:
        parser = build_parser()
        parsed.append(parser.parse_args(argv))
        if not hasattr(parsed[0], "func"):
            parser.print_help()
            return 2
        return 0

    code = run_command(next((w for w in words if not w.startswith("-")), "start"), parse)
    if code or not parsed:
        return code
    args = parsed[0]
    name = " ".join(x for x in (args.command, getattr(args, "net_command", None)) if x)

    def handle() -> int:
        from bridge.pipeline.ownership import set_command_line

        set_command_line(["qlk-sumo", *words])
        return int(args.func(args) or 0)

    code = run_command(name, handle)
    if argv is None and threading.current_thread() is threading.main_thread():
        # the command is over and its exit code fixed: a Ctrl-C while the interpreter shuts
        # down (where Python's own handler is gone) would end it as killed by SIGINT
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return code


def _interrupted_at_start(words: Sequence[str]) -> int:
    """Exit 130 and one line for a Ctrl-C before the command's handler runs.

    The interrupted import is retried for the message (stdlib only, milliseconds).
    """
    from bridge.cli.errors import interrupted

    return interrupted(next((w for w in words if not w.startswith("-")), "start"))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
