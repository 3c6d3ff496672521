"""Event corner cases of the simulator on tiny models with closed-form references.

Every model here is two single integrators joined by one pair, so that under formation j
(desired distance Δ_j, gain γ_j) the squared separation s = ‖x1 − x2‖² obeys the logistic
equation ṡ = −32 γ_j s (s − Δ_j²) (derivation: tests/test_simulate.py,
``test_two_robot_switch_time_closed_form``), with solution
``s(t) = a s0 / (s0 + (a − s0) e^{−k a t})``, ``a = Δ_j²``, ``k = 32 γ_j``. The costs
``G_j = cost_scale_j · 2 (s − Δ_j²)² + cost_offset_j`` are functions of s alone, so every
guard crossing time below is a closed form; collisions use the goal-approach closed form
``F`` of tests/test_simulate.py. Tolerances are stated next to each assertion.

The cases: a root at (or within rounding of) a sampling or output instant; a guard
crossing and a body contact inside one step; a guard that touches zero without crossing;
the event limit; a flow that overflows to non-finite values; step-size underflow; a switch
when the output buffers fill; event buffers drained many times.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from cases import (  # recurring test models and oracles (tests/cases.py)
    _pair,
    _s_at,
    _sliding_model,
    _t_at,
)
from scipy.optimize import brentq

import hybridform as hf
from hybridform import Termination
from hybridform.simulation import _simulator

# Switch times are located to ≈1e-12 s on these smooth problems (measured: ≤ 2e-15 s on
# the logistic cases, 2e-11 s on the goal-approach cases); 1e-9 s is the project's target
# and leaves three orders of magnitude for platform differences.
TOL_T = 1e-9


def _switch_at(t_star):
    """The default pair (s0 = 1/4, Δ_a = 1, Δ_b = 2, γ = 0.1, so k = 3.2) with o_a chosen so
    that the guard h_ab = G_b − G_a = 2(Δ_a² − Δ_b²)(2s − Δ_a² − Δ_b²) − o_a vanishes at
    s* = s(t_star): o_a = −6 (2 s* − 5). Mode a drives s up, so h_ab decreases through 0 at
    exactly t_star (to the rounding of o_a: |∂t*/∂o_a| = 1/|ḣ| ≈ 0.05, i.e. a few ulp)."""
    s = _s_at(t_star, 0.25, 1.0, 3.2)
    return -6.0 * (2.0 * s - 5.0)


def _rows_at(tr, te):
    return np.flatnonzero(tr.t == te)


def _assert_hybrid_time(tr, grid):
    """Trajectory contract (``Trajectory.t``): non-decreasing times, every instant of ``grid``
    present exactly once (unless it is an event time, where two rows stand for it), every
    event time exactly twice with the mode before and after, and every other row in the
    mode active at its time."""
    assert np.all(np.diff(tr.t) >= 0), f"time decreases at rows {np.flatnonzero(np.diff(tr.t) < 0).tolist()}"
    ev_t = [e.t for e in tr.events]
    for g in grid:
        n = np.count_nonzero(tr.t == g)
        assert n == (2 if g in ev_t else 1), (g, n)
    for e in tr.events:
        k = _rows_at(tr, e.t)
        assert len(k) == 2, f"event time {e.t!r} appears {len(k)} times"
        assert tr.modes[k[0]] == e.source_index and tr.modes[k[1]] == e.target_index
    if len(tr.events) == 1:
        te = tr.events[0].t
        assert np.all(tr.modes[tr.t < te] == tr.events[0].source_index)
        assert np.all(tr.modes[tr.t > te] == tr.events[0].target_index)


# -- 1. a root at a sampling / output instant --------------------------------------------


def _output_grid(rate, t_final):
    """The output instants of a run with nothing sampled: k / rate for k = 0, 1, ... up to
    t_final (computed as k · (1/rate), as the simulator documents rows 'every 1/output_rate s')."""
    dt = 1.0 / rate
    k = np.arange(int(math.floor(t_final / dt)) + 2)
    g = k * dt
    return g[g <= t_final]


@pytest.mark.parametrize("delta", [1e-9, -1e-6, -3e-8, -1e-9, -1e-12, -1e-15])
def test_switch_next_to_an_output_instant(delta):
    """Nothing is sampled, so rows are written every 1/20 s from the interpolant. The switch is
    placed `delta` from the output instant 0.35 s by the closed form (:func:`_switch_at`);
    deltas in [−3e-8, −1e-15] once wrote the grid row in the old mode after the switch's
    rows (rows were placed with the interpolant's root, before it was polished).
    Reference: t* = 0.35 + delta (1e-9 s); the rows must be the 20 Hz grid plus two rows at
    t*, in order (the Trajectory contract)."""
    t_star = 0.35 + delta
    tr = hf.simulate(_pair(oa=_switch_at(t_star)))
    assert [(e.source, e.target) for e in tr.events] == [("a", "b")]
    assert abs(tr.events[0].t - t_star) < TOL_T
    _assert_hybrid_time(tr, _output_grid(20.0, 0.6))


_SENSING = "[sensing]\nrange = 100.0\n"  # everyone in range: the flow is unchanged, the mask is held at 20 Hz
_SONAR = "[avoidance]\nsafety_distance = 0.05\nrate = 40.0\n"  # beams see nothing closer than 0.05 m: zero


def _sampling_grid(dt, t_final):
    """Sampling instants t0 + k·dt (t0 = 0), as the simulator computes them."""
    k = np.arange(int(round(t_final / dt)) + 1)
    g = k * dt
    return g[g <= t_final]


@pytest.mark.parametrize("extra, dt", [
    pytest.param(_SENSING, 0.05, id="range-mask-20Hz"),
    pytest.param(_SONAR, 0.025, id="sonar-40Hz"),
])
def test_switch_at_a_sampling_instant(extra, dt):
    """Held quantities (range mask; sonar that sees nothing) leave the flow unchanged: the
    logistic closed form holds, and 0.35 s is a sampling instant (7·0.05, 14·0.025). The
    root is swept over 41 values spaced one ulp around it, so that it falls on either side
    of, and onto, the instant (a root a few ulp below it is landed on the instant itself:
    the sample is then taken there and the switch's two rows are that instant's rows; they
    once made it appear three times). Reference: each switch at its closed-form time
    (1e-9 s); one row per sampling instant, two at the switch, in order."""
    t_final = 0.6
    grid = _sampling_grid(dt, t_final)
    assert np.min(np.abs(grid - 0.35)) <= math.ulp(0.35)  # premise: 0.35 s is a sampling instant (to 1 ulp)
    for k in range(-20, 21):
        t_star = 0.35 + k * math.ulp(0.35)
        tr = hf.simulate(_pair(oa=_switch_at(t_star), extra=extra, t_final=t_final))
        assert [(e.source, e.target) for e in tr.events] == [("a", "b")], k
        assert abs(tr.events[0].t - t_star) < TOL_T
        _assert_hybrid_time(tr, grid)


# -- 2. a guard crossing and a collision in the same step ----------------------------------


def _F(r, eps):
    """Goal approach at unit gain with smoothing ε: ṙ = −r/sqrt(r² + ε²); the time from r0 to
    r1 is F(r0) − F(r1) (tests/test_simulate.py)."""
    q = math.sqrt(r * r + eps * eps)
    return q - eps * math.log((eps + q) / r)


def _approach(s_g):
    """Robots at (±1, 0) driven to a goal at the origin; formation gains 1e-12 (their effect on
    the motion is < 1e-10 s over the run), so each robot is at distance r(t) from the origin
    with F(1) − F(r) = t and s = 4 r². Costs: G_a = 2(s − 4)² + o_a, G_b = 2(s − 1)², so
    h_ab = 12 s − 30 − o_a; with o_a = 12 s_g − 30 it crosses zero downwards at s = s_g.
    Bodies (radius 0.1) touch at r = 0.1."""
    return hf.loads(f"""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.1
initial = [[-1.0, 0.0], [1.0, 0.0]]
[formations.a]
distances = [[1, 2, 2.0]]
gain = 1e-12
cost_offset = {12.0 * s_g - 30.0!r}
[formations.b]
distances = [[1, 2, 1.0]]
gain = 1e-12
[goal]
position = [0.0, 0.0]
stop_radius = 0.01
smoothing = 0.05
""")


@pytest.mark.parametrize("gap", [-1e-6, -1e-9, 1e-9, 1e-6])
def test_guard_and_collision_in_one_step_earliest_wins(gap):
    """The guard is placed `gap` seconds from the contact time t_c = F(1) − F(0.1): its radius
    r_g solves F(1) − F(r_g) = t_c + gap (brentq to 1e-16). Steps here are ≈0.04 s (23 steps
    over 0.91 s, checked below), so both roots lie inside one step. Reference: guard first
    (gap < 0) → one switch a → b at t_c + gap, then the collision at t_c (the formations do not
    move the robots); contact first (gap > 0) → the collision at t_c and no switch."""
    t_c = _F(1.0, 0.05) - _F(0.1, 0.05)
    r_g = brentq(lambda r: _F(1.0, 0.05) - _F(r, 0.05) - (t_c + gap), 0.05, 0.2, xtol=1e-16)
    tr = hf.simulate(_approach(4 * r_g * r_g), t_final=2.0)
    assert t_c / tr.stats["steps"] > 1e3 * abs(gap)  # premise: the mean step is ≫ |gap|
    assert tr.termination is Termination.COLLISION
    assert "robot 1 / robot 2" in tr.detail
    assert abs(tr.t[-1] - t_c) < TOL_T
    if gap < 0:
        assert [(e.source, e.target) for e in tr.events] == [("a", "b")]
        assert abs(tr.events[0].t - (t_c + gap)) < TOL_T
        assert tr.modes[-1] == 1
    else:
        assert tr.events == ()
        assert np.all(tr.modes == 0)


# -- 3. a tangential guard ------------------------------------------------------------------


def _tangent(margin):
    """Mode a: Δ_a = 2, γ = 0.002, offset −20 − margin; mode b: Δ_b = 1, cost_scale 10. Then
    h_ab = 20(s − 1)² − 2(s − 4)² + 20 + margin = 2(3s − 2)² + margin: it touches `margin` at
    s = 2/3 with zero slope. Mode a drives s from 1/4 up to 4 (logistic, k = 0.064), passing
    2/3 at t = ln 3 / 0.256 ≈ 4.29 s."""
    return _pair(da=2.0, db=1.0, ga=0.002, gb=0.002, oa=-20.0 - margin, sb=10.0, t_final=8.0)


@pytest.mark.parametrize("margin", [1e-6, 1e-9, 1e-12])
def test_tangential_guard_does_not_fire(margin):
    """A guard that comes down to +margin (≥ 1e-12, above the 1e-14 rounding of G ≈ 20) and
    goes back up has no root: no event. The run must really pass the tangency (s(8) ≈ 1.36 >
    2/3), and the stored costs must show the guard came within 1e-3 of zero (the nearest
    20 Hz row is ≤ 0.0036 in s away, h ≤ 18·0.0036² ≈ 2.3e-4) without going below margin
    (less 1e-13 for rounding of the difference of two costs near 20)."""
    tr = hf.simulate(_tangent(margin))
    assert tr.events == () and tr.termination is Termination.FINAL_TIME
    s = np.sum((tr.points[:, 0] - tr.points[:, 1]) ** 2, axis=1)
    assert s[-1] > 2 / 3
    h = tr.costs[:, 1] - tr.costs[:, 0]
    assert margin - 1e-13 <= h.min() < 1e-3


def test_guard_dipping_below_zero_fires_at_its_first_root():
    """Control for the tangential case: margin −1e-3 gives two roots s1,2 = (2 ∓ sqrt(5e-4))/3.
    Reference: a → b at the logistic time (mode a) from 1/4 to s1; mode b (Δ_b = 1) keeps
    driving s up, and the reverse guard h_ba = −h_ab crosses zero at s2: b → a at that time
    plus the logistic time (mode b, a = 1, k = 0.064) from s1 to s2. 1e-9 s."""
    tr = hf.simulate(_tangent(-1e-3))
    s1, s2 = (2 - math.sqrt(5e-4)) / 3, (2 + math.sqrt(5e-4)) / 3
    t1 = _t_at(0.25, s1, 4.0, 0.064)
    t2 = t1 + _t_at(s1, s2, 1.0, 0.064)
    assert [(e.source, e.target) for e in tr.events] == [("a", "b"), ("b", "a")]
    assert abs(tr.events[0].t - t1) < TOL_T and abs(tr.events[1].t - t2) < TOL_T


# -- 4. the event limit ------------------------------------------------------------------


def test_max_events_stops_at_the_limit_with_its_message():
    """max_events = 1 on the closed-form pair: the run stops right at the first switch,
    t* = ln 3 / 3.2 (1e-9 s), with the event-limit termination and a detail naming the limit;
    both rows of the switch are stored and nothing after it."""
    t_star = math.log(3) / 3.2
    tr = hf.simulate(_pair(t_final=2.0), max_events=1)
    assert tr.termination is Termination.STEP_LIMIT
    assert tr.termination.value == "step or event limit reached"
    assert tr.detail.startswith("max_events = 1 ")
    assert len(tr.events) == 1 and abs(tr.events[0].t - t_star) < TOL_T
    assert tr.t[-1] == tr.t[-2] == tr.events[0].t and list(tr.modes[-2:]) == [0, 1]
    # the same limit from the model file
    m = _pair(t_final=2.0, extra="max_events = 1\n")
    assert hf.simulate(m).detail == tr.detail


def _sliding(hyst, t_final=2.0):
    """The sliding model of tests/test_simulate.py with hysteresis: a relaxation cycle of many
    switches (no chattering at H ≥ 1)."""
    return _sliding_model(hyst=hyst, t_final=t_final)


def test_max_events_keeps_the_first_switches_of_the_unlimited_run():
    """With a limit of 4 the run is the unlimited run cut at its 4th switch: the same four
    events (bitwise: the limit changes nothing before it) and rows up to that time."""
    full = hf.simulate(_sliding(1.0))
    assert len(full.events) > 6
    cut = hf.simulate(_sliding(1.0), max_events=4)
    assert cut.termination is Termination.STEP_LIMIT and "max_events = 4" in cut.detail
    assert [(e.t, e.source, e.target) for e in cut.events] == [(e.t, e.source, e.target) for e in full.events[:4]]
    n = len(cut.t)
    np.testing.assert_array_equal(cut.t, full.t[:n])
    assert cut.t[-1] == full.events[3].t


# -- 5. non-finite flow and step-size underflow -------------------------------------------


def _far(L):
    """The pair with robot 2 at distance L: the flow ẋ1 = 8γ(s − 1)(x2 − x1) has size ≈ 8γL³."""
    return _pair(s0=L * L, oa=0.0, t_final=1.0)


def test_overflowing_flow_is_a_named_failure_not_a_crash():
    """L = 1e60: the costs (≈ 2L⁴ = 2e240) and the flow (≈ 8e179) are finite at the initial
    state, so the model passes validation and the initial-point check; but any step of at
    least 1e-14 s moves a stage by ≥ 1e-14 · 0.05 · 8e179 ≈ 4e164 m, where the cubic flow
    overflows (≈ 1e494): every right-hand side of the step is non-finite. The run must end at
    once with the integration-failure termination naming the cause and the time."""
    m = _far(1e60)
    hf.validate(m)
    tr = hf.simulate(m)
    assert tr.termination is Termination.INTEGRATION_FAILURE
    assert tr.detail.startswith("non-finite right-hand side at t = 0 s")
    assert tr.events == () and len(tr.t) == 1 and np.all(np.isfinite(tr.states))


def test_stiff_flow_is_a_step_size_underflow():
    """L = 1e7: s0 = 1e14, and s relaxes on the time scale 1/(32γ s0) ≈ 3e-15 s (ṡ ≈ −32γ s²).
    No explicit step longer than that is accurate, and it is below the stepper's minimum step
    (≈1e-14 s here), while the flow stays finite at the stage states (≈ 1e21, no overflow):
    the named underflow termination, at t = 0."""
    tr = hf.simulate(_far(1e7))
    assert tr.termination is Termination.INTEGRATION_FAILURE
    assert tr.detail.startswith("step size underflow at t = 0 s")
    assert len(tr.t) == 1


def _raw_goal():
    """Robot 1 at (−1, 0) heads for the goal at the origin with the raw approach law
    (goal.smoothing = 0: unit speed towards the goal, direction undefined on it); robot 2 is
    50 m away, so the goal is not reached. Robot 1 arrives at t = 1 s, where the flow flips
    sign across the goal point: a discontinuous right-hand side no adaptive step can resolve."""
    return hf.loads("""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[-1.0, 0.0], [0.0, 50.0]]
