"""Every module of the project has its own basename.

``__init__.py``, ``__main__.py``, ``conftest.py`` and test files (``test_*.py``) may share
one; any other two modules of one name would be told apart only by their folder, in
tracebacks, in ``python -m`` commands and in the documentation. ``benchmarks/_baseline`` is
``qlk``'s solver as pinned, built from git by :mod:`benchmarks.baseline` (not tracked), and
keeps its modules' names.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("qlk", "bridge", "sumo_scenarios", "tests", "benchmarks", "examples")
SHARED = {"__init__.py", "__main__.py", "conftest.py"}
FROZEN = ("benchmarks/_baseline/",)


def module_basenames(root: Path) -> dict[str, list[str]]:
    """``names[basename]`` = the project's modules of that basename (paths from ``root``)."""
    names: dict[str, list[str]] = defaultdict(list)
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if path.name in SHARED or path.name.startswith("test_") or rel.startswith(FROZEN):
                continue
            names[path.name].append(rel)
    return names


def test_no_two_modules_share_a_basename() -> None:
    names = module_basenames(ROOT)
    assert len(names) > 100  # the walk sees the packages
    twice = {name: paths for name, paths in names.items() if len(paths) > 1}
    assert not twice, f"modules sharing a basename: {twice}"


def test_a_shared_basename_is_found(tmp_path: Path) -> None:
    for rel in ("bridge/sim/jobs.py", "tests/bridge/jobs.py", "qlk/__init__.py",
                "bridge/__init__.py", "tests/bridge/test_x.py", "examples/test_x.py",
                "benchmarks/_baseline/jobs.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("")
    twice = {n: p for n, p in module_basenames(tmp_path).items() if len(p) > 1}
    assert twice == {"jobs.py": ["bridge/sim/jobs.py", "tests/bridge/jobs.py"]}
