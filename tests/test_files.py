"""The one atomic writer (``hybridform._files``): umask read without being set, atomic
replacement, a symbolic link written through, a failure leaving the old file.

Reference for the umask: the mode the kernel gives a file created with mode 0o666 (what
``open()`` does), which is ``0o666 & ~umask`` by POSIX.
"""

from __future__ import annotations

import os
import stat
import threading

import pytest

from hybridform import _files


def test_umask_is_read_not_set(tmp_path, monkeypatch):
    old = os.umask(0o027)
    try:
        def refuse(mask):  # reading the umask must not set it (a race with other threads)
            raise AssertionError("os.umask called")

        monkeypatch.setattr(os, "umask", refuse)
        assert _files.umask() == 0o027
        probe = tmp_path / "probe"
        probe.write_text("x")
        assert stat.S_IMODE(probe.stat().st_mode) == _files.new_file_mode() == 0o640
        assert _files._umask_from_probe() == 0o027  # the fallback of systems without /proc
    finally:
        monkeypatch.undo()
        os.umask(old)


def test_write_atomic_replaces_and_keeps_new_file_permissions(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    _files.write_atomic(target, "new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~_files.umask()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]  # no temporary left


def test_write_atomic_writes_through_a_link(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    _files.write_atomic(link, b"new")
    assert link.is_symlink() and real.read_text() == "new"


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "out.json"
    target.write_text("old")

    def fail(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        _files.write_atomic(target, "new")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_concurrent_writers_leave_one_whole_file(tmp_path):
    target = tmp_path / "out.txt"
    texts = [str(k) * 100_000 for k in range(8)]
    threads = [threading.Thread(target=_files.write_atomic, args=(target, t)) for t in texts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert target.read_text() in texts


def test_no_module_sets_the_umask_to_read_it():
    """os.umask(m) followed by os.umask(old) races with every thread creating files between
    the two calls; the package reads the umask through hybridform._files only."""
    import ast
    from pathlib import Path

    pkg = Path(_files.__file__).parent
    offenders = [str(p.relative_to(pkg)) for p in pkg.rglob("*.py")
                 for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
                 if isinstance(n, ast.Call) and getattr(n.func, "attr", None) == "umask"]
    assert offenders == []
