"""The compiled-library cache holds no process-wide state.

Code generation must not change the working directory (two threads compiling at once
would write into each other's directories), the memo and the compiler-run counter live in
an :class:`hybridform.simulation._engine.EngineCache`, and the toolchain (compiler, flags) is read when
a library is looked up, keyed, and recorded with every result.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import numpy as np
import pytest

import hybridform as hf
from hybridform.reporting._provenance import collect
from hybridform.simulation import _engine as engine

# Two single-integrator teams of different structure (the second has a goal, far away;
# team size alone is run-time data): small libraries, gcc in a few seconds each. Each switches once, early: the cheap-offset
# formation is active first; near its target the scaled cost of the slightly larger
# shape drops below it.
_THREE = """
name = "three"
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.6, 0.1], [0.3, 1.5]]
[formations.unit]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
gain = 0.5
cost_offset = 0.2
[formations.larger]
distances = [[1, 2, 1.02], [1, 3, 1.02], [2, 3, 1.02]]
gain = 0.5
cost_scale = 10.0
[simulation]
t_final = 2.0
"""

_FOUR = """
name = "four"
[team]
robots = 4
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.5, 0.0], [1.4, 1.6], [0.1, 1.3]]
[formations.square]
shape = [[0, 0], [1, 0], [1, 1], [0, 1]]
gain = 0.5
cost_offset = 0.2
[formations.larger_square]
shape = [[0, 0], [1.02, 0], [1.02, 1.02], [0, 1.02]]
gain = 0.5
cost_scale = 3.0
[goal]
position = [50.0, 50.0]
gain = 0.01
stop_radius = 0.5
[simulation]
t_final = 2.0
"""


def _models(tmp_path: Path):
    out = []
    for name, text in (("three", _THREE), ("four", _FOUR)):
        p = tmp_path / f"{name}.toml"
        p.write_text(text)
        out.append(hf.load(p))
    return out


def _same(a: hf.Trajectory, b: hf.Trajectory) -> None:
    # Reference: the same generated code built with the same compiler and flags, run on the
    # same inputs; the integrator is deterministic, so equality is exact (tolerance 0).
    assert a.build == b.build
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.modes, b.modes)
    assert [e.t for e in a.events] == [e.t for e in b.events]
    assert a.termination == b.termination


@pytest.mark.slow  # compiles into a fresh cache
def test_two_structures_compiled_from_two_threads_at_once(tmp_path, monkeypatch):
    models = _models(tmp_path)
    cwd = os.getcwd()
    chdirs = []
    real_chdir = os.chdir
    monkeypatch.setattr(os, "chdir", lambda p: (chdirs.append(p), real_chdir(p))[1])

    monkeypatch.setenv("HYBRIDFORM_CACHE", str(tmp_path / "threads"))
    engine.clear_memo()
    runs0 = engine.compiler_runs()
    barrier = threading.Barrier(len(models))
    results: dict[int, hf.Trajectory] = {}
    errors: list[BaseException] = []

    def work(i, m):
        try:
            barrier.wait(timeout=60)
            results[i] = hf.simulate(m)
        except BaseException as exc:  # re-raised in the main thread below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i, m)) for i, m in enumerate(models)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=600)
    assert not errors, errors
    assert chdirs == [] and os.getcwd() == cwd
    assert engine.compiler_runs() - runs0 == 2  # a fresh cache: both structures were built
    assert len(list((tmp_path / "threads").glob("hf_*.so"))) == 2
    assert not list((tmp_path / "threads").glob("gen-*"))

    monkeypatch.setenv("HYBRIDFORM_CACHE", str(tmp_path / "sequential"))
    engine.clear_memo()
    for i, m in enumerate(models):
        seq = hf.simulate(m)
        _same(results[i], seq)
        assert seq.events, "the test models are meant to switch"
    assert results[0].build != results[1].build  # two structures, two libraries
    assert chdirs == [] and os.getcwd() == cwd


@pytest.mark.slow  # compiles into a fresh cache
def test_engine_cache_objects_are_independent(tmp_path):
    m = _models(tmp_path)[0]
    a, b = engine.EngineCache(), engine.EngineCache()
    ea = a.compile(m, cache=tmp_path / "c")
    assert a.compiler_runs == 1 and a.compile(m, cache=tmp_path / "c") is ea
    eb = b.compile(m, cache=tmp_path / "c")  # its own memo, the shared disk cache
    assert eb is not ea and eb.key == ea.key and eb.cached and b.compiler_runs == 0
    a.clear()
    assert a.compile(m, cache=tmp_path / "c") is not ea and a.compiler_runs == 1


@pytest.mark.slow  # compiles into a fresh cache
def test_compiler_flags_from_the_environment_reach_key_and_provenance(tmp_path, monkeypatch):
    m = _models(tmp_path)[0]
    monkeypatch.setenv("HYBRIDFORM_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("HF_EXTRA_CFLAGS", raising=False)
    monkeypatch.delenv("HF_OPT_STEPPER", raising=False)
    engine.clear_memo()
    base = hf.simulate(m, t_final=0.5)
    b = dict(base.build)
    assert Path(b["compiler"]).is_file() and b["compiler_version"]
    assert b["cflags"] == "-fPIC -fno-math-errno -fno-semantic-interposition -O3"
    assert b["library_key"] == engine.compile_model(m).key
    assert base.to_dict(samples=False)["build"] == b
    assert collect(m, build=base.build).to_dict()["build"] == b

    # set after import: read when the library is looked up, so it must take effect now
    monkeypatch.setenv("HF_OPT_STEPPER", "-O1")
    monkeypatch.setenv("HF_EXTRA_CFLAGS", "-DHF_FLAG_UNDER_TEST=1")
    runs = engine.compiler_runs()
    other = dict(hf.simulate(m, t_final=0.5).build)
    assert engine.compiler_runs() == runs + 1  # not reused: built with the new flags
    assert other["library_key"] != b["library_key"]
    assert other["cflags"] == "-fPIC -fno-math-errno -fno-semantic-interposition -DHF_FLAG_UNDER_TEST=1 -O1"
    assert sorted(p.stem.removeprefix("hf_") for p in (tmp_path / "cache").glob("hf_*.so")) == sorted(
        [b["library_key"], other["library_key"]])

    monkeypatch.delenv("HF_OPT_STEPPER")
    monkeypatch.delenv("HF_EXTRA_CFLAGS")
    engine.clear_memo()
    again = hf.simulate(m, t_final=0.5)
    assert dict(again.build) == b and engine.compiler_runs() == runs + 1  # the first library, from disk


@pytest.mark.slow  # compiles into a fresh cache
def test_report_provenance_records_the_build(tmp_path, monkeypatch):
    pytest.importorskip("jinja2")
    m = _models(tmp_path)[0]
    monkeypatch.setenv("HYBRIDFORM_CACHE", str(tmp_path / "cache"))
    traj = hf.simulate(m, t_final=0.5)
    from hybridform.reporting._writer import report_events
    from hybridform.simulation._runstats import run_stats

    prov = collect(m, build=traj.build)
    data = report_events(m, traj, run_stats(m, traj), prov)
    assert data["provenance"]["build"]["library_key"] == dict(traj.build)["library_key"]
