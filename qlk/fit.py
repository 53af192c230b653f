"""One interface for the three learning algorithms: ql-k IRL, PR2-MaxEnt and LF-MaxEnt.

``fit(algorithm, game, demonstrations, *, rng, ...)``, the one fitting entry point (also
exported as :func:`qlk.fit`), returns a
:class:`~qlk.model.LearnedModel` with the same history records for every algorithm
(per iteration: ``objective``, ``regularised``, ``marginal_loglik``, ``grad_norm``,
``weights``). All three share the features, the maximised function
``F(theta) = J(theta) / N - (l2 / 2) ||theta||^2`` (``N`` = number of transitions) and the
optimiser settings:

* ``"qlk"``: ``J`` = the expected log-likelihood over the level posterior (eq. 2); the
  core learner :func:`qlk.learner.fit_qlk`.
* ``"pr2"``: ``J`` = the plain log-likelihood with every agent at level 1 (eq. 1);
  :func:`qlk.learner.fit_qlk` with fixed levels.
* ``"lf"``: ``J`` = the LF-MaxEnt log-likelihood (:func:`qlk.baselines.lf.lf_objective`),
  maximised here with the same gradient ascent / L-BFGS-B rules as the core learner.

``level_switch`` (ql-k only) lets each agent's level change during an interaction
(:mod:`qlk.level_dynamics`): a fixed switch probability, or one learned with the weights by
the marginal log-likelihood (:mod:`qlk.markov_objective`); the model carries it.

A merge game with a fixed crash weight (:attr:`qlk.games.merge.MergeConfig.crash_weight`)
has those weights held at their value by all three (:func:`qlk.games.merge.fixed_weights`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np

from qlk.baselines.lf import lf_objective, merge_leader, pacman_leader
from qlk.baselines.pr2 import pr2_levels
from qlk.demonstration import Demonstration, validate_demonstrations
from qlk.game import Game
from qlk.games.merge import MergeGame, fixed_weights
from qlk.games.pacman import PacmanGame
from qlk.hierarchy import QLKSettings
from qlk.learner import IterationRecord, fit_qlk, maximize
from qlk.level_dynamics import resolve_level_switch
from qlk.model import LearnedModel, model_from_fit

__all__ = ["ALGORITHMS", "ALGORITHM_LABELS", "Algorithm", "default_leaders", "fit", "game_config"]

Algorithm = Literal["qlk", "pr2", "lf"]
ALGORITHMS: tuple[str, ...] = ("qlk", "pr2", "lf")
"""Names accepted by :func:`fit`."""
ALGORITHM_LABELS: dict[str, str] = {"qlk": "qlk", "pr2": "pr2-maxent", "lf": "lf-maxent"}
"""The ``algorithm`` field written into learned models."""

GameLike = Game | MergeGame | PacmanGame


def _core(game: GameLike) -> Game:
    if isinstance(game, Game):
        return game
    if isinstance(game, MergeGame | PacmanGame):
        return game.game
    raise TypeError(f"game: expected a Game, MergeGame or PacmanGame, got {type(game).__name__}")


def game_config(game: GameLike) -> dict[str, Any]:
    """Keyword arguments that rebuild ``game`` with :func:`qlk.games.make_game`.

    A bare :class:`~qlk.game.Game` has no factory config (``{}``).
    """
    if isinstance(game, MergeGame):
        cfg = dataclasses.asdict(game.config)
        cfg["accelerations"] = list(cfg["accelerations"])
        return cfg
    if isinstance(game, PacmanGame):
        lay = game.layout
        rows = []
        for r in range(lay.walls.shape[0]):
            row = []
            for c in range(lay.walls.shape[1]):
                cell = (r, c)
                row.append(
                    "#" if lay.walls[r, c] else "P" if cell == lay.pacman
                    else "G" if cell == lay.ghost else "." if cell in lay.dots else " "
                )  # fmt: skip
            rows.append("".join(row))
        return {"layout": "\n".join(rows) + "\n", "gamma": game.game.gamma, "name": game.game.name}
    return {}


def default_leaders(game: GameLike, demos: Sequence[Demonstration]) -> list[int]:
    """LF roles by the documented rules (:mod:`qlk.baselines.lf`).

    Merge: the car ahead at the first step leads (ties: car 2); Pac-Man: pac-man leads.

    Raises:
        ValueError: for a bare :class:`~qlk.game.Game` (pass ``leaders=`` explicitly).
    """
    if isinstance(game, MergeGame):
        out = []
        for demo in demos:
            x1, _, x2, _, _ = game.grid.decode(int(demo.states[0]))
            out.append(merge_leader(float(x1), float(x2)))
        return out
    if isinstance(game, PacmanGame):
        return [pacman_leader()] * len(demos)
    raise ValueError("leaders: no role rule for a bare Game; pass leaders= (one per demo)")


def fit(
    algorithm: Algorithm | str,
    game: GameLike,
    demonstrations: Sequence[Demonstration],
    *,
    rng: np.random.Generator,
    settings: QLKSettings | None = None,
    learning_rate: float = 0.5,
    l2: float = 0.0,
    max_iter: int = 100,
    tol_grad: float = 1e-6,
    tol_obj: float = 1e-10,
    method: Literal["gd", "lbfgs"] = "lbfgs",
    init: np.ndarray | Sequence[float] | None = None,
    leaders: Sequence[int] | None = None,
    callback: Callable[[IterationRecord], None] | None = None,
    progress: bool = False,
    extra: dict[str, Any] | None = None,
    level_switch: float | Sequence[float] | str | None = 0.0,
    level_switch_init: float = 0.1,
) -> LearnedModel:
    """Learn reward weights with one of the three algorithms.

    Args:
        algorithm: ``"qlk"``, ``"pr2"`` or ``"lf"``.
        game: the core Game or a game wrapper from :mod:`qlk.games` (needed for the LF
            role rule and for the model's ``game_config``).
        demonstrations: the demonstrations.
        rng: source of the random initial weights (standard normal, like the core).
        settings: ql-k settings (level set K, rationality, smooth max, backend, tol);
            default ``QLKSettings()``. PR2 uses its levels ``(1, ..., 1)``; LF uses only
            rationality, smooth max and tolerances.
        learning_rate: gradient-ascent step (``method="gd"``).
        l2: L2 penalty on the flat weights.
        max_iter: maximum iterations.
        tol_grad: stop when ``||dF|| <= tol_grad``.
        tol_obj: stop when the change of ``F`` is at most this.
        method: ``"gd"`` (the paper's gradient ascent) or ``"lbfgs"``.
        init: initial flat weights (default: drawn from ``rng``).
        leaders: LF only: leading agent per demonstration (default: :func:`default_leaders`).
        callback: called with every :class:`~qlk.learner.IterationRecord`.
        progress: show a tqdm progress bar.
        extra: JSON-serialisable metadata stored in the model.
        level_switch: ql-k only: the level dynamics (``0``: fixed levels; see
            :func:`qlk.level_dynamics.resolve_level_switch`).
        level_switch_init: initial value of a learned switch probability.

    Returns:
        The :class:`~qlk.model.LearnedModel` (``extra`` holds ``converged``, ``reason``
        and, for LF, the roles).

    Raises:
        ValueError: unknown algorithm, bad demonstrations, hyperparameters or level dynamics.
    """
    core, settings = _checked(algorithm, game, settings, level_switch)
    cfg = game_config(game)
    held = fixed_weights(game.config) if isinstance(game, MergeGame) else {}
    meta = dict(extra or {})
    opts: dict[str, Any] = dict(
        learning_rate=learning_rate, l2=l2, max_iter=max_iter, tol_grad=tol_grad,
        tol_obj=tol_obj, method=method, callback=callback, progress=progress,
    )  # fmt: skip
    if algorithm in ("qlk", "pr2"):
        opts.update(rng=rng, init=init, fixed_weights=held, level_switch=level_switch,
                    level_switch_init=level_switch_init)  # fmt: skip
        return _level_model(algorithm, core, demonstrations, settings, cfg, meta, opts)
    roles = list(default_leaders(game, demonstrations) if leaders is None else leaders)
    validate_demonstrations(core, demonstrations, "demonstrations")
    theta0 = core.join_weights(core.split_weights(init)) if init is not None else (
        rng.standard_normal(core.n_weights))  # fmt: skip
    records, converged, reason = maximize(
        _lf_evaluate(core, demonstrations, roles, settings), theta0,
        n_transitions=int(sum(d.n_steps for d in demonstrations)), desc="fit_lf", fixed=held,
        **opts,
    )  # fmt: skip
    meta.update(converged=converged, reason=reason, leaders=[int(x) for x in roles],
                policy="lf")  # fmt: skip
    return _lf_model(core, cfg, settings, records, meta)


def _level_model(
    algorithm: str,
    core: Game,
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    cfg: dict[str, Any],
    meta: dict[str, Any],
    opts: dict[str, Any],
) -> LearnedModel:
    """ql-k or PR2 (every agent at level 1) through :func:`qlk.learner.fit_qlk`."""
    fixed = pr2_levels(core.n_agents) if algorithm == "pr2" else None
    used = settings if fixed is None else dataclasses.replace(settings, levels=(1,))
    if fixed is not None:
        opts = {**opts, "level_switch": 0.0}  # refused before (_checked) unless off
    res = fit_qlk(core, demos, used, fixed_levels=fixed, **opts)
    meta.update(converged=bool(res.converged), reason=str(res.reason))
    return model_from_fit(
        res, core, used, algorithm=ALGORITHM_LABELS[algorithm], game_config=cfg, extra=meta
    )


def _checked(
    algorithm: str,
    game: GameLike,
    settings: QLKSettings | None,
    level_switch: float | Sequence[float] | str | None,
) -> tuple[Game, QLKSettings]:
    """The core game and the settings (``QLKSettings()`` for ``None``) of a fit.

    Raises:
        ValueError: an unknown algorithm, or level dynamics for PR2/LF.
        TypeError: not a game, or ``settings`` not a :class:`~qlk.hierarchy.QLKSettings`.
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm: expected one of {ALGORITHMS}, got {algorithm!r}")
    core = _core(game)
    settings = QLKSettings() if settings is None else settings
    if not isinstance(settings, QLKSettings):
        raise TypeError(f"settings: expected QLKSettings, got {type(settings).__name__}")
    if algorithm != "qlk" and resolve_level_switch(level_switch, core.n_agents, 2).mode != "off":
        raise ValueError(f"level_switch: algorithm {algorithm!r} has no levels that could "
                         f"switch (got {level_switch!r}); use 'qlk'")  # fmt: skip
    return core, settings


def _lf_evaluate(
    core: Game, demos: Sequence[Demonstration], roles: list[int], settings: QLKSettings
) -> Callable[[np.ndarray], tuple[float, np.ndarray, float, np.ndarray]]:
    """The LF-MaxEnt log-likelihood as the optimiser's ``evaluate`` (no level posterior)."""
    n = core.n_agents

    def evaluate(theta: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
        r = lf_objective(core, theta, demos, roles, settings, validate=False)
        assert r.grad is not None
        return r.value, r.grad, r.value, np.ones((len(demos), n, 1))

    return evaluate


def _lf_model(
    core: Game,
    cfg: dict[str, Any],
    settings: QLKSettings,
    records: list[IterationRecord],
    meta: dict[str, Any],
) -> LearnedModel:
    """The :class:`~qlk.model.LearnedModel` of an LF-MaxEnt fit from its records."""
    final = records[-1].theta
    history = {
        "objective": [r.objective for r in records],
        "regularised": [r.regularised for r in records],
        "marginal_loglik": [r.marginal_loglik for r in records],
        "grad_norm": [r.grad_norm for r in records],
        "weights": [r.theta.tolist() for r in records],
    }
    n = core.n_agents
    return LearnedModel(
        algorithm=ALGORITHM_LABELS["lf"],
        game_name=core.name,
        game_config=cfg,
        weights=tuple(tuple(float(x) for x in w) for w in core.split_weights(final)),
        rationality=settings.rationalities(n),
        levels=(1,),
        smooth=settings.smooth,
        posteriors=np.zeros((0, n, 1)),
        history=history,
        agent_names=core.agent_names,
        feature_names=core.feature_names,
        extra=meta,
    )
