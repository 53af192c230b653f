"""One owner per output folder: the lock, the scratch folders and the sweep of stale state.

Every ``qlk-sumo`` command that writes an output folder holds :func:`own_output` on it for the
whole command: an advisory ``fcntl.flock`` on ``<folder>/.qlk-sumo.lock`` (for a single output
file such as a model, ``<dir>/.<file>.lock`` beside it). The lock file records the holder
(pid, start time, host, command). A second process that finds the lock held gets
:class:`OutputLocked` (the CLI turns it into one line and exit code 75, EX_TEMPFAIL) before it
touches anything. The kernel drops a ``flock`` when its holder dies, so a lock left by a killed
process is simply taken over (and said so); if the lock is still held but the recorded holder
is dead (a forked child inherited the descriptor), the lock file is replaced.

Scratch folders belong to the process that made them: :func:`scratch_dir` puts the pid in the
name (``.<label>@<pid>-<random>``). :func:`sweep_stale` removes scratch folders whose owner is
dead; the lock holder also removes the nameless leftovers of older versions (``.tmp-*``,
``.work-*``, ``.old-*``, ``.<stage>-*``) and half-written ``.*.tmp`` files. The sweep runs when
a process takes the lock, so stale state never outlives the next start.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
import re
import shlex
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "LOCK_NAME",
    "Holder",
    "OutputLocked",
    "check_writable",
    "last_output",
    "lock_file_for",
    "own_output",
    "pid_alive",
    "scratch_dir",
    "scratch_owner",
    "set_command_line",
    "sweep_stale",
]

LOCK_NAME = ".qlk-sumo.lock"
"""Lock file in an output folder (hidden: folder hashes skip it)."""

_SCRATCH = re.compile(r"^\.(?P<label>.+)@(?P<pid>\d+)-[0-9a-z_]+$")
"""Scratch folder names: ``.<label>@<pid>-<random>`` (random part of ``tempfile.mkdtemp``)."""

_LEGACY = re.compile(r"^\.(tmp-|work-|old-|(network|recording|extract|learn|simulate|analyse"
                     r"|report)-).+")
"""Scratch names of earlier versions (no pid); only a lock holder removes them."""

_TMP_FILE = re.compile(r"^\..+\.tmp$")
"""Temporary files of :func:`qlk.atomic.write_atomic` and ``bridge.sim.engine``."""

SWEEP_DEPTH = 4
"""Folder levels :func:`sweep_stale` looks at (``RUN/stages/simulate/runs/.work-*`` is 4)."""

_held: dict[str, list[int]] = {}  # lock file -> [fd, depth]: re-entrant within one process
_roots: list[Path] = []  # output folders locked by this process, most recent last
_command: list[str] = []  # the command line recorded in lock files (default sys.argv)


@dataclass(frozen=True)
class Holder:
    """Who holds an output folder (the content of its lock file)."""

    pid: int
    """Process id of the holder."""
    started: str
    """When the holder took the lock (local time, ISO 8601, seconds)."""
    host: str
    """Host name of the holder."""
    command: str
    """The holder's command line."""

    def describe(self) -> str:
        """``pid 1234, started 2026-01-01T12:00:00+01:00``."""
        return f"pid {self.pid}, started {self.started}"


class OutputLocked(RuntimeError):
    """The output folder is held by another live process (exit code 75 on the CLI)."""

    def __init__(self, folder: Path, holder: Holder | None) -> None:
        self.folder = folder
        self.holder = holder
        who = holder.describe() if holder else "pid unknown"
        cmd = f" ({holder.command})" if holder and holder.command else ""
        super().__init__(
            f"{folder}: in use by another qlk-sumo process, {who}{cmd}; nothing was "
            f"changed; wait for it to finish or stop it, then rerun")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (zombies count as dead)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    try:  # a zombie (killed, not yet reaped) holds nothing any more
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[-1].split()[0] != b"Z"
    except OSError:
        return True


