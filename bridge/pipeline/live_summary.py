"""Per-driver summary of a live experiment: its collisions, and a test against SUMO's drivers.

:func:`summarise_live` folds the rows of one or more ``live.csv`` tables (one row per
algorithm and seed, :data:`bridge.pipeline.live.LIVE_COLUMNS`) into one row per algorithm
(:data:`SUMMARY_COLUMNS`), in the order the algorithms first appear:

* ``runs``, ``interactions``, ``pair_collisions``, ``background_collisions``: sums;
* ``runs_with_background_collision``: runs with at least one;
* ``background_emergency_braking``: sum of the runs' emergency braking of cars never in a
  pair (SUMO's drivers braking hard around the pairs);
* ``pair_collision_rate``: pair collisions per interaction, with its exact (Clopper-Pearson)
  95% interval ``pair_rate_low`` .. ``pair_rate_high``;
* ``pair_excess_p``: the one-sided Fisher exact p-value of "this driver's pairs collide more
  often per interaction than the ``sumo`` baseline's" (empty for ``sumo`` itself and when
  the tables hold no ``sumo`` rows). Small: more often than SUMO's own drivers; large: the
  data do not tell them apart. It treats interactions as independent trials, which pairs
  of one run are not quite (they share the traffic);
* the surrogate safety measures of SUMO's SSM device (:func:`bridge.sim.scoring.ssm_summary`
  of the runs' ``ssm_pairs.csv``, :data:`bridge.sim.scoring.SSM_SUMMARY_COLUMNS`): shares of
  interactions with a minimum TTC under 1.5 s and 3 s with Clopper-Pearson intervals, the
  median minimum TTC and the median PET at the merge with order-statistic intervals, and
  ``ttc_3_excess_p``, the one-sided Fisher exact p-value of "this driver's interactions have
  a TTC under 3 s more often than the ``sumo`` baseline's" (empty without those tables).

``python examples/summarise_live.py LIVE_CSV...`` prints it for tables of several
experiments (e.g. three 20-seed copies of ``experiments/live.toml``);
:func:`bridge.pipeline.live.run_live` writes it as ``OUTPUT/summary.csv``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from bridge.sim.scoring import SSM_SUMMARY_COLUMNS, ssm_summary
from qlk.tables import csv_text

__all__ = ["SUMMARY_COLUMNS", "format_summary", "summarise_live"]

SUMMARY_COLUMNS: tuple[str, ...] = (
    "algorithm", "runs", "interactions", "pair_collisions", "pair_collision_rate",
    "pair_rate_low", "pair_rate_high", "pair_excess_p", "background_collisions",
    "runs_with_background_collision", "background_emergency_braking", *SSM_SUMMARY_COLUMNS,
    "ttc_3_excess_p",
)  # fmt: skip
CONFIDENCE = 0.95
"""Level of the pair-collision rate's interval."""
BASELINE = "sumo"
"""The algorithm whose pairs are SUMO's own drivers."""


def _int(row: Mapping[str, Any], key: str, where: str) -> int:
    try:
        value = int(row[key])
    except KeyError:
        raise ValueError(f"{where}: no column {key!r}") from None
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key}: expected a count, got {row[key]!r}") from None
    if value < 0:
        raise ValueError(f"{where}: {key}: expected a count >= 0, got {value}")
    return value


def summarise_live(
    rows: Iterable[Mapping[str, Any]],
    *,
    source: str = "",
    ssm: Iterable[Mapping[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """One summary row per algorithm of ``live.csv`` rows (module doc).

    Args:
        rows: the tables' rows (``csv.DictReader``).
        source: the file the rows are from, for errors (then they name its line: the
            header is line 1).
        ssm: the runs' ``ssm_pairs.csv`` rows with their algorithm in ``model`` (the
            batch's ``tables/ssm_pairs.csv``); ``None``: the SSM columns are empty.

    Raises:
        ValueError: a row without an algorithm or with a bad count (the row is named), or
            more pair collisions than interactions.
    """
    from scipy import stats  # imported on use: it is 1 s of a command's start-up
    sums: dict[str, dict[str, int]] = {}
    for n, row in enumerate(rows, start=1):
        where = f"{source}: line {n + 1}" if source else f"row {n}"
        alg = str(row.get("algorithm") or "")
        if not alg:
            raise ValueError(f"{where}: no algorithm")
        s = sums.setdefault(alg, {"runs": 0, "interactions": 0, "pair_collisions": 0,
                                  "background_collisions": 0,
                                  "runs_with_background_collision": 0,
                                  "background_emergency_braking": 0})  # fmt: skip
        inter = _int(row, "interactions", where)
        pair = _int(row, "pair_collisions", where)
        bg = _int(row, "background_collisions", where)
        if pair > inter:
            raise ValueError(f"{where}: pair_collisions {pair} > interactions {inter}")
        s["runs"] += 1
        s["interactions"] += inter
        s["pair_collisions"] += pair
        s["background_collisions"] += bg
        s["runs_with_background_collision"] += bg > 0
        s["background_emergency_braking"] += _int(row, "background_emergency_braking", where)
    base = sums.get(BASELINE)
    out = []
    for alg, s in sums.items():
        n, k = s["interactions"], s["pair_collisions"]
        if n:
            ci = stats.binomtest(k, n).proportion_ci(confidence_level=CONFIDENCE,
                                                     method="exact")  # fmt: skip
            rate, low, high = k / n, float(ci.low), float(ci.high)
        else:
            rate = low = high = float("nan")
        p: float | str = ""
        if base is not None and alg != BASELINE and n and base["interactions"]:
            bk, bn = base["pair_collisions"], base["interactions"]
            table = [[k, n - k], [bk, bn - bk]]
            p = float(stats.fisher_exact(table, alternative="greater").pvalue)
        values: dict[str, Any] = {**s, "algorithm": alg, "pair_collision_rate": rate,
                                  "pair_rate_low": low, "pair_rate_high": high,
                                  "pair_excess_p": p}  # fmt: skip
        out.append({c: values.get(c, "") for c in SUMMARY_COLUMNS})
    if ssm is not None:
        _add_ssm(out, ssm)
    return out


def _add_ssm(out: list[dict[str, Any]], ssm: Iterable[Mapping[str, Any]]) -> None:
    """Fill the SSM columns of the summary rows ``out`` from ``ssm_pairs.csv`` rows."""
    from scipy import stats  # imported on use: it is 1 s of a command's start-up
    by_alg: dict[str, list[Mapping[str, Any]]] = {}
    for r in ssm:
        by_alg.setdefault(str(r.get("model", "")), []).append(r)
    figures = {alg: ssm_summary(rs) for alg, rs in by_alg.items()}
    base = figures.get(BASELINE)
    for row in out:
        f = figures.get(str(row["algorithm"]))
        if f is None:
            continue
        row.update(f)
        if base is not None and row["algorithm"] != BASELINE and f["ssm_interactions"]:
            k, n = f["ttc_under_3"], f["ssm_interactions"]
            bk, bn = base["ttc_under_3"], base["ssm_interactions"]
            table = [[k, n - k], [bk, bn - bk]]
            row["ttc_3_excess_p"] = float(stats.fisher_exact(table, alternative="greater").pvalue)


def format_summary(summary: Iterable[Mapping[str, Any]]) -> str:
    """The summary as CSV text (:data:`SUMMARY_COLUMNS`, floats rounded to 6 digits)."""
    return csv_text(SUMMARY_COLUMNS, summary, float_format="%.6g")
