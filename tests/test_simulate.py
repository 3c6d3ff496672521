"""Closed-form and semantic tests of the event-exact simulator.

Every expected value is a closed form derived in the test's docstring; tolerances are
stated next to the assertion with their reason.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cases import _sliding_model  # recurring test models and oracles (tests/cases.py)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hybridform as hf
from hybridform import Termination


def _two_robot_model(*, s0=0.25, da=1.0, db=2.0, ga=0.1, gb=0.1, oa=24.0, hyst=0.0, dwell=0.0, t_final=2.0,
                     extra=""):
    x = math.sqrt(s0)
    return hf.loads(f"""
name = "two-robots"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [{x!r}, 0.0]]
[formations.a]
distances = [[1, 2, {da!r}]]
gain = {ga!r}
cost_offset = {oa!r}
[formations.b]
distances = [[1, 2, {db!r}]]
gain = {gb!r}
[switching]
hysteresis = {hyst!r}
min_dwell = {dwell!r}
[simulation]
t_final = {t_final!r}
{extra}
""")


def _logistic_time(s0, s1, a, k):
    """Time for ṡ = −k s (s − a) to go from s0 to s1 (same side of a).

    The solution is s(t) = a s0 / (s0 + (a − s0) e^{−k a t}); solving s(t) = s1 gives
    e^{−k a t} = (a s0 / s1 − s0) / (a − s0).
    """
    return -math.log((a * s0 / s1 - s0) / (a - s0)) / (k * a)


def test_two_robot_switch_time_closed_form():
    """Two single integrators, one pair, two formations a (Δ_a = 1) and b (Δ_b = 2).

    With W = 2(s − Δ²)², s = ‖x1 − x2‖², the flow ẋ1 = −γ ∂V/∂x1 = −8γ(s − Δ²)(x1 − x2),
    ẋ2 = −ẋ1 gives d(x1 − x2)/dt = −16γ(s − Δ²)(x1 − x2), hence
    ṡ = 2(x1 − x2)·d(x1 − x2)/dt = −32γ s (s − Δ²): a logistic equation with rate k = 32γ
    and carrying capacity Δ².

    Costs G_a = V_a + o_a, G_b = V_b. The guard h_ab = G_b − G_a = 2(Δ_a² − Δ_b²)(2s − Δ_a² −
    Δ_b²) − o_a = −12 s + 30 − o_a (Δ_a = 1, Δ_b = 2) is positive at s0 = 1/4 for o_a = 24,
    so mode a is initial, and it crosses zero at s* = (30 − o_a)/12 = 1/2 while mode a drives
    s up towards 1: t* = logistic time from 1/4 to 1/2 = ln 3/(32γ · 1). After the switch
    mode b drives s towards 4, so the reverse guard G_a − G_b = 12 s − 6 grows: no second
    switch.
    """
    m = _two_robot_model()
    tr = hf.simulate(m)
    t_star = _logistic_time(0.25, 0.5, 1.0, 32 * 0.1)
    assert t_star == pytest.approx(math.log(3) / 3.2, rel=1e-14)
    assert [(e.source, e.target) for e in tr.events] == [("a", "b")]
    # 1e-9 s is the target; the defaults (DOP853, 1e-12) give ≈1e-12 here.
    assert abs(tr.events[0].t - t_star) < 1e-9
    assert tr.termination is Termination.FINAL_TIME
    # at the event the costs are equal (landed on the far side by ≤ a few ulp of G)
    c = tr.events[0].costs
    assert c[1] - c[0] == pytest.approx(0.0, abs=1e-8)
    # guard rate in mode a: d/dt(−12 s) = −12 ṡ, ṡ = −3.2 s (s − 1) at s = 1/2
    assert tr.events[0].guard_rate == pytest.approx(-12 * (-3.2 * 0.5 * (0.5 - 1)), rel=1e-6)


@pytest.mark.parametrize("hyst", [0.5, 1.0, 2.0])
def test_hysteresis_moves_switch_to_closed_form(hyst):
    """With hysteresis H the switch a → b needs G_b < G_a − H: −12 s + 30 − o_a + H = 0, so
    s* = (6 + H)/12 with o_a = 24, reached at the logistic time from 1/4 to s*."""
    m = _two_robot_model(hyst=hyst)
    tr = hf.simulate(m)
    s_star = (6 + hyst) / 12
    assert len(tr.events) == 1
    assert abs(tr.events[0].t - _logistic_time(0.25, s_star, 1.0, 3.2)) < 1e-9  # issue target


@pytest.mark.parametrize("method", ["dop853", "dopri5"])
def test_event_time_converges_with_tolerance(method):
    """Slow variant (γ_a = 0.01, t* = 10 ln 3/3.2 ≈ 3.43 s) with sparse output so that step
    sizes are set by the tolerance alone. The event-time error against the closed form
    must shrink in proportion to rtol = atol: err ≤ 20·tol (+ 1e-13 rounding) at every
    tolerance from 1e-6 to 1e-12 — the location is limited by the integration error, not
    by the root finder — and the tightest run must be ≥ 100× better than the loosest.
    (Measured: DOPRI5 err/tol between 0.1 and 10, 1.2e-7 → 1e-11; DOP853 3e-10 → 1.6e-12,
    its high order leaves little error even at 1e-6.)"""
    t_star = _logistic_time(0.25, 0.5, 1.0, 0.32)
    errs = []
    for tol in (1e-6, 1e-8, 1e-10, 1e-12):
        tr = hf.simulate(_two_robot_model(ga=0.01, t_final=5.0), rtol=tol, atol=tol, output_rate=0.1,
                         method=method)
        err = abs(tr.events[0].t - t_star)
        errs.append(err)
        assert err <= 20 * tol + 1e-13, (tol, err)
    assert errs[-1] < errs[0] / 100


def test_initial_mode_is_argmin_and_ties_go_to_declaration_order():
    """G_a(s0) = 2(1/4 − 1)² + o_a, G_b(s0) = 2(1/4 − 4)² = 28.125. With o_a = 28.125 − 1.125
    = 27 the costs tie exactly at t = 0 (h_ab = 0): mode a (declared first) is initial, and
    since h_ab = −12 s + 3 decreases as s grows under mode a, the switch happens right after."""
    tr = hf.simulate(_two_robot_model(oa=27.0), t_final=0.5)
    assert tr.modes[0] == 0
    assert len(tr.events) == 1 and tr.events[0].t < 1e-9
    tr = hf.simulate(_two_robot_model(oa=30.0), t_final=0.5)  # G_a > G_b at start
    assert tr.modes[0] == 1 and tr.events == ()


def test_sliding_surface_is_reported_as_chattering():
    tr = hf.simulate(_sliding_model())
    assert tr.termination is Termination.CHATTERING
    assert len(tr.events) == 6  # chatter_count switches, then stop
    assert tr.events[-1].t - tr.events[0].t < 0.1  # within chatter_window
    # the first switch is where the drift brings s to 1.5 (ρ = √1.5); s(t) is not closed
    # form here, so only check that the state is on the surface at every event
    for e in tr.events:
        (x1, y1), (x2, y2) = e.positions
        s = (x1 - x2) ** 2 + (y1 - y2) ** 2
        assert s == pytest.approx(1.5, abs=1e-8)  # root located to integration accuracy
    assert "hysteresis" in tr.detail


def test_hysteresis_removes_chattering():
    """With hysteresis H the relaxation cycle spans Δs = H/4 on each side (h changes at
    rate 8 per unit s), so at H = 2 six switches take ≈0.4 s ≫ the 0.1 s window."""
    tr = hf.simulate(_sliding_model(hyst=2.0))
    assert tr.termination is Termination.FINAL_TIME
    assert len(tr.events) >= 2
    gaps = np.diff([e.t for e in tr.events])
    assert gaps.min() > 0.1 / 5


def _F(r, eps):
    """Antiderivative of sqrt(r² + ε²)/r: the time to approach a goal at unit speed with
    the smoothed approach-target field ṙ = −r/sqrt(r² + ε²) is F(r0) − F(r1)."""
    q = math.sqrt(r * r + eps * eps)
    return q - eps * math.log((eps + q) / r)


def test_collision_time_closed_form():
    """Two robots at (±1, 0) both drive to a goal at the origin (C_AT = 1, smoothing
    ε = 0.05, formation gain 1e-12 so its effect on the time is < 1e-10 s). Each moves
    radially with ṙ = −r/sqrt(r² + ε²); the bodies (radius 0.1) touch at r = 0.1:
    t = F(1) − F(0.1)."""
    m = hf.loads("""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.1
