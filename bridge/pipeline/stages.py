"""The stages of an experiment and the runner that skips finished work.

Stages, in order (each in ``RUN/stages/<name>/`` with a manifest, see
:mod:`bridge.pipeline.manifest`):

1. ``network``: the scenario's shipped SUMO network (``sumo_scenarios.get``), recorded by hash.
2. ``recording``: the traffic the demonstrations come from: INTERACTION track files if
   ``[experiment.scenario] tracks`` is set, else the SUMO recording (the shipped one by default),
   copied into the stage folder.
3. ``extract``: merge pairs on the grid, train/test split (``bridge.data``).
4. ``learn``: one model per algorithm and restart (``qlk.fit.fit``), the learning history.
5. ``simulate``: the batch seeds x scenarios x models x demand levels (:mod:`.batch`), each run
   replays every test interaction in SUMO with one learned model (``bridge.sim``).
6. ``analyse``: log-likelihood, trajectory and decision similarity per run; the example
   interaction of the road figure.
7. ``report``: tables and figures in ``RUN/`` (:mod:`.report`), and ours' per-step level
   posteriors of the test interactions, ``levels.csv`` and ``figures/levels.png``
   (:mod:`.levels`).

A stage runs when its manifest is missing or stale (inputs, config or versions changed); its
outputs are written into a temporary folder that replaces the old one in one rename, except
``simulate``, whose runs are committed one by one (and resumed) by the batch runner.
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bridge.pipeline.config import ExperimentConfig, load_config
from bridge.pipeline.context import Context, StageUnavailable, run_record
from bridge.pipeline.manifest import is_fresh, read_manifest, write_manifest
from bridge.pipeline.ownership import own_output, scratch_dir
from qlk.atomic import write_atomic

__all__ = [
    "STAGES",
    "Context",
    "StageUnavailable",
    "regenerate_report",
    "run_experiment",
    "stage_available",
]

STAGES: tuple[str, ...] = (
    "network", "recording", "extract", "learn", "simulate", "analyse", "report",
)


def _api(module: str, name: str) -> Any:
    """``module.name``, or :class:`StageUnavailable` naming what is missing."""
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            raise StageUnavailable(f"{module} does not exist yet") from exc
        raise
    if not hasattr(mod, name):
        raise StageUnavailable(f"{module}.{name} does not exist yet")
    return getattr(mod, name)


@dataclass(frozen=True)
class _Stage:
    name: str
    inputs: Callable[[Context], list[Path]]
    settings: Callable[[Context], dict[str, Any]]
    run: Callable[[Context, Path], None]
    atomic: bool = True


# =============================================================================== stages
def _scenario(ctx: Context, name: str | None = None) -> Any:
    get = _api("sumo_scenarios.registry", "get")
    return get(name or ctx.config.scenario.names[0])


def _network_inputs(ctx: Context) -> list[Path]:
    out: list[Path] = []
    for name in ctx.config.scenario.names:
        sc = _scenario(ctx, name)
        out.extend(p for p in (sc.net, sc.routes, sc.vtypes, sc.sumocfg) if Path(p).exists())
    return out


def _network_run(ctx: Context, out: Path) -> None:
    import json

    info = {}
    for name in ctx.config.scenario.names:
        sc = _scenario(ctx, name)
        if not Path(sc.net).exists():
            raise FileNotFoundError(f"{sc.net}: the scenario's network is not built "
                                    f"(run qlk-sumo net build)")
        info[name] = {k: str(getattr(sc, k)) for k in ("net", "routes", "vtypes", "sumocfg")}
    write_atomic(out / "network.json", json.dumps(info, indent=2, sort_keys=True) + "\n")


def _recording_source(ctx: Context) -> Path:
    sc = ctx.config.scenario
    if sc.tracks:
        return Path(sc.tracks)
    if sc.recording:
        return Path(sc.recording)
    return Path(_scenario(ctx).directory) / "recording"


def _recording_inputs(ctx: Context) -> list[Path]:
    if ctx.config.drivers.enabled:
        return []
    src = _recording_source(ctx)
    sc = ctx.config.scenario
    if not src.exists() and (sc.tracks or sc.recording):
        raise FileNotFoundError(f"{src}: no such recording or track files")
    return [src] if src.exists() else []


def _recording_settings(ctx: Context) -> dict[str, Any]:
    scenario = ctx.config.section("scenario")
    if not scenario.get("merge"):  # no merge chosen: older manifests stay valid
        scenario.pop("merge", None)
    out = {"scenario": scenario}
    if ctx.config.drivers.enabled:  # the known drivers' recordings depend on these too
        out.update(drivers=ctx.config.section("drivers"), grid=ctx.config.section("grid"))
    return out


def _recording_run(ctx: Context, out: Path) -> None:
    if ctx.config.drivers.enabled:
        from bridge.pipeline.known import record_known

        record_known(out, scenario=ctx.config.scenario.names[0],
                     merge=ctx.config.scenario.merge, grid=ctx.config.grid.merge_kwargs(),
                     drivers=ctx.config.drivers, log=ctx.log,
                     workers=ctx.config.batch.workers)  # fmt: skip
        return
    src = _recording_source(ctx)
    dst = out / "tracks"
    if not src.exists():  # the scenario ships no recording: record one (qlk-sumo record)
        sc = ctx.config.scenario
        ctx.log(f"recording: {src} not shipped; recording {sc.record_duration:g} s of SUMO "
                f"traffic (seed {sc.record_seed})")
        ctx.log(run_record(["--scenario", sc.names[0], "--duration", f"{sc.record_duration:g}",
                            "--seed", str(sc.record_seed), "--out", dst.name, "--region",
                            "merge", *(["--merge", sc.merge] if sc.merge else [])],
                           "recording", cwd=out))  # fmt: skip
        return
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        dst.mkdir()
        shutil.copy2(src, dst / src.name)


def _extract_run(ctx: Context, out: Path) -> None:
    from bridge.pipeline.learning import extract_stage

    extract_stage(ctx, out)


def _learn_run(ctx: Context, out: Path) -> None:
    from bridge.pipeline.learning import learn_stage

    learn_stage(ctx, out)


def _simulate_run(ctx: Context, out: Path) -> None:
    from bridge.pipeline.simulation import simulate_stage

    simulate_stage(ctx, out)


def _analyse_run(ctx: Context, out: Path) -> None:
    from bridge.pipeline.analysis import analyse_stage

    analyse_stage(ctx, out)


def _report_run(ctx: Context, out: Path) -> None:
    from bridge.pipeline.report import write_report

    res = write_report(ctx.run_dir, figures=ctx.config.report.figures)
    files = [*res.files, *_level_report(ctx.run_dir, ctx.config.report.figures)]
    write_atomic(out / "files.txt",
                      "".join(f"{p.relative_to(ctx.run_dir)}\n" for p in files))
    for note in res.skipped:
        ctx.log(f"report: skipped {note}")


def _level_report(run_dir: Path, figures: bool) -> list[Path]:
    """``RUN/levels.csv`` and ``RUN/figures/levels.png`` from the learn stage (if it has them)."""
    from bridge.pipeline.levels import LEVELS_FILE, plot_level_paths

    src = run_dir / "stages" / "learn" / LEVELS_FILE
    if not src.is_file():
        return []
    out = [write_atomic(run_dir / LEVELS_FILE, src.read_bytes())]
    if figures:
        import pandas as pd

        table = pd.read_csv(src)
        if len(table):
            out.append(plot_level_paths(table, run_dir / "figures" / "levels.png"))
    return out


def _dirs(*names: str) -> Callable[[Context], list[Path]]:
    return lambda ctx: [ctx.stage_dir(n) for n in names]


def _merge(ctx: Context) -> dict[str, Any]:
    """The chosen merge, when one is chosen (older manifests stay valid without)."""
    return {"merge": ctx.config.scenario.merge} if ctx.config.scenario.merge else {}


def _sections(*names: str) -> Callable[[Context], dict[str, Any]]:
    return lambda ctx: {n: ctx.config.section(n) for n in names}


_ALL: dict[str, _Stage] = {
    s.name: s for s in (
        _Stage("network", _network_inputs, lambda c: {"names": list(c.config.scenario.names)},
               _network_run),
        _Stage("recording", _recording_inputs, _recording_settings, _recording_run),
        _Stage("extract", _dirs("recording", "network"),
               lambda c: {**_sections("data", "grid")(c), **_merge(c)},
               _extract_run),
        _Stage("learn", _dirs("extract"), _sections("grid", "learner"), _learn_run),
        _Stage("simulate", lambda c: _dirs("learn", "extract", "network")(c) + (
                   [c.stage_dir("recording")] if c.config.drivers.enabled else []),
               lambda c: {"simulation": c.config.section("simulation"),
                          "grid": c.config.section("grid"),
                          "scenarios": list(c.config.scenario.names), **_merge(c)},
               _simulate_run, atomic=False),
        _Stage("analyse", _dirs("simulate", "extract", "learn"),
               lambda c: _sections("report", "grid")(c) | (
                   {"drivers": c.config.section("drivers")} if c.config.drivers.enabled else {}),
               _analyse_run),
        _Stage("report", _dirs("analyse", "learn"), _sections("report"), _report_run),
    )
}
assert tuple(_ALL) == STAGES


def stage_available(name: str, ctx: Context | None = None) -> str | None:
    """``None`` if the stage's APIs exist, else what is missing."""
    probes = {
        "network": [("sumo_scenarios.registry", "get")],
        "recording": [("sumo_scenarios.registry", "get")],
        "extract": [("bridge.data.extract", "extract_interactions"),
                    ("bridge.data.demos", "write_extraction")],
        "learn": [("qlk.fit", "fit"), ("qlk.model", "save_model"),
                  ("bridge.data.demos", "load_demonstrations")],
        "simulate": [("bridge.sim.jobs", "run_simulation")],
        "analyse": [("bridge.sim.scoring", "analyse_run"), ("bridge.sim.scoring", "table_one")],
        "report": [],
    }
    for module, attr in probes[name]:
        try:
            _api(module, attr)
        except StageUnavailable as exc:
            return str(exc)
    return None


