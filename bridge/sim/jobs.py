"""One co-simulation job: start SUMO, run the step loop, write the logs, always close.

:func:`simulate` is the low-level job (any controllers); :func:`run_simulation` is the
job the CLI and the pipeline run: a saved model, recorded interactions (replay) or live
traffic, one seed for both SUMO (``--seed``) and the bridge's generator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bridge.sim.connection import CONNECTIONS, open_sumo
from bridge.sim.controller import (
    HISTORY_LEVELS,
    LEVEL_MODES,
    LF_FOLLOWERS,
    check_level_switch,
)
from bridge.sim.cosim import MODES, ControllerFactory, CoSimResult, CoSimSettings, run_cosim
from bridge.sim.logs import portable_path, write_run
from bridge.sim.pairs import MergeFrame, PairSpec

__all__ = [
    "DRIVERS",
    "SimulationJob",
    "check_history",
    "replay_protocol",
    "run_simulation",
    "scenario_sumo_args",
    "simulate",
]


DRIVERS = ("model", "sumo")
"""Values of :attr:`SimulationJob.drivers`."""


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
            (:mod:`bridge.sim.gui`).

    Raises:
        SumoError: SUMO failed; the message says when.
    """
    rng = np.random.default_rng(seed)
    on_step = None
    if gui:
        from bridge.sim.gui import paint

        on_step = paint
    with open_sumo(
        sumo_args, connection=connection, step_length=merge.config.step, gui=gui
    ) as conn:
        result = run_cosim(
            conn, frame, merge, pairs=pairs, factory=factory, settings=settings, rng=rng,
            n_levels=n_levels, on_step=on_step,
        )  # fmt: skip
    if out_dir is not None:
        meta = {
            "run_id": settings.run_id, "seed": seed, "connection": connection,
            "settings": asdict(settings), "sumo_args": list(sumo_args),
            "merge_config": asdict(merge.config), **(config or {}),
        }  # fmt: skip
        write_run(out_dir, result, meta)
    return result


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


