"""A batch on a Ray cluster of two nodes (a head and a worker node on this machine).

The cluster comes from ``ray.cluster_utils.Cluster``: separate raylets and object stores on
loopback, as ``ray start --head`` and ``ray start --address`` make them. Each node has one
CPU, so a batch with two workers keeps a run in flight on each node.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from bridge.pipeline.batch import make_grid, run_batch

ray = pytest.importorskip("ray")
JOB = "tests.bridge.pipeline.toy_jobs:toy_job"
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]


@pytest.fixture(scope="module")
def two_nodes() -> Iterator[tuple[Any, Any]]:
    """A head node and one worker node, one CPU each; skipped where a second node cannot start.

    The tests share it; the last one kills the worker node.
    """
    from ray.cluster_utils import Cluster

    if ray.is_initialized():
        ray.shutdown()
    try:
        cluster = Cluster(initialize_head=True,
                          head_node_args={"num_cpus": 1, "include_dashboard": False})
        node = cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes(timeout=60)
    except Exception as exc:  # noqa: BLE001 - any failure to start is a reason to skip
        pytest.skip(f"Ray cannot start a second node on this machine: "
                    f"{type(exc).__name__}: {exc}")
    try:
        yield cluster, node
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()


def _grid(tmp: Path, n: int, sleep: float, hold: Path | None = None) -> tuple[Any, ...]:
    extra = {"hold": str(hold)} if hold is not None else {}
    return make_grid(seeds=range(n), scenarios=["toy"], models=["good"], demand=[1.0],
                     params=lambda *a: {"sleep": sleep, "counter": str(tmp / "counter"),
                                        **extra})  # fmt: skip


def _tables(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "tables").glob("*.csv"))}


def _runs(out: Path) -> list[str]:
    """``runs.csv`` without the wall times."""
    return [ln.rsplit(",", 1)[0] for ln in (out / "runs.csv").read_text().splitlines()]


def test_a_batch_on_two_nodes_matches_the_process_pool(tmp_path: Path, two_nodes):
    cluster, _ = two_nodes
    specs = _grid(tmp_path, 4, 0.0)
    by_process = run_batch(specs, JOB, tmp_path / "proc", workers=2, progress=False)
    by_ray = run_batch(specs, JOB, tmp_path / "ray", workers=2, backend="ray",
                       address=cluster.address, progress=False)
    assert not ray.is_initialized()  # run_batch connected to the cluster, then disconnected
    assert by_ray.failed == by_process.failed == () and by_ray.rerun == 0
    assert _tables(tmp_path / "ray") == _tables(tmp_path / "proc")
    assert _runs(tmp_path / "ray") == _runs(tmp_path / "proc")


def test_killing_the_worker_node_mid_batch_reruns_its_run(tmp_path: Path, two_nodes, capsys):
    cluster, node = two_nodes
    go = tmp_path / "go"  # every run waits for it: none ends before the node is killed
    specs = _grid(tmp_path, 4, 0.0, hold=go)
    counter = tmp_path / "counter"
    killed: list[float] = []

    def kill_node() -> None:  # once both nodes run a task (two runs have started)
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            if counter.exists() and len(list(counter.iterdir())) >= 2:
                time.sleep(0.5)
                cluster.remove_node(node, allow_graceful=False)
                killed.append(time.monotonic())
                go.write_text("")
                return
            time.sleep(0.05)
        go.write_text("")

    killer = threading.Thread(target=kill_node, daemon=True)
    killer.start()
    summary = run_batch(specs, JOB, tmp_path / "ray", workers=2, backend="ray",
                        address=cluster.address, progress=False)
    killer.join(timeout=10)
    assert killed, "the worker node was not killed"
    out = capsys.readouterr().out
    assert summary.failed == () and summary.rerun == 1, out
    assert "batch: 1 run(s) lost with a Ray node were rerun (toy__good__d1__s" in out
    started = sorted(p.name.split(".")[0] for p in counter.iterdir())
    assert len(started) == 5  # four runs, one of them started twice
    reference = run_batch(_grid(tmp_path / "p", 4, 0.0), JOB, tmp_path / "proc", workers=2,
                          progress=False)
    assert reference.failed == ()
    assert _tables(tmp_path / "ray") == _tables(tmp_path / "proc")
    assert _runs(tmp_path / "ray") == _runs(tmp_path / "proc")