# =============================================================================== runner
def _run_stage(ctx: Context, stage: _Stage, *, force: bool) -> bool:
    """Run one stage unless fresh; return whether it ran."""
    d = ctx.stage_dir(stage.name)
    inputs = stage.inputs(ctx)
    settings = stage.settings(ctx)
    if not force and is_fresh(d, stage.name, inputs=inputs, config=settings, root=ctx.run_dir):
        ctx.log(f"stage {stage.name}: up to date, skipped")
        return False
    missing = stage.name not in ("network", "recording") and [
        p for p in inputs if p.parent.name == "stages" and read_manifest(p) is None]
    if missing:
        raise FileNotFoundError(
            f"stage {stage.name} needs stage {missing[0].name} first (no manifest in {missing[0]})")
    ctx.log(f"stage {stage.name}: running")
    _invalidate_report(ctx, stage.name)
    t0 = time.perf_counter()
    d.parent.mkdir(parents=True, exist_ok=True)
    if stage.atomic:
        tmp = d.parent / f".{stage.name}@{os.getpid()}-none"  # replaced before any work
        try:
            tmp = scratch_dir(d.parent, stage.name)
            stage.run(ctx, tmp)
            write_manifest(tmp, stage.name, inputs=inputs, config=settings, root=ctx.run_dir)
            if d.exists():
                old = scratch_dir(d.parent, f"{stage.name}-old")
                os.replace(d, old / stage.name)
                os.replace(tmp, d)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, d)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    else:
        d.mkdir(parents=True, exist_ok=True)
        (d / "manifest.json").unlink(missing_ok=True)
        stage.run(ctx, d)
        write_manifest(d, stage.name, inputs=inputs, config=settings, root=ctx.run_dir)
    ctx.log(f"stage {stage.name}: done in {time.perf_counter() - t0:.1f} s")
    return True


