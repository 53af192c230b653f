"""Probes of items 2-5: failures become one line and an exit code, and nothing finished is lost.

Each probe asserts the exit code, the one error line (no traceback), that the results that had
finished are still there, and that a rerun completes with the tables of the undisturbed run.
"""

from __future__ import annotations

import shutil
import signal
import time
from pathlib import Path

import pytest

from tests.faults.conftest import (
    ROOT,
    RUNS,
    attempt,
    copy_run,
    error_line,
    faulty_env,
    kill,
    qlk,
    qlk_env,
    start,
    tables,
    toml,
    wait_for,
)
from tests.procs import spawned_workers

NET = ROOT / "sumo_scenarios/dr_chn_merging_zs/dr_chn_merging_zs.net.xml"
REPORT = ("table1.csv", "table1_runs.csv", "sim_runs.csv", "sim_interactions.csv",
          "history.csv", "weights.csv", "figures")


def _worker_of(pid: int) -> int | None:
    """The batch worker process (``spawn_main``) among ``pid``'s children."""
    workers = spawned_workers(pid)
    return workers[0] if len(workers) == 1 else None


# ------------------------------------------------------------------ item 2 and 5: failed runs
@pytest.mark.parametrize("fault", ["worker killed", "model moved away"])
def test_failed_run_is_one_line_keeps_the_finished_run_and_the_rerun_completes(
        reference: Path, tmp_path: Path, fault: str):
    # a finished run folder whose simulation is redone (the report of before stays at the top)
    x = copy_run(reference, tmp_path / "X", drop=("simulate", "analyse", "report"))
    assert all((x / name).exists() for name in REPORT)
    cfg = toml(tmp_path / "e.toml", x, workers=1)  # one run after the other
    runs = x / "stages/simulate/runs"
    model = x / "stages/learn/models/qlk.json"
    proc = start("run", cfg, "--quiet")
    wait_for(lambda: (runs / RUNS[0] / "DONE").exists(), what="the first run")
    wait_for(lambda: any(runs.glob(f".work-{RUNS[1]}@*")), what="the second run to start")
    if fault == "worker killed":
        wait_for(lambda: _worker_of(proc.pid), what="the second run's worker")
        worker = _worker_of(proc.pid)
        assert worker is not None
        time.sleep(0.5)
        import os

        os.kill(worker, signal.SIGKILL)
    else:
        shutil.move(model, tmp_path / "qlk.json")
    out, err = proc.communicate(timeout=600)
    line = error_line((proc.returncode, out, err), "run", 3)
    assert f"simulate: 1 of 2 run(s) failed, e.g. {RUNS[1]}" in line
    assert f"log: {runs / RUNS[1] / 'log.txt'}" in line
    why = "killed by SIGKILL" if fault == "worker killed" else "qlk.json"
    assert why in line
    assert "the 1 finished runs are kept" in line
    # the finished run is kept; the report of earlier results is gone (item 5)
    assert (runs / RUNS[0] / "DONE").exists() and not (runs / RUNS[1] / "DONE").exists()
    status = (x / "stages/simulate/runs.csv").read_text()
    assert f"{RUNS[0]},0,dr_chn_merging_zs,qlk,1,done" in status
    assert f"{RUNS[1]},1,dr_chn_merging_zs,qlk,1,failed" in status
    assert not any((x / name).exists() for name in REPORT)
    kept = attempt(x, RUNS[0])
    if fault != "worker killed":
        shutil.move(tmp_path / "qlk.json", model)
    res = qlk("run", cfg, "--quiet")
    assert res.returncode == 0, res.stderr
    assert "simulate: 1 of 2 runs to run on 1 process worker(s), 1 done before" in res.stdout
    assert attempt(x, RUNS[0]) == kept  # not rerun
    assert tables(x) == tables(reference)


def test_sumo_failing_to_start_is_one_line(upstream: Path, tmp_path: Path):
    bad = tmp_path / "bad.rou.xml"
    bad.write_text("<routes><vehicle id=")
    res = qlk("simulate", "--model", upstream / "stages/learn/models/qlk.json",
              "--interactions", upstream / "stages/extract", "--out", tmp_path / "sim",
              "--net", NET, "--routes", bad)
    line = error_line(res, "simulate", 3)
    assert "SUMO (libsumo) failed to start" in line and "bad.rou.xml" in line
    assert not (tmp_path / "sim").exists()


