"""Markdown written from the project's own data: results tables and the experiment TOML reference.

Two generators keep the documentation from drifting away from what it describes:

* :func:`csv_table` renders chosen columns of a CSV file (a report of ``results/``) as a
  markdown table, and :func:`refresh_tables` rewrites every table of a markdown text that
  sits between a marker comment and its end marker::

      <!-- table: results/paper/table1.csv cols=algorithm,traj_score+-traj_score_sd round=2 -->
      ...generated rows...
      <!-- /table -->

  Marker options (``key=value``, values with spaces in double quotes):

  ``cols``
      comma-separated columns, in order; ``a+-b`` writes ``a ± b`` in one cell.
  ``names``
      ``|``-separated column headers (default: the column names).
  ``round``
      decimals of every number (default 3); ``round=traj_score:2,deci_score:3`` per column.
  ``pct``
      comma-separated columns written as percentages (``0.0124`` -> ``1.24%``).
  ``where``
      ``column=value`` (or ``column!=value``): keep only matching rows.

  Empty, NaN and missing values are written ``-``.

* :func:`toml_reference` writes ``docs/experiment-toml.md`` from the dataclasses of
  :mod:`bridge.pipeline.config`: every key with its type, default and docstring.

``python -m bridge.pipeline.markdown [--check] FILE...`` (``make docs``) rewrites the tables of
the given files in place and ``docs/experiment-toml.md``; with ``--check`` it writes nothing and
exits 1 when a file is out of date.
"""

from __future__ import annotations

import csv
import math
import re
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "TABLE_END",
    "TOML_REFERENCE",
    "TableSpec",
    "csv_table",
    "main",
    "parse_marker",
    "refresh_file",
    "refresh_tables",
    "toml_reference",
]

ROOT = Path(__file__).resolve().parents[2]
"""The repository root (marker paths are relative to it)."""

TOML_REFERENCE = "docs/experiment-toml.md"
"""Where :func:`toml_reference` is written, relative to :data:`ROOT`."""

TABLE_END = "<!-- /table -->"
_MARKER = re.compile(r"<!-- table: (?P<spec>.*?) -->\n(?P<body>.*?)" + re.escape(TABLE_END),
                     re.S)  # fmt: skip


# --------------------------------------------------------------------------- CSV tables
class TableSpec:
    """The parsed options of one table marker (see the module docstring)."""

    def __init__(self, path: str, options: dict[str, str]) -> None:
        unknown = sorted(set(options) - {"cols", "names", "round", "pct", "where"})
        if unknown:
            raise ValueError(f"table {path}: unknown option {unknown[0]!r}")
        if "cols" not in options:
            raise ValueError(f"table {path}: cols= is required")
        self.path = path
        self.cols = [c for c in options["cols"].split(",") if c]
        self.names = options["names"].split("|") if "names" in options else list(self.cols)
        if len(self.names) != len(self.cols):
            raise ValueError(f"table {path}: {len(self.names)} names for {len(self.cols)} cols")
        self.digits: dict[str, int] = {}
        self.default_digits = 3
        for part in options.get("round", "").split(","):
            if not part:
                continue
            if ":" in part:
                col, n = part.split(":", 1)
                self.digits[col] = int(n)
            else:
                self.default_digits = int(part)
        self.pct = {c for c in options.get("pct", "").split(",") if c}
        self.where: tuple[str, str, bool] | None = None
        if "where" in options:
            m = re.fullmatch(r"([^!=]+)(!?=)(.*)", options["where"])
            if not m:
                raise ValueError(f"table {path}: where= expects column=value or column!=value")
            self.where = (m.group(1), m.group(3), m.group(2) == "=")


def parse_marker(spec: str) -> TableSpec:
    """Parse the text of a ``<!-- table: PATH key=value ... -->`` marker."""
    words = shlex.split(spec)
    if not words:
        raise ValueError("table marker without a CSV path")
    options: dict[str, str] = {}
    for word in words[1:]:
        key, sep, value = word.partition("=")
        if not sep:
            raise ValueError(f"table {words[0]}: expected key=value, got {word!r}")
        options[key] = value
    return TableSpec(words[0], options)


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value


def _cell(row: dict[str, str], col: str, spec: TableSpec) -> str:
    if col not in row:
        raise ValueError(f"table {spec.path}: no column {col!r} (columns: {', '.join(row)})")
    text = row[col].strip()
    value = _number(text)
    if text == "" or (value is not None and math.isnan(value)):
        return "-"
    if value is None:
        return text
    if col in spec.pct:
        return f"{100.0 * value:.{spec.digits.get(col, 2)}f}%"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value == int(value) and "." not in text and "e" not in text.lower():
        return str(int(value))
    return f"{value:.{spec.digits.get(col, spec.default_digits)}f}"


