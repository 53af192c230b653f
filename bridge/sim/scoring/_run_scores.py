"""Analysis of co-simulation runs: likelihoods, trajectory and decision similarity, Table I.

Positions are compared in the merge frame (front bumper ``s``, ``lat`` [m]) at the same step
``t`` since take-over, over ``t = 0 .. min(T_recorded, T_regenerated)``:

* ``d_t = (||p1_reg(t) - p1_rec(t)|| + ||p2_reg(t) - p2_rec(t)||) / 2``: the mean Euclidean
  distance of both cars at step ``t`` (``per_step.csv``);
* **Traj. Score** (the paper's Table I): per interaction ``mean_t d_t``, averaged over
  interactions [m]; **ADE**: the mean distance over all car-steps of the run pooled [m];
  **FDE**: the distance at the last compared step, averaged over cars and interactions [m].
* **Deci. Score**: accuracy of the regenerated target-car decision (``yield`` /
  ``not_yield``) against the recorded one; an interaction whose merge never happened
  counts as ``none`` (a miss); ``confusion.csv`` has recorded x regenerated counts. What a
  score means depends on the classes' balance, so Table I also gives the test split's
  ``base_rate`` (share of recorded ``yield``), ``deci_balanced`` (balanced accuracy: the mean
  over the recorded classes of the share decided right), ``undecided`` (interactions that
  ended without a decision: a collision, a terminal state, the end of control before the
  merge) and a ``majority`` row, the trivial rule that always predicts the more frequent
  recorded decision.
* Log-likelihoods under the run's model, of the logged (regenerated) and of the recorded
  grid trajectories: ``qlk`` the marginal likelihood over the level set (eq. 2's inner
  term, uniform prior: ``sum_i log sum_k P(k) prod_t pi_i^k(a_t | s_t)``), ``pr2`` the plain
  likelihood at level 1 (eq. 1), ``lf`` the leader's stationary policy and the follower's
  time-indexed best response to the other car's trajectory in that same record (roles:
  the car ahead at the first step leads, as in training).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge.sim.driver_settings import STEP
from bridge.sim.engine._run_logs import log_csv, read_run_json
from qlk.atomic import write_atomic, write_atomic_files

__all__ = [
    "ANALYSIS_COLUMNS",
    "PROTOCOL_COLUMNS",
    "SE_COLUMNS",
    "TABLE_COLUMNS",
    "ALGORITHM_ORDER",
    "analyse_run",
    "decision_scores",
    "history_steps",
    "interaction_loglik",
    "majority_row",
    "standard_errors",
    "table_one",
    "write_table_one",
]

ANALYSIS_COLUMNS: tuple[str, ...] = (
    "run_id", "interaction_id", "algorithm", "n_compared", "traj_score", "fde",
    "recorded_target_decision", "target_decision", "decision_correct", "loglik_logged",
    "loglik_recorded", "logged_steps", "recorded_steps",
)  # fmt: skip
TABLE_COLUMNS: tuple[str, ...] = (
    "algorithm", "runs", "interactions", "traj_score", "ade", "fde", "deci_score",
    "deci_balanced", "base_rate", "undecided", "loglik_recorded_per_step",
    "loglik_logged_per_step", "collisions", "traj_score_se", "deci_balanced_se", "history_s",
    "uses_future",
)  # fmt: skip
SE_COLUMNS: tuple[str, ...] = ("traj_score_se", "deci_balanced_se")
"""Standard errors across the test pairs (:func:`standard_errors`)."""
PROTOCOL_COLUMNS: tuple[str, ...] = ("history_s", "uses_future")
"""What a row's scores are conditioned on (``bridge.sim.jobs.replay_protocol``)."""
ALGORITHM_ORDER: tuple[str, ...] = ("qlk", "pr2", "lf", "true", "majority")
"""Row order of Table I (others follow in order of appearance)."""
DECISIONS = ("yield", "not_yield", "none")


def _logsumexp(x: np.ndarray) -> float:
    m = float(np.max(x))
    return m + math.log(float(np.sum(np.exp(x - m))))