# ------------------------------------------------------------------ item 2: broken libsumo
def test_broken_libsumo_is_one_line_before_any_run(reference: Path, tmp_path: Path):
    fake = tmp_path / "fake" / "libsumo"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        'raise ImportError("libsumo.so: undefined symbol: _ZN8libsumo (broken build)")\n')
    env = qlk_env(PYTHONPATH=str(fake.parent))
    x = copy_run(reference, tmp_path / "X", drop=("analyse", "report"))
    shutil.rmtree(x / "stages/simulate/runs" / RUNS[1])  # one run to redo
    cfg = toml(tmp_path / "e.toml", x)
    kept = attempt(x, RUNS[0])
    res = qlk("run", cfg, "--quiet", env=env)
    line = error_line(res, "run", 69)
    assert "libsumo" in line and "undefined symbol" in line
    assert not (x / "stages/simulate/runs" / RUNS[1]).exists()  # not tried
    assert attempt(x, RUNS[0]) == kept
    assert (x / "stages/learn/manifest.json").exists()  # finished stages are kept
    sim = qlk("simulate", "--model", x / "stages/learn/models/qlk.json", "--interactions",
              x / "stages/extract", "--out", tmp_path / "sim", env=env)
    line = error_line(sim, "simulate", 69)
    assert line.startswith("qlk-sumo simulate: error: cannot import libsumo: ")
    res = qlk("run", cfg, "--quiet")
    assert res.returncode == 0, res.stderr
    assert attempt(x, RUNS[0]) == kept
    assert tables(x) == tables(reference)


# ------------------------------------------------------------------ items 2 and 3: read-only
def _command(kind: str, upstream: Path, out: Path, cfg: Path) -> list[str | Path]:
    return {
        "run": ["run", cfg, "--quiet"],
        "simulate": ["simulate", "--model", upstream / "stages/learn/models/qlk.json",
                     "--interactions", upstream / "stages/extract", "--out", out],
        "extract": ["extract", "--tracks", upstream / "stages/recording/tracks", "--net", NET,
                    "--out", out],
        "learn": ["learn", "--demonstrations", upstream / "stages/extract", "--out",
                  out / "qlk.json", "--iterations", "1", "--quiet"],
    }[kind]


@pytest.mark.parametrize("kind", ["run", "simulate", "extract", "learn"])
def test_read_only_output_fails_at_once_with_one_line(upstream: Path, tmp_path: Path, readonly,
                                                       kind: str):
    ro = tmp_path / "ro"
    env = readonly(ro)
    out = ro / "out"
    cfg = toml(tmp_path / "e.toml", out)
    res = qlk(*_command(kind, upstream, out, cfg), env=env)
    line = error_line(res, kind, 74)
    assert f"{out}: " in line
    assert "Read-only file system" in line or "Permission denied" in line
    assert res.stdout == ""  # no work was done: the learner did not fit (item 3)
    assert not any(ro.iterdir())


# ------------------------------------------------------------------ item 2: full disk
def test_full_disk_during_a_run_keeps_the_finished_stages(reference: Path, tmp_path: Path):
    x = copy_run(reference, tmp_path / "X", drop=("analyse", "report"))
    cfg = toml(tmp_path / "e.toml", x)
    env = faulty_env(QLK_FAULT_ENOSPC=f"{x}|table1_runs.csv")  # the analyse stage's table
    res = qlk("run", cfg, "--quiet", env=env)
    line = error_line(res, "run", 74)
    assert "table1_runs.csv: No space left on device" in line
    assert "finished results are kept" in line
    assert "stage simulate: up to date, skipped" in res.stdout
    assert not (x / "stages/analyse").exists() and not any((x / "stages").glob(".analyse@*"))
    assert not any((x / name).exists() for name in REPORT)
    res = qlk("run", cfg, "--quiet")
    assert res.returncode == 0, res.stderr
    assert "stage simulate: up to date, skipped" in res.stdout
    assert tables(x) == tables(reference)


def test_full_disk_in_simulate_keeps_the_earlier_run(upstream: Path, tmp_path: Path):
    out = tmp_path / "sim"
    args = _command("simulate", upstream, out, tmp_path / "unused.toml")
    assert qlk(*args).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != "run.json"}
    res = qlk(*args, env=faulty_env(QLK_FAULT_ENOSPC=f"{out}|steps.csv"))
    line = error_line(res, "simulate", 74)
    assert f"{out / 'steps.csv'}: No space left on device" in line
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "run.json"} == before
    assert sorted(p.name for p in out.iterdir()) == [
        "interactions.csv", "run.json", "ssm.csv", "ssm_pairs.csv", "steps.csv"]
    assert qlk(*args).returncode == 0
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "run.json"} == before


