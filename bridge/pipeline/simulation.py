"""The ``simulate`` stage: the co-simulation batch, and its per-run job.

Runs = seeds x scenarios x models (one per algorithm) x demand levels. Each run is
:func:`simulation_job` in its own worker process: ``bridge.sim.jobs.run_simulation`` replays
every test interaction of the extraction in SUMO among background traffic, the pair driven by
the learned model, and writes ``steps.csv``, ``interactions.csv`` and ``run.json`` (the bridge's
logs). A demand level ``d != 1`` scales SUMO's background demand (``--scale d``). The batch
collects the tables into ``stages/simulate/tables/{steps,interactions}.csv``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.pipeline.batch import RunSpec, make_grid, pending_runs, run_batch
from bridge.pipeline.context import StageFailed
from bridge.pipeline.manifest import hash_path
from bridge.sim.engine import portable_path

if TYPE_CHECKING:  # pragma: no cover
    from bridge.pipeline.context import Context

__all__ = ["check_workers_import", "simulate_specs", "simulate_stage", "simulation_job"]


def simulation_job(spec: RunSpec, out: Path) -> None:
    """One batch run: replay the test interactions with one learned model (``bridge.sim``)."""
    from bridge.sim.driver_settings import DriverSettings
    from bridge.sim.jobs import SimulationJob, run_simulation

    p = spec.params
    extra: tuple[str, ...] = () if spec.demand == 1.0 else ("--scale", f"{spec.demand:g}")
    shared = {k: p[k] for k in DriverSettings.model_fields if k in p}
    job = SimulationJob(
        model=p["model"], out=out, interactions=p["interactions"], seed=spec.seed,
        split="test", scenario=spec.scenario, run_id=spec.run_id, backend=p["backend"],
        sumo_extra=extra, merge=p.get("merge") or None,
        **{"history": 0.0, "lf_follower": "recorded", **shared},  # specs of older batches
    )
    result = run_simulation(job)
    print(f"{spec.run_id}: {len(result.interactions)} interactions, {result.n_steps} SUMO steps")


def simulate_specs(ctx: Context) -> tuple[RunSpec, ...]:
    """The experiment's batch grid."""
    cfg = ctx.config
    models = ctx.stage_dir("learn") / "models"
    interactions = ctx.stage_dir("extract")

    data_hash = hash_path(interactions) if interactions.exists() else ""
    model_hash: dict[str, str] = {}

    def model_path(model: str) -> Path:
        if model == "true":  # the known drivers' model (bridge.pipeline.known)
            from bridge.pipeline.known import TRUE_MODEL

            return ctx.stage_dir("recording") / TRUE_MODEL
        return models / f"{model}.json"

    sim = cfg.simulation.to_dict()

    def params(scenario: str, model: str, demand: float, seed: int) -> dict[str, Any]:
        path = model_path(model)
        if model not in model_hash:
            model_hash[model] = hash_path(path) if path.exists() else ""
        # the inputs' hashes are part of the spec: a resumed batch reruns runs whose model or
        # interactions changed, not only missing or failed ones
        protocol = ("history", "history_levels", "lf_follower") if sim["mode"] == "replay" else ()
        return {"model": portable_path(path), "model_sha256": model_hash[model],
                "interactions": portable_path(interactions), "interactions_sha256": data_hash,
                "backend": cfg.learner.backend.value,
                **{k: sim[k] for k in ("mode", "action", "levels", "replay_clearance", "safety",
                                       *protocol)},
                **({"merge": cfg.scenario.merge} if cfg.scenario.merge else {}),
                **({"level_switch": ls} if (ls := sim["level_switch"]) else {})}

    names = tuple(cfg.learner.algorithms) + (("true",) if cfg.drivers.enabled else ())
    return make_grid(seeds=cfg.simulation.seeds, scenarios=cfg.scenario.names,
                     models=names, demand=cfg.simulation.demand, params=params)


def check_workers_import(module: str = "libsumo") -> None:
    """Fail now, not in every run, if a fresh worker process cannot import ``module``.

    Imports it in a child interpreter (the workers are fresh ``spawn`` processes with this
    environment), so this process does not load libsumo itself.

    Raises:
        ImportError: naming the module and the worker's error.
    """
    res = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                         text=True, check=False)
    if res.returncode != 0:
        lines = [ln.strip() for ln in res.stderr.splitlines() if ln.strip()]
        why = lines[-1] if lines else f"exit code {res.returncode}"
        raise ImportError(f"{module}: the simulation workers cannot import it ({why})",
                          name=module)


def simulate_stage(ctx: Context, out: Path) -> None:
    """Run the batch into the stage folder (finished runs are kept when resuming).

    Raises:
        ImportError: the workers cannot import libsumo (checked before any run starts).
        StageFailed: some runs failed; the finished ones are kept, a rerun retries the rest.
    """
    cfg = ctx.config.batch
    specs = simulate_specs(ctx)
    todo = pending_runs(specs, out / "runs", resume=ctx.resume)
    if todo and cfg.backend == "process":
        check_workers_import("libsumo")
    kept = f", {len(specs) - len(todo)} done before" if len(todo) < len(specs) else ""
    ctx.log(f"simulate: {len(todo)} of {len(specs)} runs to run on "
            f"{min(cfg.workers, max(len(todo), 1))} {cfg.backend} worker(s){kept}")
    summary = run_batch(specs, "bridge.pipeline.simulation:simulation_job", out,
                        workers=cfg.workers, resume=ctx.resume, backend=cfg.backend,
                        address=cfg.address, progress=ctx.progress)
    ctx.log(f"simulate: {summary.total - len(summary.failed)}/{summary.total} runs done "
            f"({summary.skipped} kept from before); tables: {', '.join(summary.tables)}")
    if summary.failed:
        first = summary.failed[0]
        error = _run_error(out / "runs" / first)
        raise StageFailed(
            f"simulate: {len(summary.failed)} of {summary.total} run(s) failed, e.g. {first}"
            f"{f' ({error})' if error else ''}; log: {out / 'runs' / first / 'log.txt'}; "
            f"the {summary.total - len(summary.failed)} finished runs are kept, rerun to retry "
            f"only the failed ones")


def _run_error(run_dir: Path) -> str:
    import json

    try:
        return str(json.loads((run_dir / "status.json").read_text()).get("error", ""))
    except (OSError, ValueError):
        return ""
