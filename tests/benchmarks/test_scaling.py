"""The scaling figures of ``make bench`` (benchmarks.__main__)."""

import math

import pytest

from benchmarks.__main__ import _scale_row, growth_exponent


def _rows(axis: str, sizes: list[int], seconds: list[float]) -> list[dict]:
    out = []
    for n, t in zip(sizes, seconds, strict=True):
        r = {"n_states": n if axis == "states" else 1000, "seconds_median": t, "seconds": [t]}
        r["n_joint_actions"] = 50 if axis == "states" else n
        out.append(_scale_row(axis, "adjoint", r))
    return out


def test_growth_exponent_is_the_largest_local_log_log_slope():
    sizes = [10, 100, 1000]
    assert growth_exponent(_rows("states", sizes, [1.0, 10.0, 100.0]), "states", "adjoint") == (
        pytest.approx(1.0)
    )
    # sub-linear at first (fixed costs), then quadratic: the quadratic step is reported
    mixed = _rows("states", sizes, [5.0, 10.0, 1000.0])
    assert growth_exponent(mixed, "states", "adjoint") == pytest.approx(2.0)
    acts = _rows("joint_actions", [18, 162], [1.0, 3.0])
    assert growth_exponent(acts, "joint_actions", "adjoint") == pytest.approx(
        math.log(3.0) / math.log(9.0)
    )
    # other axes and modes are not mixed in
    assert math.isnan(growth_exponent(acts, "states", "adjoint"))
    assert math.isnan(growth_exponent(mixed, "states", "forward"))


def test_scale_row_per_state_and_per_state_action_costs():
    (row,) = _rows("states", [250_000], [1.0])
    assert row["us_per_state"] == pytest.approx(4.0)
    assert row["ns_per_state_joint_action"] == pytest.approx(80.0)
