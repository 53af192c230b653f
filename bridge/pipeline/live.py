"""Live experiments: learned pairs, and SUMO's own, in the shipped traffic (``live.csv``).

``qlk-sumo run experiments/live.toml`` runs this module when the TOML has an
``[experiment.live]`` section. Runs = algorithms x seeds, each a live co-simulation
(:func:`bridge.sim.jobs.run_simulation`, ``mode = "live"``) of ``duration`` seconds in which
merge pairs that form in the traffic are taken over by a learned model of an earlier run
(``models/<algorithm>.json``), or, for ``algorithm = "sumo"``, detected by the same rule on
the same grid (the ``qlk`` model's) and left to SUMO's own drivers. The runs go through the
batch runner (:mod:`bridge.pipeline.batch`; finished runs are kept when rerun).

``OUTPUT/live.csv`` has one row per algorithm and seed:

* ``interactions``: pairs taken over (or observed);
* ``pair_collisions``: pairs whose two cars collided (our outline check);
* ``background_collisions``: collisions of a pair car with a non-pair car (pairs x cars);
* ``override_share``: share of the controlled car-steps whose command the safety layer
  changed (:mod:`bridge.sim.safety`; 0 for ``sumo``);
* ``background_mean_speed`` [m/s]: mean trip speed (route length / duration, SUMO's
  tripinfo) of the vehicles that arrived and were never part of a pair;
* ``throughput`` [veh/h]: vehicles that drove through the merge (left its exit edge,
  :attr:`sumo_scenarios.merge_zone.MergeZone.exit_edge`, within the run; SUMO's vehroute
  output with exit times), per hour of simulated time;
* ``emergency_braking``: SUMO's own count of emergency braking events (statistic output):
  every vehicle's, the controlled cars' included (the game brakes at up to 12 m/s^2);
* ``background_emergency_braking``: those of vehicles never part of a pair (SUMO's
  warnings, :func:`emergency_braking_events`): what the pairs made SUMO's drivers do;
* ``ttc_under_1_5``, ``ttc_under_3``: interactions whose minimum time to collision (SUMO's
  SSM device on every vehicle, any conflict of a pair car while the pair is controlled or
  observed; the run's ``ssm_pairs.csv``, :mod:`bridge.sim.engine`) is below 1.5 s and 3 s.

Each run also leaves ``ssm.csv`` (every conflict of the device) and ``ssm_pairs.csv`` (one
row per interaction), collected into ``OUTPUT/tables/``.

``OUTPUT/summary.csv`` has one row per algorithm (:mod:`bridge.pipeline.live_summary`):
the sums, the pair-collision rate with its 95% interval, the one-sided exact test of
that rate against the ``sumo`` baseline's, and the surrogate safety measures with their
intervals.

TOML keys of ``[experiment.live]`` (all optional): ``models``, ``algorithms``, ``seeds``,
``duration`` [s], ``scenario``, ``safety`` (``on``/``off``), ``action``, ``levels``,
``level_switch`` (the probability that the other car's level changes between steps, in the
ql-k drivers' beliefs), ``workers``; ``[experiment]`` gives ``name`` and ``output``.
"""

from __future__ import annotations

import csv
import enum
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Annotated, Any, ClassVar

from pydantic import Field, Strict, StrictInt, model_validator

from bridge.pipeline.batch import RunSpec, make_grid, run_batch
from bridge.pipeline.live_summary import format_summary, summarise_live
from bridge.settings import StandaloneSettings, setting
from bridge.sim.driver_settings import Action, DriverSettings, Finite, LevelRule, OnOff
from bridge.sim.engine import SSM_FILES
from qlk.atomic import write_atomic
from qlk.tables import csv_text

__all__ = [
    "LIVE_COLUMNS",
    "LiveConfig",
    "emergency_braking_events",
    "has_live_section",
    "live_job",
    "run_live",
]

