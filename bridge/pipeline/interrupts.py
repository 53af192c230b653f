"""Ctrl-C at safe points: during long native work, a SIGINT stops the work at the next safe point.

A ``KeyboardInterrupt`` is raised wherever Python code runs when SIGINT arrives, and that may be
inside numba's dispatcher (the Python calls it makes while it matches a call to a compiled
version). There it does not always come out as a ``KeyboardInterrupt``: measured in this
project, Ctrl-C at a random moment of a small fit gave a ``SystemError`` ("returned a result
with an exception set") in 3 of 160 trials and a segmentation fault in 2 of 410
(DEVELOPERS.md, "Ctrl-C under python -m and during a fit").

:func:`interrupt_at_safe_points` holds the first SIGINT and raises the ``KeyboardInterrupt`` at
the next call of the ``poll`` function it yields (e.g. from a fit's per-evaluation callback) or
when the block ends. A second SIGINT raises at once: the user can always stop a long step.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType

__all__ = ["interrupt_at_safe_points"]


@contextlib.contextmanager
def interrupt_at_safe_points() -> Iterator[Callable[[], None]]:
    """Hold SIGINT until the yielded ``poll()`` (or the end of the block) raises it.

    Only Python's own SIGINT handler is replaced (in the main thread): a SIGINT that is
    ignored, or handled by a host application, is left as it is, and ``poll`` does nothing.

    Yields:
        ``poll``: raises ``KeyboardInterrupt`` if a SIGINT arrived since the block began.

    Raises:
        KeyboardInterrupt: at the end of the block, for a SIGINT that no ``poll`` raised.
    """
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield lambda: None
        return
    pending = False

    def handler(signum: int, frame: FrameType | None) -> None:
        nonlocal pending
        if pending:
            raise KeyboardInterrupt  # the second Ctrl-C: at once
        pending = True

    def poll() -> None:
        if pending:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield poll
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    poll()
