import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bridge.pipeline.batch import DONE_MARKER, RunSpec, make_grid, run_batch, run_status
from tests.procs import sigint_default

JOB = "tests.bridge.pipeline.toy_jobs:toy_job"
ROOT = Path(__file__).resolve().parents[3]


def _specs(tmp: Path, **extra) -> tuple[RunSpec, ...]:
    def params(scenario, model, demand, seed):
        p = {"counter": str(tmp / "counter"), **extra}
        if model == "bad":
            p["fail_if"] = str(tmp / "fail.flag")
        if model == "dies":
            p["kill_if"] = str(tmp / "kill.flag")
        return p

    return make_grid(seeds=[0, 1], scenarios=["toy"], models=["good", "bad", "dies"],
                     demand=[1.0], params=params)


def _executions(tmp: Path) -> list[str]:
    d = tmp / "counter"
    return sorted(p.name.split(".")[0] for p in d.iterdir()) if d.exists() else []


def test_make_grid_order_and_ids():
    specs = make_grid(seeds=[0, 1], scenarios=["a", "b"], models=["qlk", "lf"], demand=[0.5, 1])
    assert len(specs) == 16
    assert specs[0].run_id == "a__qlk__d0.5__s0"
    assert len({s.run_id for s in specs}) == 16
    with pytest.raises(ValueError, match="duplicate"):
        make_grid(seeds=[0, 0], scenarios=["a"], models=["m"], demand=[1.0])
    with pytest.raises(ValueError, match="run_id"):
        RunSpec(run_id="a/b", seed=0, scenario="s", model="m", demand=1.0)
    with pytest.raises(ValueError, match="seed"):
        RunSpec(run_id="x", seed=-1, scenario="s", model="m", demand=1.0)


def test_failures_are_recorded_and_resume_reruns_only_missing_or_failed(tmp_path: Path):
    (tmp_path / "fail.flag").write_text("")
    (tmp_path / "kill.flag").write_text("")
    specs = _specs(tmp_path)
    out = tmp_path / "batch"
    summary = run_batch(specs, JOB, out, workers=2, progress=False)
    assert summary.executed == 6
    assert sorted(summary.failed) == sorted(s.run_id for s in specs if s.model != "good")
    assert set(summary.tables) == {"scores", "summary"}

    runs = (out / "runs.csv").read_text().splitlines()
    assert runs[0] == "run_id,seed,scenario,model,demand,status,error,wall_s"
    bad = [r for r in runs if "__bad__" in r]
    assert all(",failed,RuntimeError: planned failure of" in r for r in bad)
    dies = [r for r in runs if "__dies__" in r]
    assert all("worker process died (killed by SIGKILL)" in r for r in dies)
    bad_dir = out / "runs" / "toy__bad__d1__s0"
    assert not (bad_dir / DONE_MARKER).exists()
    log = (bad_dir / "log.txt").read_text()
    assert "running toy__bad__d1__s0" in log and "Traceback" in log
    dies_log = (out / "runs" / "toy__dies__d1__s0" / "log.txt").read_text()
    assert "running toy__dies__d1__s0" in dies_log
    scores = (out / "tables" / "scores.csv").read_text().splitlines()
    assert scores[0] == "run_id,seed,scenario,model,demand,step,value"
    assert len(scores) == 1 + 2 * 3  # two good runs, three rows each
    assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".")]

    # resume: the flags are gone, a done run is deleted -> exactly those three kinds rerun
    (tmp_path / "fail.flag").unlink()
    (tmp_path / "kill.flag").unlink()
    import shutil

    shutil.rmtree(out / "runs" / "toy__good__d1__s1")
    before = _executions(tmp_path)
    summary = run_batch(specs, JOB, out, workers=2, resume=True, progress=False)
    after = _executions(tmp_path)
    new = sorted(after)
    for name in before:
        new.remove(name)
    assert sorted(new) == sorted(
        ["toy__good__d1__s1", "toy__bad__d1__s0", "toy__bad__d1__s1",
         "toy__dies__d1__s0", "toy__dies__d1__s1"])
    assert summary.executed == 5 and summary.skipped == 1 and summary.failed == ()
    assert all(run_status(out / "runs", s) == "done" for s in specs)
    assert len((out / "tables" / "scores.csv").read_text().splitlines()) == 1 + 6 * 3

    # nothing left to do
    summary = run_batch(specs, JOB, out, workers=2, resume=True, progress=False)
    assert summary.executed == 0 and summary.skipped == 6


def test_changed_spec_counts_as_missing(tmp_path: Path):
    specs = make_grid(seeds=[0], scenarios=["toy"], models=["good"], demand=[1.0])
    out = tmp_path / "b"
    run_batch(specs, JOB, out, progress=False)
    changed = make_grid(seeds=[0], scenarios=["toy"], models=["good"], demand=[1.0],
                        params=lambda *a: {"x": 1})
    assert run_status(out / "runs", changed[0]) == "missing"
    assert run_batch(changed, JOB, out, resume=True, progress=False).executed == 1


