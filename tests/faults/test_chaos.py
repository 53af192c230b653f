"""The chaos batch, small: 18 replay and live runs under 5 faults end as the undisturbed batch."""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def test_a_chaos_batch_ends_with_the_undisturbed_tables(tmp_path: Path):
    pytest.importorskip("libsumo")
    from benchmarks.chaos import run_chaos

    lines: list[str] = []
    report = run_chaos(18, 5, 0, tmp_path / "chaos", log=lines.append)
    assert report["problems"] == [], lines
    assert report["identical"]
    assert report["injected"].get("sigint") == 1
    assert sum(report["injected"].values()) + sum(report["missed"].values()) == 5
    assert sum(report["injected"].values()) >= 4, report
    assert report["resumes"] >= 1 and 130 in report["exits"]
