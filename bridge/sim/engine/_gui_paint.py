"""What ``--gui`` shows in sumo-gui: controlled cars coloured by role and level.

:func:`paint` runs after each control step (:func:`bridge.sim.engine.run_cosim`'s
``on_step``). Every car of a controlled pair is coloured by its role, darker for a higher
inferred level (the observer's MAP level, eq. 5, or the assigned level without level
inference), and carries the vehicle parameters ``qlk.role``, ``qlk.interaction``,
``qlk.level`` (the level it drives at) and ``qlk.inferred_level`` (shown in the GUI's
vehicle parameter dialog). A released car is painted grey. Colours and parameters do not
change what SUMO simulates (the logs are the same with and without ``--gui``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["RELEASED_COLOUR", "ROLE_COLOURS", "colour_of", "paint"]

ROLE_COLOURS: dict[str, tuple[int, int, int]] = {
    "merger": (230, 40, 40),  # red
    "target": (40, 90, 230),  # blue
}
RELEASED_COLOUR = (170, 170, 170, 255)


def colour_of(role: str, level: Any) -> tuple[int, int, int, int]:
    """RGBA of a controlled car: its role's colour, 25% darker per level above 0."""
    r, g, b = ROLE_COLOURS[role]
    k = int(level) if str(level).lstrip("-").isdigit() else 0
    f = max(1.0 - 0.25 * max(k, 0), 0.25)
    return (int(r * f), int(g * f), int(b * f), 255)


def paint(engine: Any) -> None:
    """Colour and label the controlled cars of ``engine``; grey the ones it released."""
    veh = engine.conn.vehicle
    present = set(veh.getIDList())
    now: set[str] = set()
    for pid, ap in sorted(engine.active.items()):
        beliefs = ap.control.beliefs
        for i, (role, car) in enumerate((("merger", ap.merger), ("target", ap.target))):
            if car.vid not in present:
                continue
            assigned = ap.control.levels[i]
            inferred = beliefs[i].map_level if beliefs else assigned
            shown = inferred if inferred is not None else ""
            veh.setColor(car.vid, colour_of(role, shown))
            veh.setParameter(car.vid, "qlk.role", role)
            veh.setParameter(car.vid, "qlk.interaction", pid)
            veh.setParameter(car.vid, "qlk.level", "" if assigned is None else str(assigned))
            veh.setParameter(car.vid, "qlk.inferred_level", str(shown))
            now.add(car.vid)
    painted: set[str] = getattr(engine, "_painted", set())
    for vid in sorted((painted - now) & present):
        veh.setColor(vid, RELEASED_COLOUR)
        veh.setParameter(vid, "qlk.role", "released")
    engine._painted = now | (painted - present - now)
