"""Atomic writes: complete files or none, the umask honoured, temporaries cleaned up, OS errors in words."""

import os
import pathlib
import subprocess
import sys

import pytest

from flexlink.base.errors import OutputError
from flexlink.base.files import atomic_write

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_writes_are_atomic_honour_the_umask_and_clean_up_after_a_killed_writer(tmp_path):
    path = tmp_path / "out.npz"
    old = os.umask(0o027)
    try:
        atomic_write(path, lambda fh: fh.write(b"data"))
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640
    # a writer killed while writing leaves its temporary file; the next write removes it
    code = ("import os; from flexlink.base.files import atomic_write; "
            f"atomic_write({str(path)!r}, lambda fh: (fh.write(b'half'), os._exit(9)))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT)
    assert proc.returncode == 9
    leftovers = list(tmp_path.glob(".out.npz.*.tmp"))
    assert len(leftovers) == 1 and path.read_bytes() == b"data"  # the old file is intact
    atomic_write(path, lambda fh: fh.write(b"new"))
    assert not list(tmp_path.glob(".out.npz.*.tmp")) and path.read_bytes() == b"new"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.npz"
    path.write_bytes(b"old")

    def fail(fh):
        fh.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_bytes() == b"old" and not list(tmp_path.glob(".*.tmp"))


def test_an_os_error_becomes_one_output_error_naming_the_path_and_the_reason(tmp_path):
    folder = tmp_path / "a-folder"
    folder.mkdir()
    with pytest.raises(OutputError, match=r"a-folder: it is a folder, not a file"):
        atomic_write(folder, lambda fh: fh.write(b"x"))
    blocker = tmp_path / "file"
    blocker.write_bytes(b"")
    with pytest.raises(OutputError, match=r"file/out.npz: a part of the path is a file, not a folder"):
        atomic_write(blocker / "out.npz", lambda fh: fh.write(b"x"))
    with pytest.raises(OutputError, match="the name is too long"):
        atomic_write(tmp_path / ("n" * 300), lambda fh: fh.write(b"x"))

    def no_space(fh):
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match="no space left on the device"):
        atomic_write(tmp_path / "full.npz", no_space)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-folder", "file"]  # no temporary left
