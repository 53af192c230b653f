"""A chaos batch: a batch of replay and live runs under repeated faults, against an undisturbed one.

``python -m benchmarks.chaos --runs N --faults M --seed S --out DIR`` runs a grid of ``N`` runs
(replay and live, the three learned models ``qlk``, ``pr2``, ``lf``) twice:

* ``DIR/reference``: undisturbed, one batch;
* ``DIR/chaos``: the same runs while ``M`` faults hit it at random times: a worker killed with
  SIGKILL, the ``sumo`` process of a run that talks to SUMO over traci killed with SIGKILL
  (with libsumo SUMO lives in the worker, so a killed worker is a killed SUMO too), a disk
  full for one write (``RLIMIT_FSIZE`` in the worker of one run, so a write beyond 32 KiB fails
  with ``EFBIG``), and Ctrl-C (SIGINT to the batch's process group) once. After a fault the batch
  goes on; a batch that ends with failed or missing runs, or interrupted, is resumed until every
  run is done.

Replay runs replay the committed known-level experiment's test split
(``results/known_levels/stages``: its extraction and learned models) after a 10 s warm-up;
live runs drive the paper run's models (``results/paper/stages/learn/models``) for 30 s.
Every other replay seed talks to SUMO over traci (a separate ``sumo`` process to kill).

At the end it checks that every table (``tables/*.csv``, each run's CSV files, ``runs.csv``
without wall times) is byte-identical to the reference, that every run is there exactly once
and done, that no scratch state is left, that every interrupted batch exited with one line and
the documented code (no traceback), and that nothing outside the output folder changed (the
inputs' hashes, the batches' working directory and temporary folder). It prints the figures
and writes them to ``DIR/chaos.json``; the exit code is 0 when every check passed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from bridge.pipeline.runs import RunSpec
from tests.procs import children, cmdline, spawned_workers

REPO = Path(__file__).resolve().parents[1]
KNOWN = REPO / "results/known_levels/stages"
PAPER_MODELS = REPO / "results/paper/stages/learn/models"
MODELS = ("qlk", "pr2", "lf")
MODES = ("replay", "live")
SCENARIO = "dr_chn_merging_zs"
REPLAY_WARMUP = 10.0  # [s] of background traffic before the first replayed pair
LIVE_DURATION = 30.0  # [s] of simulated time of a live run
FULL_LIMIT = 32 * 1024  # [bytes] RLIMIT_FSIZE of the run whose disk is full
CONTROL_ENV = "QLK_CHAOS_CONTROL"
"""Folder of the driver's fault switches (set only for the disturbed batch's workers)."""
KINDS = ("worker", "sumo", "full", "sigint")
JOB = "benchmarks.chaos:chaos_job"


# ------------------------------------------------------------------ the runs
def chaos_grid(n_runs: int) -> tuple[RunSpec, ...]:
    """``n_runs`` runs cycling through replay/live x qlk/pr2/lf, seeds 0, 1, ... in each cell."""
    if n_runs < 1:
        raise ValueError(f"--runs: expected a positive number, got {n_runs}")
    cells = [(mode, model) for mode in MODES for model in MODELS]
    specs = []
    for i in range(n_runs):
        mode, model = cells[i % len(cells)]
        seed = i // len(cells)
        if mode == "replay":
            params: dict[str, Any] = {
                "mode": "replay", "model": str(KNOWN / "learn/models" / f"{model}.json"),
                "interactions": str(KNOWN / "extract"), "warmup": REPLAY_WARMUP,
                "connection": "traci" if seed % 2 else "libsumo"}
        else:
            params = {"mode": "live", "model": str(PAPER_MODELS / f"{model}.json"),
                      "duration": LIVE_DURATION, "safety": "on", "action": "sample",
                      "levels": "belief", "level_switch": 0.24}
        specs.append(RunSpec(run_id=f"{mode}__{model}__s{seed}", seed=seed, scenario=SCENARIO,
                             model=model, demand=1.0, params=params))
    return tuple(specs)


def _disk_full_switch(spec: RunSpec) -> None:
    """If the driver armed a full disk for this run, make this worker's files 32 KiB at most.

    The switch is a file ``full-<run_id>`` in the control folder; the first worker of the run
    renames it to ``.hit`` (so the fault hits one attempt). Writing past the limit then fails
    with ``EFBIG`` (SIGXFSZ is ignored), as a full disk fails a write.
    """
    control = os.environ.get(CONTROL_ENV, "")
    if not control:
        return
    armed = Path(control) / f"full-{spec.run_id}"
    try:
        os.rename(armed, armed.with_suffix(".hit"))
    except FileNotFoundError:
        return
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    hard = resource.getrlimit(resource.RLIMIT_FSIZE)[1]
    resource.setrlimit(resource.RLIMIT_FSIZE, (FULL_LIMIT, hard))


def chaos_job(spec: RunSpec, out: Path) -> None:
    """One run of the chaos batch: a short replay or live co-simulation (module doc)."""
    _disk_full_switch(spec)
    p = spec.params
    if p["mode"] == "live":
        from bridge.pipeline.live import live_job

        live_job(spec, out)
        return
    from bridge.sim.jobs import SimulationJob, run_simulation

    job = SimulationJob(
        model=p["model"], out=out, interactions=p["interactions"], seed=spec.seed,
        split="test", scenario=spec.scenario, run_id=spec.run_id, warmup=p["warmup"],
        connection=p["connection"], history=1.0, history_levels="map", lf_follower="policy")
    result = run_simulation(job)
    print(f"{spec.run_id}: {len(result.interactions)} interactions, {result.n_steps} steps")


def _batch_command(batch: Path, grid: Path, workers: int) -> int:
    """The body of one batch process (``--batch``): run the grid with resume."""
    from bridge.cli.errors import CommandError, ExitCode
    from bridge.pipeline.batch import run_batch
    from bridge.pipeline.ownership import own_output

    specs = [RunSpec.from_dict(d) for d in json.loads(grid.read_text())]
    with own_output(batch):
        summary = run_batch(specs, JOB, batch, workers=workers, resume=True, progress=False)
    if summary.failed:
        raise CommandError(f"{len(summary.failed)} of {summary.total} run(s) failed, e.g. "
                           f"{summary.failed[0]}; rerun to retry them", ExitCode.FAILED)
    print(f"batch: {summary.executed} run(s) executed, {summary.skipped} kept")
    return 0


# ------------------------------------------------------------------ processes and faults
def _sumos(batch_pid: int) -> list[int]:
    return [s for w in spawned_workers(batch_pid) for s in children(w)
            if Path(cmdline(s)[0] if cmdline(s) else "").name.startswith("sumo")]


def _kill_one(pids: Sequence[int], rng: Any) -> bool:
    if not pids:
        return False
    try:
        os.kill(int(rng.choice(list(pids))), signal.SIGKILL)
    except ProcessLookupError:
        return False
    return True


def _arm_full(batch: Path, specs: Sequence[RunSpec], control: Path, rng: Any,
              workers: int) -> bool:
    """Arm a full disk for a run that is not done and has not started (not the next ones)."""
    from bridge.pipeline.runs import run_status

    runs = batch / "runs"
    started = {p.name.split("@")[0].removeprefix(".work-") for p in runs.glob(".work-*")}
    todo = [s.run_id for s in specs
            if run_status(runs, s) != "done" and s.run_id not in started]
    if len(todo) <= workers:
        return False
    (control / f"full-{rng.choice(todo[workers:])}").write_text("")
    return True


def _inject(kind: str, proc: subprocess.Popen[str], ctx: dict[str, Any]) -> bool:
    """Inject one fault of ``kind`` into the batch process ``proc``; whether it happened."""
    rng = ctx["rng"]
    if kind == "worker":
        return _kill_one(spawned_workers(proc.pid), rng)
    if kind == "sumo":
        return _kill_one(_sumos(proc.pid), rng)
    if kind == "full":
        return _arm_full(ctx["batch"], ctx["specs"], ctx["control"], rng, ctx["workers"])
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C at the terminal: the whole process group
    return True


def _committed(batch: Path) -> int:
    runs = batch / "runs"
    return sum(1 for p in runs.glob("*/status.json") if not p.parent.name.startswith(".")
               ) if runs.exists() else 0  # fmt: skip


# ------------------------------------------------------------------ checks
def _hash_tree(paths: Sequence[Path]) -> dict[str, str]:
    out = {}
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def _strip_wall(text: str) -> str:
    return "\n".join(ln.rsplit(",", 1)[0] for ln in text.splitlines())


def compare_batches(reference: Path, chaos: Path, specs: Sequence[RunSpec]) -> list[str]:
    """Differences between two finished batches of ``specs`` (empty: identical)."""
    problems = []
    ids = [s.run_id for s in specs]
    names = {p.name for p in (reference / "tables").glob("*.csv")}
    if names != {p.name for p in (chaos / "tables").glob("*.csv")}:
        problems.append("tables: another set of tables")
    for name in sorted(names):
        a, b = (reference / "tables" / name), (chaos / "tables" / name)
        if not b.exists() or a.read_bytes() != b.read_bytes():
            problems.append(f"tables/{name}: differs")
        with b.open() if b.exists() else open(os.devnull) as fh:
            col = [ln.split(",", 1)[0] for ln in fh.read().splitlines()[1:]]
        order = list(dict.fromkeys(col))
        if any(col[i] != col[i - 1] and col[i] in col[:i] for i in range(1, len(col))):
            problems.append(f"tables/{name}: a run's rows appear twice")
        if [r for r in ids if r in order] != order:
            problems.append(f"tables/{name}: runs out of grid order or unknown")
    if _strip_wall((reference / "runs.csv").read_text()) != _strip_wall(
            (chaos / "runs.csv").read_text()):
        problems.append("runs.csv: differs (wall times aside)")
    entries = sorted(p.name for p in (chaos / "runs").iterdir())
    if entries != sorted(ids):
        extra = sorted(set(entries) - set(ids))[:3]
        lost = sorted(set(ids) - set(entries))[:3]
        problems.append(f"runs/: left over {extra}, lost {lost}")
    for run_id in ids:
        a, b = reference / "runs" / run_id, chaos / "runs" / run_id
        if not (b / "DONE").exists():
            problems.append(f"runs/{run_id}: not done")
            continue
        for f in sorted(a.glob("*.csv")):
            if not (b / f.name).exists() or f.read_bytes() != (b / f.name).read_bytes():
                problems.append(f"runs/{run_id}/{f.name}: differs")
    return problems


def _check_exit(rc: int, err: str, interrupted: bool) -> list[str]:
    """The documented exit of one batch process: 0, 3 (failed runs) or 130, one line."""
    problems = []
    lines = [ln for ln in err.splitlines() if ln.startswith("qlk-sumo batch: ")]
    if "Traceback" in err:
        problems.append(f"exit {rc}: a traceback on stderr")
    if rc == 130:
        if not interrupted or len(lines) != 1 or "interrupted" not in lines[0]:
            problems.append(f"exit 130: expected one 'interrupted' line after a Ctrl-C: {err!r}")
    elif rc == 3:
        if len(lines) != 1 or "run(s) failed" not in lines[0]:
            problems.append(f"exit 3: expected one line naming the failed runs: {err!r}")
    elif rc != 0 or lines:
        problems.append(f"exit {rc}: unexpected: {err[-500:]!r}")
    return problems


# ------------------------------------------------------------------ the driver
def _start(batch: Path, grid: Path, workers: int, env: dict[str, str], cwd: Path
           ) -> subprocess.Popen[str]:
    """Start one batch process in its own process group (its Ctrl-C reaches the workers)."""
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks.chaos", "--batch", str(batch), "--grid", str(grid),
         "--workers", str(workers)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd, env=env,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip


def _environment(out: Path, control: Path | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != CONTROL_ENV}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    env["TMPDIR"] = str(out / "tmp")
    if control is not None:
        env[CONTROL_ENV] = str(control)
    return env


def _schedule(n_runs: int, n_faults: int, workers: int, rng: Any) -> list[tuple[int, str]]:
    """The faults: (runs committed before it, kind), Ctrl-C once, every kind at least once."""
    if n_faults < len(KINDS):
        raise ValueError(f"--faults: expected at least {len(KINDS)} (one of each kind)")
    kinds = [*KINDS, *(("worker", "sumo", "full")[i % 3] for i in range(n_faults - len(KINDS)))]
    rng.shuffle(kinds)
    last = max(2, n_runs - 3 * workers)
    at = sorted(int(x) for x in rng.integers(0, last, size=n_faults))
    return list(zip(at, kinds, strict=True))


def _chaos_batches(specs: Sequence[RunSpec], out: Path, grid: Path, *, n_faults: int,
                   seed: int, workers: int, log: Callable[[str], None]) -> dict[str, Any]:
    """Run the disturbed batch to completion; return the fault and resume figures."""
    import numpy as np

    rng = np.random.default_rng(seed)
    batch, control = out / "chaos", out / "control"
    control.mkdir(exist_ok=True)
    ctx = {"rng": rng, "batch": batch, "specs": specs, "control": control, "workers": workers}
    faults = _schedule(len(specs), n_faults, workers, rng)
    injected: Counter[str] = Counter()
    missed: Counter[str] = Counter()
    problems: list[str] = []
    exits: list[int] = []
    while True:
        proc = _start(batch, grid, workers, _environment(out, control), out / "cwd")
        interrupted, due = False, 0.0
        while proc.poll() is None:
            time.sleep(0.1)
            if not faults or _committed(batch) < faults[0][0]:
                continue
            due = due or time.monotonic() + float(rng.uniform(0.0, 4.0))
            if time.monotonic() < due:
                continue
            kind = faults[0][1]
            if _inject(kind, proc, ctx):
                injected[kind] += 1
                interrupted |= kind == "sigint"
                log(f"chaos: fault {sum(injected.values())}: {kind} after "
                    f"{_committed(batch)} runs committed")
                faults.pop(0)
                due = 0.0
            elif time.monotonic() > due + 120.0:  # e.g. no traci run left to kill SUMO in
                missed[kind] += 1
                faults.pop(0)
                due = 0.0
        _, err = proc.communicate()
        exits.append(proc.returncode)
        problems += _check_exit(proc.returncode, err, interrupted)
        if proc.returncode == 0 or len(exits) > 3 * n_faults + 5:
            break
        log(f"chaos: batch exited {proc.returncode}; resuming")
    for _, kind in faults:
        missed[kind] += 1
    hits = len(list(control.glob("*.hit")))
    injected["full"] = hits  # an armed full disk counts when its run hit it
    missed["full"] += len([p for p in control.glob("full-*") if p.suffix != ".hit"])
    return {"injected": dict(injected), "missed": dict(+missed), "exits": exits,
            "resumes": len(exits) - 1, "problems": problems}


def run_chaos(n_runs: int, n_faults: int, seed: int, out: str | Path, *, workers: int = 2,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the reference and the disturbed batch, compare them; return the report.

    Args:
        n_runs: Runs in the grid.
        n_faults: Faults injected into the disturbed batch (at least one of each kind).
        seed: Seed of the fault schedule and targets.
        out: Output folder (created; must not hold an earlier chaos batch).
        workers: Worker processes of each batch.
        log: Where progress lines go.
    """
    out = Path(out).resolve()
    if (out / "chaos").exists() or (out / "reference").exists():
        raise ValueError(f"--out: {out} already holds a chaos batch; choose a new folder")
    for sub in ("tmp", "cwd"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    specs = chaos_grid(n_runs)
    grid = out / "grid.json"
    grid.write_text(json.dumps([s.to_dict() for s in specs], indent=1) + "\n")
    inputs = [KNOWN / "extract", KNOWN / "learn/models", PAPER_MODELS]
    before = _hash_tree(inputs)
    t0 = time.monotonic()
    ref = _start(out / "reference", grid, workers, _environment(out, None), out / "cwd")
    _, err = ref.communicate()
    if ref.returncode != 0:
        raise RuntimeError(f"the undisturbed batch failed (exit {ref.returncode}): {err[-800:]}")
    t_ref = time.monotonic() - t0
    log(f"chaos: reference batch of {n_runs} runs done in {t_ref:.0f} s")
    reference = _hash_tree([out / "reference"])
    report = _chaos_batches(specs, out, grid, n_faults=n_faults, seed=seed, workers=workers,
                            log=log)
    problems = report.pop("problems") + compare_batches(out / "reference", out / "chaos", specs)
    if _hash_tree(inputs) != before:
        problems.append("inputs changed")
    if _hash_tree([out / "reference"]) != reference:
        problems.append("the reference batch changed")
    for sub in ("tmp", "cwd"):
        if any((out / sub).iterdir()):
            problems.append(f"{sub}: the batches left {sorted(os.listdir(out / sub))[:3]}")
    leftovers = [p.name for p in (out / "chaos").rglob(".*") if p.name != ".qlk-sumo.lock"]
    if leftovers:
        problems.append(f"chaos: scratch state left: {leftovers[:3]}")
    report.update(runs=n_runs, seed=seed, workers=workers, reference_s=round(t_ref, 1),
                  chaos_s=round(time.monotonic() - t0 - t_ref, 1), problems=problems,
                  identical=not problems)
    (out / "chaos.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.chaos``: see the module doc."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.chaos", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=102, help="runs in the grid (default 102)")
    ap.add_argument("--faults", type=int, default=12, help="faults to inject (default 12)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fault schedule")
    ap.add_argument("--out", type=Path, help="output folder (new)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--batch", type=Path, help=argparse.SUPPRESS)  # one batch process
    ap.add_argument("--grid", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.batch is not None:
        from bridge.cli.errors import run_command

        return run_command("batch", lambda: _batch_command(args.batch, args.grid, args.workers))
    if args.out is None:
        ap.error("--out: required")
    report = run_chaos(args.runs, args.faults, args.seed, args.out, workers=args.workers)
    print(json.dumps({k: report[k] for k in ("runs", "injected", "missed", "resumes", "exits",
                                             "identical", "problems")}))
    return 0 if report["identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
