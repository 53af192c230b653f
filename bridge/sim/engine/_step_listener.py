"""Learned drivers in a simulation the user owns: a traci / libsumo step listener.

:class:`LearnedDrivers` runs the co-simulation engine (:class:`bridge.sim.engine.CoSimEngine`,
live mode) inside the user's own SUMO loop. Attach it with ``traci.addStepListener(drivers)``
(or ``libsumo.addStepListener``), or call ``drivers.step()`` after every
``simulationStep()``. At every step it finds the merge pairs that formed at the lane drop
(:mod:`._merge_pairs`), takes them over, drives them with the learned model, and gives
them back to SUMO when their interaction ends; :meth:`LearnedDrivers.write` writes the
same ``steps.csv``, ``interactions.csv`` and ``run.json`` as ``qlk-sumo simulate``.

What it leaves alone: every car it has not taken over (and never the ids in ``exclude``),
the user's subscriptions (it only calls getters and the setters of the cars it drives), and
the simulation itself (it never steps, loads or closes it). A released car gets back the
speed mode, lane-change mode and lateral dynamics it had at take-over; while driven, its
speed and lateral position are the learned driver's. It refuses a simulation whose step
length differs from the model's, and one without the sublane model (the merger's lateral
cells are driven by ``changeSublane``).
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from traci.step import StepListener  # pure Python; the class libsumo's listeners use too

from bridge.sim.drivers._driver_models import DriverModel, load_driver_model, make_factory
from bridge.sim.engine._cosim_engine import CoSimEngine
from bridge.sim.engine._run_logs import write_run
from bridge.sim.engine._sumo_connection import SumoConnection, attach
from bridge.sim.runinfo import CoSimResult, CoSimSettings

__all__ = ["LearnedDrivers", "merge_frame_of"]


def merge_frame_of(frame: Any) -> Any:
    """The merge frame from a frame object, a ``.net.xml`` path or a shipped scenario name."""
    if hasattr(frame, "to_merge_frame"):
        return frame
    import sumo_scenarios

    if isinstance(frame, str | Path) and str(frame).endswith(".net.xml"):
        if not Path(frame).is_file():
            raise FileNotFoundError(f"frame: {frame} does not exist")
        return sumo_scenarios.merge_zone(frame)
    if isinstance(frame, str):
        return sumo_scenarios.get(frame).merge_zone()
    raise TypeError(
        f"frame: expected a merge frame, a .net.xml path or a scenario name, got {frame!r}"
    )


class LearnedDrivers(StepListener):  # type: ignore[misc]
    """Learned drivers that take over merge pairs in the user's running SUMO simulation.

    Args:
        model: a learned model (JSON path, ``qlk.model.LearnedModel`` or
            :class:`bridge.sim.drivers.DriverModel`).
        frame: the network's merge frame (``sumo_scenarios.merge_zone(net)``), a
            ``.net.xml`` path or a shipped scenario name.
        sumo: the running simulation: the ``traci`` module, a ``traci.Connection`` or the
            ``libsumo`` module (start SUMO first).
        seed: seed (or generator) of the drivers' random choices.
        levels: ``"prior"``, ``"fixed"``, ``"common"``, ``"online"`` or ``"belief"``
            (:func:`bridge.sim.drivers.make_factory`).
        action: ``"sample"`` or ``"argmax"``.
        fixed_levels: level of the merger and of the target car (default: the model's
            most frequent training level of each).
        level_switch: probability that the other car's level changes between steps, in
            the ``online``/``belief`` drivers' beliefs (0: the paper's fixed level).
        exclude: ids never taken over, or a predicate on the id (e.g. the user's own cars).
        max_pairs: most pairs taken over.
        max_gap: largest front-bumper distance [m] of a new pair.
        max_steps: steps after which a pair is released in any case.
        release_after: steps the merge must be complete before release.
        neighbour_radius: background cars within this distance [m] are logged and checked.
        run_id: run id of the log rows.
        backend: Bellman backend that solves the model (``fast`` or ``reference``).

    Raises:
        ValueError: the simulation's step length is not the model's, it runs without the
            sublane model, or a bad option (message names it).
        SumoError: no simulation is running on ``sumo``.
    """

    def __init__(
        self,
        model: Any,
        frame: Any,
        sumo: Any,
        *,
        seed: int | np.random.Generator = 0,
        levels: str = "fixed",
        action: str = "sample",
        fixed_levels: tuple[int, int] | None = None,
        level_switch: float = 0.0,
        exclude: Collection[str] | Callable[[str], bool] = (),
        max_pairs: int = 1_000_000,
        max_gap: float = 15.0,
        max_steps: int = 120,
        release_after: int = 4,
        neighbour_radius: float = 30.0,
        run_id: str = "learned",
        backend: str = "fast",
    ) -> None:
        self.conn: SumoConnection = attach(sumo)
        self.model_path = str(Path(model).resolve()) if isinstance(model, str | Path) else None
        self.driver: DriverModel = (
            model if isinstance(model, DriverModel) else load_driver_model(model, backend=backend)
        )
        cfg = self.driver.merge.config
        dt = self.conn.step_length()
        if abs(dt - cfg.step) > 1e-9:
            raise ValueError(
                f"step length: the simulation runs {dt} s steps, the model "
                f"{self.model_path or self.driver.model.algorithm} was learned with {cfg.step} s "
                f"steps: start SUMO with --step-length {cfg.step}"
            )
        _check_sublane(self.conn)
        self.seed = seed if isinstance(seed, int) else None
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.settings = CoSimSettings(
            run_id=run_id, algorithm=self.driver.label, mode="live",
            release_after=release_after, neighbour_radius=neighbour_radius,
            live_max_gap=max_gap, live_max_steps=max_steps, live_max_pairs=max_pairs,
        )  # fmt: skip
        if callable(exclude):
            never: Callable[[str], bool] | None = exclude
        else:
            ids = frozenset(exclude)
            never = ids.__contains__ if ids else None
        level_seed = seed if isinstance(seed, int) else int(self.rng.integers(2**31))
        factory = make_factory(
            self.driver, levels=levels, action=action, fixed_levels=fixed_levels,
            seed=level_seed, level_switch=level_switch,
        )
        self.options = {"levels": levels, "action": action, "fixed_levels": fixed_levels,
                        "level_switch": level_switch}  # fmt: skip
        self.engine = CoSimEngine(
            self.conn, merge_frame_of(frame), self.driver.merge, factory=factory,
            settings=self.settings, rng=self.rng, n_levels=self.driver.n_levels,
            restore=True, exclude=never,
        )  # fmt: skip
        self.n_steps = 0
        self._last_t: float | None = None
        self._closed = False

    def step(self, t: float = 0) -> bool:
        """Drive the learned pairs for the step that follows (call once per SUMO step).

        ``t`` is what traci passes to a step listener (ignored: the engine reads SUMO's
        time). A second call at the same SUMO time does nothing.

        Returns:
            ``True`` while attached (traci keeps the listener), ``False`` after
            :meth:`close`.
        """
        if self._closed:
            return False
        now = self.conn.time()
        if self._last_t is not None and abs(now - self._last_t) < 1e-9:
            return True
        self._last_t = now
        self.engine.step(now)
        self.n_steps += 1
        return True

    @property
    def controlled(self) -> dict[str, tuple[str, str]]:
        """Pairs driven now: interaction id -> (merger id, target id)."""
        return {pid: (a.merger.vid, a.target.vid) for pid, a in self.engine.active.items()}

    @property
    def result(self) -> CoSimResult:
        """The log so far (pairs still driven are summarised as ``end_of_run``)."""
        return self.engine.result(self.n_steps)

    @property
    def interactions(self) -> list[dict[str, Any]]:
        """One summary per pair taken over so far (the rows of ``interactions.csv``)."""
        return self.result.interactions

    def close(self) -> None:
        """Give every driven pair back to SUMO and stop taking over (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.engine.release_all()
        except self.conn.exceptions:  # the simulation is already gone: nothing to give back
            pass

    def cleanUp(self) -> None:  # noqa: N802 - traci's name
        """Called by traci / libsumo when the listener is removed or SUMO is closed."""
        self.close()

    def write(self, out_dir: str | Path, *, config: dict[str, Any] | None = None) -> list[Path]:
        """Write ``steps.csv``, ``interactions.csv`` and ``run.json`` (as ``simulate`` does).

        Returns:
            The written paths.
        """
        meta = {
            "run_id": self.settings.run_id, "seed": self.seed, "connection": self.conn.kind,
            "settings": self.settings.to_dict(), "merge_config": asdict(self.driver.merge.config),
            "source": "LearnedDrivers", "model": self.model_path,
            "model_algorithm": self.driver.model.algorithm, "levels": list(self.driver.levels),
            "options": dict(self.options), **(config or {}),
        }  # fmt: skip
        return write_run(out_dir, self.result, meta)


def _check_sublane(conn: SumoConnection) -> None:
    getter = getattr(conn.simulation, "getOption", None)
    if getter is None:
        return
    try:
        res = float(getter("lateral-resolution"))
    except Exception:  # noqa: BLE001 - an older SUMO without the option: nothing to check
        return
    if not res > 0:
        raise ValueError(
            "lateral-resolution: learned drivers need SUMO's sublane model; start SUMO with "
            "--lateral-resolution 0.8"
        )
