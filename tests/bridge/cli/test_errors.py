"""The one top-level handler (``bridge.cli.errors.run_command``): Ctrl-C in all its forms."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.cli.errors import ExitCode, run_command

ROOT = Path(__file__).resolve().parents[3]


def _interrupt() -> int:
    raise KeyboardInterrupt


def _interrupt_in_numba() -> int:
    """What numba's dispatcher raises when Ctrl-C arrives during a call."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as exc:
        raise SystemError("CPUDispatcher(<function f>) returned a result with an "
                          "exception set") from exc


@pytest.mark.parametrize("func", [_interrupt, _interrupt_in_numba], ids=["plain", "numba"])
def test_an_interrupt_is_one_line_and_exit_130(func, capsys):
    assert run_command("run", func) == ExitCode.INTERRUPTED == 130
    err = capsys.readouterr().err.splitlines()
    assert err == ["qlk-sumo run: interrupted; finished work is kept, rerun to continue"]


def test_a_system_error_of_another_cause_stays_internal(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))

    def broken() -> int:
        raise SystemError("something else")

    assert run_command("run", broken) == ExitCode.INTERNAL
    assert "internal error: SystemError: something else" in capsys.readouterr().err


PROBE = """\
import sys
{body}
"""

CAUGHT = """\
try:
    exec("raise KeyboardInterrupt", {})
except KeyboardInterrupt:
    pass
sys.exit(130)
"""

HANDLED = """\
from bridge.cli.errors import run_command

def work():
    exec("raise KeyboardInterrupt", {})  # as dataclasses does while a module is imported

sys.exit(run_command("probe", work))
"""


def _run_module(tmp_path: Path, body: str) -> int:
    (tmp_path / "probe_mod.py").write_text(PROBE.format(body=body))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(tmp_path)]))
    res = subprocess.run([sys.executable, "-m", "probe_mod"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=60, check=False)
    return res.returncode


def test_an_interrupt_inside_a_string_exec_exits_130_under_python_m(tmp_path):
    if _run_module(tmp_path, CAUGHT) != -2:
        pytest.skip("this Python does not mark a caught interrupt of a string exec as "
                    "unhandled, so the probe cannot fail here")
    assert _run_module(tmp_path, HANDLED) == 130
