"""Shared helpers of the documentation tests: which markdown files are the documentation."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def doc_files() -> list[Path]:
    """README.md, results/README.md and every page of docs/."""
    return [ROOT / "README.md", ROOT / "results" / "README.md",
            *sorted((ROOT / "docs").glob("*.md"))]  # fmt: skip
