"""Tables as CSV text: the one writer of the project's CSV files.

:func:`csv_text` turns a header and rows (sequences in column order, or mappings by column
name) into CSV text with Unix line ends; :func:`frame_csv` gives a pandas ``DataFrame`` to
it with what ``DataFrame.to_csv(index=False)`` writes. Writing the text to disk is
:func:`qlk.atomic.write_atomic`'s (and :func:`qlk.atomic.write_atomic_files`').

A cell is written as:

* ``None``: the empty string;
* a ``bool``: ``bools[0]`` for false, ``bools[1]`` for true (``"False"``/``"True"``);
* a ``float`` (also ``numpy.float64``): ``nan`` for NaN, else ``float_format % value``, or
  without a format Python's shortest round-trip ``repr`` (``inf`` for infinity), so that equal
  values give equal bytes;
* anything else: ``str(value)``.

Quoting is the :mod:`csv` module's minimal quoting (a field with a comma, a quote or a line
end is quoted).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

__all__ = ["csv_text", "frame_csv"]


def csv_text(
    columns: Sequence[str],
    rows: Iterable[Sequence[Any] | Mapping[str, Any]],
    *,
    float_format: str | None = None,
    nan: str = "nan",
    bools: tuple[str, str] = ("False", "True"),
    extra: Literal["raise", "ignore"] = "raise",
) -> str:
    """CSV text: a header line of ``columns``, then one line per row.

    Args:
        columns: the header, and the order of a mapping row's values.
        rows: each a sequence of ``len(columns)`` values in column order, or a mapping from
            column name to value (a column it lacks is written empty).
        float_format: a ``%`` format for floats (``"%.4f"``); ``None``: shortest ``repr``.
        nan: the text of a NaN float.
        bools: the texts of ``False`` and ``True``.
        extra: what a mapping row's key outside ``columns`` does: ``"raise"`` a
            ``ValueError``, or ``"ignore"`` it.

    Returns:
        The text, every line ended by a line feed.

    Raises:
        ValueError: a sequence row of another length than ``columns``, or (with
            ``extra="raise"``) a mapping row with a key outside ``columns``.
    """
    names = list(columns)
    known = set(names)
    n = len(names)

    def cell(v: Any) -> Any:
        if v is None:
            return ""
        if isinstance(v, bool):
            return bools[v]
        if isinstance(v, float):
            if v != v:
                return nan
            return float_format % v if float_format else float.__repr__(v)
        return v

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for j, row in enumerate(rows):
        if isinstance(row, Mapping):
            if extra == "raise" and not known.issuperset(row):
                wrong = ", ".join(repr(k) for k in row if k not in known)
                raise ValueError(f"row {j}: column(s) {wrong} not in the header")
            w.writerow([cell(row.get(c)) for c in names])
        else:
            if len(row) != n:
                raise ValueError(f"row {j}: expected {n} values, got {len(row)}")
            w.writerow([cell(v) for v in row])
    return buf.getvalue()


def frame_csv(frame: Any, *, float_format: str | None = None) -> str:
    """A pandas ``DataFrame`` as CSV text, byte for byte ``frame.to_csv(index=False)``.

    As pandas writes it: NaN and ``None`` are empty, ``float_format`` applies to the float
    columns only, and a float column of another width than 64 bits (``float32``) is written
    with numpy's shortest repr of its own width.

    Args:
        frame: a ``pandas.DataFrame`` (its index is not written).
        float_format: a ``%`` format for the float columns' values (``"%.4f"``).

    Returns:
        The text, every line ended by a line feed.
    """
    columns: list[Any] = []
    for name in frame.columns:
        col = frame[name]
        kind, size = col.dtype.kind, getattr(col.dtype, "itemsize", 0)
        if kind == "f" and size == 8:
            columns.append(col.tolist())
        elif kind == "f":
            columns.append([None if v != v else (float_format % v if float_format else str(v))
                            for v in col.to_numpy()])  # fmt: skip
        else:
            columns.append([_object_cell(v, float_format) for v in col.tolist()])
    rows = zip(*columns, strict=True) if columns else iter([[]] * len(frame))
    return csv_text([str(c) for c in frame.columns], rows, float_format=float_format, nan="")


def _object_cell(v: Any, float_format: str | None) -> Any:
    """A value of a non-float column as :func:`frame_csv` gives it to :func:`csv_text`."""
    if isinstance(v, float):  # pandas writes a float outside a float column with str()
        return None if v != v else (str(v) if float_format else v)
    if type(v).__name__ in ("NAType", "NaTType"):
        return None
    return v