def lock_file_for(output: str | os.PathLike[str], *, file: bool = False) -> Path:
    """The lock file of an output folder, or (``file=True``) of a single output file."""
    p = Path(output)
    return p.parent / f".{p.name}.lock" if file else p / LOCK_NAME


def last_output() -> Path | None:
    """The output folder this process locked most recently (``None`` if none)."""
    return _roots[-1] if _roots else None


def check_writable(folder: str | os.PathLike[str]) -> None:
    """Create and remove a file in ``folder``: fail now, not after the work.

    Raises:
        OSError: the folder cannot be written (``EACCES``, ``EROFS``, ``ENOSPC``, ...); the
            error names the folder.
    """
    folder = Path(folder)
    try:
        fd, name = tempfile.mkstemp(prefix=f".write-check@{os.getpid()}-", suffix=".tmp",
                                    dir=folder)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(folder)) from None
    os.close(fd)
    os.unlink(name)


def _read_holder(fd: int) -> Holder | None:
    for _ in range(25):  # the holder writes its record right after locking
        try:
            data = json.loads(os.pread(fd, 4096, 0).decode() or "null")
        except (ValueError, OSError):
            data = None
        if isinstance(data, dict) and isinstance(data.get("pid"), int):
            return Holder(int(data["pid"]), str(data.get("started", "")),
                          str(data.get("host", "")), str(data.get("command", "")))
        time.sleep(0.02)
    return None


def _same_file(fd: int, path: Path) -> bool:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _acquire(lock: Path) -> tuple[int, Holder | None]:
    """Lock ``lock`` (create it); return the descriptor and a dead previous holder, if any."""
    orphaned: Holder | None = None
    for _ in range(50):
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            if (holder is not None and holder.host == socket.gethostname()
                    and not pid_alive(holder.pid) and _same_file(fd, lock)):
                # the recorded holder is dead but a process it forked keeps the lock: replace
                # the lock file (new inode); that orphan no longer owns anything
                os.unlink(lock)
                os.close(fd)
                orphaned = holder
                continue
            os.close(fd)
            raise OutputLocked(lock.parent, holder) from None
        except BaseException:
            os.close(fd)
            raise
        if not _same_file(fd, lock):  # the previous owner removed it while we waited: retry
            os.close(fd)
            continue
        previous = _read_holder(fd) if os.fstat(fd).st_size else None
        return fd, previous or orphaned
    raise OSError(errno.EAGAIN, "lock file keeps changing", str(lock))  # pragma: no cover


def set_command_line(argv: list[str]) -> None:
    """The command line lock files record for this process (default: ``sys.argv``)."""
    _command[:] = [str(a) for a in argv]


def _record(fd: int) -> None:
    now = _dt.datetime.now().astimezone().replace(microsecond=0).isoformat()
    rec = {"pid": os.getpid(), "started": now, "host": socket.gethostname(),
           "command": " ".join(shlex.quote(a) for a in (_command or sys.argv))}
    data = (json.dumps(rec, sort_keys=True) + "\n").encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)


