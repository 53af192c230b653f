"""Child processes that tests and the chaos batch interrupt, and finding them (Linux ``/proc``)."""

from __future__ import annotations

import signal
from pathlib import Path


def sigint_default() -> None:
    """``preexec_fn`` of a child a test interrupts: SIGINT at its default disposition.

    A non-interactive shell starts a background job (``make test &``) with SIGINT ignored,
    and children inherit that: Python then installs no ``KeyboardInterrupt`` handler, and
    the test's Ctrl-C would reach nothing.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def children(pid: int) -> list[int]:
    """The live (not zombie) child processes of ``pid``.

    Args:
        pid: The parent's process id.

    Returns:
        The children's process ids, in ``/proc`` order.
    """
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(d.name))
    return out


def cmdline(pid: int) -> list[str]:
    """The command line of process ``pid``, split at its NUL bytes.

    Args:
        pid: The process id.

    Returns:
        The NUL-separated fields of ``/proc/PID/cmdline`` (the last one empty), or an empty
        list when the process is gone.
    """
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


def spawned_workers(pid: int) -> list[int]:
    """The children of ``pid`` that are ``multiprocessing`` spawn workers (``spawn_main``).

    Args:
        pid: The parent's process id (a batch).

    Returns:
        The workers' process ids.
    """
    return [c for c in children(pid) if "spawn_main" in " ".join(cmdline(c))]
