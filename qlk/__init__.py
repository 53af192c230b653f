"""qlk: cognition-aware multi-agent inverse reinforcement learning (quantal level-k).

Tian, Tomizuka and Sun, "Learning Human Rewards by Inferring Their Latent
Intelligence Levels in Multi-Agent Games", IROS 2021. This package is pure
numpy/scipy/numba and never imports SUMO.

:func:`fit` (``fit(algorithm, game, demonstrations, *, rng, ...)``, from :mod:`qlk.fit`)
is the one fitting entry point: ql-k IRL, PR2-MaxEnt and LF-MaxEnt, each returning a
:class:`LearnedModel`. Importing it here makes ``qlk.fit`` the function; its module is
imported by name (``from qlk.fit import game_config``).
"""

from qlk.backends import Backend, LevelSolution, get_backend
from qlk.demonstration import Demonstration, sample_demonstration, validate_demonstration
from qlk.fit import ALGORITHMS, fit
from qlk.game import Game
from qlk.hierarchy import (
    Hierarchy,
    QLKSettings,
    quantal_policy,
    solve_hierarchy,
)
from qlk.inference import LevelPosterior, level_posterior
from qlk.learner import (
    FitResult,
    History,
    IterationRecord,
    maximize,
    normalize_weights,
)
from qlk.level_dynamics import MarkovLevelPosterior, markov_level_posterior
from qlk.markov_objective import markov_objective
from qlk.metrics import WeightCorrelation, log_likelihood, weight_correlation
from qlk.model import LearnedModel, load_model, model_from_fit, save_model
from qlk.objective import ObjectiveResult, objective
from qlk.smoothmax import SmoothMax, smooth_max, smooth_max_weights

__all__ = [
    "ALGORITHMS",
    "Backend",
    "Demonstration",
    "FitResult",
    "Game",
    "Hierarchy",
    "History",
    "IterationRecord",
    "LearnedModel",
    "LevelPosterior",
    "LevelSolution",
    "MarkovLevelPosterior",
    "ObjectiveResult",
    "QLKSettings",
    "SmoothMax",
    "WeightCorrelation",
    "fit",
    "get_backend",
    "level_posterior",
    "load_model",
    "log_likelihood",
    "markov_level_posterior",
    "markov_objective",
    "maximize",
    "model_from_fit",
    "normalize_weights",
    "objective",
    "quantal_policy",
    "sample_demonstration",
    "save_model",
    "smooth_max",
    "smooth_max_weights",
    "solve_hierarchy",
    "validate_demonstration",
    "weight_correlation",
]