initial = [[-1.0, 0.0], [1.0, 0.0]]
[formations.f]
distances = [[1, 2, 2.0]]
gain = 1e-12
[goal]
position = [0.0, 0.0]
stop_radius = 0.01
smoothing = 0.05
""")
    tr = hf.simulate(m, t_final=5.0)
    assert tr.termination is Termination.COLLISION
    assert "robot 1 / robot 2" in tr.detail
    t_hit = _F(1.0, 0.05) - _F(0.1, 0.05)
    assert abs(tr.t[-1] - t_hit) < 1e-9  # event located like a switch


def test_obstacle_collision_and_goal_reached_closed_form():
    """A robot at (0, 0) heads to a goal at (3, 0) through an obstacle at (1, 0) of radius
    0.3 (no avoidance): contact at x = 0.6, i.e. goal distance 2.4: t = F(3) − F(2.4).
    Without the obstacle robot 2 (5.83 m away, the farther one) reaches stop_radius 0.5 at
    t = F(5.83) − F(0.5). The formation (gain 1e-15, |∂V/∂x| ≲ 1e3) moves the robots by
    < 1e-11 m over the run, below the 1e-9 s tolerance."""
    src = """
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.1
initial = [[0.0, 0.0], [0.0, 5.0]]
[formations.f]
distances = [[1, 2, 5.0]]
gain = 1e-15
[goal]
position = [3.0, 0.0]
stop_radius = {stop}
smoothing = 0.05
"""
    m = hf.loads(src.format(stop=0.5) + "[[obstacles]]\ncenter = [1.0, 0.0]\nradius = 0.3\n")
    tr = hf.simulate(m, t_final=10.0)
    assert tr.termination is Termination.COLLISION
    assert "robot 1 / obstacle 1" in tr.detail
    assert abs(tr.t[-1] - (_F(3.0, 0.05) - _F(2.4, 0.05))) < 1e-9
    # both robots must be inside stop_radius: robot 2 starts 5.83 m away, robot 1 3 m away
    m = hf.loads(src.format(stop=0.5))
    tr = hf.simulate(m, t_final=20.0)
    assert tr.termination is Termination.GOAL_REACHED
    r2 = math.hypot(3.0, 5.0)
    assert abs(tr.t[-1] - (_F(r2, 0.05) - _F(0.5, 0.05))) < 1e-9


def test_trajectory_shapes_and_hybrid_time():
    tr = hf.simulate(_two_robot_model())
    T = len(tr.t)
    assert tr.states.shape == (T, 2, 2) and tr.points.shape == (T, 2, 2)
    assert tr.costs.shape == (T, 2) and tr.modes.shape == (T,)
    assert np.all(np.diff(tr.t) >= 0)
    # the event time appears twice, once per mode
    k = np.flatnonzero(tr.t == tr.events[0].t)
    assert len(k) == 2 and tr.modes[k[0]] == 0 and tr.modes[k[1]] == 1
    # rows at 20 Hz when nothing is sampled: 2 s → 41 grid rows + 2 event rows
    assert T == 43
    assert tr.jumps == 1


def test_step_limit_is_reported_not_hung():
    tr = hf.simulate(_two_robot_model(), max_steps=5)
    assert tr.termination is Termination.STEP_LIMIT
    assert "max_steps = 5" in tr.detail


def test_invalid_options_raise():
    m = _two_robot_model()
    with pytest.raises(hf.SimulationError, match="t_final"):
        hf.simulate(m, t_final=-1.0)
    with pytest.raises(hf.SimulationError, match="rtol"):
        hf.simulate(m, rtol=0.5)


def test_min_dwell_spaces_switches_exactly():
    """Sliding model with min_dwell = 0.05 s. Mode b pushes s up fast (≈ +19 /s), so
    0.05 s after entering b the state is deep in a's region: when the guards re-arm the
    guard is already negative and the switch b → a happens at that instant,
    t = t_prev + dwell (to rounding: the dwell end is a step stop). Mode a drifts slowly
    (≈ −4.8 /s) and needs longer than the dwell to come back, so a → b switches are genuine
    crossings, located on the surface s = 1.5. No chattering: dwell > window/(count − 1)."""
    dwell = 0.05
    tr = hf.simulate(_sliding_model(dwell=dwell, t_final=0.8))
    assert tr.termination is Termination.FINAL_TIME
    ev = tr.events
    assert len(ev) >= 5
    for prev, e in zip(ev, ev[1:], strict=False):
        if e.target == "a":
            assert e.t - prev.t == pytest.approx(dwell, abs=1e-12)
        else:
            assert e.t - prev.t > dwell
            (x1, y1), (x2, y2) = e.positions
            assert (x1 - x2) ** 2 + (y1 - y2) ** 2 == pytest.approx(1.5, abs=1e-8)


def _grazing_model():
    """Robot 1 drives along y = 0 at ≈ unit speed towards a far goal (100, 0) and passes
    through an obstacle at (5.5, 0.25) of radius 0.2 (no avoidance): the body clearance is
    negative only for x ∈ 5.5 ∓ sqrt(0.3² − 0.25²) = [5.3342, 5.6658] — a dip that starts and
    ends inside one 1-s step."""
    return hf.loads("""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.1
