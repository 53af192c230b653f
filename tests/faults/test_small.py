"""Probes of item 6 (the small ones)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from bridge.cli.main import main
from tests.faults.conftest import error_line, qlk

RUN_FOLDER = ["interactions.csv", "run.json", "ssm.csv", "ssm_pairs.csv", "steps.csv"]
"""What a simulate run folder holds."""


def _run(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("fault", ["bad game_config", "not UTF-8"])
def test_model_file_errors_name_the_file(upstream: Path, tmp_path: Path, capsys, fault: str):
    model = tmp_path / "model.json"
    if fault == "bad game_config":
        data = json.loads((upstream / "stages/learn/models/qlk.json").read_text())
        data["game_config"]["n_x1"] = -3
        model.write_text(json.dumps(data))
        expected = f"{model}: game_config: n_x1: expected >= 2, got -3"
    else:
        model.write_bytes(b"\xff\xfe{}")
        expected = f"{model}: not a model file (not UTF-8 text"
    res = _run(capsys, "simulate", "--model", model, "--interactions",
               upstream / "stages/extract", "--out", tmp_path / "sim")
    line = error_line(res, "simulate", 1)
    assert line.startswith(f"qlk-sumo simulate: error: {expected}")
    assert not (tmp_path / "sim").exists()


def test_unknown_top_level_key_names_the_file_once(tmp_path: Path, capsys):
    cfg = tmp_path / "e.toml"
    cfg.write_text(f'[experiments]\nname = "e"\n[experiment]\noutput = "{tmp_path / "o"}"\n')
    line = error_line(_run(capsys, "run", cfg), "run", 1)
    assert line == (f"qlk-sumo run: error: {cfg}: unknown top-level key 'experiments' "
                    f"(expected [experiment])")


@pytest.mark.parametrize("text", ["", '[experiment]\nname = "x"\n'])
def test_experiment_without_output_is_refused(tmp_path: Path, text: str):
    cfg = tmp_path / "e.toml"
    cfg.write_text(text)
    res = qlk("run", cfg, "--quiet", cwd=tmp_path)  # from the user's folder
    line = error_line(res, "run", 1)
    assert f"{cfg}: experiment.output: required" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.toml"]  # no results/paper


def test_unknown_split_lists_the_choices(tmp_path: Path):
    res = qlk("simulate", "--model", "m.json", "--out", tmp_path / "s", "--split", "nosuch")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "--split: invalid choice: 'nosuch' (choose from" in res.stderr
    assert "'all'" in res.stderr and "None" not in res.stderr


def test_simulate_refuses_a_foreign_folder_and_replaces_its_own_run(
        upstream: Path, tmp_path: Path, capsys):
    sim = tmp_path / "sim"
    sim.mkdir()
    (sim / "notes.txt").write_text("mine")
    args = ["simulate", "--model", upstream / "stages/learn/models/qlk.json",
            "--interactions", upstream / "stages/extract", "--out", sim]
    line = error_line(qlk(*args), "simulate", 1)
    assert f"--out: {sim} is not empty and not a simulate run folder (holds notes.txt)" in line
    assert "--force" in line and (sim / "notes.txt").read_text() == "mine"
    assert qlk(*args, "--force").returncode == 0
    assert sorted(p.name for p in sim.iterdir()) == RUN_FOLDER
    assert qlk("analyse", sim).returncode == 0  # writes analysis/ and table1.csv into the run
    assert (sim / "analysis").is_dir() and (sim / "table1.csv").exists()
    res = qlk(*args)  # its own run folder: allowed, and the older files go
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in sim.iterdir()) == RUN_FOLDER


def test_folders_have_the_usual_permissions(reference: Path):
    umask = os.umask(0)
    os.umask(umask)
    want = 0o777 & ~umask
    folders = [reference / "stages" / s for s in ("network", "extract", "learn", "simulate",
                                                  "analyse", "report")]
    folders += [p for p in (reference / "stages/simulate/runs").iterdir()]
    folders += [reference / "figures", reference / "stages/learn/models"]
    for d in folders:
        assert d.stat().st_mode & 0o777 == want, d


@pytest.mark.parametrize("command", [[], ["run"], ["simulate"], ["net", "build"]])
def test_help_lists_the_exit_codes(command: list[str], capsys):
    with pytest.raises(SystemExit) as info:
        main([*command, "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    assert "exit codes:" in text
    for code in ("0", "1", "2", "3", "69", "70", "74", "75", "130"):
        assert f"\n  {code:>3}  " in text
    assert "QLK_SUMO_DEBUG=1" in text


@pytest.mark.parametrize("module", ["bridge.cli.main", "bridge.cli.errors",
                                    "bridge.pipeline.ownership"])
def test_ctrl_c_while_the_command_line_is_imported_is_one_line(tmp_path: Path, module: str):
    """A Ctrl-C that lands in an import before the command's handler runs: 130 and one line."""
    import signal
    import subprocess
    import time

    from tests.faults.conftest import cmd, faulty_env, wait_for
    from tests.procs import sigint_default

    flag = tmp_path / "importing"
    env = faulty_env(QLK_FAULT_SLOW_IMPORT=f"{module}|3|{flag}")
    args = ("learn", "--demonstrations", tmp_path / "none", "--out", tmp_path / "m.json")
    proc = subprocess.Popen(cmd(*args), env=env, text=True, preexec_fn=sigint_default,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    wait_for(flag.exists, timeout=60, what=f"the import of {module}")
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.splitlines() == [
        "qlk-sumo learn: interrupted; finished work is kept, rerun to continue"], err
