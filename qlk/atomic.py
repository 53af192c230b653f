"""Atomic file writes: the one implementation used by qlk, sumo_scenarios and bridge.

A file is written to a temporary file in its own directory and renamed over the target with
``os.replace``, so that readers see either the old file or the complete new one, never a
half-written file. :func:`write_atomic` writes one file, :func:`write_atomic_files` several
that are renamed into place together, in order, once all are complete.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

__all__ = ["file_mode", "write_atomic", "write_atomic_files"]


def file_mode() -> int:
    """Permission bits of a new file under the process umask (``0o666 & ~umask``).

    :func:`tempfile.mkstemp` creates ``0o600`` files; a file renamed into place from one
    gets these bits, as if ``open()`` had created it.
    """
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _payload(data: bytes | str) -> bytes:
    if isinstance(data, str):
        return data.encode("utf-8")
    if isinstance(data, bytes | bytearray | memoryview):
        return bytes(data)
    raise TypeError(f"data: expected bytes or str, got {type(data).__name__}")


def _named(exc: OSError, path: Path) -> OSError:
    """``exc``, or one naming ``path`` where it names no file (``write()``, ``fsync()``)."""
    if exc.filename is None:
        return OSError(exc.errno, exc.strerror, str(path))
    return exc


def _write_temp(path: Path, data: bytes | str, *, fsync: bool) -> Path:
    """A complete temporary copy of ``data`` beside ``path``, with :func:`file_mode`'s bits.

    Removed again if writing it fails.
    """
    payload = _payload(data)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, file_mode())
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise _named(exc, path) from exc
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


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
    (p,) = write_atomic_files(Path(path).parent, {Path(path).name: data}, fsync=fsync)
    return p


def write_atomic_files(directory: str | os.PathLike[str], files: Mapping[str, bytes | str], *,
                       fsync: bool = True) -> list[Path]:
    """Write several files into ``directory`` so that each appears complete or not at all.

    Every content is first written completely to a temporary file in ``directory``; then
    they are renamed into place in the given order (a reader that sees the last one sees
    all). On any error no temporary file is left behind.

    Args:
        directory: the folder (created).
        files: file name -> content (``str`` is written as UTF-8 without newline
            translation).
        fsync: flush each content to disk before the renames.

    Returns:
        The final paths, in order.

    Raises:
        TypeError: a content is neither bytes nor str.
        OSError: a file cannot be written (it names the file, also for a full disk).
    """
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    temps: list[tuple[Path, Path]] = []
    try:
        for name, data in files.items():
            final = folder / name
            temps.append((final, _write_temp(final, data, fsync=fsync)))
        for final, tmp in temps:
            try:
                os.replace(tmp, final)
            except OSError as exc:
                raise _named(exc, final) from exc
        return [final for final, _ in temps]
    finally:
        for _, tmp in temps:
            tmp.unlink(missing_ok=True)