_DRIVER = """
import sys
from bridge.pipeline.batch import make_grid, run_batch
tmp = sys.argv[1]
# seeds 4-7 wait for the test's go-ahead: at most 4 runs can finish before the interrupt
specs = make_grid(seeds=range(8), scenarios=["toy"], models=["good"], demand=[1.0],
                  params=lambda sc, m, d, seed: {"sleep": 0.6, "counter": tmp + "/counter",
                                                 **({"hold": tmp + "/go"} if seed >= 4 else {})})
run_batch(specs, "tests.bridge.pipeline.toy_jobs:toy_job", tmp + "/batch", workers=2,
          resume=len(sys.argv) > 2, progress=False)
"""


def _committed(runs: Path) -> set[str]:
    """Runs whose folder has been renamed into place with its DONE marker.

    pathlib's ``*`` also matches the hidden ``.tmp-*`` folders of runs still being written,
    which hold the marker just before their rename: those are not finished runs yet.
    """
    return {p.parent.name for p in runs.glob(f"*/{DONE_MARKER}")
            if not p.parent.name.startswith(".")}  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_batch_loses_no_finished_run(tmp_path: Path, sig):
    proc = subprocess.Popen([sys.executable, "-c", _DRIVER, str(tmp_path)], cwd=ROOT,
                            start_new_session=True, preexec_fn=sigint_default)
    runs = tmp_path / "batch" / "runs"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if runs.exists() and len(_committed(runs)) >= 2:
            break
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("batch made no progress")
    os.killpg(proc.pid, sig)  # the whole group: parent and workers (Ctrl-C or kill -9)
    proc.wait(timeout=30)
    done = _committed(runs)
    assert 2 <= len(done) < 8
    for d in runs.iterdir():
        if d.name.startswith("."):
            continue  # temporary folders of unfinished attempts (removed by the next batch)
        assert (d / DONE_MARKER).exists() or json.loads((d / "status.json").read_text())[
            "status"] == "failed"
        if (d / DONE_MARKER).exists():
            assert len((d / "scores.csv").read_text().splitlines()) == 4
    before = _executions(tmp_path)
    (tmp_path / "go").write_text("")
    subprocess.run([sys.executable, "-c", _DRIVER, str(tmp_path), "resume"], cwd=ROOT,
                   check=True, timeout=120)
    after = _executions(tmp_path)
    rerun = list(after)
    for name in before:
        rerun.remove(name)
    assert not set(rerun) & done  # finished runs were kept, not redone
    assert len({p.parent.name for p in runs.glob(f"*/{DONE_MARKER}")}) == 8
    assert len((tmp_path / "batch" / "tables" / "scores.csv").read_text().splitlines()) == 1 + 24


def test_workers_get_a_share_of_the_cores(tmp_path: Path, monkeypatch):
    for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        monkeypatch.delenv(v, raising=False)
    specs = make_grid(seeds=[0], scenarios=["toy"], models=["m"], demand=[1.0])
    run_batch(specs, "tests.bridge.pipeline.toy_jobs:env_job", tmp_path, workers=2, progress=False)
    rows = (tmp_path / "tables" / "env.csv").read_text().splitlines()[1:]
    share = str(max(1, (os.cpu_count() or 1) // 2))
    assert [r.rsplit(",", 1)[1] for r in rows] == [share] * 3
    assert "OMP_NUM_THREADS" not in os.environ  # the parent's environment is restored


def test_moved_inputs_with_the_same_content_hash_are_the_same_run(tmp_path: Path):
    def grid(location: str, digest: str) -> tuple[RunSpec, ...]:
        return make_grid(seeds=[0], scenarios=["toy"], models=["good"], demand=[1.0],
                         params=lambda *a: {"data": location, "data_sha256": digest, "k": 1})

    out = tmp_path / "b"
    run_batch(grid("/old/clone/data", "abc"), JOB, out, progress=False)
    assert run_status(out / "runs", grid("/new/clone/data", "abc")[0]) == "done"
    assert run_status(out / "runs", grid("/new/clone/data", "abd")[0]) == "missing"
    assert run_batch(grid("/new/clone/data", "abc"), JOB, out, resume=True,
                     progress=False).executed == 0
    # a parameter without a hash companion is still compared by its value
    other = make_grid(seeds=[0], scenarios=["toy"], models=["good"], demand=[1.0],
                      params=lambda *a: {"data": "/old/clone/data", "data_sha256": "abc", "k": 2})
    assert run_status(out / "runs", other[0]) == "missing"