def interaction_loglik(
    dm: Any, states: np.ndarray, actions: np.ndarray, *, start: int = 0
) -> float:
    """Log-likelihood of one grid trajectory's steps ``t >= start`` under a driver model.

    The steps before ``start`` are the history the replay was given: a ql-k model's level
    posterior after them (eq. 5, uniform prior) weighs the levels of the rest, so the value
    is ``log P(a_start.. | history)``; PR2 and LF have no levels and score the steps from
    ``start`` on (module doc).

    Args:
        dm: a :class:`bridge.sim.drivers.DriverModel`.
        states: ``states[t]``, ``t = 0..T`` (the last has no action).
        actions: ``actions[t, i]``, ``t = 0..T-1``.
        start: the first scored step.
    """
    states = np.asarray(states, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64).reshape(-1, 2)
    if actions.shape[0] <= start:
        return 0.0
    s = states[: actions.shape[0]]
    scored = np.arange(actions.shape[0]) >= start
    if dm.algorithm == "lf":
        from bridge.sim.drivers._lf_closed_loop import _OTHER_AXES, lf_policies
        from qlk.baselines.lf import merge_leader

        cells = dm.merge.grid.cells(states)
        x1, _, x2, _, _ = dm.merge.grid.decode(int(states[0]))
        lead = merge_leader(float(x1), float(x2)) + 1
        total = 0.0
        for car in (1, 2):
            if car == lead and dm.leader_pi is not None:
                p = dm.leader_pi[car - 1][s, actions[:, car - 1]][scored]
                total += float(np.log(np.maximum(p, 1e-300)).sum())
                continue
            other = np.stack([cells[ax] for ax in _OTHER_AXES[car]], axis=1)
            pis = lf_policies(
                dm.merge, np.asarray(dm.model.weights[car - 1]), dm.model.rationality[car - 1],
                car, other, smooth=dm.model.smooth,
            )  # fmt: skip
            own_axes = (0, 1, 3) if car == 1 else (2, 4)
            own_shape = tuple(dm.merge.config.shape[ax] for ax in own_axes)
            own = np.ravel_multi_index(tuple(cells[ax] for ax in own_axes), own_shape)
            for t in range(start, actions.shape[0]):
                total += math.log(max(float(pis[t][own[t], actions[t, car - 1]]), 1e-300))
        return total
    h = dm.hierarchy
    if dm.algorithm == "pr2":
        return float(sum(
            np.log(np.maximum(h.pi[i][1][s, actions[:, i]], 1e-300))[scored].sum() for i in (0, 1)
        ))  # fmt: skip
    total = 0.0
    log_prior = -math.log(len(dm.levels))
    for i in (0, 1):
        per_step = np.array(
            [np.log(np.maximum(h.pi[i][k][s, actions[:, i]], 1e-300)) for k in dm.levels]
        )  # [k, t]
        past = per_step[:, ~scored].sum(axis=1) + log_prior
        log_post = past - _logsumexp(past)  # the history's posterior (the prior if none)
        total += _logsumexp(per_step[:, scored].sum(axis=1) + log_post)
    return total


def _logged(steps: pd.DataFrame) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    pair = steps[steps["role"].isin(["merger", "target"])]
    for iid, g in pair.groupby("interaction_id", sort=True):
        m = g[g["role"] == "merger"].sort_values("time")
        t = g[g["role"] == "target"].sort_values("time")
        a1 = m["action"].to_numpy(dtype=np.int64)
        a2 = t["action"].to_numpy(dtype=np.int64)
        # transitions t -> t+1 with both actions known (a run can end without a last row)
        n_act = min(int(np.sum((a1 >= 0) & (a2 >= 0))), len(a1) - 1)
        out[str(iid)] = {
            "s1": m["s"].to_numpy(float), "lat1": m["lat"].to_numpy(float),
            "s2": t["s"].to_numpy(float), "lat2": t["lat"].to_numpy(float),
            "states": m["state"].to_numpy(dtype=np.int64),
            "actions": np.stack([a1[:n_act], a2[:n_act]], axis=1),
        }  # fmt: skip
    return out


