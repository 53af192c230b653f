"""Results tables in the documentation are written from ``results/*/*.csv`` by ``make docs``."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bridge.pipeline.markdown import (
    TABLE_END,
    csv_table,
    parse_marker,
    refresh_file,
    refresh_tables,
)
from tests.docs.conftest import ROOT, doc_files

FIGURE = re.compile(r"[\s\d.,/±%()+\-]*\d\.\d[\s\d.,/±%()+\-]*")


def has_figures(row: str) -> bool:
    """Whether a table row has a cell that is a figure (numbers only, one with decimals)."""
    return any(FIGURE.fullmatch(cell.strip()) for cell in row.strip().strip("|").split("|"))


def tables_outside_markers(text: str) -> list[str]:
    """The first row of every markdown table with a decimal figure that is neither generated
    (between ``<!-- table: ... -->`` and ``<!-- /table -->``) nor marked as a measured
    statement (``<!-- measured: COMMAND -->`` on the line before it)."""
    found = []
    inside = False
    lines = text.splitlines()
    n = 0
    while n < len(lines):
        line = lines[n]
        if line.startswith("<!-- table:"):
            inside = True
        elif line.startswith(TABLE_END):
            inside = False
        if line.startswith("|") and (n == 0 or not lines[n - 1].startswith("|")):
            block = []
            while n < len(lines) and lines[n].startswith("|"):
                block.append(lines[n])
                n += 1
            before = lines[n - len(block) - 1] if n - len(block) > 0 else ""
            measured = before.startswith("<!-- measured:") and before.rstrip().endswith("-->")
            if not inside and not measured and any(has_figures(r) for r in block[2:]):
                found.append(block[0])
            continue
        n += 1
    return found


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_committed_table_is_what_its_csv_gives(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    assert refresh_tables(text) == text, f"{path.relative_to(ROOT)}: run `make docs`"


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_table_of_figures_is_generated_or_names_its_measurement(path: Path) -> None:
    loose = tables_outside_markers(path.read_text(encoding="utf-8"))
    assert not loose, f"{path.relative_to(ROOT)}: tables of figures without a source: {loose}"


def test_the_documentation_has_generated_tables() -> None:
    markers = [m for p in doc_files() for m in re.findall(r"<!-- table: (.*?) -->",
                                                          p.read_text(encoding="utf-8"))]
    assert len(markers) >= 4
    assert all((ROOT / parse_marker(m).path).is_file() for m in markers)


def test_a_table_renders_columns_rounding_and_missing_values(tmp_path: Path) -> None:
    csv = tmp_path / "t.csv"
    csv.write_text("algorithm,score,score_sd,rate,n\nqlk,4.2791,0.1054,0.0124,40\n"
                   "majority,,,nan,1\n")  # fmt: skip
    spec = parse_marker('t.csv cols=algorithm,score+-score_sd,rate,n '
                        'names="alg|Traj. [m]|rate|n" round=score:2,score_sd:2 pct=rate')
    assert csv_table(csv, spec).splitlines() == [
        "| alg | Traj. [m] | rate | n |", "|---|---|---|---|",
        "| qlk | 4.28 ± 0.11 | 1.24% | 40 |", "| majority | - | - | 1 |"]
    only = parse_marker("t.csv cols=algorithm where=algorithm!=majority")
    assert csv_table(csv, only).splitlines()[2:] == ["| qlk |"]
    with pytest.raises(ValueError, match="no column 'nope'"):
        csv_table(csv, parse_marker("t.csv cols=nope"))


def test_a_hand_edited_table_fails_and_make_docs_mends_it(tmp_path: Path) -> None:
    (tmp_path / "r.csv").write_text("algorithm,traj_score\nqlk,4.2790\n")
    page = tmp_path / "page.md"
    good = f"<!-- table: r.csv cols=algorithm,traj_score round=2 -->\n{csv_table(tmp_path / 'r.csv', parse_marker('r.csv cols=algorithm,traj_score round=2'))}\n{TABLE_END}\n"  # noqa: E501
    page.write_text(good.replace("4.28", "4.21"))
    assert refresh_tables(page.read_text(), tmp_path) != page.read_text()
    assert refresh_file(page, check=True, root=tmp_path)
    assert refresh_file(page, root=tmp_path)
    assert page.read_text() == good
    assert tables_outside_markers("| a | b |\n|---|---|\n| x | 1.25 |\n") == ["| a | b |"]
    assert not tables_outside_markers("| option | meaning |\n|---|---|\n| `-x` | default 0.3 m |")
    assert not tables_outside_markers("<!-- measured: cmd -->\n| a | b |\n|---|---|\n| x | 1.25 |")
