"""Fixed levels against level dynamics on an extraction: learned rho, held-out fit, level paths.

:func:`compare_level_models` learns ours twice on the training split of an extraction (the
``stages/extract`` of a run): with fixed levels (the paper's model) and with one switch
probability for both cars learned with the weights (``qlk.fit.fit(level_switch="shared")``),
from the same initial weights. It writes into ``out``:

* ``models/fixed/qlk.json``, ``models/markov/qlk.json``: each a models folder like a run's
  ``stages/learn/models``, so ``[experiment.live] models`` can name it;
* ``comparison.csv``: per model ``rho``, the training and held-out (test split)
  log-likelihood per step (level paths summed out), and how often the smoothed MAP level
  of a car changes along a test interaction: ``changing_share`` (the share of test cars
  whose smoothed MAP level is not the same in every step), ``early_change_share`` (the share
  whose first change falls in the first ``early_steps`` steps) and ``mean_changes``;
* ``levels.csv``: the per-step filtered and smoothed posteriors of every test interaction
  under both models (:mod:`bridge.pipeline.levels`);
* ``levels.png``: three test interactions (the first three by id) under the Markov model.

Run as ``python -m bridge.pipeline.level_compare EXTRACT OUT [--max-iter N] [--restarts R]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from qlk.atomic import write_atomic
from qlk.tables import frame_csv

__all__ = ["change_counts", "compare_level_models", "main"]


def change_counts(table: pd.DataFrame, early_steps: int = 2) -> dict[str, float]:
    """How often the smoothed MAP level changes along an interaction (module doc)."""
    changes, early = [], []
    for _, g in table.groupby(["interaction_id", "car"], sort=True):
        path = g.sort_values("step")["map_smoothed"].to_numpy()
        moves = np.flatnonzero(path[1:] != path[:-1])
        changes.append(len(moves))
        early.append(bool(len(moves)) and int(moves[0]) + 1 <= early_steps)
    n = len(changes)
    return {
        "cars": float(n),
        "changing_share": float(np.mean([c > 0 for c in changes])) if n else float("nan"),
        "early_change_share": float(np.mean(early)) if n else float("nan"),
        "mean_changes": float(np.mean(changes)) if n else float("nan"),
    }


def _fit(extract: Path, switch: Any, *, max_iter: int, restarts: int, seed: int,
         backend: str) -> Any:  # fmt: skip
    """The best of ``restarts`` fits of ours (highest final training log-likelihood)."""
    from bridge.data.demos import load_demonstrations, load_merge_config
    from qlk.fit import fit
    from qlk.games.merge import make_merge_game
    from qlk.hierarchy import QLKSettings

    mg = make_merge_game(load_merge_config(extract))
    demos = load_demonstrations(extract, split="train", game=mg.game)
    best = None
    for r in range(restarts):
        model = fit("qlk", mg, demos, rng=np.random.default_rng([seed, 0, r]),
                    settings=QLKSettings(levels=(0, 1, 2), backend=backend), max_iter=max_iter,
                    method="lbfgs", level_switch=switch)  # fmt: skip
        final = float(model.history["marginal_loglik"][-1])
        if best is None or final > best[0]:
            best = (final, model)
    assert best is not None
    return best[1]


def compare_level_models(
    extract: str | Path,
    out: str | Path,
    *,
    max_iter: int = 30,
    restarts: int = 1,
    seed: int = 0,
    backend: str = "fast",
    early_steps: int = 2,
    log: Any = print,
) -> pd.DataFrame:
    """Learn both models on ``extract`` and write the comparison into ``out`` (module doc).

    Returns:
        The ``comparison.csv`` table.
    """
    from bridge.pipeline.levels import level_scores, level_table, plot_level_paths
    from qlk.model import save_model

    extract, out = Path(extract), Path(out)
    rows, tables = [], []
    for name, switch in (("fixed", 0.0), ("markov", "shared")):
        log(f"level_compare: learning {name} on {extract}")
        path = save_model(out / "models" / name / "qlk.json",
                          _fit(extract, switch, max_iter=max_iter, restarts=restarts,
                               seed=seed, backend=backend))  # fmt: skip
        from qlk.model import load_model

        rho = load_model(path).level_switch
        table, marginal = level_table(path, extract, split=None, label=name, backend=backend)
        test, train = table[table["split"] == "test"], table[table["split"] == "train"]
        held = level_scores(test, {k: marginal[k] for k in set(test["interaction_id"])})
        fit = level_scores(train, {k: marginal[k] for k in set(train["interaction_id"])})
        rows.append({"model": name, "rho": " ".join(f"{x:.4f}" for x in rho),
                     "train_loglik_per_step": fit["loglik_per_step"],
                     "heldout_loglik_per_step": held["loglik_per_step"],
                     "test_steps": int(held["n_steps"]),
                     **change_counts(test, early_steps)})  # fmt: skip
        tables.append(test)
    comparison = pd.DataFrame(rows)
    for df, name in ((comparison, "comparison.csv"),
                     (pd.concat(tables, ignore_index=True), "levels.csv")):
        write_atomic(out / name, frame_csv(df))
    plot_level_paths(tables[1], out / "levels.png",
                     title=f"learned level dynamics on {extract} (rho = {rows[1]['rho']}; "
                     "solid: smoothed, dashed: filtered)")  # fmt: skip
    return comparison


def main(argv: list[str] | None = None) -> int:
    """Command line (module doc)."""
    p = argparse.ArgumentParser(prog="python -m bridge.pipeline.level_compare",
                                description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("extract", help="an extraction folder (a run's stages/extract)")
    p.add_argument("out", help="output folder")
    p.add_argument("--max-iter", type=int, default=30)
    p.add_argument("--restarts", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    table = compare_level_models(args.extract, args.out, max_iter=args.max_iter,
                                 restarts=args.restarts, seed=args.seed)  # fmt: skip
    print(table.to_string(index=False))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
