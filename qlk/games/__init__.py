"""The paper's two games as :class:`qlk.Game` instances: merge (general-sum) and Pac-Man.

:func:`make_game` is the registry: ``make_game("merge", n_x1=10, ...)`` or
``make_game("pacman", layout=TEXT)`` builds the game wrapper (an object with ``.game``,
the core :class:`~qlk.game.Game`); :data:`GAMES` lists the names.
"""

from __future__ import annotations

from typing import Any

from qlk.games.merge import (
    STEP,
    MergeConfig,
    MergeGame,
    MergeGrid,
    make_merge_game,
    small_merge_config,
)
from qlk.games.pacman import (
    DEFAULT_LAYOUT,
    Layout,
    PacmanGame,
    make_pacman_game,
    parse_layout,
)

__all__ = [
    "DEFAULT_LAYOUT",
    "GAMES",
    "STEP",
    "Layout",
    "MergeConfig",
    "MergeGame",
    "MergeGrid",
    "PacmanGame",
    "make_game",
    "make_merge_game",
    "make_pacman_game",
    "parse_layout",
    "small_merge_config",
]

GAMES: tuple[str, ...] = ("merge", "merge-small", "pacman")
"""Names accepted by :func:`make_game`."""


def make_game(name: str, /, **config: Any) -> MergeGame | PacmanGame:
    """Build a game by name.

    Args:
        name: ``"merge"`` (keywords = :class:`MergeConfig` fields), ``"merge-small"``
            (:func:`small_merge_config` with overrides) or ``"pacman"`` (keywords of
            :func:`make_pacman_game`: ``layout``, ``gamma``, ``name``). Any other name
            that starts with ``"merge"`` or ``"pacman"`` (a configuration's own ``name``,
            as persisted in learned models with the full configuration) selects that game.
        **config: The game's configuration.

    Returns:
        The game wrapper; its ``.game`` is the core :class:`~qlk.game.Game`.

    Raises:
        ValueError: for an unknown name or bad configuration.
    """
    if name == "merge-small":
        return make_merge_game(small_merge_config(**config))
    if name.startswith("merge"):
        cfg = dict(config)
        if "accelerations" in cfg:
            cfg["accelerations"] = tuple(cfg["accelerations"])
        if name != "merge":
            cfg.setdefault("name", name)
        return make_merge_game(MergeConfig(**cfg))
    if name.startswith("pacman"):
        return make_pacman_game(**config)
    raise ValueError(f"game: unknown name {name!r}; expected one of {', '.join(GAMES)}")
