from __future__ import annotations

import numpy as np
import pytest

from qlk.learner import maximize


def _quadratic(theta: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
    value = -float(np.sum((theta - 1.0) ** 2))
    return value, -2.0 * (theta - 1.0), value, np.ones((1, 2, 1))


def test_progress_bar_is_silent_when_stderr_is_not_a_terminal(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """tqdm's convention (``disable=None``): no carriage-return frames in a log file."""
    maximize(_quadratic, np.zeros(2), n_transitions=1, max_iter=30, method="gd",
             learning_rate=0.1, progress=True)  # fmt: skip
    err = capfd.readouterr().err
    assert "\r" not in err and "it/s" not in err and "s/it" not in err
    import sys

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # a terminal: the bar shows
    maximize(_quadratic, np.zeros(2), n_transitions=1, max_iter=30, method="gd",
             learning_rate=0.1, progress=True)  # fmt: skip
    assert "\r" in capfd.readouterr().err