def analyse_run(
    run_dir: str | Path,
    *,
    recorded: str | Path | None = None,
    model: Any = None,
    write: bool = True,
) -> dict[str, Any]:
    """Analyse one run directory against the recorded interactions.

    Args:
        run_dir: a complete run directory (``run.json``, ``steps.csv``, ``interactions.csv``).
        recorded: extraction directory (default: the run's ``interactions`` job setting).
        model: a :class:`~bridge.sim.drivers.DriverModel` (default: loaded from the run's
            model path; ``None`` there skips the likelihoods).
        write: write ``analysis/{analysis,per_step,confusion}.csv`` into the run directory.

    Returns:
        ``{"algorithm", "rows": [per-interaction dicts], "per_step": DataFrame,
        "confusion": DataFrame, "ade": float, "collisions": int}``.

    Raises:
        FileNotFoundError: incomplete run or missing recorded interactions.
    """
    from bridge.sim.engine._replay_pairs import recorded_tracks

    run_dir = Path(run_dir)
    meta = read_run_json(run_dir)
    job = meta.get("job", {})
    rec_dir = recorded if recorded is not None else job.get("interactions")
    if rec_dir in (None, "None"):
        raise FileNotFoundError(f"{run_dir}: no recorded interactions (give --recorded DIR)")
    split = job.get("split", "test")
    recs = recorded_tracks(rec_dir, split=None if split in (None, "None") else split)
    h = history_steps(meta)
    steps = pd.read_csv(run_dir / "steps.csv", dtype={"interaction_id": str})
    inter = pd.read_csv(run_dir / "interactions.csv", dtype={"interaction_id": str})
    logged = _logged(steps)
    algorithm = str(meta.get("settings", {}).get("algorithm", "unknown"))
    if model is None and job.get("model"):
        from bridge.sim.drivers._driver_models import load_driver_model

        model = load_driver_model(job["model"], backend=job.get("backend", "reference"))
    rows: list[dict[str, Any]] = []
    per_step: list[tuple[Any, ...]] = []
    all_d: list[float] = []
    for d in inter.to_dict("records"):
        iid = str(d["interaction_id"])
        if iid not in recs or iid not in logged:
            continue
        row, steps_of, dists = _score_interaction(d, recs[iid], logged[iid], h, model, algorithm)
        rows.append(row)
        per_step.extend(steps_of)
        all_d.extend(dists)
    conf = pd.DataFrame(0, index=list(DECISIONS), columns=list(DECISIONS))
    for r in rows:
        conf.loc[r["recorded_target_decision"], r["target_decision"]] += 1
    per_step_df = pd.DataFrame(
        per_step, columns=["run_id", "interaction_id", "step", "dist_merger", "dist_target",
                           "dist_mean"],
    )  # fmt: skip
    collisions = int(inter["pair_collision"].sum()) if "pair_collision" in inter else 0
    protocol = meta.get("protocol", {})
    out = {
        "algorithm": algorithm, "rows": rows, "per_step": per_step_df, "confusion": conf,
        "ade": float(np.mean(all_d)) if all_d else math.nan, "collisions": collisions,
        "protocol": {"history_s": float(protocol.get("history_s", 0.0)),
                     "uses_future": int(protocol.get("uses_future", 0))},
    }  # fmt: skip
    if write:
        conf_rows = [(k, *(int(conf.loc[k, c]) for c in DECISIONS)) for k in DECISIONS]
        write_atomic_files(run_dir / "analysis", {
            "analysis.csv": log_csv(ANALYSIS_COLUMNS, rows),
            "per_step.csv": log_csv(tuple(per_step_df.columns), per_step),
            "confusion.csv": log_csv(("recorded", *DECISIONS), conf_rows),
        })  # fmt: skip
    return out



