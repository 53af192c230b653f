"""Exit codes of ``qlk-sumo`` and the one handler that turns every failure into one line.

:func:`run_command` runs a sub-command's handler. An expected failure (bad input, an I/O error,
SUMO failing, failed runs, a library that cannot be imported, an output folder held by another
process) becomes one line ``qlk-sumo COMMAND: error: ...`` on stderr and its exit code
(:data:`EXIT_CODES`, also printed by ``--help``). An unexpected exception becomes one line
naming it and the log file that holds the full traceback (in the output folder the command
holds, else in the system's temporary folder), and exit code 70. With ``QLK_SUMO_DEBUG=1``
the traceback is printed too.
"""

from __future__ import annotations

import datetime as _dt
import errno
import os
import re
import sys
import tempfile
import traceback
from collections.abc import Callable
from enum import IntEnum
from pathlib import Path

__all__ = [
    "EXIT_CODES",
    "CommandError",
    "ExitCode",
    "classify",
    "exit_code_help",
    "interrupted",
    "run_command",
]


class ExitCode(IntEnum):
    """Exit codes of every ``qlk-sumo`` command."""

    OK = 0
    INPUT = 1
    USAGE = 2
    FAILED = 3
    UNAVAILABLE = 69
    INTERNAL = 70
    IO = 74
    LOCKED = 75
    INTERRUPTED = 130


EXIT_CODES: tuple[tuple[ExitCode, str], ...] = (
    (ExitCode.OK, "done"),
    (ExitCode.INPUT, "bad input: a file, TOML key, option or model (named)"),
    (ExitCode.USAGE, "command-line usage error"),
    (ExitCode.FAILED, "SUMO or simulation runs failed (finished runs are kept;\n"
                      "       a rerun retries only the failed ones)"),
    (ExitCode.UNAVAILABLE, "a required library cannot be imported (libsumo, ray)"),
    (ExitCode.INTERNAL, "internal error (one line; the traceback goes to a log file)"),
    (ExitCode.IO, "output cannot be written (permission, read-only, disk full)"),
    (ExitCode.LOCKED, "the output folder is in use by another qlk-sumo process;\n"
                      "       nothing was changed, retry later"),
    (ExitCode.INTERRUPTED, "interrupted (Ctrl-C); finished work is kept"),
)
"""Every exit code with its meaning (the ``--help`` epilog)."""

_INPUT_OS_ERRORS = (FileNotFoundError, IsADirectoryError, NotADirectoryError, FileExistsError)
_HINTS = {
    errno.ENOSPC: "free space and rerun; finished results are kept",
    errno.EDQUOT: "free space and rerun; finished results are kept",
    errno.EROFS: "choose another output folder",
    errno.EACCES: "choose another output folder, or fix its permissions",
}


class CommandError(Exception):
    """An expected failure of a command, with its one-line message and exit code."""

    def __init__(self, message: str, code: ExitCode = ExitCode.INPUT) -> None:
        super().__init__(message)
        self.code = code


def exit_code_help() -> str:
    """The exit codes as an ``--help`` epilog."""
    rows = "\n".join(f"  {int(code):>3}  {text}" for code, text in EXIT_CODES)
    return ("exit codes:\n" + rows + "\n\nQLK_SUMO_DEBUG=1 prints the traceback of any error.")


def _one_line(text: str) -> str:
    return re.sub(r"\s*\n\s*", "; ", text.strip()) or "(no message)"


def _os_message(exc: OSError) -> str:
    if not exc.strerror:
        return str(exc)
    from bridge.pipeline.ownership import last_output

    where = exc.filename if exc.filename is not None else (last_output() or "")
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    hint = _HINTS.get(exc.errno or 0)
    text = f"{where}: {exc.strerror}" if where else exc.strerror
    return f"{text} ({hint})" if hint and not isinstance(exc, _INPUT_OS_ERRORS) else text


def _is(exc: BaseException, module: str, name: str) -> bool:
    """``isinstance(exc, module.name)``, not importing ``module`` (had it raised, it is loaded)."""
    cls = getattr(sys.modules.get(module), name, None)
    return isinstance(cls, type) and isinstance(exc, cls)


