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
from bridge.sim.logs import portable_path

if TYPE_CHECKING:  # pragma: no cover
    from bridge.pipeline.context import Context

__all__ = ["check_workers_import", "simulate_specs", "simulate_stage", "simulation_job"]


def simulation_job(spec: RunSpec, out: Path) -> None:
    """One batch run: replay the test interactions with one learned model (``bridge.sim``)."""
    from bridge.sim.jobs import SimulationJob, run_simulation

    p = spec.params
    extra: tuple[str, ...] = () if spec.demand == 1.0 else ("--scale", f"{spec.demand:g}")
    job = SimulationJob(
        model=p["model"], out=out, interactions=p["interactions"], mode=p["mode"],
        seed=spec.seed, action=p["action"], levels=p["levels"], split="test",
        history=float(p.get("history", 0.0)), history_levels=p.get("history_levels", "map"),
        lf_follower=p.get("lf_follower", "recorded"),
        scenario=spec.scenario, run_id=spec.run_id, backend=p["backend"], sumo_extra=extra,
        replay_clearance=float(p.get("replay_clearance", 1.0)),
        safety=p.get("safety", "on") == "on", merge=p.get("merge") or None,
        level_switch=float(p.get("level_switch", 0.0)),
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

    def params(scenario: str, model: str, demand: float, seed: int) -> dict[str, Any]:
        path = model_path(model)
        if model not in model_hash:
            model_hash[model] = hash_path(path) if path.exists() else ""
        # the inputs' hashes are part of the spec: a resumed batch reruns runs whose model or
        # interactions changed, not only missing or failed ones
        return {"model": portable_path(path), "model_sha256": model_hash[model],
                "interactions": portable_path(interactions), "interactions_sha256": data_hash,
                "mode": cfg.simulation.mode, "action": cfg.simulation.action,
                "levels": cfg.simulation.levels, "backend": cfg.learner.backend,
                "replay_clearance": cfg.simulation.replay_clearance,
                "safety": cfg.simulation.safety,
                **({"merge": cfg.scenario.merge} if cfg.scenario.merge else {}),
                **(_protocol_params(cfg.simulation) if cfg.simulation.mode == "replay" else {}),
                **({"level_switch": ls} if (ls := cfg.simulation.level_switch) else {})}

    names = tuple(cfg.learner.algorithms) + (("true",) if cfg.drivers.enabled else ())
    return make_grid(seeds=cfg.simulation.seeds, scenarios=cfg.scenario.names,
                     models=names, demand=cfg.simulation.demand, params=params)


def _protocol_params(sim: Any) -> dict[str, Any]:
    """The replay protocol's settings of a run (``bridge.sim.jobs.SimulationJob``)."""
    return {"history": sim.history, "history_levels": sim.history_levels,
            "lf_follower": sim.lf_follower}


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