LIVE_COLUMNS: tuple[str, ...] = (
    "algorithm", "seed", "interactions", "pair_collisions", "background_collisions",
    "override_share", "background_mean_speed", "throughput", "emergency_braking",
    "background_emergency_braking", "ttc_under_1_5", "ttc_under_3",
)  # fmt: skip
ALGORITHMS = ("qlk", "pr2", "lf", "sumo")


class LiveDriver(enum.StrEnum):
    """Who drives a live run's pairs: a learned model, or SUMO's own drivers."""

    QLK = "qlk"
    PR2 = "pr2"
    LF = "lf"
    SUMO = "sumo"


def _shared(name: str) -> Any:
    """A field of :class:`DriverSettings` (the driver settings are declared once)."""
    return DriverSettings.model_fields[name]


class LiveConfig(StandaloneSettings):
    """A live experiment, ``[experiment.live]`` (validated on construction; errors name the key).

    ``safety``, ``action``, ``levels`` and ``level_switch`` are the co-simulation's own
    settings (:class:`bridge.sim.driver_settings.DriverSettings`).
    """

    SECTION: ClassVar[str] = "experiment.live"
    TABLE: ClassVar[str] = "live"
    name: str = setting("live", "Experiment name.")
    output: str = setting("results/live", "Output folder.")
    models: Annotated[str, Strict()] = setting(
        "", "Folder of the learned models (`<algorithm>.json`, e.g. an experiment run's "
        "`stages/learn/models`); required.")
    algorithms: Annotated[tuple[LiveDriver, ...], Field(min_length=1)] = setting(
        tuple(LiveDriver), "Drivers of the pairs: `qlk`, `pr2`, `lf` (learned) and `sumo` "
        "(SUMO's own drivers, the pairs detected on the `qlk` model's grid).")
    seeds: tuple[Annotated[StrictInt, Field(ge=0)], ...] = setting(
        (0, 1, 2, 3, 4), "SUMO `--seed` and the drivers' generator of each run.",
        min_length=1)
    duration: Annotated[Finite, Field(gt=0.0)] = setting(600.0, "Simulated time of each run.",
                                                         unit="s")
    scenario: str = setting("dr_chn_merging_zs", "Shipped scenario, or a scenario folder "
                            "(`qlk-sumo scenario new`: its path or registered name).")
    safety: OnOff = _shared("safety")
    action: Action = _shared("action")
    levels: LevelRule = _shared("levels")
    level_switch: Finite = _shared("level_switch")
    workers: Annotated[StrictInt, Field(ge=1)] = setting(2, "Worker processes.")

    @model_validator(mode="after")
    def _distinct_and_live(self) -> Any:
        if len(set(self.algorithms)) != len(self.algorithms):
            raise ValueError(f"algorithms: expected distinct values of {ALGORITHMS}, got "
                             f"{[a.value for a in self.algorithms]}")
        if self.levels == LevelRule.HISTORY:
            raise ValueError("levels: 'history' needs a replay (live traffic has no record)")
        return self


def has_live_section(path: str | Path) -> bool:
    """Whether a TOML experiment is a live one (``[experiment.live]``); False if unreadable."""
    return LiveConfig.in_file(path)


def live_job(spec: RunSpec, out: Path) -> None:
    """One batch run: a live co-simulation, then its ``live.csv`` row (module doc)."""
    import sumo_scenarios
    from bridge.sim.jobs import SimulationJob, run_simulation

    p = spec.params
    sumo = spec.model == "sumo"
    stats, trips = out / "sumo_statistics.xml", out / "sumo_tripinfo.xml"
    routes, warnings = out / "sumo_vehroutes.xml", out / "sumo_warnings.txt"
    job = SimulationJob(
        model=p["model"], out=out / "run", mode="live", seed=spec.seed, action=p["action"],
        levels=p["levels"], level_switch=float(p.get("level_switch", 0.0)),
        scenario=spec.scenario, run_id=spec.run_id, duration=p["duration"],
        safety=p["safety"], drivers="sumo" if sumo else "model",
        sumo_extra=("--statistic-output", str(stats), "--tripinfo-output", str(trips),
                    "--vehroute-output", str(routes), "--vehroute-output.exit-times", "true",
                    "--vehroute-output.write-unfinished", "true"),  # fmt: skip
        warnings_log=str(warnings),
    )  # fmt: skip
    result = run_simulation(job)
    for name in ("interactions.csv", "steps.csv", *SSM_FILES):  # batch tables
        shutil.copyfile(out / "run" / name, out / name)  # (steps.csv is not committed)
    exit_edge = sumo_scenarios.get(spec.scenario).merge_zone().exit_edge
    row = live_row(spec.model, spec.seed, result.interactions, stats, trips, p["duration"],
                   vehroutes=routes, exit_edge=exit_edge, warnings=warnings,
                   ssm_pairs=out / "ssm_pairs.csv")  # fmt: skip
    write_atomic(out / "live.csv", csv_text(LIVE_COLUMNS, [row]))
    print(f"{spec.run_id}: {row}")


