"""The paper's two games as :class:`qlk.Game` instances: merge (general-sum) and Pac-Man.

:func:`make_game` is the registry: ``make_game("merge", n_x1=10, ...)`` builds a game
from keyword configuration; :data:`GAMES` lists the names.
"""

from qlk.games.merge import (
    STEP,
    MergeConfig,
    MergeGame,
    MergeGrid,
    make_merge_game,
    small_merge_config,
)

__all__ = [
    "STEP",
    "MergeConfig",
    "MergeGame",
    "MergeGrid",
    "make_merge_game",
    "small_merge_config",
]