def csv_table(path: str | Path, spec: TableSpec) -> str:
    """The markdown table of ``spec``'s columns of the CSV file ``path`` (no trailing newline).

    Raises:
        FileNotFoundError: if the CSV file does not exist.
        ValueError: on a column the file does not have.
    """
    with Path(path).open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if spec.where is not None:
        col, value, equal = spec.where
        rows = [r for r in rows if (r.get(col) == value) == equal]
    lines = ["| " + " | ".join(spec.names) + " |", "|" + "---|" * len(spec.cols)]
    for row in rows:
        cells = []
        for col in spec.cols:
            if "+-" in col:
                mean, sd = col.split("+-", 1)
                a, b = _cell(row, mean, spec), _cell(row, sd, spec)
                cells.append(a if a == "-" else f"{a} ± {b}")
            else:
                cells.append(_cell(row, col, spec))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def refresh_tables(text: str, root: Path = ROOT) -> str:
    """``text`` with every marked table rewritten from its CSV (paths relative to ``root``)."""

    def render(m: re.Match[str]) -> str:
        spec = parse_marker(m.group("spec"))
        table = csv_table(root / spec.path, spec)
        return f"<!-- table: {m.group('spec')} -->\n{table}\n{TABLE_END}"

    return _MARKER.sub(render, text)


def refresh_file(path: str | Path, *, check: bool = False, root: Path = ROOT) -> bool:
    """Rewrite the marked tables of one markdown file; True if it was (or would be) changed."""
    path = Path(path)
    old = path.read_text(encoding="utf-8")
    new = refresh_tables(old, root)
    if new != old and not check:
        path.write_text(new, encoding="utf-8")
    return new != old


# --------------------------------------------------------------------------- TOML reference
def toml_reference() -> str:
    """The experiment TOML reference (``docs/experiment-toml.md``) as markdown.

    Every key of every section of :class:`bridge.pipeline.config.ExperimentConfig` and of
    ``[experiment.live]`` with its type, default, allowed values, unit and meaning, read from
    the settings' one definition (:func:`bridge.settings.describe`). All knowledge of how the
    configuration is defined lives in this one function.
    """
    from bridge.pipeline.config import SECTIONS, ExperimentConfig
    from bridge.pipeline.live import LiveConfig
    from bridge.pipeline.refinement import RefinementConfig
    from bridge.settings import describe

    def cell(text: Any) -> str:
        return str(text).replace("|", "\\|")

    def rows(cls: Any, skip: set[str]) -> list[str]:
        lines = ["| key | type | default | allowed | unit | meaning |",
                 "|---|---|---|---|---|---|"]  # fmt: skip
        for r in describe(cls):
            if r.name in skip:
                continue
            lines.append(f"| `{r.name}` | {cell(r.type)} | "
                         f"`{toml_value(r.default)}` | {cell(r.allowed)} | {r.unit} | "
                         f"{cell(r.help)} |")
        return lines

    def doc_of(cls: Any) -> str:
        doc = " ".join((cls.__doc__ or "").split("\n\n")[0].split())
        doc = re.sub(r"^``\[experiment\.\w+\]``:\s*", "", doc).replace("``", "`")
        return doc[:1].upper() + doc[1:]

    out = [
        "# The experiment TOML reference",
        "",
        "<!-- generated by `make docs` from the settings' definitions; do not edit -->",
        "",
        "An experiment file (`experiments/*.toml`, run with `qlk-sumo run FILE`) has one table",
        "`[experiment]` and the sub-tables below. Every key is optional except",
        "`experiment.output`; an unknown key or a bad value stops the run with exit 1 and names",
        "the full key. `RUN/experiment.json` holds every key of a run, defaults included.",
        "",
        "## `[experiment]`",
        "",
        *rows(ExperimentConfig, set(SECTIONS)),
    ]
    for name, cls in SECTIONS.items():
        out += ["", f"## `[experiment.{name}]`", "", doc_of(cls), "", *rows(cls, set())]
    out += [
        "",
        "## `[experiment.live]`: a live experiment",
        "",
        "A file with an `[experiment.live]` table is a live experiment (`experiments/live.toml`):",
        "learned models take over the merge pairs that form in a scenario's traffic, one run per",
        "algorithm and seed, and `OUTPUT/live.csv` gets one row per run. Such a file holds only",
        "`[experiment] name`, `output` and this table; it has no stages.",
        "",
        *rows(LiveConfig, {"name", "output"}),
        "",
        "## `[experiment.refinement]`: a grid-refinement study",
        "",
        "A file with an `[experiment.refinement]` table (`experiments/grid_refinement.toml`) runs",
        "ordinary experiment files at several grid resolutions, each run in",
        "`OUTPUT/stages/<name>_x<n_x>/`, and writes `OUTPUT/refinement.csv`",
        "(`bridge.pipeline.refinement`). Such a file holds only `[experiment] name`, `output` and",
        "this table.",
        "",
        *rows(RefinementConfig, {"name", "output"}),
    ]
    return "\n".join(out) + "\n"


def toml_value(value: Any) -> str:
    """A default as TOML writes it (``unset`` for none)."""
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


# --------------------------------------------------------------------------- command line
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m bridge.pipeline.markdown [--check] FILE...``: tables and the reference."""
    args = list(sys.argv[1:] if argv is None else argv)
    check = "--check" in args
    files = [a for a in args if a != "--check"]
    stale = [f for f in files if refresh_file(f, check=check)]
    reference = ROOT / TOML_REFERENCE
    text = toml_reference()
    if not reference.exists() or reference.read_text(encoding="utf-8") != text:
        stale.append(TOML_REFERENCE)
        if not check:
            reference.parent.mkdir(parents=True, exist_ok=True)
            reference.write_text(text, encoding="utf-8")
    for f in stale:
        print(f"{'out of date' if check else 'rewrote'}: {f}")
    return 1 if check and stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
