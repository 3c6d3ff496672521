"""Run-time parameters and sweeps: one compiled library per model structure.

* Perturbed models share the library: equal structure, equal generated source, no new
  compiler run (asserted on the compile counter and the cache key, never on time).
* Results with run-time parameters: the generated flow of a *perturbed* model against the
  independent numpy flow of :mod:`hybridform.reference` at random states, and the bundled
  Fig. 5 switch times against the values recorded with the numbers baked in as constants
  (commit 65e8b42).
* Concurrency: two processes compiling the same key into one cold cache directory.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import reference  # the numpy oracle, tests/reference.py
from compiled import Compiled

import hybridform as hf
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

# Fig. 5 switch times recorded on main at 65e8b42 (every number baked into the C source),
# default tolerances (DOP853, rtol = atol = 1e-12).
_BAKED_SWITCHES = (4.155986609015709, 11.00365487082489)

# The environment the recorded switch times below were last verified under (they pass here to
# 1e-9 s); the golden tests skip elsewhere (tests/conftest.py). Update it with the values when
# re-recording.
_GOLDEN_ENV = {
    "python": "3.11.7", "numpy": "2.4.6", "scipy": "1.17.1", "casadi": "3.8.2", "machine": "Linux-x86_64",
    "compiler": "x86_64-linux-gnu-gcc-12 (Debian 12.2.0-14+deb12u1) 12.2.0",
}


def _fig5_as_recorded():
    """The bundled Fig. 5 model with the gains and the goal it had when the switch times below
    were recorded (γ = 0.1 in both formations, C_OA = 1.0, every robot pulled to the goal
    point and a 1.5 m stop radius; the bundled file has since been retuned for robustness
    and uses the team's centroid, see reports/paper)."""
    m = hf.load(FIG5)
    return replace(m, formations=tuple(replace(f, gain=0.1) for f in m.formations),
                   avoidance=replace(m.avoidance, gain=1.0),
                   goal=replace(m.goal, target=hf.GoalTarget.EACH, stop_radius=1.5))


def _moved(m):
    """Every kind of number changed (not only gains): a library that baked any of them
    in would differ."""
    return replace(
        hf.perturb(m, 3),
        team=replace(hf.perturb(m, 3).team, offset=0.12, speed=0.9, radius=0.11),
        goal=replace(m.goal, position=(8.5, 9.2), stop_radius=0.6),
        avoidance=replace(m.avoidance, safety_distance=0.75,
                          angles=tuple(a + 0.01 for a in m.avoidance.angles)),
        obstacles=tuple(replace(o, center=(o.center[0] + 0.1, o.center[1] - 0.05), radius=o.radius * 1.1)
                        for o in m.obstacles),
        formations=tuple(replace(f, distances=tuple(d * 1.05 for d in f.distances), cost_scale=1.1,
                                 cost_offset=0.01) for f in m.formations),
    )


def test_perturbed_models_reuse_the_library():
    m = hf.load(FIG5)
    m2 = _moved(m)
    assert dynamics.structure(m) == dynamics.structure(m2)
    assert not np.array_equal(dynamics.parameters(m).values, dynamics.parameters(m2).values)
    e1 = engine.compile_model(m)
    runs = engine.compiler_runs()
    e2 = engine.compile_model(m2)
    assert e2 is e1 and e2.key == e1.key
    t1, t2 = hf.simulate(m, t_final=3.0), hf.simulate(m2, t_final=3.0)
    assert engine.compiler_runs() == runs
    assert not np.allclose(t1.states[-1], t2.states[-1])  # the numbers did reach the library


def test_generated_source_has_no_model_numbers():
    """The structure, not the values, decides the C source: two models with different
    numbers generate byte-identical code (so the on-disk key is a structure hash)."""
    import tempfile

    m = hf.load(FIG5)
    srcs = []
    for mm in (m, _moved(m)):
        with tempfile.TemporaryDirectory() as d:
            srcs.append(engine._generate(dynamics.build(dynamics.structure(mm)), Path(d)))
    assert srcs[0] == srcs[1]


def test_structure_changes_do_change_the_key():
    """The library depends on the dynamics, the input law, the control mode and which
    behaviours the robot kernel holds — not on the team's size or what it is made of."""
    m = hf.load(FIG5)
    fewer = replace(m, obstacles=m.obstacles[:-1])
    assert dynamics.structure(fewer) == dynamics.structure(m)  # obstacles are run-time data
    law = replace(m, team=replace(m.team, law=hf.InputLaw.PAPER))
    assert dynamics.structure(law) != dynamics.structure(m)
    no_goal = replace(m, goal=None)
    assert dynamics.structure(no_goal) != dynamics.structure(m)


@pytest.mark.parametrize("sensing", [False, True])
def test_runtime_parameters_match_numpy_reference(sensing):
    """Perturbed model (every kind of number moved), evaluated through the structure-only
    functions with k = parameters(model). Reference: the numpy flow, which reads the numbers
    from the model directly. Tolerance 1e-9 relative + 1e-12 absolute, as in
    test_simulate_reference (same formulas, different evaluation order)."""
    m = _moved(hf.load(FIG5))
    if sensing:
        tri = replace(m.formations[0], pair_gains=((0, 1, 0.3), (1, 0, 0.05), (2, 1, 0.2)))
        m = replace(m, formations=(tri, *m.formations[1:]), sensing=hf.Sensing(range=1.7))
    rng = np.random.default_rng(1)
    M = len(m.formations)
    base = np.array(m.team.initial)[:, :3]
    with Compiled(m) as f:
        for _ in range(10):
            z = base + rng.normal(size=base.shape)
            z[:, :2] += rng.uniform(0, 5, size=2)
            z = z.ravel()
            held = f.sample(z)
            np.testing.assert_allclose(held, reference.sample(m, z), rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(f.costs(z), reference.costs(m, z), rtol=1e-12)
            for j in range(M):
                np.testing.assert_allclose(f.rhs(z, j, held), reference.rhs(m, z, j, held), rtol=1e-9, atol=1e-12)


@pytest.mark.golden(recorded=_GOLDEN_ENV)
@pytest.mark.parametrize("k", [0])
def test_fig5_switch_times_equal_the_baked_in_build(k):
    """Reference: switch times of the same model with every number compiled in as a
    constant (recorded above). Tolerance 1e-9 s: the first switch is well conditioned
    (measured within 1e-12 s of the recorded value). The second switch is not compared: it
    moves 3e-8 s for a 1e-12 m change of one initial coordinate (bench_simulate's sensitivity
    line), so only a rounding-identical evaluation of a build that no longer exists would pass;
    its correctness is test_perturbed_switch_times_match_solve_ivp's."""
    t = hf.simulate(_fig5_as_recorded())
    assert [(e.source, e.target) for e in t.events] == [("triangle", "line"), ("line", "triangle")]
    assert abs(t.events[k].t - _BAKED_SWITCHES[k]) <= 1e-9


# Switch times of hf.perturb(Fig. 5, seed) recorded with the baked-in code of 65e8b42
# (every number a C constant, one library per sample); seed 2 never switches.
_BAKED_PERTURBED = {0: (4.0935886020289285, 9.210921464128267), 1: (5.132960689807084, 12.57942743371145)}


@pytest.mark.golden(recorded=_GOLDEN_ENV)
@pytest.mark.parametrize("seed, k", [(0, 0), (1, 0)])
def test_perturbed_switch_times_equal_the_baked_in_build(seed, k):
    """Reference: the same perturbed models compiled with their numbers baked in (recorded
    above). Tolerance 1e-9 s, which the well-conditioned first switches meet; the second
    ones are as ill-conditioned as Fig. 5's and not compared. Correctness is
    test_perturbed_switch_times_match_solve_ivp's."""
    t = hf.simulate(hf.perturb(_fig5_as_recorded(), seed))
    assert len(t.events) == len(_BAKED_PERTURBED[seed])
    assert abs(t.events[k].t - _BAKED_PERTURBED[seed][k]) <= 1e-9


@pytest.mark.parametrize("seed", [0, 2, 5])
def test_perturbed_switch_times_match_solve_ivp(seed):
    """Correctness beside the two golden tests above (which only compare with recorded
    values): a perturbed model runs with its numbers as run-time inputs of the shared
    library, and its switches must be those of an independent integration. Reference:
    scipy DOP853 at rtol = atol = 1e-13 on the numpy flow of tests/reference.py, with
    terminal events on the guards (``_scipy_switch_times`` of tests/test_simulate_reference.py),
    on the three-robot, three-formation model of that module perturbed by hf.perturb(seed)
    (seeds that switch; measured agreement ≤ 7e-12 s). Tolerance 1e-9 s, the project's
    target. All seeds share the unperturbed model's library (same structure)."""
    from cases import _scipy_switch_times, _three

    base = _three()
    m = hf.perturb(base, seed)
    ref = _scipy_switch_times(m, 10.0)
    assert len(ref) >= 2
    tr = hf.simulate(m)
    assert [(e.source_index, e.target_index) for e in tr.events] == [(a, b) for _, a, b in ref]
    np.testing.assert_allclose([e.t for e in tr.events], [r[0] for r in ref], rtol=0, atol=1e-9)
    assert dict(tr.build)["library_key"] == dict(hf.simulate(base, t_final=0.1).build)["library_key"]


def test_sweep_in_process_and_on_a_process_pool_agree():
    m = hf.load(FIG5)
    seeds = [0, 1, 2, 3]
    runs = engine.compiler_runs()
    here = hf.sweep(m, seeds, t_final=6.0)
    assert engine.compiler_runs() - runs <= 1  # at most the first compile of this structure
    assert len({s.structure_key for s in here}) == 1
    assert len({s.switch_times for s in here}) > 1  # the samples did differ
    with ProcessPoolExecutor(2) as ex:
        there = hf.sweep(m, seeds, t_final=6.0, executor=ex)
    assert [s.switch_times for s in there] == [s.switch_times for s in here]  # seeded: worker-independent
    assert all(s.compile_seconds == 0.0 for s in there)  # workers found the parent's library


_SMALL = """
name = "two"
[team]
robots = 2
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.5, 0.2]]
[formations.near]
distances = [[1, 2, 1.0]]
[formations.far]
distances = [[1, 2, 2.0]]
cost_offset = 0.3
"""

_COMPILE_ONE = """
import sys, time
from hybridform import load
from hybridform.simulation import _engine as engine
e = engine.compile_model(load(sys.argv[1]))
print(e.key, engine.compiler_runs(), flush=True)
"""


def test_two_processes_compiling_the_same_key(tmp_path):
    """Two processes start cold on one cache directory at once: both end with a loadable
    library under the same key, and the per-key lock makes exactly one of them run gcc."""
    model = tmp_path / "small.toml"  # no sonar: a small library, gcc in about a second
    model.write_text(_SMALL)
    cache = tmp_path / "cache"
    env = dict(os.environ, HYBRIDFORM_CACHE=str(cache), PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", _COMPILE_ONE, str(model)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    keys = {o[0].split()[0] for o in outs}
    compiles = sorted(int(o[0].split()[1]) for o in outs)
    assert len(keys) == 1 and compiles == [0, 1]
    assert [p.name for p in cache.glob("*.so")] == [f"hf_{keys.pop()}.so"]
    assert not list(cache.glob("gen-*"))  # private build directories cleaned up
