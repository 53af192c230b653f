"""Probes of item 1: one owner per output folder (real second processes)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from bridge.cli.main import main
from tests.faults.conftest import (
    ROOT,
    RUNS,
    copy_run,
    error_line,
    kill,
    qlk,
    qlk_env,
    start,
    tables,
    toml,
    wait_for,
)

LOCK = ".qlk-sumo.lock"
NET = ROOT / "sumo_scenarios/dr_chn_merging_zs/dr_chn_merging_zs.net.xml"


def _holder_pid(folder: Path) -> int | None:
    try:
        return int(json.loads((folder / LOCK).read_text())["pid"])
    except (OSError, ValueError, KeyError):
        return None


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != LOCK}


def test_second_batch_is_refused_and_the_first_loses_no_run(reference: Path, tmp_path: Path):
    # the campaign's probe: cp -a results/demo X; rm -rf X/stages/{simulate,analyse,report};
    # qlk-sumo batch ... --out X & qlk-sumo batch ... --out X
    x = copy_run(reference, tmp_path / "X", drop=("simulate", "analyse", "report"))
    cfg = toml(tmp_path / "e.toml", x)
    first = start("batch", cfg, "--out", x, "--quiet")
    wait_for(lambda: _holder_pid(x) == first.pid, what="the first batch to hold the folder")
    second = qlk("batch", cfg, "--out", x, "--quiet")
    line = error_line(second, "batch", 75)
    assert f"pid {first.pid}, started " in line and "in use by another qlk-sumo process" in line
    assert second.stdout == ""  # it did not start any stage
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    runs = (x / "stages/simulate/runs.csv").read_text()
    assert runs.count(",done,") == len(RUNS) and "died" not in runs
    res = qlk("run", cfg, "--quiet")  # analyse + report of the kept runs
    assert res.returncode == 0, res.stderr
    assert "stage simulate: up to date, skipped" in res.stdout
    assert tables(x) == tables(reference)


def test_four_runs_within_one_second_exactly_one_runs(upstream: Path, reference: Path,
                                                       tmp_path: Path):
    x = copy_run(upstream, tmp_path / "X")
    cfg = toml(tmp_path / "e.toml", x)
    procs = []
    t0 = time.monotonic()
    for _ in range(4):
        procs.append(start("run", cfg, "--quiet"))
        time.sleep(0.1)
    assert time.monotonic() - t0 < 1.5  # all four start while the first holds the folder
    results = [(p.pid, p.wait(timeout=600), *p.communicate()) for p in procs]
    winners = [r for r in results if r[1] == 0]
    losers = [r for r in results if r[1] != 0]
    assert len(winners) == 1, [r[3] for r in results]
    for _pid, rc, out, err in losers:
        line = error_line((rc, out, err), "run", 75)
        assert f"pid {winners[0][0]}, started " in line
        assert out == ""
    assert tables(x) == tables(reference)


def test_lock_of_a_killed_run_is_taken_over(upstream: Path, reference: Path, tmp_path: Path):
    x = copy_run(upstream, tmp_path / "X")
    cfg = toml(tmp_path / "e.toml", x)
    proc = start("run", cfg, "--quiet")
    wait_for(lambda: any((x / "stages/simulate").glob("runs/.work-*")), what="a simulation run")
    dead = proc.pid
    kill(proc)
    assert _holder_pid(x) == dead  # the killed holder's record stays
    assert any(f"@{dead}-" in p.name for p in x.rglob(".*"))  # and its scratch folders
    res = qlk("run", cfg, "--quiet")
    assert res.returncode == 0, res.stderr
    assert f"took over from pid {dead}, started " in res.stdout
    assert not any(f"@{dead}-" in p.name for p in x.rglob(".*"))
    assert not (x / LOCK).exists()
    assert tables(x) == tables(reference)


HOLD = textwrap.dedent("""
    import contextlib, sys
    from bridge.pipeline.ownership import own_output
    with contextlib.ExitStack() as stack:
        for arg in sys.argv[1:]:
            kind, _, path = arg.partition(":")
            stack.enter_context(own_output(path, file=kind == "file"))
        print("held", flush=True)
        sys.stdin.read()
""")


@pytest.fixture(scope="module")
def held(upstream: Path, tmp_path_factory: pytest.TempPathFactory):
    """A run folder whose outputs another process holds, and each command writing them."""
    base = tmp_path_factory.mktemp("held")
    x = copy_run(upstream, base / "X")
    (x / "sim").mkdir()
    cfg = toml(base / "e.toml", x)
    model = x / "stages/learn/models/qlk.json"
    commands: dict[str, list[str | Path]] = {
        "run": ["run", cfg, "--quiet"], "batch": ["batch", cfg, "--quiet"],
        "report": ["report", x],
        "simulate": ["simulate", "--model", model, "--interactions", x / "stages/extract",
                     "--out", x / "sim"],
        "extract": ["extract", "--tracks", x / "stages/recording/tracks", "--net", NET,
                    "--out", x / "stages/extract"],
        "learn": ["learn", "--demonstrations", x / "stages/extract", "--out", model,
                  "--quiet"],
        "record": ["record", "--duration", "5", "--seed", "1", "--out", x / "rec"],
        "analyse": ["analyse", x / "sim", "--out", x / "sim"],
    }
    targets = [f"folder:{x}", f"folder:{x / 'sim'}", f"folder:{x / 'stages/extract'}",
               f"file:{model}", f"folder:{x / 'rec'}"]
    holder = subprocess.Popen([sys.executable, "-c", HOLD, *targets], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=qlk_env())
    assert holder.stdout is not None and holder.stdout.readline() == "held\n"
    yield x, holder.pid, commands
    holder.communicate("", timeout=30)
    assert holder.returncode == 0


@pytest.mark.parametrize("command", ["run", "batch", "report", "simulate", "extract", "learn",
                                     "record", "analyse"])
def test_every_writing_command_is_refused_while_another_process_holds(
        held, command: str, capsys: pytest.CaptureFixture[str]):
    x, pid, commands = held
    before = _files(x)
    rc = main([str(a) for a in commands[command]])  # here: the holder is the other process
    out, err = capsys.readouterr()
    line = error_line((rc, out, err), command, 75)
    assert f"pid {pid}, started " in line
    assert _files(x) == before  # nothing was touched
