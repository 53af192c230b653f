"""Every source path and dotted module the documentation names exists in the code."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", ROOT / "DEVELOPERS.md", ROOT / "CHANGELOG.md",
        ROOT / "results" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PATH = re.compile(r"`((?:qlk|bridge|sumo_scenarios|tests|benchmarks|examples)/[\w/.-]+\.py)")
DOTTED = re.compile(r"`((?:qlk|bridge|sumo_scenarios)(?:\.\w+)+)")
VEHICLE_PARAMETERS = {"qlk.role", "qlk.level", "qlk.inferred_level", "qlk.interaction"}
"""SUMO vehicle parameters the GUI sets (``bridge.sim.engine.paint``), not modules."""


def _named(pattern: re.Pattern[str]) -> list[tuple[str, str]]:
    return [(doc.relative_to(ROOT).as_posix(), m) for doc in DOCS
            for m in pattern.findall(doc.read_text(encoding="utf-8"))]


@pytest.mark.parametrize(("doc", "path"), _named(PATH))
def test_a_named_file_exists(doc: str, path: str) -> None:
    assert (ROOT / path).is_file(), f"{doc} names {path}, which does not exist"


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):  # the longest importable module, then attributes
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize(
    ("doc", "name"), [d for d in _named(DOTTED) if d[1] not in VEHICLE_PARAMETERS]
)
def test_a_named_module_or_object_exists(doc: str, name: str) -> None:
    assert _resolves(name), f"{doc} names {name}, which does not exist"
