"""The Ctrl-C campaign: ``run``, ``batch``, ``record``, ``extract``, ``learn`` and ``simulate``
interrupted at random moments, as a user does at the terminal.

``python -m tests.faults.ctrl_c --trials 200 --seed 0 --out DIR [--parallel 2]`` first runs
each command undisturbed twice on the tiny experiment of :mod:`tests.faults.conftest` (the
result files that are the same both times are the ones compared; the first run's wall time
sets the delays). Each trial then starts one command (cycling through the six) in its own
process group, sends SIGINT to the group after a delay drawn uniformly from
``[0, 1.1 x its undisturbed time]`` and checks:

* the exit code is 130 with exactly one line ``qlk-sumo CMD: interrupted...`` and no traceback
  (or 0, when the command finished before the signal; counted apart); a signal that lands
  while the interpreter itself starts, before it runs any of the project's code, ends the
  process as Python does (killed by SIGINT with nothing printed, or its ``init_import_site``
  fatal error): such a trial is counted apart (``interpreter_start``) and its other checks
  still apply;
* no half-written file: no ``.*.tmp`` file, no scratch folder of the interrupted processes,
  and every result file present is byte-identical to the undisturbed one (a batch table of
  an interrupted batch holds the finished runs' rows of the undisturbed table);
* every simulation run that was finished is kept (its attempt token survives the rerun);
* the rerun (the same command; ``batch`` with ``--resume``) exits 0 with the same files.

Trials run ``--parallel`` at a time (the load: each ``run`` and ``batch`` has two workers).
It prints the figures as one JSON line and writes every trial to ``DIR/trials.csv``; the exit
code is 0 when every trial passed.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

from tests.faults.conftest import ROOT, cmd, qlk_env, toml

NET = ROOT / "sumo_scenarios/dr_chn_merging_zs/dr_chn_merging_zs.net.xml"
COMMANDS = ("run", "batch", "record", "extract", "learn", "simulate")
_VOLATILE = ("log.txt", "status.json", ".qlk-sumo.lock")


@dataclass
class Trial:
    """One interrupted command and what the checks found."""

    index: int
    command: str
    delay: float
    """Seconds between the start and the SIGINT."""
    code: int
    """Exit code of the interrupted command."""
    seconds: float
    """From the SIGINT to the exit."""
    problems: str
    """``; ``-separated failed checks (empty: passed)."""
    interpreter_start: bool = False
    """The signal ended the interpreter's own start-up (module doc)."""


def _args(command: str, work: Path, up: Path, cfg: Path) -> list[str | Path]:
    """The command line (without ``qlk-sumo``) of one trial writing into ``work``."""
    return {
        "run": ["run", cfg, "--quiet"],
        "batch": ["batch", cfg, "--quiet"],
        "record": ["record", "--scenario", "dr_chn_merging_zs", "--duration", "40", "--seed",
                   "3", "--out", work / "out"],
        "extract": ["extract", "--tracks", up / "stages/recording/tracks", "--net", NET,
                    "--out", work / "out"],
        "learn": ["learn", "--demonstrations", up / "stages/extract", "--out",
                  work / "out/qlk.json", "--iterations", "1", "--quiet"],
        "simulate": ["simulate", "--model", up / "stages/learn/models/qlk.json",
                     "--interactions", up / "stages/extract", "--out", work / "out"],
    }[command]


def _prepare(command: str, work: Path, up: Path) -> tuple[Path, Path]:
    """A fresh trial folder; return the experiment TOML and the output folder checked."""
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    out = work / "out"
    if command == "run":  # the stages from the extraction on: extract, learn, simulate, ...
        shutil.copytree(up, out, symlinks=True)
        for stage in ("extract", "learn"):
            shutil.rmtree(out / "stages" / stage)
    elif command == "batch":
        shutil.copytree(up, out, symlinks=True)
    return toml(work / "e.toml", out), out


def _files(out: Path) -> dict[str, bytes]:
    """Every visible file under ``out`` (relative name -> content)."""
    if not out.exists():
        return {}
    found = {}
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out)
        if p.is_file() and not any(part.startswith(".") for part in rel.parts):
            found[str(rel)] = p.read_bytes()
    return found


