"""Helpers shared by the sub-command modules."""

from __future__ import annotations

import argparse
import functools
from collections.abc import Callable

__all__ = ["Handler", "owns"]

Handler = Callable[[argparse.Namespace], int]
"""A sub-command handler: parsed arguments -> exit code."""


def owns(attr: str, *, file: bool = False) -> Callable[[Handler], Handler]:
    """Run a handler holding the output named by ``args.<attr>`` (one owner per output).

    A second process writing the same output is refused with exit code 75 before anything is
    changed; an output that cannot be written fails before the work (exit code 74). See
    :func:`bridge.pipeline.ownership.own_output`.
    """

    def wrap(handler: Handler) -> Handler:
        @functools.wraps(handler)
        def run(args: argparse.Namespace) -> int:
            from bridge.pipeline.ownership import own_output

            with own_output(getattr(args, attr), file=file):
                return handler(args)

        return run

    return wrap