@contextlib.contextmanager
def own_output(output: str | os.PathLike[str], *, file: bool = False,
               log: Callable[[str], None] | None = None) -> Iterator[Path]:
    """Hold an output folder (or output file) for the duration of the block.

    Creates the folder, takes the lock, checks that the folder is writable and sweeps stale
    scratch state; at the end it releases the lock and removes the lock file (and the folder,
    if this call created it and it stayed empty). Re-entrant within one process (an inner call
    for the same output is a no-op).

    Args:
        output: The output folder, or with ``file=True`` the output file.
        file: ``output`` is a file; its lock file goes beside it.
        log: Where a note on a taken-over lock goes (default: stderr).

    Yields:
        The output folder (for a file: its parent folder).

    Raises:
        OutputLocked: another live process holds it; nothing was changed.
        OSError: the folder cannot be created or written.
    """
    out = Path(output)
    folder = out.parent if file else out
    lock = lock_file_for(out, file=file)
    key = os.path.realpath(lock)
    if key in _held:
        _held[key][1] += 1
        try:
            yield folder
        finally:
            _held[key][1] -= 1
        return
    created = not folder.exists()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, previous = _acquire(lock)
    except OSError as exc:  # name the folder, not the lock file
        raise OSError(exc.errno, exc.strerror, str(folder)) from None
    try:
        _held[key] = [fd, 1]
        if previous is not None and previous.pid != os.getpid():
            (log or _stderr)(f"note: {folder}: took over from {previous.describe()} "
                             f"(no longer running)")
        _roots.append(folder.resolve())
        try:
            _record(fd)
            check_writable(folder)
        except OSError as exc:  # e.g. a full disk: name the folder
            raise OSError(exc.errno, exc.strerror, str(folder)) from None
        if not file:
            sweep_stale(folder, owner=True)
        yield folder
    finally:
        _held.pop(key, None)
        with contextlib.suppress(OSError):
            if _same_file(fd, lock):
                os.unlink(lock)  # while still locked: a waiter then re-opens a fresh file
        os.close(fd)
        if created:  # a command that failed before writing leaves no empty folder behind
            with contextlib.suppress(OSError):
                folder.rmdir()


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def scratch_dir(parent: str | os.PathLike[str], label: str) -> Path:
    """Make a scratch folder ``parent/.<label>@<pid>-<random>`` owned by this process.

    Its permissions are the usual ``0o777`` minus the umask (not ``mkdtemp``'s ``0o700``), so a
    scratch folder renamed into place is an ordinary folder.
    """
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    path = Path(tempfile.mkdtemp(prefix=f".{label}@{os.getpid()}-", dir=parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(path, 0o777 & ~umask)
    except BaseException:  # also Ctrl-C: leave nothing behind
        shutil.rmtree(path, ignore_errors=True)
        raise
    return path


def scratch_owner(name: str) -> int | None:
    """The owner pid in a scratch folder's name (``None`` if it is not one)."""
    m = _SCRATCH.match(name)
    return int(m.group("pid")) if m else None


def _is_run_folder(root: Path) -> bool:
    """An experiment or batch folder of the pipeline (whose every hidden leftover is ours)."""
    return any((root / n).exists() for n in ("experiment.json", "batch.json", "stages"))


def sweep_stale(root: str | os.PathLike[str], *, owner: bool = False,
                depth: int = SWEEP_DEPTH) -> list[Path]:
    """Remove scratch state under ``root`` whose owner is dead.

    Only names this project makes are touched, and only ``depth`` levels deep (an output folder
    may be any folder of the user's, e.g. the home folder).

    Args:
        root: The folder to sweep (removed folders are not entered, hidden ones neither).
        owner: The caller holds ``root``'s lock: in a pipeline run or batch folder, also remove
            the pid-less leftovers of older versions and half-written ``.*.tmp`` files
            (nothing else can be writing them there).
        depth: How many folder levels below ``root`` are looked at.

    Returns:
        The removed paths.
    """
    root = Path(root)
    removed: list[Path] = []
    me = os.getpid()
    ours = owner and _is_run_folder(root)
    base = len(root.parts)
    for dirpath, dirnames, filenames in os.walk(root):
        level = len(Path(dirpath).parts) - base
        for name in list(dirnames):
            pid = scratch_owner(name)
            stale = (pid is not None and pid != me and not pid_alive(pid)) or (
                ours and pid is None and _LEGACY.match(name) is not None)
            if stale:
                path = Path(dirpath, name)
                shutil.rmtree(path, ignore_errors=True)
                removed.append(path)
                dirnames.remove(name)
            elif name.startswith(".") or level + 1 >= depth:
                dirnames.remove(name)  # never enter live scratch, hidden folders, or too deep
        if ours:
            for name in filenames:
                if _TMP_FILE.match(name):
                    path = Path(dirpath, name)
                    with contextlib.suppress(OSError):
                        path.unlink()
                        removed.append(path)
    return removed
