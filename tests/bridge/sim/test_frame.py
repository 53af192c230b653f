from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from bridge.sim.engine._fast_frame import FastFrame, fast_frame


def _zones(zone: Any) -> list[Any]:
    out = [zone]
    try:
        import sumo_scenarios

        sc = sumo_scenarios.get()
        if sc.net.is_file():
            out.append(sc.merge_zone())
    except (ImportError, ValueError):
        pass
    return out


def test_fast_projection_equals_the_zone_projection(zone: Any) -> None:
    rng = np.random.default_rng(0)
    for z in _zones(zone):
        ff = fast_frame(z)
        assert isinstance(ff, FastFrame)
        s_lo, s_hi = z.s_range
        pts = []
        for s, lat in zip(rng.uniform(s_lo - 20, s_hi + 20, 400), rng.uniform(-8, 12, 400)):
            pts.append(z.from_merge_frame(float(s), float(lat))[:2])
        pts.append((1e4, 1e4))  # far away: the extended end segments
        xy = np.array(pts)
        np.testing.assert_allclose(ff.project(xy), z.project(xy), rtol=0, atol=1e-9)
        s, lat, lane = ff.to_merge_frame(*pts[0])
        assert (s, lat) == pytest.approx(z.to_merge_frame(*pts[0])[:2], abs=1e-9)
