import numpy as np
import pytest

from qlk.games import make_game
from qlk.synth import SynthConfig, random_initial_state, run_synth, summary

TINY = """\
#####
#P.G#
# # #
#. .#
#####
"""


def _cfg(**kw):
    base = dict(
        game="pacman", game_config={"layout": TINY, "gamma": 0.8, "name": "pacman"},
        n_interactions=4, n_trials=2, max_iter=3, max_steps=6, backend="reference",
    )
    base.update(kw)
    return SynthConfig(**base)


def test_run_synth_shapes_and_determinism():
    a = run_synth(_cfg(seed=7))
    b = run_synth(_cfg(seed=7))
    assert a.history == b.history and repr(a.recovery) == repr(b.recovery)  # nan-safe
    assert len(a.recovery) == 2 * 3
    assert {r["algorithm"] for r in a.history} == {"qlk", "pr2", "lf"}
    assert set(a.weight_names) <= set(a.history[0])
    assert a.true_levels.shape == (4, 2)
    assert np.all(np.isin(a.true_levels, [0, 1, 2]))
    assert a.gt_loglik < 0 and a.gt_loglik_true_levels < 0
    qlk = [r for r in a.recovery if r["algorithm"] == "qlk"]
    assert all(0.0 <= r["level_accuracy"] <= 1.0 for r in qlk)
    assert a.confusion.shape == (2, 3, 3) and a.confusion[0].sum() == 4 * 2
    # each history ends at the model's final log-likelihood
    for r in a.recovery:
        last = [h for h in a.history if h["algorithm"] == r["algorithm"]
                and h["trial"] == r["trial"]][-1]
        assert last["loglik"] == r["final_loglik"]
    s = summary(a)
    assert [x["algorithm"] for x in s] == ["qlk", "pr2", "lf"]
    c = run_synth(_cfg(seed=8))
    assert c.history != a.history


def test_random_initial_states_are_valid():
    rng = np.random.default_rng(0)
    for name in ("pacman", "merge-small"):
        w = make_game(name)
        for _ in range(20):
            s = random_initial_state(w, rng)
            assert not w.game.terminal[s]
    mg = make_game("merge-small")
    s = random_initial_state(mg, rng)
    assert int(mg.grid.cells(s)[1]) == 0  # car 1 starts in the ending lane


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(game="tetris"), "game"),
        (dict(n_interactions=0), "n_interactions"),
        (dict(algorithms=("qlk", "bc")), "algorithms"),
        (dict(levels=(1, 1)), "levels"),
        (dict(method="adam"), "method"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        _cfg(**kw)
