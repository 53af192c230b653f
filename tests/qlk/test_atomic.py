import os
import stat

import pytest

from qlk.atomic import write_atomic


def test_writes_text_and_bytes_with_normal_permissions(tmp_path):
    p = write_atomic(tmp_path / "sub" / "a.txt", "héllo\n")
    assert p.read_bytes() == "héllo\n".encode()
    write_atomic(p, b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    assert [q.name for q in p.parent.iterdir()] == ["a.txt"]  # no temporary left


def test_failure_keeps_old_file_and_leaves_no_temporary(tmp_path):
    p = write_atomic(tmp_path / "a.txt", "old")
    with pytest.raises(TypeError, match="data: expected bytes or str"):
        write_atomic(p, 42)  # type: ignore[arg-type]
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]
