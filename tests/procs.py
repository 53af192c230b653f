"""Child processes that tests interrupt."""

from __future__ import annotations

import signal


def sigint_default() -> None:
    """``preexec_fn`` of a child a test interrupts: SIGINT at its default disposition.

    A non-interactive shell starts a background job (``make test &``) with SIGINT ignored,
    and children inherit that: Python then installs no ``KeyboardInterrupt`` handler, and
    the test's Ctrl-C would reach nothing.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