def _score_interaction(
    d: dict[str, Any],
    rec: dict[str, Any],
    lg: dict[str, Any],
    h: int,
    model: Any,
    algorithm: str,
) -> tuple[dict[str, Any], list[tuple[Any, ...]], list[float]]:
    """One interaction's ``analysis.csv`` row, ``per_step.csv`` rows and car distances.

    ``d``: its ``interactions.csv`` row; ``rec`` / ``lg``: its recorded and logged
    trajectories; ``h``: the history steps (not scored).
    """
    iid = str(d["interaction_id"])
    fut = {k: rec[k][h:] for k in ("s1", "lat1", "s2", "lat2")}  # the scored future
    n = min(len(fut["s1"]), len(lg["s1"]))
    d1 = np.hypot(lg["s1"][:n] - fut["s1"][:n], lg["lat1"][:n] - fut["lat1"][:n])
    d2 = np.hypot(lg["s2"][:n] - fut["s2"][:n], lg["lat2"][:n] - fut["lat2"][:n])
    dt = (d1 + d2) / 2
    dists = [*d1.tolist(), *d2.tolist()]
    per_step = [(d["run_id"], iid, t, float(d1[t]), float(d2[t]), float(dt[t]))
                for t in range(n)]  # fmt: skip
    rec_dec = str(rec["target_decision"] or "none")
    reg_dec = str(d["target_decision"]) if str(d["target_decision"]) in DECISIONS else "none"
    ll_logged = ll_rec = math.nan
    if model is not None:  # both conditioned on the recorded history
        ll_logged = interaction_loglik(
            model, np.concatenate([rec["states"][:h], lg["states"]]),
            np.concatenate([rec["actions"][:h], lg["actions"]]), start=h,
        )  # fmt: skip
        ll_rec = interaction_loglik(model, rec["states"], rec["actions"], start=h)
    row = {
        "run_id": d["run_id"], "interaction_id": iid, "algorithm": algorithm,
        "n_compared": n, "traj_score": float(dt.mean()),
        "fde": float((d1[n - 1] + d2[n - 1]) / 2), "recorded_target_decision": rec_dec,
        "target_decision": reg_dec, "decision_correct": int(rec_dec == reg_dec),
        "loglik_logged": ll_logged, "loglik_recorded": ll_rec,
        "logged_steps": int(lg["actions"].shape[0]),
        "recorded_steps": int(len(rec["actions"])) - h,
    }  # fmt: skip
    return row, per_step, dists


def history_steps(meta: dict[str, Any], step: float = STEP) -> int:
    """Steps of each interaction a run was given as history (``run.json`` ``protocol``)."""
    return round(float(meta.get("protocol", {}).get("history_s", 0.0)) / step)


def decision_scores(recorded: Sequence[str], regenerated: Sequence[str]) -> dict[str, float]:
    """Deci. Score and what it means, from recorded and regenerated target decisions.

    Returns:
        ``deci_score`` (accuracy), ``deci_balanced`` (mean over the recorded classes
        ``yield``/``not_yield`` present of the share decided right), ``base_rate`` (share of
        recorded ``yield``) and ``undecided`` (count of regenerated ``none``); NaN when empty.
    """
    rec = np.asarray(list(recorded), dtype=object)
    reg = np.asarray(list(regenerated), dtype=object)
    if rec.size == 0:
        return {"deci_score": math.nan, "deci_balanced": math.nan, "base_rate": math.nan,
                "undecided": 0}  # fmt: skip
    recalls = [
        float(np.mean(reg[rec == c] == c)) for c in ("yield", "not_yield") if (rec == c).any()
    ]
    return {
        "deci_score": float(np.mean(rec == reg)),
        "deci_balanced": float(np.mean(recalls)) if recalls else math.nan,
        "base_rate": float(np.mean(rec == "yield")),
        "undecided": int(np.sum(reg == "none")),
    }