def classify(exc: BaseException) -> tuple[ExitCode, str] | None:
    """The exit code and message of an expected failure; ``None`` for an unexpected one."""
    if isinstance(exc, CommandError):
        return exc.code, str(exc)
    if _is(exc, "bridge.pipeline.ownership", "OutputLocked"):
        return ExitCode.LOCKED, str(exc)
    if _is(exc, "bridge.sim.engine", "SumoError"):
        return ExitCode.FAILED, f"SUMO: {exc}"
    if _is(exc, "bridge.pipeline.context", "StageFailed"):
        return ExitCode.FAILED, str(exc)
    if _is(exc, "bridge.pipeline.context", "StageUnavailable"):
        return ExitCode.UNAVAILABLE, str(exc)
    if isinstance(exc, ImportError):
        name = exc.name or _failing_module(exc)
        text = str(exc)
        msg = text if text.startswith(f"{name}:") else f"cannot import {name}: {text}"
        if name in ("libsumo", "traci", "sumolib"):
            msg += " (SUMO's Python bindings: pip install eclipse-sumo libsumo traci)"
        return ExitCode.UNAVAILABLE, msg
    if isinstance(exc, _INPUT_OS_ERRORS):
        return ExitCode.INPUT, _os_message(exc)
    if isinstance(exc, OSError):
        return ExitCode.IO, _os_message(exc)
    if isinstance(exc, ValueError | TypeError):
        return ExitCode.INPUT, str(exc)
    return None


def _failing_module(exc: BaseException) -> str:
    """The package whose import raised ``exc`` (from its deepest non-frozen frame)."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if not f.filename.startswith("<")]
    if not frames:
        return "a module"
    path = Path(frames[-1].filename)
    return path.parent.name if path.name == "__init__.py" else path.stem


def _write_traceback(command: str, exc: BaseException) -> Path | None:
    """Write the full traceback into the output folder (else the temporary folder)."""
    from bridge.pipeline.ownership import last_output

    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    name = f"qlk-sumo-error-{stamp}-{os.getpid()}.log"
    text = (f"qlk-sumo {command}: {type(exc).__name__}: {exc}\n"
            f"command line: {' '.join(sys.argv)}\ntime: {stamp}\npython: {sys.version}\n\n"
            + "".join(traceback.format_exception(exc)))
    candidates = [p for p in (last_output(), Path(tempfile.gettempdir())) if p is not None]
    for folder in candidates:
        try:
            path = folder / name
            path.write_text(text)
            return path
        except OSError:
            continue
    return None


def run_command(command: str, func: Callable[[], int]) -> int:
    """Run a command's handler; return its exit code, never letting a traceback through.

    Args:
        command: The sub-command's name (for the messages).
        func: The handler, returning the exit code.
    """
    debug = os.environ.get("QLK_SUMO_DEBUG", "") not in ("", "0")
    try:
        return int(func() or 0)
    except KeyboardInterrupt:
        return interrupted(command)
    except Exception as exc:  # noqa: BLE001 - this is the one top-level handler
        if _wraps_interrupt(exc):
            return interrupted(command)
        known = classify(exc)
        if debug:
            traceback.print_exc()
        if known is not None:
            code, msg = known
            print(f"qlk-sumo {command}: error: {_one_line(msg)}", file=sys.stderr)
            return code
        log = _write_traceback(command, exc)
        where = f"full traceback in {log}" if log else "the traceback could not be written"
        first = _one_line(str(exc)).split("; ")[0][:300]
        print(f"qlk-sumo {command}: internal error: {type(exc).__name__}: {first} ({where}; "
              f"QLK_SUMO_DEBUG=1 prints it)", file=sys.stderr)
        return ExitCode.INTERNAL


def interrupted(command: str) -> int:
    """Report Ctrl-C in one line; return :attr:`ExitCode.INTERRUPTED`.

    CPython (3.11) marks a ``KeyboardInterrupt`` that ends a string ``exec`` as unhandled even
    when a caller catches it, and ``python -m`` then kills itself with SIGINT at exit (exit -2,
    not 130). ``dataclasses`` runs such an ``exec`` for every class it makes, so a Ctrl-C while
    a module is imported hit it. A string ``exec`` clears the mark when it starts, hence the
    one below (DEVELOPERS.md, "Ctrl-C under python -m and during a fit").
    """
    print(f"qlk-sumo {command}: interrupted; finished work is kept, rerun to continue",
          file=sys.stderr)
    exec("pass", {})  # noqa: S102 - clears CPython's unhandled-interrupt mark, see above
    return ExitCode.INTERRUPTED


def _wraps_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a ``KeyboardInterrupt``.

    A Ctrl-C that arrives while numba's dispatcher runs comes out as a ``SystemError``
    ("returned a result with an exception set") whose cause is the interrupt.
    """
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False