@dataclass(frozen=True, kw_only=True)
class SimulationJob:
    """A ``qlk-sumo simulate`` job (validated on construction)."""

    model: str | Path
    """Saved model JSON (``qlk.model.save_model``), any of qlk / pr2 / lf."""
    out: str | Path
    """Run directory."""
    interactions: str | Path | None = None
    """Directory of recorded interactions (``interactions.csv``, ``trajectories.csv``);
    required in replay mode."""
    mode: str = "replay"
    """``replay`` or ``live``."""
    seed: int = 0
    """Seed of SUMO and of the bridge's generator."""
    connection: str = "libsumo"
    """``libsumo`` or ``traci``."""
    action: str = "sample"
    """``sample`` or ``argmax``."""
    levels: str = "auto"
    """Where a ql-k driver's level comes from (:func:`bridge.sim.drivers.make_factory`):
    ``auto`` is ``history`` in replay (the level posterior of the pair's recorded history)
    and ``online`` in live traffic (one above the other car's level inferred from its
    actions so far); ``fixed`` in replay is the MAP of the whole recorded trajectory,
    which reads the future the run is scored on."""
    history: float = 1.0
    """Replay: the first ``history`` seconds of each interaction are given to the models
    and not scored; the pair is inserted at its recorded state at their end [s] (a
    multiple of the 0.5 s step; 0: from the interaction's start)."""
    history_levels: str = "map"
    """``levels="history"``: drive at the MAP level pair (``map``) or at one drawn from the
    history's posterior (``sample``)."""
    lf_follower: str = "policy"
    """LF: the follower answers the leader's policy (``policy``), or the other car's
    recorded trajectory (``recorded``, the paper's variant: it reads the future)."""
    level_switch: float = 0.0
    """Probability that the other car's level changes between steps, in the observers'
    level beliefs (:func:`bridge.sim.drivers.make_factory`; 0: the paper's fixed level)."""
    split: str | None = "test"
    """Replay only interactions of this split (``None``: all)."""
    scenario: str = "dr_chn_merging_zs"
    """Shipped scenario (ignored when ``net`` is given)."""
    net: str | Path | None = None
    """Explicit SUMO network (with ``routes``) instead of the scenario."""
    routes: str | Path | None = None
    """Explicit SUMO routes."""
    warmup: float = 60.0
    """Replay: background traffic time before the first pair [s]."""
    duration: float = 600.0
    """Live: simulated time [s]."""
    extra_steps: int = 10
    """Replay: steps beyond the recorded length before control is released."""
    run_id: str = "run"
    """Run id of the log rows."""
    backend: str = "fast"
    """Bellman backend for solving the model's hierarchy (``fast``: numba)."""
    sumo_extra: tuple[str, ...] = field(default=())
    """Extra SUMO options."""
    warnings_log: str | Path | None = None
    """File for SUMO's warnings (e.g. its emergency braking, by vehicle); ``None``: off."""
    replay_clearance: float = 1.0
    """Replay: time headway [s] cleared of background cars around an inserted pair
    (:attr:`bridge.sim.runinfo.CoSimSettings.replay_clearance`; 0 = keep them all)."""
    gui: bool = False
    """Run in sumo-gui (needs ``connection="traci"``), controlled cars coloured."""
    safety: bool = True
    """Run the safety layer (:mod:`bridge.sim.safety`); ``False``: the pure model."""
    drivers: str = "model"
    """``model``: the model drives the pairs; ``sumo`` (live mode only): the same pair
    detection on the model's grid, the pairs left to SUMO's drivers (the baseline)."""
    merge: str | None = None
    """Merge of the network whose pairs are driven (``qlk-sumo net merges``; default: the
    network's default merge); in live mode several, comma-separated, are driven at once."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        if self.connection not in CONNECTIONS:
            raise ValueError(f"connection: expected one of {CONNECTIONS}, got {self.connection!r}")
        if self.gui and self.connection != "traci":
            raise ValueError("gui: sumo-gui runs over traci; use connection='traci'")
        if self.mode == "replay" and self.interactions is None:
            raise ValueError("interactions: required in replay mode")
        for name in ("warmup", "duration", "replay_clearance"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{name}: expected a finite value >= 0, got {v}")
        check_level_switch(self.level_switch)
        check_history(self.history, self.step)
        for name, allowed in (("levels", ("auto", *LEVEL_MODES)),
                              ("history_levels", HISTORY_LEVELS), ("lf_follower", LF_FOLLOWERS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        if self.mode == "live" and self.resolved_levels == "history":
            raise ValueError("levels: 'history' needs replay mode (live traffic has no record)")
        if self.mode == "live" and self.lf_follower == "recorded":
            raise ValueError("lf_follower: 'recorded' needs replay mode (live traffic has no "
                             "record)")
        if int(self.seed) < 0:
            raise ValueError(f"seed: expected >= 0, got {self.seed}")
        if not isinstance(self.safety, bool):
            raise TypeError(f"safety: expected a bool, got {self.safety!r}")
        if self.drivers not in DRIVERS:
            raise ValueError(f"drivers: expected one of {DRIVERS}, got {self.drivers!r}")
        if self.drivers == "sumo" and self.mode != "live":
            raise ValueError("drivers: 'sumo' (pairs left to SUMO) needs mode 'live'")


    step: float = 0.5
    """The merge game's sampling period [s] (the history is a whole number of steps)."""

    @property
    def resolved_levels(self) -> str:
        """The level rule with ``auto`` resolved: ``history`` in replay, ``online`` live."""
        if self.levels != "auto":
            return self.levels
        return "history" if self.mode == "replay" else "online"

    @property
    def history_steps(self) -> int:
        """The history in steps (replay; 0 in live mode)."""
        return round(self.history / self.step) if self.mode == "replay" else 0

    def uses_future(self, algorithm: str) -> bool:
        """Whether a model of ``algorithm`` (``qlk``, ``true``, ``pr2``, ``lf``) reads the future.

        The rules that read the recorded future a replay is scored on: ``fixed`` levels of a
        ql-k model, the LF follower of the recorded trajectory (labelled in Table I).
        """
        if self.mode != "replay":
            return False
        if algorithm == "lf":
            return self.lf_follower == "recorded"
        return algorithm in ("qlk", "true") and self.resolved_levels == "fixed"


def check_history(history: float, step: float = 0.5) -> float:
    """``history`` [s] if it is a finite, non-negative multiple of ``step``.

    Raises:
        ValueError: naming the value.
    """
    h = float(history)
    if not math.isfinite(h) or h < 0 or abs(h / step - round(h / step)) > 1e-9:
        raise ValueError(f"history: expected a non-negative multiple of the {step:g} s step, "
                         f"got {history!r}")
    return h


def run_simulation(job: SimulationJob) -> CoSimResult:
    """Run a :class:`SimulationJob`: load the model, build pairs, simulate, write logs.

    Raises:
        FileNotFoundError: missing model or interactions.
        ValueError: bad model or interactions (message names the file).
        SumoError: SUMO failed (no log file is written).
    """
    import sumo_scenarios
    from bridge.sim.drivers import DriverModel, load_driver_model, make_factory, sumo_factory
    from bridge.sim.recorded import load_recorded_pairs

    observe = job.drivers == "sumo"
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
        replay_clearance=job.replay_clearance, safety=job.safety,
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
        for k, v in asdict(job).items()
    }
    config = {
        "job": job_meta, "model_algorithm": dm.model.algorithm, "levels": list(dm.levels),
        "protocol": replay_protocol(job, dm.algorithm),
    }  # fmt: skip
    return simulate(
        args, frame=frame, merge=dm.merge, factory=factory, settings=settings, seed=job.seed,
        out_dir=job.out, pairs=pairs, connection=job.connection,
        n_levels=0 if observe else dm.n_levels, config=config, gui=job.gui,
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