[formations.f]
distances = [[1, 2, 50.0]]
gain = 1e-15
[goal]
position = [0.0, 0.0]
stop_radius = 0.1
smoothing = 0.0
[simulation]
t_final = 3.0
""")


def test_discontinuous_flow_stops_at_the_step_limit_with_its_time():
    """The stepper creeps at the goal point with ever shorter steps; it must stop with the
    step-limit termination, naming the limit and a time just past the arrival at t = 1 s
    (closed form: unit speed over 1 m; within 1e-3 s, the creep is ≪ 1 ms of simulated time)."""
    tr = hf.simulate(_raw_goal(), max_steps=20_000)
    assert tr.termination is Termination.STEP_LIMIT
    assert tr.detail.startswith("max_steps = 20000 reached at t = ")
    t_stop = float(tr.detail.split("at t = ")[1].split(" s")[0])
    assert 1.0 <= t_stop < 1.001


def test_step_limit_hint_does_not_blame_sonar_that_is_not_there():
    tr = hf.simulate(_raw_goal(), max_steps=20_000)
    assert _raw_goal().avoidance is None
    assert "sonar" not in tr.detail and "avoidance" not in tr.detail
    assert "goal.smoothing" in tr.detail  # the cause this model has: the raw goal law's kink


def test_non_finite_initial_point_is_refused_before_integrating():
    """L = 1e80: G ≈ 2L⁴ overflows already at the initial state; the initial-point check must
    refuse it with a SimulationError naming the costs (not integrate, not crash)."""
    with pytest.raises(hf.SimulationError, match="not finite at the initial state"):
        hf.simulate(_far(1e80))


# -- 6. output and event buffers ----------------------------------------------------------


def test_switch_when_the_output_buffer_fills():
    """Nothing sampled, one chunk (chunks = 1), so the compiled loop returns to Python only
    when its row buffer is nearly full. The output rate is swept so that the number of rows
    before the switch t* = ln 3 / 3.2 runs from 24 below to 8 above the buffer's 4096 rows:
    the buffer fills before, at and after the step holding the switch. Reference: one switch
    at t* (1e-9 s) and exactly the rows k/rate (k = 0, 1, ...) ≤ t_final, plus two at t*, plus
    one at t_final — none lost, none repeated, bitwise the grid (the simulator computes
    k·(1/rate))."""
    t_star = math.log(3) / 3.2
    t_final = 0.4
    m = _pair(t_final=t_final)
    cap = getattr(_simulator, "_BUF_ROWS", 4096)
    for n_before in range(cap - 24, cap + 8):
        rate = (n_before - 0.5) / t_star  # rows at k/rate < t*: k = 0 .. n_before − 1
        tr = hf.simulate(m, output_rate=rate, chunks=1)
        assert len(tr.events) == 1 and abs(tr.events[0].t - t_star) < TOL_T, n_before
        te = tr.events[0].t
        grid = _output_grid(rate, t_final)
        assert np.count_nonzero(grid < te) == n_before
        expected = np.sort(np.concatenate([grid, [te, te], [t_final] if grid[-1] < t_final else []]))
        np.testing.assert_array_equal(tr.t, expected)
        _assert_hybrid_time(tr, grid)


@pytest.mark.parametrize("rows, events", [(16, 512), (17, 512), (23, 512), (4096, 3), (31, 2)])
def test_tiny_buffers_lose_or_repeat_nothing(monkeypatch, rows, events):
    """The hysteresis relaxation cycle (many switches, rows at 20 Hz) with the simulator's
    row and event buffers shrunk to a few entries, so that they fill many times and at
    switches. Reference: the same run with the default buffers — resuming after a full
    buffer must not change a bit of the result (times, modes, states, events)."""
    # the buffer sizes are ours: if they are renamed, this test must follow, not skip
    assert hasattr(_simulator, "_BUF_ROWS") and hasattr(_simulator, "_BUF_EVENTS")
    ref = hf.simulate(_sliding(1.0))
    assert len(ref.events) > 6
    monkeypatch.setattr(_simulator, "_BUF_ROWS", rows)
    monkeypatch.setattr(_simulator, "_BUF_EVENTS", events)
    tr = hf.simulate(_sliding(1.0))
    np.testing.assert_array_equal(tr.t, ref.t)
    np.testing.assert_array_equal(tr.modes, ref.modes)
    np.testing.assert_array_equal(tr.states, ref.states)
    assert [(e.t, e.source, e.target) for e in tr.events] == [(e.t, e.source, e.target) for e in ref.events]
    assert tr.termination is ref.termination
    _assert_hybrid_time(tr, ())