def _start(args: Sequence[str | Path], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=cwd, env=qlk_env(), start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _group_pids(pgid: int) -> set[int]:
    """Live processes of process group ``pgid``."""
    pids = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid:
                pids.add(int(d.name))
    return pids


def _attempts(out: Path) -> dict[str, str]:
    """Finished simulation runs (``DONE``) and their attempt tokens."""
    found = {}
    for done in out.glob("**/runs/*/DONE"):
        if not done.parent.name.startswith("."):
            status = json.loads((done.parent / "status.json").read_text())
            found[str(done.parent.relative_to(out))] = str(status["attempt"])
    return found


def _leftovers(out: Path, pids: set[int]) -> list[str]:
    """Half-written files and scratch folders of the interrupted processes."""
    bad = []
    for p in out.rglob(".*") if out.exists() else []:
        name = p.name
        owner = name.split("@", 1)[1].split("-", 1)[0] if "@" in name else ""
        if (name.endswith(".tmp") or (owner.isdigit() and int(owner) in pids)
                or name == ".qlk-sumo.lock"):
            bad.append(str(p.relative_to(out)))
    return bad


@dataclass
class Reference:
    """One command's undisturbed result."""

    seconds: float
    files: dict[str, bytes]
    """The result files that were the same in two undisturbed runs."""


def reference(command: str, base: Path, up: Path) -> Reference:
    """Run ``command`` undisturbed twice; keep the files that came out the same."""
    runs = []
    for k in range(2):
        cfg, out = _prepare(command, base / f"ref-{command}-{k}", up)
        t0 = time.monotonic()
        res = subprocess.run(cmd(*_args(command, out.parent, up, cfg)), capture_output=True,
                             text=True, cwd=out.parent, env=qlk_env(), check=False)
        if res.returncode != 0:
            raise RuntimeError(f"{command}: the undisturbed run failed: {res.stderr[-500:]}")
        runs.append((time.monotonic() - t0, _files(out)))
    (seconds, a), (_, b) = runs
    same = {k: v for k, v in a.items() if b.get(k) == v and Path(k).name not in _VOLATILE}
    return Reference(seconds, same)


def _check(out: Path, ref: Reference, files: dict[str, bytes], *, partial: bool = False
           ) -> list[str]:
    """Result files that differ from the undisturbed ones.

    With ``partial`` (an interrupted batch), a batch table (``tables/*.csv``) may hold the
    finished runs only: its header and each of its rows must be the undisturbed table's.
    """
    bad = []
    for name, data in files.items():
        if name not in ref.files or ref.files[name] == data:
            continue
        if partial and "tables/" in name:
            want = ref.files[name].splitlines()
            rows = data.splitlines()
            if rows[:1] == want[:1] and set(rows) <= set(want):
                continue
        bad.append(f"{name}: differs from the undisturbed run")
    return bad


def trial(index: int, command: str, delay: float, work: Path, up: Path,
          ref: Reference) -> Trial:
    """Interrupt ``command`` after ``delay`` seconds, check, rerun and check again."""
    cfg, out = _prepare(command, work, up)
    args = _args(command, work, up, cfg)
    proc = _start(args, work)
    time.sleep(delay)
    pids = _group_pids(proc.pid) | {proc.pid}
    t_sig = time.monotonic()
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        pass
    _, err = proc.communicate(timeout=600)
    took = time.monotonic() - t_sig
    problems: list[str] = []
    lines = [ln for ln in err.splitlines() if ln.startswith(f"qlk-sumo {command}: ")]
    early = _interpreter_start(proc.returncode, err)
    if "Traceback" in err and not early:
        problems.append("a traceback on stderr")
    if early:
        pass
    elif proc.returncode == 130:
        if len(lines) != 1 or "interrupted" not in lines[0] or len(err.splitlines()) != 1:
            problems.append(f"expected one 'interrupted' line, got {err.strip()[-300:]!r}")
    elif proc.returncode != 0:
        problems.append(f"exit {proc.returncode}: {err.strip()[-300:]!r}")
    problems += [f"left {name}" for name in _leftovers(out, pids)]
    problems += _check(out, ref, _files(out), partial=True)
    kept = _attempts(out)
    rerun = [*args, "--resume"] if command == "batch" else args
    res = subprocess.run(cmd(*rerun), capture_output=True, text=True, cwd=work, env=qlk_env(),
                         check=False, timeout=900)
    if res.returncode != 0:
        problems.append(f"rerun: exit {res.returncode}: {res.stderr.strip()[-300:]!r}")
    files = _files(out)
    problems += [f"rerun: {p}" for p in _check(out, ref, files)]
    problems += [f"rerun: {name} missing" for name in ref.files if name not in files]
    after = _attempts(out)
    problems += [f"finished run {r} was rerun" for r, a in kept.items() if after.get(r) != a]
    shutil.rmtree(work, ignore_errors=True)
    return Trial(index, command, round(delay, 3), proc.returncode, round(took, 2),
                 "; ".join(problems), early)


def _interpreter_start(code: int, err: str) -> bool:
    """Whether the SIGINT ended the interpreter before it ran the project's first line."""
    return (code == -signal.SIGINT and not err.strip()) or err.startswith(
        "Fatal Python error: init_import_site")


def upstream(base: Path) -> Path:
    """The tiny experiment up to and including ``learn``."""
    out = base / "upstream"
    if not (out / "stages/learn/manifest.json").exists():
        res = subprocess.run(cmd("run", toml(base / "up.toml", out), "--stage", "learn",
                                 "--quiet"), capture_output=True, text=True, cwd=ROOT,
                             env=qlk_env(), check=False)
        if res.returncode != 0:
            raise RuntimeError(f"the tiny experiment failed: {res.stderr[-500:]}")
    return out


def campaign(n_trials: int, seed: int, base: Path, *, parallel: int = 2,
             commands: Sequence[str] = COMMANDS) -> list[Trial]:
    """Run the campaign (module doc); return the trials."""
    import numpy as np

    base = base.resolve()
    base.mkdir(parents=True, exist_ok=True)
    up = upstream(base)
    refs = {c: reference(c, base, up) for c in commands}
    rng = np.random.default_rng(seed)
    plan = [(i, commands[i % len(commands)]) for i in range(n_trials)]
    delays = [float(rng.uniform(0.0, 1.1 * refs[c].seconds)) for _, c in plan]
    fields = [f.name for f in dataclasses.fields(Trial)]
    with (base / "trials.csv").open("w", newline="") as fh, \
            ThreadPoolExecutor(max_workers=parallel) as pool:
        w = csv.DictWriter(fh, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        futures = [pool.submit(trial, i, c, d, base / f"trial-{i}", up, refs[c])
                   for (i, c), d in zip(plan, delays, strict=True)]
        trials = []
        for future in as_completed(futures):  # each row as it comes: a long campaign's figures
            trials.append(future.result())
            w.writerow(asdict(trials[-1]))
            fh.flush()
    trials.sort(key=lambda t: t.index)
    return trials


def summary(trials: Sequence[Trial]) -> dict[str, object]:
    """The campaign's figures: trials, exits by code, failures, slowest exit after SIGINT."""
    by = Counter((t.command, t.code) for t in trials)
    return {
        "trials": len(trials),
        "exit_130": sum(t.code == 130 for t in trials),
        "finished_first": sum(t.code == 0 for t in trials),
        "interpreter_start": sum(t.interpreter_start for t in trials),
        "failed": sum(bool(t.problems) for t in trials),
        "by_command": {c: {str(k): n for (cc, k), n in sorted(by.items()) if cc == c}
                       for c in dict.fromkeys(t.command for t in trials)},
        "max_exit_s": max((t.seconds for t in trials if t.code == 130), default=0.0),
        "problems": [f"{t.index} {t.command} @{t.delay}s: {t.problems}" for t in trials
                     if t.problems][:20],
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m tests.faults.ctrl_c``: see the module doc."""
    ap = argparse.ArgumentParser(prog="python -m tests.faults.ctrl_c", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="work folder")
    ap.add_argument("--parallel", type=int, default=2, help="trials at a time (default 2)")
    args = ap.parse_args(argv)
    trials = campaign(args.trials, args.seed, args.out, parallel=args.parallel)
    report = summary(trials)
    print(json.dumps(report))
    return 0 if not report["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
