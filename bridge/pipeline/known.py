"""Experiments with known drivers: the true model, its recordings, and recovery against it.

With ``[experiment.drivers] weights`` set (:class:`bridge.pipeline.config.DriversConfig`):

* the ``recording`` stage writes the true model ``true.json`` (label ``true``: the
  experiment's grid, the given weights, rationality and level set; no training) and one
  recording per level pair, ``tracks/L<merger>-<target>_s<seed>/``, by ``qlk-sumo record
  --drivers true.json`` in its own process (libsumo holds one simulation per process);
  each recording carries its ``controlled_pairs.csv`` and ``controlled_steps.csv``; with
  ``[experiment.drivers] level_switch`` above 0 the drivers change level during each
  interaction (``record --level-switch``; the true model carries that level dynamics) and
  ``controlled_steps.csv`` logs the level each car acted at;
* the ``extract`` stage (``[experiment.data] pairs = "controlled"``) keeps exactly the
  controlled pairs and writes ``fidelity.csv`` (:mod:`bridge.data.controlled`);
* the ``simulate`` stage also runs the true model (model ``true``);
* the ``analyse`` stage writes ``recovery.csv`` (:func:`recovery_rows`).

Recovery (``recovery.csv``, one row per learned algorithm, :func:`bridge.recovery.recovery`):
``pcc`` and ``scc`` between the learned and the true weights after the synthetic
experiment's normalisation (each car's weight vector scaled to unit length); for ``qlk`` also
``level_accuracy``, the share of cars (of all extracted controlled pairs, train and test)
whose MAP level under the learned weights (posterior eq. 5, uniform prior) is the level
they were driven at, and ``level_accuracy_true``, the same at the true weights.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["TRUE_MODEL", "record_known", "recovery_rows", "truth_model"]

TRUE_MODEL = "true.json"
"""File name of the true model in the recording stage."""


def truth_model(grid: dict[str, Any], drivers: Any) -> Any:
    """The true model (a :class:`qlk.model.LearnedModel` labelled ``true``).

    With the crash feature on the grid (``crash_feature = true``) and three weights per car,
    the true drivers get the grid's fixed ``crash_weight``, or 0 if it is learned (then they
    are the same drivers as on the 3-feature grid: a crash weight of 0 is exactly that
    game). Four weights per car give it explicitly (equal to a fixed ``crash_weight``).

    Args:
        grid: keyword arguments of :class:`qlk.games.merge.MergeConfig`.
        drivers: the :class:`~bridge.pipeline.config.DriversConfig`.

    Raises:
        ValueError: a car's weights do not match the grid's features.
    """
    import dataclasses

    from qlk.games.merge import FEATURE_NAMES, MergeConfig
    from qlk.model import LearnedModel
    from qlk.smoothmax import SmoothMax

    cfg = MergeConfig(**grid)
    names = cfg.feature_names
    weights = []
    pad = 0.0 if cfg.crash_weight is None else cfg.crash_weight
    for i, w in enumerate(drivers.weights):
        w = tuple(w) + ((pad,) if len(w) == len(FEATURE_NAMES) < len(names) else ())
        if len(w) != len(names):
            raise ValueError(f"experiment.drivers.weights[{i}]: expected {len(names)} weights "
                             f"({', '.join(names)}), got {len(drivers.weights[i])}")  # fmt: skip
        if cfg.crash_weight is not None and w[-1] != cfg.crash_weight:
            raise ValueError(f"experiment.drivers.weights[{i}]: the crash weight is fixed at "
                             f"{cfg.crash_weight:g} by experiment.grid.crash_weight, got "
                             f"{w[-1]:g}")  # fmt: skip
        weights.append(w)
    game_config = {
        f.name: (list(v) if isinstance(v := getattr(cfg, f.name), tuple) else v)
        for f in dataclasses.fields(cfg)
    }
    return LearnedModel(
        algorithm="true", game_name="merge", game_config=game_config,
        weights=tuple(weights), rationality=(drivers.rationality,) * 2,
        levels=drivers.levels, smooth=SmoothMax("lse"), agent_names=("car1", "car2"),
        feature_names=(names, names),
        extra={"truth": True, "level_pairs": [list(p) for p in drivers.level_pairs]},
        level_switch=(drivers.level_switch,) * 2 if drivers.level_switch > 0 else (),
    )  # fmt: skip


def record_known(
    out: Path,
    *,
    scenario: str,
    merge: str | None = None,
    grid: dict[str, Any],
    drivers: Any,
    log: Any = print,
    workers: int = 1,
) -> Path:
    """Write the true model and one known-driver recording per level pair into ``out``.

    ``workers`` recordings run at once (each in its own process); the files do not depend
    on it.

    Returns:
        The ``tracks`` folder.

    Raises:
        StageFailed: a recording failed (names its level pair and seed, with its message).
    """
    from concurrent.futures import ThreadPoolExecutor

    from bridge.pipeline.context import run_record
    from qlk.model import save_model

    model = save_model(out / TRUE_MODEL, truth_model(grid, drivers))
    tracks = out / "tracks"
    jobs = []
    for (k1, k2), seed in zip(drivers.level_pairs, drivers.seeds):
        dst = tracks / f"L{k1}-{k2}_s{seed}"
        switching = f", switching with {drivers.level_switch:g}" if drivers.level_switch else ""
        log(f"recording: ql-k drivers at levels {k1},{k2}{switching} (seed {seed}, "
            f"{drivers.duration:g} s after {drivers.warmup:g} s warm-up)")  # fmt: skip
        args = ["--scenario", scenario, "--drivers", model.name, "--driver-levels", f"{k1},{k2}",
                "--duration", f"{drivers.duration:g}", "--warmup", f"{drivers.warmup:g}",
                "--seed", str(seed), "--out", str(dst.relative_to(out)), "--region", "merge",
                "--gzip", *(["--merge", merge] if merge else []),
                *(["--level-switch", f"{rho:g}"] if (rho := drivers.level_switch) > 0 else []),
                ]  # fmt: skip
        jobs.append((args, f"recording L{k1}-{k2} seed {seed}"))
    with ThreadPoolExecutor(max_workers=max(1, int(workers))) as pool:
        for line in pool.map(lambda job: run_record(job[0], job[1], cwd=out), jobs):
            log(line)
    return tracks


def recovery_rows(
    models: dict[str, Path], truth: Path, extract_dir: Path, *, backend: str = "fast"
) -> list[dict[str, Any]]:
    """One ``recovery.csv`` row per learned model (module docstring).

    Args:
        models: the learned model file per algorithm (``qlk``, ``pr2``, ``lf``).
        truth: the true model file.
        extract_dir: the extraction of the controlled pairs (its ``controlled_pairs.csv``
            holds the true levels).
        backend: Bellman backend for the level posteriors.

    Returns:
        :func:`bridge.recovery.recovery`'s rows with ``algorithm`` the experiment's name of
        the model, and ``level_accuracy_true`` (the true model's own level accuracy on the
        same pairs) on the ``qlk`` row.
    """
    from bridge.recovery import recovery

    at_truth = recovery(truth, truth, extract_dir, backend=backend)["level_accuracy"]
    rows = []
    for alg, path in models.items():
        row = recovery(path, truth, extract_dir, backend=backend)
        row["algorithm"] = alg
        row["level_accuracy_true"] = at_truth if alg == "qlk" else float("nan")
        if alg != "qlk":
            row["level_accuracy"] = float("nan")
        rows.append(row)
    return rows
