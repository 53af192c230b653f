import os
import sys
from pathlib import Path

import pytest

from bridge.pipeline.batch import make_grid, run_batch

ray = pytest.importorskip("ray")
JOB = "tests.bridge.pipeline.toy_jobs:toy_job"
pytestmark = pytest.mark.xdist_group("ray")  # one Ray instance per machine


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}})
    yield
    ray.shutdown()


def _grid(tmp: Path):
    (tmp / "fail.flag").write_text("")
    return make_grid(seeds=[0, 1], scenarios=["toy"], models=["good", "bad"], demand=[0.5, 1.0],
                     params=lambda s, m, d, seed: {"fail_if": str(tmp / "fail.flag")}
                     if m == "bad" else {})


def _tables(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "tables").glob("*.csv"))}


def test_ray_batch_matches_process_batch(tmp_path: Path, local_ray):
    specs = _grid(tmp_path)
    by_process = run_batch(specs, JOB, tmp_path / "proc", workers=2, progress=False)
    by_ray = run_batch(specs, JOB, tmp_path / "ray", workers=2, backend="ray", progress=False)
    assert by_ray.failed == by_process.failed and len(by_ray.failed) == 4
    assert _tables(tmp_path / "ray") == _tables(tmp_path / "proc")
    assert set(_tables(tmp_path / "ray")) == {"scores.csv", "summary.csv"}
    for spec in specs:
        a = tmp_path / "proc" / "runs" / spec.run_id
        b = tmp_path / "ray" / "runs" / spec.run_id
        assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
        for name in ("scores.csv", "summary.csv", "spec.json"):
            if (a / name).exists():
                assert (a / name).read_bytes() == (b / name).read_bytes()
    log = (tmp_path / "ray" / "runs" / "toy__bad__d1__s0" / "log.txt").read_text()
    assert "planned failure" in log
    # resume on Ray reruns only the failed runs
    (tmp_path / "fail.flag").unlink()
    again = run_batch(specs, JOB, tmp_path / "ray", workers=2, backend="ray", resume=True,
                      progress=False)
    assert again.executed == 4 and again.skipped == 4 and again.failed == ()


def test_ray_killed_worker_is_recorded_and_batch_goes_on(tmp_path: Path, local_ray):
    (tmp_path / "kill.flag").write_text("")
    specs = make_grid(seeds=[0, 1], scenarios=["toy"], models=["dies"], demand=[1.0],
                      params=lambda *a: {"kill_if": str(tmp_path / "kill.flag")})
    specs = specs + make_grid(seeds=[0], scenarios=["toy"], models=["good"], demand=[1.0])
    out = tmp_path / "b"
    summary = run_batch(specs, JOB, out, workers=2, backend="ray", progress=False)
    assert sorted(summary.failed) == ["toy__dies__d1__s0", "toy__dies__d1__s1"]
    runs = (out / "runs.csv").read_text()
    assert "toy__good__d1__s0,0,toy,good,1,done" in runs
    assert runs.count(",failed,") == 2


def test_ray_tasks_get_one_thread_per_pool(tmp_path: Path, local_ray):
    specs = make_grid(seeds=[0], scenarios=["toy"], models=["m"], demand=[1.0])
    run_batch(specs, "tests.bridge.pipeline.toy_jobs:env_job", tmp_path, workers=2, backend="ray",
              progress=False)
    rows = (tmp_path / "tables" / "env.csv").read_text().splitlines()[1:]
    assert [r.rsplit(",", 1)[1] for r in rows] == ["1"] * 3