initial = [[0.0, 0.0], [0.0, 50.0]]
[formations.f]
distances = [[1, 2, 50.0]]
gain = 1e-15
[goal]
position = [100.0, 0.0]
stop_radius = 0.1
[[obstacles]]
center = [5.5, 0.25]
radius = 0.2
""")


def test_two_crossings_inside_one_step_are_found_by_the_sub_point_check():
    """With output_rate = 1 Hz the steps grow to 1 s and more (the flow is nearly constant),
    so the clearance goes − and back + inside a single step. The sign check at 4 sub-points
    per step finds it; contact at x = 5.5 − sqrt(0.05) (speed 1 − O(ε²/r²) ≈ 1 − 1.3e-7, so
    t = x within 1e-5 s). With a single check per step (event_subdivisions = 1) no
    sub-point falls inside the dip: the extremum check (the clearance's rate changes sign
    inside the step) finds it, at the same time."""
    x_hit = 5.5 - math.sqrt(0.3 ** 2 - 0.25 ** 2)
    tr = hf.simulate(_grazing_model(), t_final=8.0, output_rate=1.0)
    assert tr.termination is Termination.COLLISION
    assert abs(tr.t[-1] - x_hit) < 1e-5
    tr1 = hf.simulate(_grazing_model(), t_final=8.0, output_rate=1.0, event_subdivisions=1)
    assert tr1.termination is Termination.COLLISION
    assert abs(tr1.t[-1] - x_hit) < 1e-5


@pytest.mark.slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(s0=st.floats(0.05, 0.8), da=st.floats(1.0, 1.5), db=st.floats(1.8, 2.5), ga=st.floats(0.02, 0.3),
       frac=st.floats(0.1, 0.9))
def test_two_robot_switch_time_property(s0, da, db, ga, frac):
    """Random instances of the two-robot closed form. Mode a drives s = ‖x1 − x2‖² from s0
    up towards Δ_a² along the logistic solution; the offset o_a is chosen so that the guard
    h_ab = 2(Δ_a² − Δ_b²)(2s − Δ_a² − Δ_b²) − o_a vanishes at s* = s0 + frac·(Δ_a² − s0).
    The switch must happen at the logistic time from s0 to s*, within 1e-9 s."""
    a, b = da * da, db * db
    s_star = s0 + frac * (a - s0)
    oa = 2 * (a - b) * (2 * s_star - a - b)
    m = _two_robot_model(s0=s0, da=da, db=db, ga=ga, oa=oa, t_final=_logistic_time(s0, s_star, a, 32 * ga) + 0.5)
    tr = hf.simulate(m)
    assert tr.events and tr.events[0].source == "a" and tr.events[0].target == "b"
    assert abs(tr.events[0].t - _logistic_time(s0, s_star, a, 32 * ga)) < 1e-9


def test_starting_inside_the_goal_stops_at_once():
    """Every robot already within stop_radius: no crossing can happen, so the run must end
    at t = 0 with GOAL_REACHED (not run to t_final)."""
    m = hf.loads("""