def _invalidate_report(ctx: Context, stage: str) -> None:
    """A stage reruns: the report in ``RUN/`` no longer shows the current results; remove it.

    It comes back when the report stage runs on the new outputs (``qlk-sumo run``, ``report``).
    """
    from bridge.pipeline.report import clear_report

    removed = clear_report(ctx.run_dir)
    if removed:
        ctx.log(f"stage {stage}: removed the old report in {ctx.run_dir} ({len(removed)} files); "
                f"it is rewritten when the report stage runs")


def run_experiment(
    config: ExperimentConfig,
    *,
    stage: str | None = None,
    progress: bool = True,
    force: bool = False,
    resume: bool = True,
    upstream: bool = False,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Run an experiment's stages, skipping those that are up to date.

    Args:
        config: The experiment.
        stage: Only this stage (its inputs must exist), or with ``upstream`` this stage and all
            before it; ``None`` = all stages.
        progress: Show progress bars.
        force: Rerun even up-to-date stages (a forced ``simulate`` reruns every run).
        resume: Simulation batch: keep finished runs (only missing/failed ones run);
            ignored when ``simulate`` is forced.
        upstream: With ``stage``: also the stages before it.
        log: Message sink (default: print to stdout).

    Returns:
        The run folder.

    Raises:
        OutputLocked: another process holds the run folder (nothing was changed).
        StageFailed: a stage could not finish (e.g. simulation runs failed); what finished is
            kept and a rerun retries the rest.
    """
    if stage is not None and stage not in STAGES:
        raise ValueError(f"stage: expected one of {', '.join(STAGES)}, got {stage!r}")
    run_dir = Path(config.output)
    forced_sim = force and stage in (None, "simulate")
    sink = log or (lambda m: print(m, flush=True))
    ctx = Context(config, run_dir, progress, resume and not forced_sim, sink)
    if stage is None:
        names = list(STAGES)
    elif upstream:
        names = list(STAGES[: STAGES.index(stage) + 1])
    else:
        names = [stage]
    with own_output(run_dir, log=sink):  # one owner for the whole run (exit 75 for a second)
        _write_config(config, run_dir)
        for name in names:
            _run_stage(ctx, _ALL[name], force=force and (stage is None or name == stage))
    return run_dir


def _write_config(config: ExperimentConfig, run_dir: Path) -> None:
    """Keep the experiment beside its results (``RUN/experiment.json``)."""
    import json

    write_atomic(run_dir / "experiment.json",
                      json.dumps(config.to_dict(), indent=2, sort_keys=True) + "\n")


def regenerate_report(run_dir: str | os.PathLike[str]) -> Path:
    """Rebuild ``RUN``'s report from its stage outputs (``qlk-sumo report RUN``).

    Raises:
        FileNotFoundError: if ``run_dir`` is not a finished run folder.
    """
    from bridge.pipeline.report import format_table1, write_report

    run = Path(run_dir)
    if not (run / "stages").is_dir():
        raise FileNotFoundError(f"{run}: not a run folder (no stages/ inside)")
    cfg_path = run / "experiment.json"
    figures = True
    if cfg_path.exists():
        import json

        from bridge.pipeline.config import parse_config

        cfg = parse_config({"experiment": json.loads(cfg_path.read_text())}, source=str(cfg_path))
        figures = cfg.report.figures
    with own_output(run):
        res = write_report(run, figures=figures)
        _level_report(run, figures)
    for note in res.skipped:
        print(f"report: skipped {note}", file=sys.stderr)
    if res.table1 is not None:
        print(format_table1(res.table1))
    print(f"report: {len(res.files)} files in {run}")
    return run


def load_and_run(path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """:func:`run_experiment` on a TOML file."""
    return run_experiment(load_config(Path(path)), **kwargs)