def live_row(
    algorithm: str,
    seed: int,
    interactions: list[dict[str, Any]],
    statistics: Path,
    tripinfo: Path,
    duration: float,
    *,
    vehroutes: Path,
    exit_edge: str,
    warnings: Path,
    ssm_pairs: Path | None = None,
) -> dict[str, Any]:
    """The ``live.csv`` row of one run from its summaries and SUMO's output files.

    Args:
        algorithm: the run's algorithm label.
        seed: the run's seed.
        interactions: the run's ``interactions.csv`` rows.
        statistics: SUMO's ``--statistic-output``.
        tripinfo: SUMO's ``--tripinfo-output``.
        duration: simulated time [s].
        vehroutes: SUMO's ``--vehroute-output`` with exit times (unfinished vehicles too).
        exit_edge: the merge's exit edge (vehicles that left it drove through the merge).
        warnings: SUMO's warnings (``--error-log``), for the emergency braking by vehicle.
        ssm_pairs: the run's ``ssm_pairs.csv`` (``None``: the TTC counts are empty).

    Raises:
        ValueError: the warnings hold another number of emergency braking events than
            the statistics (both files named): SUMO's warning text is not the one parsed.
    """
    taken = {d[k] for d in interactions for k in ("merger_id", "target_id")}
    speeds = []
    through = 0
    for veh in ET.parse(vehroutes).getroot().iter("vehicle"):
        route = veh.find("route")
        if route is None:
            continue
        edges = route.get("edges", "").split()
        exits = route.get("exitTimes", "").split()
        if exit_edge in edges[: len(exits)]:
            through += float(exits[edges.index(exit_edge)]) <= duration
    for trip in ET.parse(tripinfo).getroot().iter("tripinfo"):
        dur = float(trip.get("duration", "0"))
        if trip.get("id") not in taken and dur > 0:
            speeds.append(float(trip.get("routeLength", "0")) / dur)
    safety = ET.parse(statistics).getroot().find("safety")
    braking = int(safety.get("emergencyBraking", "0")) if safety is not None else 0
    events = emergency_braking_events(warnings)
    if len(events) != braking:
        raise ValueError(f"{warnings}: {len(events)} emergency braking warnings, but "
                         f"{statistics} counts {braking}")  # fmt: skip
    commanded = sum(int(d["commanded_car_steps"]) for d in interactions)
    overrides = sum(int(d["safety_overrides"]) for d in interactions)
    return {
        "algorithm": algorithm,
        "seed": seed,
        "interactions": len(interactions),
        "pair_collisions": sum(int(d["pair_collision"]) for d in interactions),
        "background_collisions": sum(
            len([v for v in str(d["collided_with"]).split(";") if v]) for d in interactions
        ),
        "override_share": overrides / commanded if commanded else 0.0,
        "background_mean_speed": sum(speeds) / len(speeds) if speeds else float("nan"),
        "throughput": through / duration * 3600.0,
        "emergency_braking": braking,
        "background_emergency_braking": sum(vid not in taken for vid, _ in events),
        **_ttc_counts(ssm_pairs),
    }


