"""The one CSV writer (``qlk.tables``) gives the bytes the project's tables are made of.

Its cell rules are pinned against what ``csv.DictWriter`` and ``DataFrame.to_csv`` write for
the tricky values (NaN, ``None``, ints, bools, ``float_format``), and the two-file atomic
write against its failures.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qlk.atomic import write_atomic_files
from qlk.tables import csv_text, frame_csv


def _dict_writer(columns: list[str], rows: list[dict[str, object]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def test_cells_are_written_as_the_csv_module_writes_python_values() -> None:
    rows: list[dict[str, object]] = [
        {"a": 0.1, "b": None, "c": 3, "d": True, "e": "x,y"},
        {"a": 1e-5, "b": 1e16, "c": -0.0, "d": False, "e": 'say "hi"'},
        {"a": math.inf, "b": math.nan, "c": 2.5e-300, "d": 1 / 3},
    ]
    cols = ["a", "b", "c", "d", "e"]
    assert csv_text(cols, rows) == _dict_writer(cols, rows)
    assert csv_text(cols, rows).splitlines()[3] == "inf,nan,2.5e-300,0.3333333333333333,"


def test_float_format_nan_and_bools_are_options() -> None:
    text = csv_text(["x", "y", "f"], [(math.nan, 1.23456789, True), (np.float64(0.5), 7, False)],
                    float_format="%.4f", nan="", bools=("0", "1"))  # fmt: skip
    assert text == "x,y,f\n,1.2346,1\n0.5000,7,0\n"
    assert csv_text(["v"], [(np.float64(0.25),)]) == "v\n0.25\n"  # not "np.float64(0.25)"


def test_mapping_rows_fill_missing_columns_and_check_extra_ones() -> None:
    assert csv_text(["a", "b"], [{"a": 1}]) == "a,b\n1,\n"
    assert csv_text(["a"], [{"a": 1, "z": 2}], extra="ignore") == "a\n1\n"
    with pytest.raises(ValueError, match="row 0: column.*'z'"):
        csv_text(["a"], [{"a": 1, "z": 2}])
    with pytest.raises(ValueError, match="row 1: expected 2 values, got 1"):
        csv_text(["a", "b"], [(1, 2), (1,)])


@pytest.mark.parametrize("float_format", [None, "%.4f", "%.6g"])
def test_a_frame_is_written_as_pandas_writes_it(float_format: str | None) -> None:
    rng = np.random.default_rng(0)
    frames = [
        pd.DataFrame({
            "f": [1.5, np.nan, 1e-5, -0.0, np.inf], "i": [1, 2, 3, 4, 5],
            "b": [True, False, True, True, False], "int_with_nan": [1, None, 3, 4, 5],
            "obj": [0.123456, "x", None, np.nan, 4], "s": ["a,b", '"q"', "", "d", "e"],
            "f32": np.array([0.1, 0.2, np.nan, 4.0, 5.5], dtype=np.float32),
        }),  # fmt: skip
        pd.DataFrame({"x": rng.normal(size=50) * 10.0 ** rng.integers(-8, 18, 50),
                      "n": rng.integers(-5, 5, 50)}),  # fmt: skip
        pd.DataFrame(columns=["a", "b"]),
        pd.DataFrame({"a": [np.nan]}),
        pd.DataFrame({"nullable": pd.array([1, None, 3], dtype="Int64")}),
    ]
    for df in frames:
        want = df.to_csv(index=False, lineterminator="\n", float_format=float_format)
        assert frame_csv(df, float_format=float_format) == want


def test_a_frame_s_ints_with_nan_are_floats_and_nan_is_empty() -> None:
    df = pd.DataFrame([{"k": 1, "v": 0.5}, {"k": None, "v": math.nan}])
    assert frame_csv(df) == "k,v\n1.0,0.5\n,\n"


def test_several_files_appear_together_or_not_at_all(tmp_path: Path) -> None:
    out = tmp_path / "d"
    paths = write_atomic_files(out, {"a.csv": "a\n", "b.bin": b"\x00\x01"})
    assert [p.name for p in paths] == ["a.csv", "b.bin"]
    assert (out / "b.bin").read_bytes() == b"\x00\x01"
    with pytest.raises(TypeError, match="data"):
        write_atomic_files(out, {"c.csv": "c\n", "d.csv": 3})  # type: ignore[dict-item]
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "b.bin"]
