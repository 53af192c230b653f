"""One co-simulation job: start SUMO, run the step loop, write the logs, always close.

:func:`simulate` is the low-level job (any controllers); :func:`run_simulation` is the
job the CLI and the pipeline run: a saved model, recorded interactions (replay) or live
traffic, one seed for both SUMO (``--seed``) and the bridge's generator.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import StrictBool, StrictInt, model_validator

from bridge.settings import setting
from bridge.sim.driver_settings import Backend, DriverSettings, Finite, Mode, OnOff
from bridge.sim.engine import (
    CONNECTIONS,
    PAIR_COLUMNS,
    SSM_COLUMNS,
    SSM_MEASURES,
    SSM_RANGE,
    SSM_THRESHOLDS,
    ControllerFactory,
    CoSimResult,
    CoSimSettings,
    MergeFrame,
    PairSpec,
    log_csv,
    open_sumo,
    pair_measures,
    portable_path,
    read_ssm_log,
    run_cosim,
    ssm_args,
    ssm_rows,
    step_columns,
    write_run,
)

__all__ = [
    "Drivers",
    "SimulationJob",
    "replay_protocol",
    "run_simulation",
    "scenario_sumo_args",
    "simulate",
]


def simulate(
    sumo_args: Sequence[str],
    *,
    frame: MergeFrame,
    merge: Any,
    factory: ControllerFactory,
    settings: CoSimSettings,
    seed: int,
    out_dir: str | Path | None,
    pairs: Sequence[PairSpec] = (),
    connection: str = "libsumo",
    n_levels: int = 0,
    config: dict[str, Any] | None = None,
    gui: bool = False,
    ssm: bool = False,
) -> CoSimResult:
    """Run one co-simulation and write its logs (nothing is written if anything fails).

    Args:
        sumo_args: SUMO command line without the binary (must contain the same ``--seed``).
        frame: the scenario's merge frame.
        merge: the merge game.
        factory: controllers of each pair.
        settings: run settings.
        seed: seed of the bridge's generator (``np.random.default_rng(seed)``).
        out_dir: run directory for ``steps.csv``, ``interactions.csv``, ``run.json``
            (``None``: do not write).
        pairs: replay pairs.
        connection: ``libsumo`` or ``traci``.
        n_levels: level-posterior columns.
        config: extra run configuration for ``run.json``.
        gui: run in sumo-gui (traci) with the controlled cars coloured by role and level
            (:mod:`bridge.sim.engine`'s ``paint``).
        ssm: equip every vehicle with SUMO's SSM device and write ``ssm.csv`` and
            ``ssm_pairs.csv`` (:mod:`bridge.sim.engine`'s ``read_ssm_log``; needs
            ``out_dir``).

    Raises:
        SumoError: SUMO failed; the message says when.
    """
    rng = np.random.default_rng(seed)
    on_step = None
    if gui:
        from bridge.sim.engine import paint

        on_step = paint
    xml = None
    if ssm and out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        xml = Path(out_dir) / f".ssm.{settings.run_id}.xml"
    try:
        with open_sumo(
            [*sumo_args, *(ssm_args(xml) if xml is not None else ())], connection=connection,
            step_length=merge.config.step, gui=gui,
        ) as conn:
            result = run_cosim(
                conn, frame, merge, pairs=pairs, factory=factory, settings=settings, rng=rng,
                n_levels=n_levels, on_step=on_step,
            )  # fmt: skip
        if out_dir is not None:
            meta = {
                "run_id": settings.run_id, "seed": seed, "connection": connection,
                "settings": settings.to_dict(), "sumo_args": list(sumo_args),
                "merge_config": asdict(merge.config), **(config or {}),
            }  # fmt: skip
            extra = {}
            if xml is not None:
                meta["ssm"] = {"measures": list(SSM_MEASURES),
                               "thresholds": list(SSM_THRESHOLDS), "range": SSM_RANGE}
                extra = _ssm_files(xml, frame, merge, settings.run_id, result)
            write_run(out_dir, result, meta, extra)
    finally:
        if xml is not None:
            xml.unlink(missing_ok=True)
    return result


def _ssm_files(xml: Path, frame: Any, merge: Any, run_id: str,
               result: CoSimResult) -> dict[str, str]:  # fmt: skip
    """``ssm.csv`` and ``ssm_pairs.csv`` of a run from its SSM device log."""
    conflicts = read_ssm_log(xml, frame)
    one = frame[0] if isinstance(frame, Sequence) else frame
    lane_width = float(getattr(one, "lane_offset", merge.config.lane_width))
    pairs = pair_measures(
        conflicts, result.interactions, result.step_rows, step_columns(result.n_levels),
        run_id=run_id, dt=merge.config.step, lane_width=lane_width,
    )  # fmt: skip
    rows = ssm_rows(conflicts, result.interactions, run_id)
    return {
        "ssm.csv": log_csv(SSM_COLUMNS, rows),
        "ssm_pairs.csv": log_csv(PAIR_COLUMNS, pairs),
    }


def scenario_sumo_args(
    scenario: str = "dr_chn_merging_zs",
    *,
    seed: int,
    net: str | Path | None = None,
    routes: str | Path | None = None,
    extra: Sequence[str] = (),
    warnings_log: str | Path | None = None,
) -> list[str]:
    """SUMO command line of a shipped scenario, or of an explicit net and routes.

    Uses ``sumo_scenarios.sumo_args`` when the scenario package provides it. SUMO's
    warnings are off, unless ``warnings_log`` names a file for them (``--error-log``; they
    then go to stderr as well).
    """
    warn = ["--no-warnings", "true"] if warnings_log is None else ["--error-log", str(warnings_log)]
    base = [
        "--seed", str(seed), "--collision.action", "warn", "--no-step-log", "true",
        "--duration-log.disable", "true", *warn,
    ]  # fmt: skip
    if net is not None:
        if routes is None:
            raise ValueError("routes: required with net")
        return [
            "-n", str(net), "-r", str(routes), "--step-length", "0.5",
            "--lateral-resolution", "0.8", *base, *extra,
        ]  # fmt: skip
    import sumo_scenarios

    sc = sumo_scenarios.get(scenario)
    maker = getattr(sumo_scenarios, "sumo_args", None)
    if maker is not None:
        quiet = [*warn, "--duration-log.disable", "true"]
        out = list(maker(sc, seed=seed, extra=[*quiet, *extra]))
        return out[1:] if out and not out[0].startswith("-") else out  # drop the binary
    if not Path(sc.sumocfg).is_file():
        raise FileNotFoundError(f"{sc.sumocfg}: scenario {scenario!r} has no SUMO configuration")
    return ["-c", str(sc.sumocfg), *base, *extra]


class Drivers(enum.StrEnum):
    """Who drives the pairs of a run."""

    MODEL = "model"
    """The learned (or true) model."""
    SUMO = "sumo"
    """SUMO's own drivers (live mode): the same pair detection, the pairs left to SUMO."""


class SimulationJob(DriverSettings):
    """A ``qlk-sumo simulate`` job: :class:`DriverSettings` and what one run needs besides.

    Validated on construction; a bad value raises :class:`ValueError` naming the field.
    """

    model: str | Path = setting(..., "Saved model JSON (`qlk.model.save_model`): qlk, pr2, "
                                "lf or a true model.")
    out: str | Path = setting(..., "Run directory.")
    interactions: str | Path | None = setting(
        None, "Directory of recorded interactions (an extraction); required in replay mode.")
    seed: StrictInt = setting(0, "Seed of SUMO and of the drivers.", ge=0)
    connection: str = setting("libsumo", "`libsumo` or `traci`.")
    split: str | None = setting("test", "Replay only interactions of this split (`None`: all).")
    scenario: str = setting("dr_chn_merging_zs", "Shipped scenario (ignored with `net`).")
    net: str | Path | None = setting(None, "SUMO network instead of the scenario's (with "
                                     "`routes`).")
    routes: str | Path | None = setting(None, "SUMO routes (with `net`).")
    warmup: Finite = setting(60.0, "Replay: background traffic time before the first pair.",
                             unit="s", ge=0.0)
    duration: Finite = setting(600.0, "Live: simulated time.", unit="s", ge=0.0)
    extra_steps: StrictInt = setting(10, "Replay: steps beyond the recorded length before "
                                     "control is released.", ge=0)
    run_id: str = setting("run", "Run id of the log rows.")
    backend: Backend = setting(Backend.FAST, "Bellman backend for solving the model's "
                               "hierarchy (`fast`: numba, `reference`: numpy).")
    sumo_extra: tuple[str, ...] = setting((), "Extra SUMO options.")
    warnings_log: str | Path | None = setting(
        None, "File for SUMO's warnings (e.g. its emergency braking, by vehicle); unset: off.")
    gui: StrictBool = setting(False, "Run in sumo-gui (needs `connection = traci`), the "
                              "controlled cars coloured.")
    drivers: Drivers = setting(Drivers.MODEL, "`model`: the model drives the pairs; `sumo` "
                               "(live mode only): the pairs are detected and left to SUMO.")
    merge: str | None = setting(
        None, "Merge of the network whose pairs are driven (`qlk-sumo net merges`; default: "
        "the network's default merge); in live mode several, comma-separated, at once.")
    ssm: OnOff = setting(OnOff.ON, "SUMO's SSM device on every vehicle (`on`): the run's "
                         "conflicts with their TTC, DRAC and PET in `ssm.csv`, per "
                         "interaction in `ssm_pairs.csv`; `off`: neither.")

    @model_validator(mode="after")
    def _consistent(self) -> Any:
        if self.connection not in CONNECTIONS:
            raise ValueError(f"connection: expected one of {CONNECTIONS}, got "
                             f"{self.connection!r}")
        if self.gui and self.connection != "traci":
            raise ValueError("gui: sumo-gui runs over traci; use connection='traci'")
        if self.mode == Mode.REPLAY and self.interactions is None:
            raise ValueError("interactions: required in replay mode")
        if self.drivers == Drivers.SUMO and self.mode != Mode.LIVE:
            raise ValueError("drivers: 'sumo' (pairs left to SUMO) needs mode 'live'")
        return self


def run_simulation(job: SimulationJob) -> CoSimResult:
    """Run a :class:`SimulationJob`: load the model, build pairs, simulate, write logs.

    Raises:
        FileNotFoundError: missing model or interactions.
        ValueError: bad model or interactions (message names the file).
        SumoError: SUMO failed (no log file is written).
    """
    import sumo_scenarios
    from bridge.sim.drivers import DriverModel, load_driver_model, make_factory, sumo_factory
    from bridge.sim.engine import load_recorded_pairs

    observe = job.drivers == Drivers.SUMO
    if observe:  # only the model's grid is needed: no hierarchy to solve
        from qlk.games import make_game
        from qlk.model import load_model

        model = load_model(job.model)
        dm: Any = DriverModel(model, "sumo", make_game(model.game_name, **model.game_config),
                              None, tuple(model.levels))  # fmt: skip
    else:
        dm = load_driver_model(job.model, backend=job.backend)
    ids: list[str | None] = [m.strip() for m in job.merge.split(",")] if job.merge else [None]
    if len(ids) > 1 and job.mode != "live":
        raise ValueError(f"--merge: several merges ({job.merge}) need --mode live")
    if job.net is not None:
        frames: list[Any] = [sumo_scenarios.merge_zone(job.net, merge_id=m) for m in ids]
    else:
        sc = sumo_scenarios.get(job.scenario)
        frames = [sc.merge_zone(merge_id=m) for m in ids]
    frame: Any = frames[0] if len(frames) == 1 else frames
    args = scenario_sumo_args(
        job.scenario, seed=job.seed, net=job.net, routes=job.routes, extra=job.sumo_extra,
        warnings_log=job.warnings_log,
    )
    pairs: list[PairSpec] = []
    if job.mode == "replay":
        assert job.interactions is not None
        pairs = load_recorded_pairs(
            job.interactions, frame, dm.merge, split=job.split, extra_steps=job.extra_steps,
            warmup=job.warmup, history_steps=job.history_steps,
            future_visible=job.uses_future(dm.algorithm),
        )
    settings = CoSimSettings(
        run_id=job.run_id, algorithm="sumo" if observe else dm.label, mode=job.mode,
        end_time=job.duration if job.mode == "live" else None,
        replay_clearance=job.replay_clearance, safety=job.safety == OnOff.ON,
    )  # fmt: skip
    if observe:
        factory = sumo_factory()
    else:
        factory = make_factory(dm, levels=job.resolved_levels, action=job.action,
                               seed=job.seed, level_switch=job.level_switch,
                               history_levels=job.history_levels,
                               lf_follower=job.lf_follower)  # fmt: skip
    paths = ("model", "interactions", "net", "routes", "out")
    job_meta = {
        k: (portable_path(v) if k in paths and v is not None else v)
        for k, v in job.to_dict().items()
    }
    config = {
        "job": job_meta, "model_algorithm": dm.model.algorithm, "levels": list(dm.levels),
        "protocol": replay_protocol(job, dm.algorithm),
    }  # fmt: skip
    return simulate(
        args, frame=frame, merge=dm.merge, factory=factory, settings=settings, seed=job.seed,
        out_dir=job.out, pairs=pairs, connection=job.connection,
        n_levels=0 if observe else dm.n_levels, config=config, gui=job.gui,
        ssm=job.ssm == OnOff.ON,
    )  # fmt: skip


def replay_protocol(job: SimulationJob, algorithm: str) -> dict[str, Any]:
    """What a run's scores are conditioned on (``run.json`` ``protocol``, Table I columns).

    ``history_s`` [s] given and not scored; ``levels`` the resolved level rule;
    ``uses_future`` 1 when a rule reads the recorded future (``fixed`` levels, the LF
    follower of the recorded trajectory).
    """
    return {"history_s": job.history if job.mode == "replay" else 0.0,
            "levels": job.resolved_levels, "history_levels": job.history_levels,
            "lf_follower": job.lf_follower, "uses_future": int(job.uses_future(algorithm))}