def standard_errors(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Standard errors of Traj. Score and balanced Deci. Score across the test pairs.

    Runs repeat the same pairs, so a pair is one sample: ``traj_score_se`` is the standard
    deviation over pairs of each pair's Traj. Score (mean over its runs) over ``sqrt(n)``;
    ``deci_balanced_se`` the binomial error of the balanced accuracy,
    ``sqrt(sum_c r_c (1 - r_c) / n_c) / C`` over the recorded classes ``c`` present
    (``r_c`` the pooled share decided right, ``n_c`` its pairs). NaN when undefined.
    """
    traj: dict[str, list[float]] = {}
    right: dict[str, list[int]] = {}
    klass: dict[str, str] = {}
    for r in rows:
        iid = str(r["interaction_id"])
        traj.setdefault(iid, []).append(float(r["traj_score"]))
        right.setdefault(iid, []).append(int(r["recorded_target_decision"] == r["target_decision"]))
        klass[iid] = str(r["recorded_target_decision"])
    per_pair = np.array([np.mean(v) for v in traj.values()])
    n_pairs = per_pair.size
    se_traj = float(per_pair.std(ddof=1) / math.sqrt(n_pairs)) if n_pairs > 1 else math.nan
    terms = []
    for c in ("yield", "not_yield"):
        ids = [i for i, k in klass.items() if k == c]
        if ids:
            rate = float(np.mean([x for i in ids for x in right[i]]))
            terms.append(rate * (1.0 - rate) / len(ids))
    se_deci = math.sqrt(sum(terms)) / len(terms) if terms else math.nan
    return {"traj_score_se": se_traj, "deci_balanced_se": se_deci}


def majority_row(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Table-I row of the trivial rule "always the more frequent recorded decision"."""
    seen: dict[str, str] = {}
    for r in rows:  # each test interaction once (runs repeat them)
        seen.setdefault(str(r["interaction_id"]), str(r["recorded_target_decision"]))
    rec = list(seen.values())
    n_yield = sum(d == "yield" for d in rec)
    guess = "yield" if n_yield > len(rec) - n_yield else "not_yield"
    row: dict[str, Any] = {c: math.nan for c in TABLE_COLUMNS}
    row.update(algorithm="majority", runs=0, interactions=len(rec), collisions=0)
    row.update(decision_scores(rec, [guess] * len(rec)))
    row.update(standard_errors([
        {"interaction_id": i, "traj_score": math.nan, "recorded_target_decision": d,
         "target_decision": guess} for i, d in seen.items()
    ]))  # fmt: skip
    row.update(traj_score_se=math.nan, uses_future=0)
    return row


def table_one(analyses: Sequence[dict[str, Any]], *, majority: bool = True) -> list[dict[str, Any]]:
    """One Table-I row per algorithm (its runs pooled), then the trivial majority row.

    Rows are in :data:`ALGORITHM_ORDER`; ``majority=False`` leaves the majority row out.
    """
    by_alg: dict[str, list[dict[str, Any]]] = {}
    for a in analyses:
        by_alg.setdefault(a["algorithm"], []).append(a)
    order = sorted(by_alg, key=lambda k: (list(ALGORITHM_ORDER) + [k]).index(k))
    out = []
    for alg in order:
        runs = by_alg[alg]
        rows = [r for a in runs for r in a["rows"]]
        dists = pd.concat([a["per_step"] for a in runs])
        ll_rec = [r["loglik_recorded"] for r in rows]
        ll_log = [r["loglik_logged"] for r in rows]
        n_rec = sum(r["recorded_steps"] for r in rows)
        n_log = sum(r["logged_steps"] for r in rows)
        pooled = np.concatenate([dists["dist_merger"].to_numpy(), dists["dist_target"].to_numpy()])
        out.append({
            "algorithm": alg, "runs": len(runs), "interactions": len(rows),
            "traj_score": float(np.mean([r["traj_score"] for r in rows])) if rows else math.nan,
            "ade": float(pooled.mean()) if pooled.size else math.nan,
            "fde": float(np.mean([r["fde"] for r in rows])) if rows else math.nan,
            **decision_scores([r["recorded_target_decision"] for r in rows],
                              [r["target_decision"] for r in rows]),
            "loglik_recorded_per_step": float(np.sum(ll_rec)) / n_rec if n_rec else math.nan,
            "loglik_logged_per_step": float(np.sum(ll_log)) / n_log if n_log else math.nan,
            "collisions": sum(a["collisions"] for a in runs),
            **standard_errors(rows), **_protocol(runs),
        })  # fmt: skip
    all_rows = [r for a in analyses for r in a["rows"]]
    if majority and all_rows:
        out.append({**majority_row(all_rows), "history_s": out[0]["history_s"]})
    return out


def _protocol(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The protocol shared by an algorithm's runs (one Table-I row is one protocol)."""
    seen = {tuple(sorted(a.get("protocol", {}).items())) for a in runs}
    if len(seen) != 1:
        raise ValueError(f"runs of {runs[0]['algorithm']}: replayed under different protocols "
                         f"{sorted(seen)}; analyse them apart")
    proto = dict(seen.pop())
    return {c: proto.get(c, 0) for c in PROTOCOL_COLUMNS}


def write_table_one(out_dir: str | Path, table: Sequence[dict[str, Any]]) -> Path:
    """Write ``table1.csv`` (columns :data:`TABLE_COLUMNS`) atomically."""
    return write_atomic(Path(out_dir) / "table1.csv", log_csv(TABLE_COLUMNS, table))