def test_full_disk_in_extract_keeps_the_earlier_extraction(upstream: Path, tmp_path: Path):
    out = tmp_path / "ex"
    args = _command("extract", upstream, out, tmp_path / "unused.toml")
    assert qlk(*args).returncode == 0
    names = ("interactions.csv", "trajectories.csv", "extract.json")
    before = {name: (out / name).read_bytes() for name in names}
    res = qlk(*args, env=faulty_env(QLK_FAULT_ENOSPC=f"{out}|trajectories.csv"))
    line = error_line(res, "extract", 74)
    assert "trajectories.csv: No space left on device" in line
    assert {name: (out / name).read_bytes() for name in names} == before
    assert qlk(*args).returncode == 0
    assert {name: (out / name).read_bytes() for name in names} == before


def test_full_disk_at_the_end_of_learn_keeps_the_fit(upstream: Path, tmp_path: Path):
    out = tmp_path / "models"
    args = _command("learn", upstream, out, tmp_path / "unused.toml")
    res = qlk(*args, env=faulty_env(QLK_FAULT_ENOSPC=f"{out}|qlk.json"))
    line = error_line(res, "learn", 74)
    assert f"{out / 'qlk.json'}: cannot write (No space left on device)" in line
    rescued = Path(line.split("the fitted model is saved in ")[1].strip())
    assert not (out / "qlk.json").exists()
    assert qlk(*args).returncode == 0
    assert rescued.read_bytes() == (out / "qlk.json").read_bytes()
    shutil.rmtree(rescued.parent)


# ------------------------------------------------------------------ item 4: learn interrupted
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_learn_interrupted_leaves_no_stale_folder_and_the_rerun_matches(
        upstream: Path, tmp_path: Path, sig: int):
    x = copy_run(upstream, tmp_path / "X", drop=("learn",))
    cfg = toml(tmp_path / "e.toml", x)
    for _ in range(5):  # the signal must arrive while the stage runs
        proc = start("run", cfg, "--stage", "learn", "--quiet")
        wait_for(lambda: any((x / "stages").glob(".learn@*")), what="the learn stage")
        time.sleep(0.05)  # into the fit
        rc, out, err = kill(proc, sig)
        if not (x / "stages/learn").exists():
            break
        # The tiny fit finished first (a busy machine); a SIGINT that then arrives while
        # Python shuts down ends it with -2 (the default handler is back by then).
        shutil.rmtree(x / "stages/learn")
    stale = list((x / "stages").glob(".learn@*"))
    if sig == signal.SIGKILL:
        assert rc == -signal.SIGKILL and stale  # the campaign's probe: it stayed for good
    else:
        line = error_line((rc, out, err), "run", 130)
        assert "interrupted" in line and not stale
    assert not (x / "stages/learn").exists()
    res = qlk("run", cfg, "--stage", "learn", "--quiet")
    assert res.returncode == 0, res.stderr
    assert not any((x / "stages").glob(".learn@*"))
    for name in ("history.csv", "restarts.csv", "models/qlk.json", "models/qlk_r0.json"):
        assert (x / "stages/learn" / name).read_bytes() == (
            upstream / "stages/learn" / name).read_bytes()


# ------------------------------------------------------------------ unexpected errors
def test_unexpected_error_is_one_line_and_a_traceback_log(tmp_path: Path, monkeypatch, capsys):
    import dataclasses

    from bridge.cli.main import main
    from bridge.pipeline import stages

    def boom(ctx, out):
        raise KeyError("a bug")

    monkeypatch.setitem(stages._ALL, "network",
                        dataclasses.replace(stages._ALL["network"], run=boom))
    out = tmp_path / "run"
    cfg = toml(tmp_path / "e.toml", out)
    rc = main(["run", str(cfg), "--stage", "network", "--quiet"])
    _, err = capsys.readouterr()
    line = error_line((rc, "", err), "run", 70)
    assert line.startswith("qlk-sumo run: internal error: KeyError: 'a bug' (full traceback in ")
    log = Path(line.split("full traceback in ")[1].split(";")[0])
    assert log.parent == out.resolve()
    text = log.read_text()
    assert "Traceback (most recent call last)" in text and "KeyError: 'a bug'" in text
    monkeypatch.setenv("QLK_SUMO_DEBUG", "1")
    assert main(["run", str(cfg), "--stage", "network", "--quiet"]) == 70
    assert "Traceback (most recent call last)" in capsys.readouterr().err
