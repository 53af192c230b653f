"""The targets table and the profile's timers of ``make bench``."""

import sys
from collections import defaultdict

from benchmarks.__main__ import _targets
from benchmarks.iteration import _timers


def test_targets_are_ratios_with_their_absolute_figures(capsys):
    base = {"speedup": 2.5, "median_baseline": 0.5, "median_new": 0.2, "iterations": 10,
            "n_states": 250_000, "grad_diff": 1e-9}  # fmt: skip
    bw = {"value_fraction": 0.2, "value_sweep_bandwidth": 2e9, "copy_bandwidth_numpy": 10e9,
          "copy_bandwidth_numba": 9e9}  # fmt: skip
    mem = {"1m_adjoint": {"peak_memory_gib": 1.5, "n_states": 10**6},
           "4m": {"peak_memory_gib": 9.0, "n_states": 4 * 10**6}}  # fmt: skip
    out = _targets(base, 900.0, 300.0, {"seconds_cold": 0.33}, bw, mem)
    assert out == {
        "learner_iteration_speedup_vs_baseline": 2.5, "speedup_vs_reference": 900.0,
        "bandwidth_fraction": 0.2, "peak_memory_gib_1m": 1.5, "peak_memory_gib_4m": 9.0,
    }  # fmt: skip
    lines = {ln.split(" | ")[0].strip("| "): ln for ln in capsys.readouterr().out.splitlines()}
    assert "| met |" in lines["learner_iteration_speedup_vs_baseline"]
    assert "MISSED" in lines["bandwidth_fraction"]
    assert "MISSED" in lines["peak_memory_gib_4m"]
    assert "0.500 s baseline / 0.200 s code" in lines["learner_iteration_speedup_vs_baseline"]


def test_timers_add_up_and_restore_the_functions():
    mod = sys.modules[__name__]
    acc: dict[str, float] = defaultdict(float)
    with _timers([(__name__, "_work", "work"), ("no.such.module", "f", "x")], acc):
        assert mod._work(2) == 4
        assert mod._work is not _original
    assert mod._work is _original
    assert acc["work"] > 0.0 and "x" not in acc


def _work(x: int) -> int:
    return x * 2


_original = _work
