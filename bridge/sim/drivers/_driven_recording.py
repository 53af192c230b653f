"""SUMO recordings in which merge pairs are driven by known ql-k drivers (ground truth).

The co-simulation bridge (:func:`bridge.sim.engine.run_cosim`, live mode) takes over merge
pairs in SUMO traffic and drives both cars with :class:`bridge.sim.drivers.QlkController`
at fixed, known levels of a given reward model; the rest of the traffic is SUMO's. The
whole traffic is recorded by the same :class:`bridge.data.record.VehicleSampler` as a plain
recording: :class:`RecordingConnection` wraps the connection the bridge steps and samples
every vehicle after each of its steps. The result goes through the same
``samples_to_tracks`` / INTERACTION layout / ``qlk-sumo extract`` path as any recording, so
weight and level recovery can be measured through a real simulator; the controlled pairs
and their true levels are returned beside it (:func:`controlled_pairs_table`), and so is the
controllers' own log of every controlled step (:func:`controlled_steps_table`: the grid
state each controller acted on and the actions it chose), the ground truth against which
extraction is checked (:mod:`bridge.data.controlled`).

With ``level_switch`` above 0 the known drivers change level during the interaction: each
car follows its own seeded level chain from its given level
(:class:`bridge.sim.drivers.LevelChain`), and the ``level_merger``/``level_target`` of
``controlled_steps.csv`` are the levels each car acted at in that step (those of
``controlled_pairs.csv`` are the levels the cars started at). At 0 the drivers keep their
levels and draw nothing more from any generator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from bridge.data.record import VehicleSampler, check_durations, track_ids
from bridge.sim.drivers._driver_models import make_factory
from bridge.sim.runinfo import CoSimSettings, step_columns

__all__ = [
    "CONTROLLED_PAIR_COLUMNS",
    "CONTROLLED_STEP_COLUMNS",
    "RecordingConnection",
    "controlled_pairs_table",
    "controlled_steps_table",
    "record_with_drivers",
]

CONTROLLED_PAIR_COLUMNS: tuple[str, ...] = (
    "interaction_id",
    "merger_track_id",
    "target_track_id",
    "merger_vehicle",
    "target_vehicle",
    "level_merger",
    "level_target",
    "start_time",
    "n_steps",
    "end_reason",
    "merger_decision",
    "target_decision",
    "collision",
)
"""Columns of ``controlled_pairs.csv`` (times [s] on the recording's clock)."""

CONTROLLED_STEP_COLUMNS: tuple[str, ...] = (
    "interaction_id",
    "time",
    "state",
    "action_merger",
    "action_target",
    "level_merger",
    "level_target",
    "on_grid",
    "off_grid",
)
"""Columns of ``controlled_steps.csv``: one row per controlled pair and step, ``time`` [s]
on the recording's clock, the grid ``state`` the controllers observed, the actions they
chose (-1 at the step control ended), the levels they acted at, and the bridge's
``on_grid``/``off_grid`` check of the transition into this step (see
:func:`bridge.sim.runinfo.step_columns`)."""


class RecordingConnection:
    """A SUMO connection that samples every vehicle after each ``step()``.

    Everything but ``step`` is delegated to the wrapped connection, so the bridge runs on
    it unchanged.

    Args:
        conn: the open connection (:class:`bridge.sim.engine.SumoConnection`).
        sampler: the sampler (its ``start`` is the recording's time 0).
        record_from: [s] simulation time from which steps are sampled.
    """

    def __init__(self, conn: Any, sampler: VehicleSampler, *, record_from: float) -> None:
        self._conn = conn
        self._sampler = sampler
        self._record_from = float(record_from)

    def step(self) -> float:
        """Advance one step, then announce new vehicles and sample (after ``record_from``)."""
        t = float(self._conn.step())
        self._sampler.announce()
        if t >= self._record_from - 1e-9:
            self._sampler.count_collisions()
            self._sampler.sample()
        return t

    def __getattr__(self, name: str) -> Any:
        return getattr(self._conn, name)


def record_with_drivers(
    conn: Any,
    frame: Any,
    driver_model: Any,
    *,
    levels: Sequence[int],
    duration: float,
    warmup: float,
    rng: np.random.Generator,
    on_new_vehicle: Callable[[Any, str], None] | None = None,
    max_gap: float = 15.0,
    level_switch: float = 0.0,
    seed: int = 0,
) -> tuple[pd.DataFrame, list[dict[str, Any]], list[tuple[Any, ...]]]:
    """Run live ql-k pair control and record all traffic.

    Args:
        conn: an open SUMO connection whose step is the driver model's game step.
        frame: the scenario's merge frame (``MergeZone``).
        driver_model: a :class:`bridge.sim.drivers.DriverModel` (``load_driver_model``).
        levels: the fixed ql-k levels of the merger and the target-lane car.
        duration: [s] recorded time after the warm-up.
        warmup: [s] simulated first (pairs may be taken over already) without recording.
        rng: the bridge's generator (action sampling).
        on_new_vehicle: called once per new vehicle (see ``VehicleSampler``).
        max_gap: [m] largest front-bumper distance of a pair the bridge takes over.
        level_switch: the drivers' probability of changing level between two steps (module
            doc), in ``[0, 1)``.
        seed: the seed of the cars' level chains (with each pair's id and car).

    Returns:
        ``(samples, pairs, steps)``: the samples (``bridge.data.record.SAMPLE_COLUMNS``, time
        0 at the end of the warm-up), the bridge's summary of every controlled pair and its
        step rows (:func:`bridge.sim.runinfo.step_columns` of ``driver_model.n_levels``).

    Raises:
        ValueError: bad durations, levels or ``level_switch``.
    """
    check_durations(duration, warmup)
    lv = tuple(int(k) for k in levels)
    if len(lv) != 2:
        raise ValueError(f"levels: expected 2 levels (merger, target), got {list(levels)}")
    t0 = float(conn.time())
    sampler = VehicleSampler(conn, start=t0 + warmup, on_new_vehicle=on_new_vehicle)
    sampler.announce()
    if warmup == 0:
        sampler.sample()
    proxy = RecordingConnection(conn, sampler, record_from=t0 + warmup)
    factory = make_factory(driver_model, fixed_levels=(lv[0], lv[1]), action="sample",
                           seed=seed, level_chain=level_switch)
    from bridge.sim.engine import run_cosim  # the engine runs the drivers: imported late

    settings = CoSimSettings(
        run_id="record",
        algorithm=driver_model.algorithm,
        mode="live",
        end_time=t0 + warmup + duration,
        live_max_gap=max_gap,
        safety=False,  # ground truth: every controlled step is the known drivers' own
    )
    result = run_cosim(
        proxy,  # type: ignore[arg-type]
        frame,
        driver_model.merge,
        factory=factory,
        settings=settings,
        rng=rng,
        n_levels=driver_model.n_levels,
    )
    return sampler.frame(), list(result.interactions), list(result.step_rows)


def controlled_pairs_table(
    samples: pd.DataFrame, pairs: Sequence[dict[str, Any]], *, warmup: float
) -> pd.DataFrame:
    """The controlled pairs with the track ids the recording gives their cars.

    Args:
        samples: the recording's samples (track ids as in ``samples_to_tracks``).
        pairs: the bridge's pair summaries (``record_with_drivers``).
        warmup: [s] the warm-up (the bridge's times are shifted to the recording's clock).

    Returns:
        Columns :data:`CONTROLLED_PAIR_COLUMNS`; a car never sampled has track id -1.
    """
    ids = track_ids(samples)
    rows = []
    for p in pairs:
        rows.append(
            {
                "interaction_id": p["interaction_id"],
                "merger_track_id": ids.get(str(p["merger_id"]), -1),
                "target_track_id": ids.get(str(p["target_id"]), -1),
                "merger_vehicle": p["merger_id"],
                "target_vehicle": p["target_id"],
                "level_merger": p["level_merger"],
                "level_target": p["level_target"],
                "start_time": round(float(p["start_time"]) - warmup, 6),
                "n_steps": p["n_steps"],
                "end_reason": p["end_reason"],
                "merger_decision": p["merger_decision"],
                "target_decision": p["target_decision"],
                "collision": p["collision"],
            }
        )
    return pd.DataFrame(rows, columns=list(CONTROLLED_PAIR_COLUMNS))


def controlled_steps_table(
    step_rows: Sequence[tuple[Any, ...]], n_levels: int, *, warmup: float
) -> pd.DataFrame:
    """The controllers' own log of every controlled step (:data:`CONTROLLED_STEP_COLUMNS`).

    Args:
        step_rows: the bridge's step rows (``record_with_drivers``).
        n_levels: the driver model's number of level columns.
        warmup: [s] the warm-up (times are shifted to the recording's clock).

    Returns:
        One row per pair and step, sorted by interaction and time.
    """
    cols = step_columns(n_levels)
    steps = pd.DataFrame.from_records(list(step_rows), columns=list(cols))
    m = steps[steps["role"] == "merger"].set_index(["interaction_id", "time"])
    t = steps[steps["role"] == "target"].set_index(["interaction_id", "time"])
    out = pd.DataFrame(
        {
            "state": m["state"],
            "action_merger": m["action"],
            "action_target": t["action"],
            "level_merger": m["level"],
            "level_target": t["level"],
            "on_grid": m["on_grid"],
            "off_grid": m["off_grid"],
        }
    ).reset_index()
    out["time"] = (out["time"].astype(float) - float(warmup)).round(6)
    out = out.sort_values(["interaction_id", "time"], kind="stable").reset_index(drop=True)
    return out[list(CONTROLLED_STEP_COLUMNS)]
