"""Differential tests: the compiled simulator against independent implementations.

* The generated right-hand side and sampled sensors against the plain-numpy restatement
  in :mod:`hybridform.reference` (closed-form gradient, numpy ray casting).
* Switch times against ``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-13,
  terminal events, a restart loop) on a three-robot, three-formation case.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import reference  # the numpy oracle, tests/reference.py
from cases import _scipy_switch_times, _three  # recurring test models and oracles (tests/cases.py)
from compiled import Compiled

import hybridform as hf
from hybridform.model import InputLaw

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"


def _random_states(model, rng, k):
    n = model.team.robots
    base = np.array(model.team.initial, dtype=float)[:, :model.team.state_dim]
    for _ in range(k):
        z = base + rng.normal(scale=[1.0, 1.0, 1.0][:model.team.state_dim], size=base.shape)
        z[:, :2] += rng.uniform(0, 5, size=2)  # move the team into the obstacle field
        yield z.ravel(), n


@pytest.mark.parametrize("law, control, directed", [
    (InputLaw.OFFSET, None, False), (InputLaw.PAPER, None, False), (InputLaw.PAPER, "continuous", False),
    (InputLaw.OFFSET, "sampled", False), (InputLaw.OFFSET, None, True)])
def test_generated_flow_matches_numpy_reference(law, control, directed):
    """Fig. 5 model (unicycles, 16-beam sonar against 5 obstacles and 2 bodies, range mask).
    Reference: the numpy restatement. Tolerance 1e-9 relative + 1e-12 absolute: the two
    evaluate the same formulas in different orders (the sonar terms C(D − d)/d² reach ~10²,
    so rounding differences of ~1e-13 relative are expected; 1e-9 leaves room, while any
    modelling difference would show at 1e-2 or more)."""
    m = hf.load(FIG5)
    m = replace(m, team=replace(m.team, law=law, control=control))
    if directed:  # Sec. 5 directed gains on the triangle (undeclared directions keep `gain`)
        tri = replace(m.formations[0], pair_gains=((0, 1, 0.3), (1, 0, 0.05), (2, 1, 0.2)))
        m = replace(m, formations=(tri, *m.formations[1:]))
    rng = np.random.default_rng(0)
    M = len(m.formations)
    checked_sonar = 0
    with Compiled(m) as f:  # the library the engine runs: kernels looped over with the team as data
        for z, _n in _random_states(m, rng, 25):
            held_c = f.sample(z)
            held_r = reference.sample(m, z)
            np.testing.assert_allclose(held_c, held_r, rtol=1e-9, atol=1e-12)
            checked_sonar += int(np.any(held_r[: 2 * m.team.robots] != 0))
            for j in range(M):
                u_c = f.control(z, j, held_c)
                np.testing.assert_allclose(u_c, reference.inputs(m, z, j, held_c), rtol=1e-9, atol=1e-12)
                full = np.concatenate([held_c, u_c])  # held inputs: used only under sampled control
                np.testing.assert_allclose(f.rhs(z, j, full), reference.rhs(m, z, j, full), rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(f.costs(z), reference.costs(m, z), rtol=1e-12)
    assert checked_sonar >= 5  # the sample really exercised the sonar


@pytest.mark.slow
def test_switch_times_match_solve_ivp_and_converge():
    """Reference: scipy DOP853 at rtol = atol = 1e-13 (its own error ≈1e-12 s on these
    times). The compiled engine must agree on the switch sequence and, at its default
    tolerance (DOP853, 1e-12), on the times to 1e-9 s (the issue's target); the error must
    shrink as the tolerance tightens, for both Runge–Kutta pairs (each 100× tighter →
    error ≤ 20·tol, as in the closed-form test). Measured at the defaults: ≈1e-13 s."""
    m = _three()
    ref = _scipy_switch_times(m, 10.0)
    assert len(ref) >= 2
    tr = hf.simulate(m)
    got = [(e.t, e.source_index, e.target_index) for e in tr.events]
    assert [g[1:] for g in got] == [r[1:] for r in ref]
    for (tg, *_), (tr_, *_) in zip(got, ref, strict=True):
        assert abs(tg - tr_) < 1e-9
    for method in ("dop853", "dopri5"):
        for tol in (1e-6, 1e-8, 1e-10):
            tr = hf.simulate(m, rtol=tol, atol=tol, method=method)
            assert len(tr.events) == len(ref)
            err = max(abs(e.t - r[0]) for e, r in zip(tr.events, ref, strict=True))
            assert err <= 20 * tol + 2e-12, (method, tol, err)


def _switch_times(model, **kw):
    return [e.t for e in hf.simulate(model, rtol=1e-12, atol=1e-12, **kw).events]


def test_fig5_reaches_goal_with_both_laws_without_stalling():
    """The Fig. 5 set-up must integrate without stalling (measured with scipy's solve_ivp,
    RK45 at rtol 1e-6, on the paper law: ≈270,000 right-hand-side evaluations and 190 s for
    the first simulated second, where the behaviours cancel and the law is singular). Both laws finish in a few hundred
    steps with a verdict of the automaton, not a step limit or a failure,
    and start with the triangle → line switch. The model is tuned for the offset law,
    which reaches the goal; the paper law reaches it too with the team goal (measured:
    26.2 s), and with every robot pulled to the goal point
    (models/fig5_line_triangle_each.toml) slides along the triangle/line guard near
    t ≈ 12 s, which must be reported as chattering."""
    m = hf.load(FIG5)
    verdicts = {InputLaw.OFFSET: {hf.Termination.GOAL_REACHED},
                InputLaw.PAPER: {hf.Termination.GOAL_REACHED, hf.Termination.CHATTERING}}
    for law, allowed in verdicts.items():
        tr = hf.simulate(replace(m, team=replace(m.team, law=law)))
        assert tr.termination in allowed, (law, tr.termination, tr.detail)
        assert tr.events[0].source == "triangle" and tr.events[0].target == "line"
        # no stall, counted in steps rather than wall time: the measured stall of an adaptive
        # integrator on this set-up took more than 10,000 steps inside one 0.5 s interval; the whole run needs ≈1,200 (offset law)
        # and ≈260 (paper law) accepted plus rejected steps (measured)
        assert tr.stats["steps"] + tr.stats["rejected_steps"] < 10_000


@pytest.mark.slow
def test_paper_law_switch_times_converge_as_epsilon_shrinks():
    """ε regularises the paper law where the behaviours cancel. The first two switch times
    must converge as ε → 0: successive differences shrink (measured on the bundled model:
    the first switch moves 2e-4, 2e-6, < 1e-8 s for ε = 1e-4 → 1e-5 → 1e-6 → 0; later
    switches are sensitive to everything, see the report)."""
    m = hf.load(FIG5)
    m = replace(m, team=replace(m.team, law=InputLaw.PAPER))
    ts = [_switch_times(replace(m, team=replace(m.team, paper_epsilon=e)))[:2] for e in (1e-4, 1e-5, 1e-6, 0.0)]
    for k in range(2):
        d = [abs(a[k] - b[k]) for a, b in zip(ts, ts[1:], strict=False)]
        assert d[2] < d[1] < d[0], (k, d)


@pytest.mark.slow
def test_sampled_sonar_converges_to_continuous_as_rate_grows():
    """Zero-order-hold sonar at rate r: the first switch (triangle → line at the passage)
    must approach the continuous-sonar limit as r grows (measured: first order, it moves
    0.056, 0.031, 0.015 s per doubling from 20 Hz)."""
    m = hf.load(FIG5)
    ts = [_switch_times(replace(m, avoidance=replace(m.avoidance, rate=r)))[0] for r in (20.0, 40.0, 80.0, 160.0)]
    d = [abs(a - b) for a, b in zip(ts, ts[1:], strict=False)]
    assert d[2] < d[1] < d[0], d


@pytest.mark.slow  # compiles the ray casting into the flow (~8 s of gcc)
def test_continuous_sonar_is_bounded_by_the_step_limit():
    """rate = "continuous" puts the ray casting inside the flow (beam-grazing surfaces, where a
    reading jumps, can attract an adaptive stepper's state: it stalls);
    the run must stop with a stated reason rather than hang."""
    m = hf.load(FIG5)
    m = replace(m, avoidance=replace(m.avoidance, rate=None))
    tr = hf.simulate(m, max_steps=300)
    assert tr.termination is hf.Termination.STEP_LIMIT
    assert "max_steps = 300" in tr.detail and tr.stats["sonar"] == "continuous"
