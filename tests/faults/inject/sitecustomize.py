"""Fault injection for ``tests/faults``: imported at start-up when this folder is on PYTHONPATH.

Environment variables (set by the tests for one ``qlk-sumo`` process and its workers):

* ``QLK_FAULT_ENOSPC="FOLDER|NAME"``: flushing (``os.fsync``) a file under ``FOLDER`` whose
  name contains ``NAME`` fails with ``ENOSPC``, as a full disk does (every writer of the project
  flushes before it renames a file into place).
* ``QLK_FAULT_EROFS="FOLDER"``: creating or writing anything under ``FOLDER`` fails with
  ``EROFS``, as on a read-only mount (used when the tests run as root, where ``chmod`` does not
  stop writes).
* ``QLK_FAULT_SLOW_IMPORT="MODULE|SECONDS|FILE"``: importing ``MODULE`` first touches ``FILE``
  (the test's signal that the import is under way) and then sleeps ``SECONDS``, so a signal
  sent meanwhile lands inside that import.
"""

import builtins
import errno
import io
import os

_full = os.environ.get("QLK_FAULT_ENOSPC", "")
_slow = os.environ.get("QLK_FAULT_SLOW_IMPORT", "")
_ro = os.environ.get("QLK_FAULT_EROFS", "")


def _under(path, root):
    try:
        p = os.path.realpath(os.fsdecode(path))
    except (TypeError, ValueError):
        return False
    r = os.path.realpath(root)
    return p == r or p.startswith(r + os.sep)


if _full:
    _folder, _, _name = _full.partition("|")
    _fsync = os.fsync

    def _full_fsync(fd):
        try:
            target = os.readlink(f"/proc/self/fd/{fd if isinstance(fd, int) else fd.fileno()}")
        except OSError:
            target = ""
        if _under(target, _folder) and _name in os.path.basename(target):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return _fsync(fd)

    os.fsync = _full_fsync

if _ro:
    _open, _mkdir, _bopen = os.open, os.mkdir, builtins.open
    _WRITE = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND

    def _deny(path):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fsdecode(path))

    def _ro_open(path, flags, *args, **kwargs):
        if flags & _WRITE and _under(path, _ro):
            _deny(path)
        return _open(path, flags, *args, **kwargs)

    def _ro_mkdir(path, *args, **kwargs):
        if _under(path, _ro):
            _deny(path)
        return _mkdir(path, *args, **kwargs)

    def _ro_bopen(file, mode="r", *args, **kwargs):
        if not isinstance(file, int) and any(c in mode for c in "wax+") and _under(file, _ro):
            _deny(file)
        return _bopen(file, mode, *args, **kwargs)

    os.open, os.mkdir = _ro_open, _ro_mkdir
    builtins.open = io.open = _ro_bopen

if _slow:
    import importlib.abc
    import sys
    import time

    _module, _seconds, _flag = _slow.split("|")

    class _SlowImport(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == _module:
                with open(_flag, "w"):
                    pass
                time.sleep(float(_seconds))
            return None  # the usual finders then import it

    sys.meta_path.insert(0, _SlowImport())
