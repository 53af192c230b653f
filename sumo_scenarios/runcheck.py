"""Headless run of a shipped scenario with its background traffic, and its statistics."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from types import ModuleType

from sumo_scenarios.demand import STEP, sumo_args
from sumo_scenarios.registry import Scenario

__all__ = ["RunStats", "run_scenario"]


@dataclass(frozen=True)
class RunStats:
    """Statistics of one headless run."""

    seed: int
    """SUMO ``--seed``."""
    end_s: float
    """Simulated time [s]."""
    inserted: int
    """Vehicles inserted."""
    arrived: dict[str, int]
    """Vehicles that left the network, by stream (vehicle id prefix)."""
    teleports: int
    """Teleports started."""
    collisions: int
    """Sum over steps of the number of vehicles SUMO reports as colliding."""
    mean_speed: float
    """Mean over vehicles and steps of the speed [m/s]."""
    merges: int
    """Cars that went from an ending lane to a target lane of the merge zone."""

    def __post_init__(self) -> None:
        if self.inserted < 0 or self.teleports < 0 or self.collisions < 0:
            raise ValueError("RunStats: counts must be >= 0")

    def summary(self) -> str:
        """One line of text."""
        arr = ", ".join(f"{k} {v}" for k, v in sorted(self.arrived.items()))
        return (f"seed {self.seed}: {self.end_s:.0f} s, inserted {self.inserted}, arrived "
                f"[{arr}], teleports {self.teleports}, colliding {self.collisions}, mean speed "
                f"{self.mean_speed:.2f} m/s, merges {self.merges}")


def run_scenario(
    sumo: ModuleType,
    scenario: Scenario,
    *,
    seed: int,
    end_s: float = 600.0,
    extra: tuple[str, ...] = (),
) -> RunStats:
    """Run ``scenario`` headless for ``end_s`` seconds and collect statistics.

    Args:
        sumo: The SUMO connection module (``libsumo`` or ``traci``), injected by the caller.
        scenario: The scenario (its ``.sumocfg``).
        seed: SUMO's ``--seed``.
        end_s: Simulated time [s].
        extra: More SUMO options.

    Returns:
        The run's statistics.
    """
    if not end_s > 0:
        raise ValueError(f"end_s: must be > 0 [s], got {end_s}")
    zone = scenario.merge_zone()
    ending, target = set(zone.ending_lanes), set(zone.target_lanes)
    args = sumo_args(scenario, seed=seed, extra=("--end", f"{end_s}", *extra))
    sumo.start(args)
    try:
        teleports = collisions = inserted = merges = 0
        speed_sum, speed_n = 0.0, 0
        arrived: Counter[str] = Counter()
        last_lane: dict[str, str] = {}
        n_steps = int(round(end_s / STEP))
        for _ in range(n_steps):
            sumo.simulationStep()
            teleports += sumo.simulation.getStartingTeleportNumber()
            collisions += sumo.simulation.getCollidingVehiclesNumber()
            inserted += sumo.simulation.getDepartedNumber()
            for vid in sumo.simulation.getArrivedIDList():
                arrived[vid.split(".")[0]] += 1
                last_lane.pop(vid, None)
            for vid in sumo.vehicle.getIDList():
                speed_sum += sumo.vehicle.getSpeed(vid)
                speed_n += 1
                lane = sumo.vehicle.getLaneID(vid)
                if lane in target and last_lane.get(vid) in ending:
                    merges += 1
                last_lane[vid] = lane
    finally:
        sumo.close()
    return RunStats(
        seed=seed,
        end_s=end_s,
        inserted=inserted,
        arrived=dict(arrived),
        teleports=teleports,
        collisions=collisions,
        mean_speed=speed_sum / max(speed_n, 1),
        merges=merges,
    )
