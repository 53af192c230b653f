"""The synthetic-agent experiment of the paper (Tian, Tomizuka and Sun, IROS 2021, Sec. V).

Ground-truth agents are ql-k agents with hand-set rewards and random levels drawn from
the level set K; they play ``n_interactions`` interactions from random initial states.
From these demonstrations the weights are learned ``n_trials`` times (each trial from its
own random initial weights) by ql-k IRL and the two baselines (:mod:`qlk.fit`). The
function :func:`run_synth` is pure: it returns the data; :mod:`qlk.synth_report` writes
the CSV files and figures.

Default setups (:func:`default_synth_config`), chosen so that one game's full default
experiment runs within minutes on two cores:

* Pac-Man: the 12-cell, 3-dot layout :data:`SYNTH_PACMAN_LAYOUT` (1152 states); the
  7056-state default layout of :mod:`qlk.games.pacman` works too (``game_config``) but a
  fit there takes a few seconds per evaluation.
* Merge: a 24 x 4 x 24 x 3 x 3 grid (20736 states, ``dx = 1.5 m``, ``v`` in {0, 3, 6}
  m/s, x from -30 m to 4.5 m, 6 x 3 actions). The paper's 250k-state grid is the
  performance work's (``game_config`` accepts any :class:`~qlk.games.merge.MergeConfig`
  fields).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qlk.demonstration import Demonstration, sample_demonstration
from qlk.fit import ALGORITHMS, fit
from qlk.games import make_game
from qlk.games.merge import MergeGame, recovery_weights
from qlk.games.pacman import PacmanGame
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.metrics import weight_recovery
from qlk.objective import objective

__all__ = [
    "SYNTH_PACMAN_LAYOUT",
    "SynthConfig",
    "SynthResult",
    "default_synth_config",
    "random_initial_state",
    "run_synth",
    "summary",
]

SYNTH_PACMAN_LAYOUT = """\
#######
#.   .#
# ### #
#P . G#
#######
"""

_DEFAULTS: dict[str, dict[str, Any]] = {
    "pacman": {
        "game_config": {"layout": SYNTH_PACMAN_LAYOUT, "gamma": 0.8, "name": "pacman"},
        # pac-man: safety, proximity, winning; ghost: closeness, proximity, dots_left
        "true_weights": ((1.0, 2.0, 3.0), (3.0, -1.0, 1.0)),
        "rationality": 3.0,
        "max_steps": 20,
        "max_iter": 60,
        "restarts": 3,
        "screen_iter": 8,
    },
    "merge": {
        "game_config": {
            "n_x1": 24, "n_y1": 4, "n_x2": 24, "n_v1": 3, "n_v2": 3, "x1_min": -30.0,
            "x2_min": -30.0, "v_max": 6.0, "accelerations": [-6.0, 0.0, 6.0], "d_safe": 6.0,
            "gamma": 0.9, "name": "merge",
        },
        # car 1 and car 2: progress, comfort, safety
        "true_weights": ((2.0, -1.0, 6.0), (1.0, -2.0, 6.0)),
        "rationality": 5.0,
        # 40 steps (about 28 on average before a terminal state): with 20 steps the level
        # posterior at the *true* weights reaches only 0.72-0.83 MAP accuracy (4 seeds),
        # with 40 steps 0.80-0.87 (measured with the ground-truth hierarchy, lambda 5)
        "max_steps": 40,
        "start_gap": 12.0,
        # slow directions in the merge objective (the scale of the safety weights) and
        # local optima: more and longer screened restarts, more iterations
        "max_iter": 100,
        "restarts": 5,
        "screen_iter": 20,
    },
}


@dataclass(frozen=True, kw_only=True)
class SynthConfig:
    """Settings of one synthetic experiment (validated on construction)."""

    game: str = "pacman"
    """``"pacman"`` or ``"merge"``."""
    game_config: Mapping[str, Any] = field(default_factory=dict)
    """Keywords of :func:`qlk.games.make_game` (empty: the game's synth default)."""
    true_weights: tuple[tuple[float, ...], ...] = ()
    """Ground-truth weights per agent (empty: the game's default). Merge with
    ``crash_feature`` in ``game_config``: three weights per car get the fixed
    ``crash_weight``, or 0 if it is learned (the 3-feature game's agents); give four for a
    price of their own."""
    n_interactions: int = 30
    """Number of demonstrated interactions (the paper: 30)."""
    n_trials: int = 3
    """Learning trials (random restarts) per algorithm."""
    max_iter: int = -1
    """Maximum optimiser iterations per fit (negative: the game's default, 60 for Pac-Man,
    100 for merge)."""
    levels: tuple[int, ...] = (0, 1, 2)
    """Level set K of the ground truth and of ql-k IRL."""
    rationality: float = 0.0
    """lambda of all agents (0: the game's default)."""
    max_steps: int = 0
    """Maximum steps per interaction (0: the game's default)."""
    algorithms: tuple[str, ...] = ALGORITHMS
    """Algorithms to run."""
    method: str = "lbfgs"
    """Optimiser (``"lbfgs"`` or ``"gd"``)."""
    learning_rate: float = 0.5
    """Gradient-ascent step (``method="gd"``)."""
    backend: str = "fast"
    """Bellman backend (:func:`qlk.backends.get_backend`)."""
    tol: float = 1e-8
    """Value-iteration tolerance."""
    seed: int = 0
    """Seed of the one random generator of the experiment."""
    restarts: int = 0
    """Random starts per trial and algorithm (0: the game's default, 3 for Pac-Man, 5 for
    merge); each is run for ``screen_iter`` iterations and the one with the highest
    regularised objective (the learner's own criterion, no ground truth) is then run to
    ``max_iter``. 1 = a single start."""
    screen_iter: int = -1
    """Iterations of the screening runs (negative: the game's default, 8 / 20)."""
    start_gap: float = -1.0
    """Merge: maximal initial distance between the cars [m] (0: anywhere; negative: the
    game's default)."""

    def __post_init__(self) -> None:
        if self.game not in _DEFAULTS:
            raise ValueError(f"game: expected one of {sorted(_DEFAULTS)}, got {self.game!r}")
        for name in ("n_interactions", "n_trials"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        if int(self.restarts) < 0:
            raise ValueError(f"restarts: expected >= 1 (0: default), got {self.restarts}")
        if int(self.max_steps) < 0:
            raise ValueError(f"max_steps: expected >= 0, got {self.max_steps}")
        if not self.rationality >= 0:
            raise ValueError(f"rationality: expected >= 0, got {self.rationality}")
        bad = [a for a in self.algorithms if a not in ALGORITHMS]
        if bad or not self.algorithms:
            raise ValueError(
                f"algorithms: expected a subset of {ALGORITHMS}, got {self.algorithms}"
            )
        if self.method not in ("lbfgs", "gd"):
            raise ValueError(f"method: expected 'lbfgs' or 'gd', got {self.method!r}")
        levels = tuple(int(k) for k in self.levels)
        if not levels or min(levels) < 0 or len(set(levels)) != len(levels):
            raise ValueError(f"levels: expected distinct non-negative ints, got {self.levels}")
        object.__setattr__(self, "levels", tuple(sorted(levels)))
        d = _DEFAULTS[self.game]
        object.__setattr__(self, "game_config", dict(self.game_config or d["game_config"]))
        tw = tuple(tuple(float(x) for x in w) for w in (self.true_weights or d["true_weights"]))
        if self.game == "merge" and self.game_config.get("crash_feature"):
            pad = float(self.game_config.get("crash_weight") or 0.0)  # fixed, or learned: 0
            tw = tuple(w + (pad,) if len(w) == 3 else w for w in tw)
        object.__setattr__(self, "true_weights", tw)
        object.__setattr__(self, "rationality", float(self.rationality or d["rationality"]))
        object.__setattr__(self, "max_steps", int(self.max_steps or d["max_steps"]))
        for name in ("max_iter", "screen_iter"):
            if int(getattr(self, name)) < 0:
                object.__setattr__(self, name, int(d[name]))
        object.__setattr__(self, "restarts", int(self.restarts or d["restarts"]))
        gap = float(self.start_gap)
        object.__setattr__(self, "start_gap", d.get("start_gap", 0.0) if gap < 0 else gap)


def default_synth_config(game: str, **overrides: Any) -> SynthConfig:
    """The default experiment for ``game`` with keyword overrides."""
    return SynthConfig(game=game, **overrides)


@dataclass(frozen=True, eq=False)
class SynthResult:
    """Everything the experiment measured (plain data; see :mod:`qlk.synth_report`)."""

    config: SynthConfig
    """The configuration."""
    weight_names: tuple[str, ...]
    """Column names of the flat weights, ``"<agent>.<feature>"``."""
    true_theta: np.ndarray
    """Ground-truth flat weights ``[W]``."""
    true_levels: np.ndarray
    """``true_levels[d, i]``: level of agent ``i`` in interaction ``d``."""
    demos: tuple[Demonstration, ...]
    """The demonstrations."""
    gt_loglik: float
    """Marginal log-likelihood (uniform level prior) of the demos at the true weights."""
    gt_loglik_true_levels: float
    """Plain log-likelihood (eq. 1) at the true weights and the true levels."""
    history: tuple[dict[str, Any], ...]
    """Rows: algorithm, trial, iteration, objective, loglik, one column per weight."""
    recovery: tuple[dict[str, Any], ...]
    """Rows: algorithm, trial, ``pcc``/``scc`` (over all agents' weights, each agent's
    weights scaled to unit norm first, as the paper's figures normalise; merge: over the
    three original features, a crash price left out), ``pcc_raw``/
    ``scc_raw`` (unscaled), per-agent ``pcc_agent<i>``/``scc_agent<i>``, final loglik, gt
    loglik, relative loglik gap, level accuracy (ql-k only), iterations, converged."""
    confusion: np.ndarray
    """``confusion[trial, true k, MAP k]`` of ql-k IRL (counts over interactions x agents)."""
    gt_confusion: np.ndarray
    """``gt_confusion[true k, MAP k]`` of the level posterior at the *true* weights: the
    best any learner can do with these demonstrations (levels that are not identifiable
    from the data are confused here too)."""

    @property
    def gt_level_accuracy(self) -> float:
        """MAP level accuracy of the posterior at the true weights."""
        return float(np.trace(self.gt_confusion) / max(self.gt_confusion.sum(), 1))


def random_initial_state(
    game: MergeGame | PacmanGame, rng: np.random.Generator, *, max_gap: float = 0.0
) -> int:
    """A random non-terminal start.

    Pac-Man: pac-man and the ghost on distinct free cells at L1 distance >= 2, pac-man
    not on a dot, all dots uneaten. Merge: car 1 in the centre of the ending lane at
    least one cell upstream of the lane end, car 2 upstream of its exit cell and, if
    ``max_gap > 0``, within ``max_gap`` [m] of car 1 (so that the cars interact), random
    speed levels, no collision.
    """
    g = game.game
    for _ in range(10_000):
        if isinstance(game, PacmanGame):
            free = game.layout.free_cells
            p, q = rng.choice(len(free), size=2, replace=False)
            pc, gc = free[int(p)], free[int(q)]
            if pc in game.layout.dots or abs(pc[0] - gc[0]) + abs(pc[1] - gc[1]) < 2:
                continue
            s = game.state_index(pc, gc, 2 ** len(game.layout.dots) - 1)
        else:
            cfg = game.config
            end_cell = int(np.floor((cfg.lane_end - cfg.x1_min) / cfg.dx1))
            c1 = int(rng.integers(0, max(end_cell - 1, 1)))
            c2 = int(rng.integers(0, cfg.n_x2 - 1))
            x1 = cfg.x1_min + c1 * cfg.dx1
            x2 = cfg.x2_min + c2 * cfg.dx2
            if max_gap > 0 and abs(x1 - x2) > max_gap:
                continue
            s = int(game.grid.cell_index(c1, 0, c2, int(rng.integers(cfg.n_v1)),
                                         int(rng.integers(cfg.n_v2))))  # fmt: skip
        if not g.terminal[s]:
            return int(s)
    raise RuntimeError("random_initial_state: no non-terminal start found")


def _weight_names(game: Any) -> tuple[str, ...]:
    return tuple(
        f"{a}.{f}" for a, names in zip(game.agent_names, game.feature_names) for f in names
    )


def run_synth(config: SynthConfig, *, progress: bool = False) -> SynthResult:
    """Run the synthetic-agent experiment (see the module docstring).

    Args:
        config: the experiment.
        progress: show a tqdm progress bar over all optimiser iterations.

    Returns:
        The :class:`SynthResult`. Same config (seed) -> identical result.
    """
    rng = np.random.default_rng(config.seed)
    wrapper = make_game(config.game, **dict(config.game_config))
    game = wrapper.game
    true_theta = game.join_weights([np.array(w) for w in config.true_weights])
    settings = QLKSettings(
        levels=config.levels, rationality=config.rationality, backend=config.backend,
        tol=config.tol,
    )  # fmt: skip
    truth = solve_hierarchy(game, true_theta, settings, gradients=False)
    true_levels, demos = _demonstrations(config, wrapper, truth, rng)
    gt = objective(game, true_theta, demos, settings, gradients=False, warm=truth)
    gt_confusion, gt_true = _ground_truth_scores(config, game, truth, true_levels, demos, gt)
    names = _weight_names(game)
    history: list[dict[str, Any]] = []
    recovery: list[dict[str, Any]] = []
    levels = config.levels
    confusion = np.zeros((config.n_trials, len(levels), len(levels)), dtype=np.int64)
    bar = _progress_bar(config) if progress else None
    try:
        for trial in range(config.n_trials):
            inits = [rng.standard_normal(game.n_weights) for _ in range(config.restarts)]
            for alg in config.algorithms:
                rows, model = _fit_trial(
                    alg, trial, inits, wrapper, demos, rng, settings, config, names, bar
                )
                history.extend(rows)
                recovery.append(_recovery_row(alg, trial, model, config, true_theta,
                                              true_levels, gt.marginal_loglik, confusion))
    finally:
        if bar is not None:
            bar.close()
    return SynthResult(
        config=config,
        weight_names=names,
        true_theta=true_theta,
        true_levels=true_levels,
        demos=tuple(demos),
        gt_loglik=float(gt.marginal_loglik),
        gt_loglik_true_levels=gt_true,
        history=tuple(history),
        recovery=tuple(recovery),
        confusion=confusion,
        gt_confusion=gt_confusion,
    )


def _demonstrations(
    config: SynthConfig, wrapper: Any, truth: Any, rng: np.random.Generator
) -> tuple[np.ndarray, list[Demonstration]]:
    """The true levels ``[d, i]`` and one demonstration per interaction, drawn from ``rng``."""
    game = wrapper.game
    levels = np.array(config.levels)
    true_levels = levels[rng.integers(len(levels), size=(config.n_interactions, game.n_agents))]
    demos = []
    for d in range(config.n_interactions):
        start = random_initial_state(wrapper, rng, max_gap=config.start_gap)
        demos.append(sample_demonstration(
            game, truth, true_levels[d], start=start, max_steps=config.max_steps, rng=rng,
            name=f"synth-{d}",
        ))  # fmt: skip
    return true_levels, demos


def _ground_truth_scores(
    config: SynthConfig,
    game: Any,
    truth: Any,
    true_levels: np.ndarray,
    demos: list[Demonstration],
    gt: Any,
) -> tuple[np.ndarray, float]:
    """The true weights' level confusion and log-likelihood at the true levels."""
    levels = config.levels
    gt_confusion = np.zeros((len(levels), len(levels)), dtype=np.int64)
    gt_map = gt.posterior.argmax(axis=2)  # [d, i] index into K
    for t_k, m_k in zip(true_levels.ravel(), gt_map.ravel()):
        gt_confusion[list(config.levels).index(int(t_k)), int(m_k)] += 1
    gt_true = 0.0
    for d, demo in enumerate(demos):
        for i in range(game.n_agents):
            s, a = demo.states[:-1], demo.actions[:, i]
            gt_true += float(np.log(truth.pi[i][int(true_levels[d, i])][s, a]).sum())
    return gt_confusion, gt_true


def _progress_bar(config: SynthConfig) -> Any:
    """A tqdm bar over every optimiser iteration of the experiment (off without a TTY)."""
    from tqdm import tqdm

    per_fit = config.max_iter + (config.restarts * config.screen_iter
                                 if config.restarts > 1 else 0)  # fmt: skip
    total = config.n_trials * len(config.algorithms) * per_fit
    return tqdm(total=total, desc=f"synth {config.game}", unit="it", disable=None)


def _fit_trial(
    alg: str,
    trial: int,
    inits: list[np.ndarray],
    wrapper: Any,
    demos: list[Demonstration],
    rng: np.random.Generator,
    settings: QLKSettings,
    config: SynthConfig,
    names: tuple[str, ...],
    bar: Any,
) -> tuple[list[dict[str, Any]], Any]:
    """One algorithm's fit of one trial, from the start that screening prefers.

    Returns:
        ``(history rows, learned model)``.
    """
    rows: list[dict[str, Any]] = []
    init = inits[0]
    if config.restarts > 1:  # screening: keep the start the learner itself prefers
        screened = [
            fit(alg, wrapper, demos, rng=rng, settings=settings, init=x,
                max_iter=config.screen_iter, method=config.method,  # type: ignore[arg-type]
                learning_rate=config.learning_rate).history["regularised"][-1]
            for x in inits
        ]  # fmt: skip
        init = inits[int(np.argmax(screened))]
        if bar is not None:
            bar.update(config.restarts * config.screen_iter)

    def on_record(rec: Any) -> None:
        row = {"algorithm": alg, "trial": trial, "iteration": rec.iteration,
               "objective": rec.objective, "loglik": rec.marginal_loglik}  # fmt: skip
        row.update({n: float(x) for n, x in zip(names, rec.theta)})
        rows.append(row)
        if bar is not None and rec.iteration > 0:
            bar.update(1)

    model = fit(
        alg, wrapper, demos, rng=rng, settings=settings, init=init,
        max_iter=config.max_iter, method=config.method,  # type: ignore[arg-type]
        learning_rate=config.learning_rate, callback=on_record,
    )  # fmt: skip
    if bar is not None:
        bar.update(max(config.max_iter - (len(rows) - 1), 0))
    return rows, model

def _recovery_row(
    alg: str,
    trial: int,
    model: Any,
    config: SynthConfig,
    true_theta: np.ndarray,
    true_levels: np.ndarray,
    gt_loglik: float,
    confusion: np.ndarray,
) -> dict[str, Any]:
    true_w = [np.array(w) for w in config.true_weights]
    learned = [np.array(w) for w in model.weights]
    if config.game == "merge":  # recovery over the original features, no crash price
        true_w = recovery_weights(true_w)
        learned = recovery_weights(learned, model.feature_names or None)
    final = float(model.history["marginal_loglik"][-1])
    row: dict[str, Any] = {"algorithm": alg, "trial": trial, **weight_recovery(learned, true_w)}
    row.update(
        final_loglik=final,
        gt_loglik=gt_loglik,
        loglik_gap=(final - gt_loglik) / abs(gt_loglik),
        level_accuracy=float("nan"),
        iterations=len(model.history["objective"]) - 1,
        converged=bool(model.extra.get("converged", False)),
    )
    if alg == "qlk":
        post = np.asarray(model.posteriors)  # [d, i, k]
        map_k = np.asarray(model.levels)[post.argmax(axis=2)]
        row["level_accuracy"] = float(np.mean(map_k == true_levels))
        lv = list(model.levels)
        for t, m in zip(true_levels.ravel(), map_k.ravel()):
            confusion[trial, lv.index(int(t)), lv.index(int(m))] += 1
    return row


def summary(result: SynthResult) -> list[dict[str, Any]]:
    """Per algorithm: mean PCC, SCC, level accuracy and log-likelihood gap over trials."""
    out = []
    for alg in result.config.algorithms:
        rows = [r for r in result.recovery if r["algorithm"] == alg]
        out.append({
            "algorithm": alg,
            "pcc": float(np.mean([r["pcc"] for r in rows])),
            "scc": float(np.mean([r["scc"] for r in rows])),
            "level_accuracy": float(np.mean([r["level_accuracy"] for r in rows])),
            "final_loglik": float(np.mean([r["final_loglik"] for r in rows])),
            "gt_loglik": result.gt_loglik,
            "loglik_gap": float(np.mean([r["loglik_gap"] for r in rows])),
            "gt_level_accuracy": result.gt_level_accuracy,
        })  # fmt: skip
    return out

