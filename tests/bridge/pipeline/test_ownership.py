"""The output-folder lock, scratch folders and the sweep (bridge.pipeline.ownership)."""

from __future__ import annotations

import fcntl
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.pipeline.ownership import (
    LOCK_NAME,
    OutputLocked,
    lock_file_for,
    own_output,
    pid_alive,
    scratch_dir,
    scratch_owner,
    sweep_stale,
)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    assert not pid_alive(proc.pid)
    return proc.pid


def _hold_elsewhere(lock: Path, pid: int) -> int:
    """Lock ``lock`` through another open file description, recording ``pid`` as holder."""
    fd = os.open(lock, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    rec = {"pid": pid, "started": "2026-01-01T00:00:00+00:00", "host": socket.gethostname(),
           "command": "qlk-sumo run x.toml"}
    os.write(fd, json.dumps(rec).encode())
    return fd


def test_lock_is_exclusive_reentrant_and_leaves_nothing(tmp_path: Path):
    out = tmp_path / "run"
    with own_output(out) as folder:
        assert folder == out and (out / LOCK_NAME).exists()
        rec = json.loads((out / LOCK_NAME).read_text())
        assert rec["pid"] == os.getpid() and rec["started"]
        with own_output(out):  # the same process again: fine
            pass
        assert (out / LOCK_NAME).exists()
        (out / "result.csv").write_text("x\n")
    assert not (out / LOCK_NAME).exists()
    assert (out / "result.csv").exists()


def test_a_folder_made_for_nothing_is_removed(tmp_path: Path):
    with pytest.raises(ValueError, match="bad input"):
        with own_output(tmp_path / "new" / "run"):
            raise ValueError("bad input")
    assert not (tmp_path / "new" / "run").exists()


def test_live_holder_is_refused_with_pid_and_start(tmp_path: Path):
    out = tmp_path / "run"
    out.mkdir()
    fd = _hold_elsewhere(out / LOCK_NAME, os.getpid())
    try:
        with pytest.raises(OutputLocked) as info:
            with own_output(out):
                raise AssertionError("must not get here")
        msg = str(info.value)
        assert f"pid {os.getpid()}, started 2026-01-01T00:00:00+00:00" in msg
        assert "qlk-sumo run x.toml" in msg and "nothing was changed" in msg
        assert info.value.holder is not None and info.value.holder.pid == os.getpid()
    finally:
        os.close(fd)


def test_lock_kept_by_an_orphan_of_a_dead_holder_is_taken_over(tmp_path: Path):
    out = tmp_path / "run"
    out.mkdir()
    dead = _dead_pid()
    fd = _hold_elsewhere(out / LOCK_NAME, dead)  # e.g. a forked child of the dead holder
    notes: list[str] = []
    try:
        with own_output(out, log=notes.append):
            assert json.loads((out / LOCK_NAME).read_text())["pid"] == os.getpid()
    finally:
        os.close(fd)
    assert len(notes) == 1 and f"took over from pid {dead}" in notes[0]


def test_lock_file_of_a_killed_holder_is_taken_over_with_a_note(tmp_path: Path):
    out = tmp_path / "run"
    out.mkdir()
    dead = _dead_pid()
    (out / LOCK_NAME).write_text(json.dumps({"pid": dead, "started": "2026-01-01T00:00:00",
                                             "host": socket.gethostname(), "command": ""}))
    notes: list[str] = []
    with own_output(out, log=notes.append):
        pass
    assert notes == [f"note: {out}: took over from pid {dead}, started 2026-01-01T00:00:00 "
                     f"(no longer running)"]


def test_file_outputs_lock_beside_the_file(tmp_path: Path):
    model = tmp_path / "models" / "qlk.json"
    assert lock_file_for(model, file=True) == tmp_path / "models" / ".qlk.json.lock"
    with own_output(model, file=True) as folder:
        assert folder == model.parent and (folder / ".qlk.json.lock").exists()
        with own_output(tmp_path / "models" / "pr2.json", file=True):  # another file: fine
            pass


def test_unwritable_folder_fails_before_the_work(tmp_path: Path, monkeypatch):
    import errno
    import tempfile

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    out = tmp_path / "run"
    out.mkdir()
    monkeypatch.setattr(tempfile, "mkstemp", full)
    with pytest.raises(OSError, match="No space left") as info:
        with own_output(out):
            raise AssertionError("must not get here")
    assert info.value.filename == str(out)
    assert not (out / LOCK_NAME).exists()


def test_scratch_folders_carry_the_pid_and_usual_permissions(tmp_path: Path):
    s = scratch_dir(tmp_path, "work-run_1")
    assert scratch_owner(s.name) == os.getpid() and s.name.startswith(".work-run_1@")
    umask = os.umask(0)
    os.umask(umask)
    assert s.stat().st_mode & 0o777 == 0o777 & ~umask
    assert scratch_owner("run_1") is None and scratch_owner(".work-a@b@12-x_y") == 12


def test_sweep_removes_only_what_dead_owners_left(tmp_path: Path):
    dead = _dead_pid()
    runs = tmp_path / "runs"
    live = scratch_dir(runs, "work-a")
    (runs / f".work-b@{dead}-abc").mkdir(parents=True)
    (runs / f".tmp-b@{dead}-abc").mkdir()
    (runs / ".work-legacy-abc").mkdir()
    (runs / "done_run").mkdir()
    (runs / ".table1.csv.x1y2.tmp").write_text("half")
    removed = sweep_stale(tmp_path)
    assert sorted(p.name for p in removed) == sorted([f".work-b@{dead}-abc", f".tmp-b@{dead}-abc"])
    assert live.exists() and (runs / ".work-legacy-abc").exists()
    assert (runs / ".table1.csv.x1y2.tmp").exists()
    # the lock holder of any folder (e.g. the user's home): the names of other programs stay
    assert sweep_stale(tmp_path, owner=True) == []
    (tmp_path / "experiment.json").write_text("{}")  # a run folder: also pid-less leftovers
    removed = sweep_stale(tmp_path, owner=True)
    assert sorted(p.name for p in removed) == [".table1.csv.x1y2.tmp", ".work-legacy-abc"]
    assert live.exists() and (runs / "done_run").exists()


def test_sweep_stays_within_its_depth(tmp_path: Path):
    dead = _dead_pid()
    deep = tmp_path / "a" / "b" / "c" / "d" / f".work-x@{dead}-abc"
    deep.mkdir(parents=True)
    shallow = tmp_path / "a" / "b" / "c" / f".work-x@{dead}-abc"
    shallow.mkdir()
    assert sweep_stale(tmp_path) == [shallow]
    assert deep.exists()
