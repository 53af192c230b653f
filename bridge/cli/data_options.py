"""What ``qlk-sumo record`` and ``qlk-sumo extract`` share: their options and ``--merge-config``.

:data:`RECORD_OPTIONS` and :data:`EXTRACT_OPTIONS` list each command's flags in the order
:func:`command_line` spells them out (the command written into ``recording.json`` and
``extract.json``); :func:`read_merge_config` reads a ``--merge-config`` file.
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import Any

__all__ = ["EXTRACT_OPTIONS", "RECORD_OPTIONS", "command_line", "read_merge_config"]

RECORD_OPTIONS: tuple[tuple[str, str], ...] = (
    ("scenario", "--scenario"),
    ("duration", "--duration"),
    ("seed", "--seed"),
    ("out_dir", "--out"),
    ("warmup", "--warmup"),
    ("step_length", "--step-length"),
    ("region", "--region"),
    ("gzip", "--gzip"),
    ("connection", "--connection"),
    ("vtype_max_speed", "--vtype-max-speed"),
    ("lc_strategic", "--lc-strategic"),
    ("drivers", "--drivers"),
    ("driver_levels", "--driver-levels"),
    ("driver_backend", "--driver-backend"),
    ("driver_level_switch", "--level-switch"),
    ("merge_config", "--merge-config"),
    ("rate_ending", "--rate-ending"),
    ("rate_main", "--rate-main"),
    ("rate_west", "--rate-west"),
    ("rate_ramp", "--rate-ramp"),
    ("rate", "--rate"),
    ("merge", "--merge"),
)
"""``record``'s ``(attribute, flag)`` pairs."""
EXTRACT_OPTIONS: tuple[tuple[str, str], ...] = (
    ("tracks", "--tracks"),
    ("net", "--net"),
    ("out", "--out"),
    ("seed", "--seed"),
    ("n_train", "--n-train"),
    ("n_test", "--n-test"),
    ("merge_config", "--merge-config"),
    ("ending_lane", "--ending-lane"),
    ("merge", "--merge"),
    ("max_gap", "--max-gap"),
    ("contact_gap", "--contact-gap"),
    ("window", "--window"),
    ("post_steps", "--post-steps"),
    ("min_steps_before", "--min-steps-before"),
    ("max_speed", "--max-speed"),
    ("pairs", "--pairs"),
)
"""``extract``'s ``(attribute, flag)`` pairs."""


def command_line(name: str, args: argparse.Namespace, options: tuple[tuple[str, str], ...]) -> str:
    """The command line equivalent to ``args`` (every option spelled out).

    Args:
        name: the sub-command (``"record"`` or ``"extract"``).
        args: its parsed arguments.
        options: its ``(attribute, flag)`` pairs, in the order they are written.

    Returns:
        ``qlk-sumo NAME --flag value ...``, shell-quoted; unset options and ``False``
        switches are left out, and so are the ``--driver-*`` options without ``--drivers``.
    """
    parts = ["qlk-sumo", name]
    for attr, flag in options:
        value = getattr(args, attr)
        if value is None or value is False:
            continue
        if attr.startswith("driver_") and getattr(args, "drivers", None) is None:
            continue
        if isinstance(value, list):
            for v in value:
                parts += [flag, shlex.quote(str(v))]
            continue
        text = f"{value:g}" if isinstance(value, float) else str(value)
        if value is True:
            parts.append(flag)
        elif text.startswith("-") and not isinstance(value, int | float):
            parts.append(shlex.quote(f"{flag}={text}"))  # argparse would take it for an option
        else:
            parts += [flag, shlex.quote(text)]
    return " ".join(parts)


def read_merge_config(path: str | None) -> object:
    """The :class:`~qlk.games.merge.MergeConfig` of a ``--merge-config`` file.

    Args:
        path: a JSON object of ``MergeConfig`` fields, or an ``extract.json`` (its
            ``merge_config``); ``None`` gives the game's defaults.

    Returns:
        The ``MergeConfig``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not JSON, not an object, or fields ``MergeConfig`` refuses.
    """
    from bridge.data.demos import merge_config_from
    from qlk.games.merge import MergeConfig

    if path is None:
        return MergeConfig()
    return merge_config_from(merge_config_fields(path), "--merge-config")


def merge_config_fields(path: str) -> dict[str, Any]:
    """The ``MergeConfig`` fields of a ``--merge-config`` file (as :func:`read_merge_config`).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not JSON, or not an object.
    """
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"--merge-config: no such file {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"--merge-config: {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--merge-config: {path}: expected a JSON object of MergeConfig fields")
    fields: dict[str, Any] = data.get("merge_config", data)  # an extract.json works too
    return fields
