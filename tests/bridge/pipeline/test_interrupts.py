"""Ctrl-C at safe points (``bridge.pipeline.interrupts``), with real SIGINTs to this process."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator

import pytest

from bridge.pipeline.interrupts import interrupt_at_safe_points


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handler (a background ``make test`` starts with SIGINT ignored)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _ctrl_c() -> None:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.01)  # Python runs its handler at the next bytecode


def test_the_first_ctrl_c_waits_for_the_next_poll(python_sigint):
    steps = []
    with pytest.raises(KeyboardInterrupt), interrupt_at_safe_points() as poll:
        poll()
        _ctrl_c()
        steps.append("work after the signal")  # the step in progress is not cut
        poll()
        steps.append("never")
    assert steps == ["work after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_second_ctrl_c_stops_at_once(python_sigint):
    steps = []
    with pytest.raises(KeyboardInterrupt), interrupt_at_safe_points():
        _ctrl_c()
        steps.append("held")
        _ctrl_c()
        steps.append("never")
    assert steps == ["held"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_ctrl_c_no_poll_raised_is_raised_at_the_end(python_sigint):
    with pytest.raises(KeyboardInterrupt):
        with interrupt_at_safe_points():
            _ctrl_c()
        pytest.fail("the block's end must raise")


def test_no_signal_no_interrupt(python_sigint):
    with interrupt_at_safe_points() as poll:
        poll()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_an_ignored_or_foreign_sigint_is_left_alone():
    def foreign(signum, frame):
        raise RuntimeError("the host's handler")

    for disposition in (signal.SIG_IGN, foreign):
        before = signal.signal(signal.SIGINT, disposition)
        try:
            with interrupt_at_safe_points() as poll:
                assert signal.getsignal(signal.SIGINT) is disposition
                poll()
        finally:
            signal.signal(signal.SIGINT, before)