def _ttc_counts(ssm_pairs: Path | None) -> dict[str, Any]:
    """``ttc_under_1_5`` and ``ttc_under_3`` of a run's ``ssm_pairs.csv`` (empty if none)."""
    if ssm_pairs is None:
        return {"ttc_under_1_5": "", "ttc_under_3": ""}
    with ssm_pairs.open(newline="") as fh:
        ttc = [float(r["ttc_min"]) for r in csv.DictReader(fh)]
    return {"ttc_under_1_5": sum(t < 1.5 for t in ttc), "ttc_under_3": sum(t < 3.0 for t in ttc)}


_BRAKING = re.compile(r"^Warning: Vehicle '(?P<vid>.+)' performs emergency braking .*"
                      r"time=(?P<t>[0-9.]+?)\.?$")  # fmt: skip


def emergency_braking_events(warnings: Path) -> list[tuple[str, float]]:
    """``(vehicle id, time [s])`` of each emergency braking in SUMO's warnings file.

    SUMO (1.28) writes one line per event: ``Warning: Vehicle 'ID' performs emergency
    braking on lane 'L' with decel=D, wished=W, severity=S, time=T.``
    """
    out = []
    for line in warnings.read_text().splitlines():
        m = _BRAKING.match(line)
        if m:
            out.append((m["vid"], float(m["t"])))
    return out


def run_live(
    path: str | Path, *, out: str | None = None, progress: bool = True, force: bool = False
) -> Path:
    """Run a live experiment TOML; return the output folder (``live.csv``, ``summary.csv``).

    Finished runs whose spec is unchanged are kept (a rerun retries only missing or failed
    ones); ``force`` reruns every run (``qlk-sumo run --force``: after a change of the code).

    Raises:
        ValueError: bad TOML (file and key named), or a missing model file.
        RuntimeError: runs failed (the message names one and its log).
    """
    path = Path(path)
    cfg = LiveConfig.read(path)
    output = Path(out or cfg.output)
    if not cfg.models:
        raise ValueError(f"{path}: experiment.live.models: required (the folder of the learned "
                         f"models, e.g. an experiment run's stages/learn/models)")
    models = Path(cfg.models)
    for alg in cfg.algorithms:
        m = models / f"{'qlk' if alg == 'sumo' else alg}.json"
        if not m.is_file():
            raise ValueError(f"{path}: experiment.live.models: {m} does not exist")

    def params(scenario: str, model: str, demand: float, seed: int) -> dict[str, Any]:
        m = models / f"{'qlk' if model == 'sumo' else model}.json"
        # as given (relative to the working directory): batch.json is the same in any clone
        return {"model": m.as_posix(), "duration": cfg.duration, "safety": cfg.safety.value,
                "action": cfg.action.value, "levels": _live_levels(cfg.levels),
                **({"level_switch": float(ls)} if (ls := cfg.level_switch) else {})}  # fmt: skip

    specs = make_grid(seeds=cfg.seeds, scenarios=[cfg.scenario], models=cfg.algorithms,
                      demand=[1.0], params=params)  # fmt: skip
    summary = run_batch(specs, "bridge.pipeline.live:live_job", output, workers=cfg.workers,
                        resume=not force, progress=progress)  # fmt: skip
    if summary.failed:
        raise RuntimeError(f"live: {len(summary.failed)} run(s) failed, e.g. "
                           f"{summary.failed[0]} (see {output / 'runs' / summary.failed[0]})")
    table = output / "tables" / "live.csv"
    with table.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    write_atomic(output / "live.csv", csv_text(LIVE_COLUMNS, rows, extra="ignore"))
    ssm = output / "tables" / "ssm_pairs.csv"
    ssm_rows = None
    if ssm.is_file():
        with ssm.open(newline="") as fh:
            ssm_rows = list(csv.DictReader(fh))
    write_atomic(output / "summary.csv", format_summary(summarise_live(rows, ssm=ssm_rows)))
    return output


def _live_levels(rule: LevelRule) -> str:
    """The level rule a live run's spec names (``auto`` is ``online`` in live traffic)."""
    return LevelRule.ONLINE.value if rule == LevelRule.AUTO else rule.value
