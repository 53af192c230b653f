"""The Ctrl-C campaign, small: each command interrupted once at a random moment.

The full campaign is ``python -m tests.faults.ctrl_c --trials 200 --out DIR``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.faults import ctrl_c

pytestmark = pytest.mark.slow


def test_ctrl_c_at_a_random_moment_of_each_command(upstream: Path, tmp_path: Path):
    import shutil

    shutil.copytree(upstream, tmp_path / "upstream", symlinks=True)
    trials = ctrl_c.campaign(len(ctrl_c.COMMANDS), 1, tmp_path, parallel=2)
    report = ctrl_c.summary(trials)
    assert report["failed"] == 0, report["problems"]
    assert sorted(t.command for t in trials) == sorted(ctrl_c.COMMANDS)
