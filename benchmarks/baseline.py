"""The benchmark's baseline: the learner's solver as pinned, built from git on first use.

:data:`PIN` is the commit whose solver (``qlk/backends/``, ``qlk/hierarchy.py``,
``qlk/adjoint.py``, ``qlk/objective.py``) :mod:`benchmarks.iteration` times against the code
in the same process. :func:`ensure_baseline` writes those files from ``git show PIN:...``
into ``benchmarks/_baseline/`` (not tracked), their imports of each other renamed to that
package; the rest (games, demonstrations, level inference) stays the live ``qlk``. A clone
without the pinned commit (a shallow one) gets one line saying so.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

PIN = "12e55c654e5607e3402920e25dfa57bf1e783559"
"""The pinned commit (the solver the speed-up is measured against)."""
REPO = Path(__file__).resolve().parents[1]
PACKAGE = "benchmarks._baseline"
FOLDER = REPO / "benchmarks" / "_baseline"
MODULES = ("backends", "hierarchy", "adjoint", "objective")
"""The pinned parts of ``qlk`` (a package or a module each)."""
_IMPORTS = re.compile(r"\bqlk\.(" + "|".join(MODULES) + r")\b")


def _git(*args: str) -> str:
    res = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"benchmark baseline: git {' '.join(args)} failed "
                           f"({res.stderr.strip() or res.returncode}); the baseline needs the "
                           f"pinned commit {PIN[:12]} (a full clone)")
    return res.stdout


def _files() -> list[str]:
    """Paths under ``qlk/`` of the pinned parts at :data:`PIN`."""
    listed = _git("ls-tree", "-r", "--name-only", PIN, "qlk/").splitlines()
    keep = [f"qlk/{m}.py" for m in MODULES] + ["qlk/backends/"]
    return [f for f in listed if f.endswith(".py") and any(f == k or f.startswith(k)
                                                           for k in keep)]  # fmt: skip


def ensure_baseline() -> Path:
    """Build ``benchmarks/_baseline/`` from :data:`PIN` unless it is there; return the folder."""
    stamp = FOLDER / "PIN"
    if stamp.exists() and stamp.read_text().strip() == PIN:
        return FOLDER
    for name in _files():
        text = _IMPORTS.sub(PACKAGE + r".\1", _git("show", f"{PIN}:{name}"))
        path = FOLDER / name.removeprefix("qlk/")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    (FOLDER / "__init__.py").write_text(
        f'"""The solver of commit {PIN[:12]}, built by :mod:`benchmarks.baseline`."""\n')
    stamp.write_text(PIN + "\n")
    return FOLDER