[team]
robots = 2
dynamics = "single_integrator"
initial = [[0.0, 0.0], [0.5, 0.0]]
[formations.f]
distances = [[1, 2, 0.5]]
[goal]
position = [0.25, 0.0]
stop_radius = 0.5
""")
    tr = hf.simulate(m, t_final=3.0)
    assert tr.termination is Termination.GOAL_REACHED
    assert tr.t[-1] == 0.0 and len(tr.t) == 1


def test_long_runs_drain_the_output_buffer():
    """More rows than the 4096-row C buffer: the run is resumed and nothing is lost — one
    row per 1/20 s on the grid plus two per switch (t_final = 250 s → 5001 + 2 rows)."""
    tr = hf.simulate(_two_robot_model(t_final=250.0), stop_at_rest=False)  # at rest from t ≈ 2.6 s on
    assert len(tr.events) == 1
    assert len(tr.t) == 5001 + 2
    grid = tr.t[np.isin(np.arange(len(tr.t)), np.flatnonzero(tr.t == tr.events[0].t), invert=True)]
    np.testing.assert_allclose(np.diff(grid), 0.05, atol=1e-12)


def test_simultaneous_guards_resolve_by_argmin_then_declaration_order():
    """Formations b and c are identical (Δ = 2), so in mode a both guards h_ab and h_ac
    cross zero at the same instant t* = ln 3/3.2 (the closed form above). The rule picks
    the argmin of the costs, ties by declaration order: b, declared before c. With c made
    cheaper by a tiny offset, c wins instead."""
    def model(oc):
        return hf.loads(f"""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [0.5, 0.0]]
[formations.a]
distances = [[1, 2, 1.0]]
cost_offset = 24.0
[formations.b]
distances = [[1, 2, 2.0]]
[formations.c]
distances = [[1, 2, 2.0]]
cost_offset = {oc!r}
[simulation]
t_final = 1.0
""")
    t_star = math.log(3) / 3.2
    tr = hf.simulate(model(0.0))
    assert [(e.source, e.target) for e in tr.events] == [("a", "b")]
    assert abs(tr.events[0].t - t_star) < 1e-9
    # c cheaper by 1e-6: its guard crosses first, 1e-6/|ḣ| ≈ 1e-7 s earlier (ḣ = −9.6 at t*)
    tr = hf.simulate(model(-1e-6))
    assert [(e.source, e.target) for e in tr.events] == [("a", "c")]
    assert tr.events[0].t < t_star
