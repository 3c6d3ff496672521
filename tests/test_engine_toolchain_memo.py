"""The compiler's version line is remembered per compiler binary, so a warm run spawns no process.

Reference: the first line of ``cc --version`` run here with :mod:`subprocess`. The memo is
keyed by the binary's path, inode, size and modification time: a changed compiler (a fake
``cc`` script rewritten in place) is asked again, and the library key changes with it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import types

import pytest

import hybridform as hf
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine

MODEL = os.path.join(os.path.dirname(__file__), os.pardir, "models", "fig5_line_triangle.toml")


def _fake_cc(path, version: str) -> str:
    path.write_text(f"#!/bin/sh\necho '{version}'\necho 'more text'\n")
    path.chmod(0o755)
    return os.path.realpath(path)


def test_version_line_is_the_compilers_and_is_remembered(tmp_path, monkeypatch):
    cc = os.path.realpath(shutil.which("gcc") or shutil.which("cc") or pytest.skip("no C compiler"))
    want = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0].strip()
    assert engine._version_line(cc, tmp_path) == want
    assert len(list(tmp_path.glob("cc-*.txt"))) == 1

    def no_process(_cc):
        raise AssertionError("ran the compiler although its version line is remembered")

    monkeypatch.setattr(engine, "_run_version", no_process)
    assert engine._version_line(cc, tmp_path) == want  # from the memo, no process


@pytest.mark.skipif(sys.platform == "win32", reason="a /bin/sh script stands in for the compiler")
def test_a_changed_compiler_is_asked_again_and_changes_the_library_key(tmp_path, monkeypatch):
    cc = _fake_cc(tmp_path / "cc", "fakecc 1.0")
    memo = tmp_path / "memo"
    assert engine._version_line(cc, memo) == "fakecc 1.0"
    st = os.stat(cc)
    # the upgrade: same path, new text of another size, and a later modification time
    _fake_cc(tmp_path / "cc", "fakecc 2.0.1")
    os.utime(cc, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert engine._version_line(cc, memo) == "fakecc 2.0.1"
    assert len(list(memo.glob("cc-*.txt"))) == 2

    monkeypatch.setenv("CC", cc)
    monkeypatch.setenv("HYBRIDFORM_CACHE", str(memo))
    tc = engine.toolchain()
    assert tc.compiler == cc and tc.version == "fakecc 2.0.1"
    structure = dynamics.structure(hf.load(MODEL))
    older = engine.Toolchain(compiler=cc, version="fakecc 1.0", cflags=tc.cflags, opt_stepper=tc.opt_stepper)
    assert engine._library_path(structure, tc, memo) != engine._library_path(structure, older, memo)


def test_a_compiler_that_cannot_run_is_not_remembered(tmp_path):
    bad = tmp_path / "cc"
    bad.write_text("not a program\n")  # not executable: --version cannot run
    assert engine._version_line(os.path.realpath(bad), tmp_path / "memo") == ""
    assert not (tmp_path / "memo").exists()  # nothing written: the next lookup asks again


def test_casadi_version_without_importing_casadi_equals_casadi_version(tmp_path, monkeypatch):
    import casadi

    want = casadi.__version__
    assert engine.casadi_version(tmp_path) == want  # imported: read from the module, no memo
    assert not list(tmp_path.glob("casadi-*.txt"))
    monkeypatch.delitem(sys.modules, "casadi")  # as in a process that has not imported it
    assert engine.casadi_version(tmp_path) == want  # imports it once, remembers the answer
    assert len(list(tmp_path.glob("casadi-*.txt"))) == 1
    monkeypatch.delitem(sys.modules, "casadi")
    real_import = __builtins__["__import__"] if isinstance(__builtins__, dict) else __builtins__.__import__

    def guarded(name, *args, **kw):
        if name == "casadi":
            raise AssertionError("imported CasADi although its version is remembered")
        return real_import(name, *args, **kw)

    monkeypatch.setattr("builtins.__import__", guarded)
    assert engine.casadi_version(tmp_path) == want  # from the memo
    monkeypatch.undo()
    assert sys.modules["casadi"] is casadi


def test_casadi_memo_is_named_by_the_installed_files(tmp_path, monkeypatch):
    # a changed CasADi core (another size, a later time) is another memo file: asked again
    import casadi

    pkg = os.path.dirname(casadi.__file__)
    core = sorted(e.path for e in os.scandir(pkg) if e.name.startswith("_casadi") and e.is_file())
    assert core  # the compiled core whose identity is keyed
    real_stat = os.stat
    monkeypatch.delitem(sys.modules, "casadi")
    assert engine.casadi_version(tmp_path) == casadi.__version__
    monkeypatch.delitem(sys.modules, "casadi")

    def upgraded(path, *a, **kw):
        st = real_stat(path, *a, **kw)
        if str(path) == core[0]:
            return types.SimpleNamespace(st_dev=st.st_dev, st_ino=st.st_ino, st_size=st.st_size,
                                         st_mtime_ns=st.st_mtime_ns + 10**9)
        return st

    monkeypatch.setattr(engine.os, "stat", upgraded)
    assert engine.casadi_version(tmp_path) == casadi.__version__
    assert len(list(tmp_path.glob("casadi-*.txt"))) == 2
    monkeypatch.undo()
    sys.modules["casadi"] = casadi

