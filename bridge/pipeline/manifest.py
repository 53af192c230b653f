"""Stage manifests: what a stage read, with which settings, and what it wrote.

Every stage of an experiment writes ``<stage_dir>/manifest.json`` after its outputs::

    {"stage": "learn",
     "inputs": {"<path>": "<sha256>", ...},     # files or folders the stage read
     "config": {...},                           # the settings the stage depends on
     "versions": {"qlk-sumo": "0.1.0", "sumo": "1.28.0", "python": "3.11.7"},
     "outputs": {"<relative path>": "<sha256>", ...},
     "finished": "2026-01-01T12:00:00+00:00"}

A stage is *fresh* (and a rerun skips it) when its manifest exists, its inputs hash the same,
its config and versions are equal and every recorded output still has its recorded hash.
Because each stage's inputs are the previous stages' outputs, a changed input reruns exactly
the stages that depend on it, and a stage whose recomputed output is byte-identical does not
invalidate what comes after it.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from qlk.atomic import write_atomic

__all__ = [
    "MANIFEST_NAME",
    "Manifest",
    "hash_path",
    "is_fresh",
    "read_manifest",
    "versions",
    "write_manifest",
]

MANIFEST_NAME = "manifest.json"
_CHUNK = 1 << 20  # [bytes] read size when hashing


def _hash_file(path: Path, h: Any) -> None:
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)


def hash_path(path: str | Path, *, exclude: Iterable[str] = (MANIFEST_NAME,)) -> str:
    """SHA-256 of a file, or of a folder (every file's relative path and bytes, sorted).

    Hidden files (names starting with ``.``) and names in ``exclude`` are skipped in folders.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
    """
    path = Path(path)
    h = hashlib.sha256()
    if path.is_file():
        _hash_file(path, h)
        return h.hexdigest()
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such file or folder")
    skip = set(exclude)
    files = sorted(
        p for p in path.rglob("*")
        if p.is_file() and p.name not in skip
        and not any(part.startswith(".") for part in p.relative_to(path).parts)
    )
    for p in files:
        h.update(p.relative_to(path).as_posix().encode() + b"\0")
        _hash_file(p, h)
        h.update(b"\0")
    return h.hexdigest()


@lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    """Versions that results depend on: this package, SUMO, numpy and Python."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist, key in (("qlk-sumo", "qlk-sumo"), ("eclipse-sumo", "sumo"), ("numpy", "numpy")):
        try:
            out[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[key] = "absent"
    return out


def _canonical(value: Any) -> Any:
    """JSON round trip, so tuples/lists and int/float spellings compare equal."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


@dataclass(frozen=True)
class Manifest:
    """The record of one finished stage (see the module docstring for the file layout)."""

    stage: str
    """Stage name."""
    inputs: dict[str, str]
    """Input path (as given) -> SHA-256 of its content."""
    config: dict[str, Any]
    """Settings the stage depends on (JSON-compatible)."""
    versions: dict[str, str]
    """Package versions, see :func:`versions`."""
    outputs: dict[str, str] = field(default_factory=dict)
    """Output path relative to the stage folder -> SHA-256."""
    finished: str = ""
    """ISO-8601 UTC time the stage finished."""

    def __post_init__(self) -> None:
        if not self.stage:
            raise ValueError("stage: expected a non-empty name")
        object.__setattr__(self, "config", _canonical(dict(self.config)))

    def to_json(self) -> str:
        """The manifest as indented JSON."""
        return json.dumps(
            {
                "stage": self.stage,
                "inputs": self.inputs,
                "config": self.config,
                "versions": self.versions,
                "outputs": self.outputs,
                "finished": self.finished,
            },
            indent=2,
            sort_keys=True,
        ) + "\n"


def read_manifest(stage_dir: str | Path) -> Manifest | None:
    """The manifest of a stage folder, or ``None`` if absent or unreadable."""
    path = Path(stage_dir) / MANIFEST_NAME
    try:
        d = json.loads(path.read_text())
        return Manifest(
            stage=d["stage"],
            inputs=dict(d["inputs"]),
            config=dict(d["config"]),
            versions=dict(d["versions"]),
            outputs=dict(d.get("outputs", {})),
            finished=str(d.get("finished", "")),
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None


SOURCE_ROOT = Path(__file__).resolve().parents[2]
"""The folder holding the ``bridge`` package (the clone, for a development install)."""

SOURCE_PREFIX = "<source>/"
"""Key prefix of inputs inside :data:`SOURCE_ROOT` (the shipped scenarios)."""


def _key(path: str | Path, root: str | Path | None) -> str:
    """An input's manifest key, independent of where the run folder and the clone are.

    Relative to ``root`` when inside it (so run folders can move), else ``<source>/...``
    when inside the project's source tree (so a clone at another path, with the shipped
    scenario files, keeps its finished stages), else the path as given.
    """
    p = Path(path)
    if root is not None:
        try:
            return p.resolve().relative_to(Path(root).resolve()).as_posix()
        except ValueError:
            pass
    try:
        return SOURCE_PREFIX + p.resolve().relative_to(SOURCE_ROOT).as_posix()
    except ValueError:
        return str(p)


def _hash_inputs(inputs: Iterable[str | Path], root: str | Path | None) -> dict[str, str]:
    return {_key(p, root): hash_path(p) for p in inputs}


def is_fresh(
    stage_dir: str | Path,
    stage: str,
    *,
    inputs: Iterable[str | Path],
    config: Mapping[str, Any],
    root: str | Path | None = None,
) -> bool:
    """Whether the stage's recorded work is still valid (a rerun may skip it).

    Args:
        stage_dir: The stage's output folder.
        stage: Stage name.
        inputs: Files or folders the stage reads.
        config: Settings the stage depends on.
        root: Inputs inside this folder are keyed by their relative path.
    """
    stage_dir = Path(stage_dir)
    m = read_manifest(stage_dir)
    if m is None or m.stage != stage:
        return False
    try:
        current_inputs = _hash_inputs(inputs, root)
    except FileNotFoundError:
        return False
    if m.inputs != current_inputs or m.config != _canonical(dict(config)):
        return False
    if m.versions != versions():
        return False
    for rel, digest in m.outputs.items():
        p = stage_dir / rel
        if not p.exists() or hash_path(p) != digest:
            return False
    return True


def write_manifest(
    stage_dir: str | Path,
    stage: str,
    *,
    inputs: Iterable[str | Path],
    config: Mapping[str, Any],
    outputs: Iterable[str] | None = None,
    root: str | Path | None = None,
) -> Manifest:
    """Record a finished stage (write this only after all outputs are in place).

    Args:
        stage_dir: The stage's output folder.
        stage: Stage name.
        inputs: Files or folders the stage read.
        config: Settings the stage depends on.
        outputs: Output paths relative to ``stage_dir``; default every visible top-level entry
            except the manifest itself.
        root: Inputs inside this folder are keyed by their relative path.
    """
    stage_dir = Path(stage_dir)
    if outputs is None:
        outputs = sorted(
            p.name for p in stage_dir.iterdir()
            if p.name != MANIFEST_NAME and not p.name.startswith(".")
        )
    m = Manifest(
        stage=stage,
        inputs=_hash_inputs(inputs, root),
        config=dict(config),
        versions=versions(),
        outputs={rel: hash_path(stage_dir / rel) for rel in outputs},
        finished=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    )
    write_atomic(stage_dir / MANIFEST_NAME, m.to_json())
    return m
