"""Atomic file writes: the one implementation used by qlk, sumo_scenarios and bridge.

A file is written to a temporary file in its own directory and renamed over the target with
``os.replace``, so that readers see either the old file or the complete new one, never a
half-written file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["file_mode", "write_atomic"]


def file_mode() -> int:
    """Permission bits of a new file under the process umask (``0o666 & ~umask``).

    :func:`tempfile.mkstemp` creates ``0o600`` files; a file renamed into place from one
    gets these bits, as if ``open()`` had created it.
    """
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *, fsync: bool = True) -> Path:
    """Write ``data`` (bytes, or text encoded as UTF-8) to ``path`` atomically.

    Creates the parent directory. The file gets the usual permissions (``0o666`` minus the
    umask), not the ``0o600`` of :func:`tempfile.mkstemp`.

    Args:
        path: the target file.
        data: the content; ``str`` is written as UTF-8 without newline translation.
        fsync: flush the content to disk before the rename.

    Returns:
        The written path.

    Raises:
        TypeError: if ``data`` is neither bytes nor str.
        OSError: the file cannot be written (it names ``path``, also for a full disk).
    """
    if isinstance(data, str):
        payload = data.encode("utf-8")
    elif isinstance(data, bytes | bytearray | memoryview):
        payload = bytes(data)
    else:
        raise TypeError(f"data: expected bytes or str, got {type(data).__name__}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, p)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        if exc.filename is None:  # write() and fsync() errors (disk full) name no file
            raise OSError(exc.errno, exc.strerror, str(p)) from exc
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
