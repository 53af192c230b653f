"""One rule for "the same merge grid": the fields that fix what a grid state means.

Grid states are indices into ``MergeConfig.shape`` over the cell origins and spacings
(:class:`qlk.games.merge.MergeGrid`), and actions index ``accelerations``: demonstrations,
models and recordings made on different values of :data:`GRID_FIELDS` cannot be mixed.
The other fields (``gamma``, ``d_safe``, ``a_max``, car sizes, ``name``) only change the
rewards and terminal rule and may differ.
"""

from __future__ import annotations

from typing import Any

__all__ = ["GRID_FIELDS", "check_same_grid", "grid_differences"]

GRID_FIELDS: tuple[str, ...] = (
    "n_x1", "n_y1", "n_x2", "n_v1", "n_v2", "x1_min", "x2_min", "lane_end", "lane_width",
    "v_max", "accelerations", "step",
)  # fmt: skip


def _raw(cfg: Any, name: str) -> Any:
    if isinstance(cfg, dict):  # a model's game_config may leave defaults out
        from qlk.games.merge import MergeConfig

        v = cfg.get(name, getattr(MergeConfig, name, None))
    else:
        v = getattr(cfg, name)
    return tuple(v) if isinstance(v, list | tuple) else v


def _value(cfg: Any, name: str) -> Any:
    v = _raw(cfg, name)
    if isinstance(v, tuple):
        return tuple(float(x) for x in v)
    return float(v) if isinstance(v, int | float) else v


def grid_differences(a: Any, b: Any) -> list[str]:
    """``"field: A vs B"`` for each of :data:`GRID_FIELDS` where two configs differ.

    ``a`` and ``b`` are ``MergeConfig`` objects or dicts of their fields.
    """
    out = []
    for name in GRID_FIELDS:
        if _value(a, name) != _value(b, name):
            out.append(f"{name}: {_raw(a, name)} vs {_raw(b, name)}")
    return out


def check_same_grid(expected: Any, got: Any, *, expected_what: str, got_what: str) -> None:
    """Raise a one-line ``ValueError`` naming both sources if the grids differ."""
    diffs = grid_differences(expected, got)
    if diffs:
        raise ValueError(
            f"{got_what}: its merge grid differs from {expected_what} ({'; '.join(diffs)})"
        )
