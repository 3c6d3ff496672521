"""Event semantics at the edges of the hybrid rule (csrc/events.c, "The event contract").

Every model here is two (or three) single integrators, so that under formation j (desired
squared distance a_j = Δ_j², gain γ_j) the squared separation s obeys the logistic equation
ṡ = −32 γ_j s (s − a_j) with a closed-form solution (tests/test_events.py, ``_s_at`` /
``_t_at``), and every cost G_j = cost_scale_j · 2 (s − a_j)² + cost_offset_j is a function
of s alone: every crossing time below is a closed form.

* Dips of a guard shorter than a step (the tangent family): found by the extremum check,
  both crossings at their closed-form times.
* Two guards crossing 1e-9 s and 1e-7 s apart: the earliest wins, with both methods.
* Three guards crossing at once: one switch, to the formation that stays cheapest.
* Identical formations listed in another order: a tie, never a switch.
* A converged run on an unbounded horizon ends ``converged``; stored rows are bounded.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from cases import _pair, _s_at, _t_at  # recurring test models and oracles (tests/cases.py)
from scipy.optimize import brentq

import hybridform as hf
from hybridform import Termination

ROOT = Path(__file__).resolve().parents[1]

# Switch times on these smooth problems are located to ≈1e-12 s (measured below: ≤ 5e-12 s
# on the tangent family, ≤ 6e-13 s on the close guards); 1e-9 s is the project's target.
TOL_T = 1e-9


# -- 1. the tangent family: dips of a guard from 0.4 s down to 1 µs ------------------------

S_STAR, A_A, A_B = 2.0 / 3.0, 4.0 / 3.0, 1.0  # tangency, Δ_a², Δ_b²


def _tangent_family(dur, depth):
    """Formations a (Δ_a² = 4/3) and b (Δ_b² = 1), equal gains γ, cost scales c_a and
    c_b = 2 c_a, offset o_a. Then h_ab = G_b − G_a = 2 c_b (s − 1)² − 2 c_a (s − 4/3)² − o_a,
    and with c_b (1 − s*) = c_a (4/3 − s*) (true for c_b = 2 c_a at s* = 2/3) its slope in s
    vanishes at s*: h_ab = 2 (c_b − c_a)(s − s*)² − depth exactly, for
    o_a = 2 c_b (s* − 1)² − 2 c_a (s* − 4/3)² + depth. The roots are s* ∓ w with
    w² = depth / (2 c_a); w is chosen so that mode a's flow (from s0 = 1/4 towards 4/3)
    takes `dur` seconds from s* − w to s* + w.

    Reference: the first crossing a → b at t1 = T_a(1/4 → s* − w); mode b (towards 1 > s* + w)
    keeps s rising and its reverse guard h_ba = −h_ab crosses at s* + w: b → a at
    t2 = t1 + T_b(s* − w → s* + w).

    Conditioning. The costs near s* are ≈ depth · (2T/dur)² for the flow's time scale
    T = 1/(32 γ s*); they must stay far above the rounding that decides the crossing and
    their tie band (1e-12 of their magnitude) far below the depth, so γ is raised for the
    shortest dips: γ = max(0.05, 1/(32 s* · 5e4 · dur)) keeps costs ≤ 1e10 · depth (the
    band ≤ 1 % of the depth; rounding ≈ 1e-6 of it)."""
    gam = max(0.05, 1.0 / (32 * S_STAR * 5e4 * dur))
    k = 32 * gam
    w = brentq(lambda w: _t_at(0.25, S_STAR + w, A_A, k) - _t_at(0.25, S_STAR - w, A_A, k) - dur,
               1e-15, 0.3, xtol=1e-18)
    ca = depth / (2 * w * w)
    cb = 2 * ca
    oa = 2 * cb * (S_STAR - A_B) ** 2 - 2 * ca * (S_STAR - A_A) ** 2 + depth
    m = _pair(da=math.sqrt(A_A), db=math.sqrt(A_B), ga=gam, gb=gam, sa=ca, sb=cb, oa=oa, ob=0.0, t_final=6.0)
    t1 = _t_at(0.25, S_STAR - w, A_A, k)
    t2 = t1 + _t_at(S_STAR - w, S_STAR + w, A_B, k)
    return m, t1, t2


@pytest.mark.parametrize("method", ["dop853", "dopri5"])
@pytest.mark.parametrize("depth", [1e-2, 1e-5, 1e-9])
@pytest.mark.parametrize("dur", [0.4, 1e-2, 1e-4, 1e-6])
def test_tangent_family_dips_are_found_at_their_closed_form_times(dur, depth, method):
    """A guard dipping below zero for `dur` seconds by `depth`. Premise: the mean step up to
    the first crossing is ≥ 100 dips long for the short dips (so sub-point sign checks alone
    would see nothing: it is the extremum check that finds them). Reference: the closed form
    of :func:`_tangent_family`; both crossings within 1e-9 s (measured ≤ 5e-12 s)."""
    m, t1, t2 = _tangent_family(dur, depth)
    if dur <= 1e-4:
        approach = hf.simulate(m, t_final=t1 * (1 - 1e-6), method=method)
        assert approach.events == () and t1 / approach.stats["steps"] > 100 * dur
    tr = hf.simulate(m, method=method)
    assert [(e.source, e.target) for e in tr.events] == [("a", "b"), ("b", "a")]
    assert abs(tr.events[0].t - t1) < TOL_T
    assert abs(tr.events[1].t - t2) < TOL_T


def test_tangent_dip_inside_the_tie_band_is_not_a_crossing():
    """The same 1 µs family at γ = 0.05 (time scale ≈1 s): its costs near the tangency are
    ≈ 3.5e12 × the depth, so a dip of 1e-9 is inside the tie band (1e-12 of the costs, ≈3.5e-9):
    by the contract it is a tie, not a crossing — no event. With tie_rtol = 0 the same dip is
    a crossing and is found (the band, not the search, is what ignores it)."""
    k = 32 * 0.05
    w = brentq(lambda w: _t_at(0.25, S_STAR + w, A_A, k) - _t_at(0.25, S_STAR - w, A_A, k) - 1e-6,
               1e-15, 0.3, xtol=1e-18)
    ca = 1e-9 / (2 * w * w)
    oa = 4 * ca * (S_STAR - A_B) ** 2 - 2 * ca * (S_STAR - A_A) ** 2 + 1e-9
    m = _pair(da=math.sqrt(A_A), db=math.sqrt(A_B), ga=0.05, gb=0.05, sa=ca, sb=2 * ca, oa=oa, ob=0.0, t_final=2.0)
    assert 2 * ca * (S_STAR - A_A) ** 2 * 1e-12 > 1e-9  # premise: the band is wider than the dip
    assert hf.simulate(m).events == ()
    tr = hf.simulate(m, tie_rtol=0.0)
    assert [(e.source, e.target) for e in tr.events][:1] == [("a", "b")]
    assert abs(tr.events[0].t - _t_at(0.25, S_STAR - w, A_A, k)) < 1e-7  # rounding of costs ≈3e3 at rate 4e-3


# -- 2. two guards crossing close together, and three at once --------------------------------


def _three(oa, ob, oc, *, sb=1.0, sc=1.0, od=None, sd=1.0, extra="", t_final=0.6):
    """Two robots at distance 1/2; formation a (Δ = 1) drives s = ‖x1 − x2‖² from 1/4 up to
    1 (logistic, k = 3.2); b, c (and d) have Δ = 2 (the same flow, towards s = 4). With
    unit scales h_ak = G_k − G_a = −12 s + 30 + o_k − o_a crosses zero downwards at
    s = (30 + o_k − o_a)/12."""
    d = "" if od is None else f"""
[formations.d]
distances = [[1, 2, 2.0]]
gain = 0.1
cost_scale = {sd!r}
cost_offset = {od!r}
"""
    return hf.loads(f"""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [0.5, 0.0]]
[formations.a]
distances = [[1, 2, 1.0]]
gain = 0.1
cost_offset = {oa!r}
[formations.b]
distances = [[1, 2, 2.0]]
gain = 0.1
cost_scale = {sb!r}
cost_offset = {ob!r}
[formations.c]
distances = [[1, 2, 2.0]]
gain = 0.1
cost_scale = {sc!r}
cost_offset = {oc!r}
{d}
[simulation]
t_final = {t_final!r}
{extra}
""")


@pytest.mark.parametrize("method", ["dop853", "dopri5"])
@pytest.mark.parametrize("first", ["b", "c"])
@pytest.mark.parametrize("gap", [1e-9, 1e-7])
def test_earliest_of_two_close_crossings_wins(gap, first, method):
    """Guards a → b and a → c cross `gap` seconds apart (o_k = 12 s(t_k) − 30, s the logistic
    solution). Reference: one switch, a → `first`, at the earlier closed-form time (1e-9 s:
    the later one is 1e-9 s or more away, so the wrong guard would fail the time); after it
    h between b and c is the constant o difference, so nothing follows. DOP853 once refined
    the later root here (its cubic interpolant misorders roots closer than ≈1e-7 s)."""
    t_first, t_second = 0.3, 0.3 + gap
    tb, tc = (t_first, t_second) if first == "b" else (t_second, t_first)
    ob = 12 * _s_at(tb, 0.25, 1.0, 3.2) - 30
    oc = 12 * _s_at(tc, 0.25, 1.0, 3.2) - 30
    tr = hf.simulate(_three(0.0, ob, oc), method=method)
    assert [(e.source, e.target) for e in tr.events] == [("a", first)]
    assert abs(tr.events[0].t - t_first) < min(TOL_T, gap / 2)


@pytest.mark.parametrize("method", ["dop853", "dopri5"])
def test_three_guards_at_once_make_one_switch(method):
    """b, c and d (cost scales 1, 3, 2) all tie with a at s* = s(0.3): o_k = 2(s* − 1)² −
    s_k · 2(s* − 4)². The three roots coincide to rounding (≤ 1e-12 s apart), so they are one
    simultaneous crossing. After it every flow that can follow drives s up, where
    G_k − G_a(s*) = s_k (V(s) − V(s*)) with V = 2(s − 4)² decreasing: the largest scale (c)
    is and stays the cheapest. Reference: exactly one switch a → c at 0.3 s (1e-9 s), and
    no zero-length mode after it (once: a → c, then c → b 1.1e-16 s later)."""
    s = _s_at(0.3, 0.25, 1.0, 3.2)
    off = {k: 2 * (s - 1) ** 2 - sk * 2 * (s - 4) ** 2 for k, sk in (("b", 1.0), ("c", 3.0), ("d", 2.0))}
    m = _three(0.0, off["b"], off["c"], sb=1.0, sc=3.0, od=off["d"], sd=2.0)
    tr = hf.simulate(m, method=method)
    assert [(e.source, e.target) for e in tr.events] == [("a", "c")]
    assert abs(tr.events[0].t - 0.3) < TOL_T


# -- 3. ties -------------------------------------------------------------------------------


def _permuted(goal: bool):
    """Formations x and y with the same distance set (an equilateral triangle of side 1),
    listed in another order: their costs agree to rounding (≈1e-14 of ≈50) for every state."""
    g = "[goal]\nposition = [3.0, 3.0]\nstop_radius = 0.8\n" if goal else ""
    return hf.loads(f"""
[team]
robots = 3
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [2.0, 0.3], [0.4, 1.7]]
[formations.x]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
gain = 0.5
[formations.y]
distances = [[2, 3, 1.0], [1, 3, 1.0], [1, 2, 1.0]]
gain = 0.5
{g}
[simulation]
t_final = 10.0
""")


@pytest.mark.parametrize("goal", [False, True])
def test_identical_formations_listed_in_another_order_never_switch(goal):
    """Ties go to the earlier declaration and are not crossings. Reference: the run stays in x
    (the first declared) from start to end, with no event; the costs really are a tie all
    along (|G_y − G_x| ≤ 1e-12 · max G at every row: rounding, not a difference), and the run
    ends normally (final time, or the goal) — once it switched 41 times in 10 s, and with a
    goal ended in CHATTERING."""
    tr = hf.simulate(_permuted(goal))
    assert tr.events == ()
    assert np.all(tr.modes == 0)
    assert np.all(np.abs(tr.costs[:, 1] - tr.costs[:, 0]) <= 1e-12 * np.max(np.abs(tr.costs), axis=1))
    assert tr.termination in ((Termination.GOAL_REACHED,) if goal else (Termination.FINAL_TIME, Termination.CONVERGED))


# -- 4. unbounded horizons -----------------------------------------------------------------


def test_converged_run_on_an_unbounded_horizon_ends_converged():
    """Fig. 1 (one formation, no goal) to t_final = 1e6 s. The triangle converges in a few tens
    of seconds; steps are no longer capped at the 1/20 s output interval, and the run ends
    with the rest termination at the time it came to rest. Reference: termination
    ``converged`` at t_end ≪ 1e6 s (measured 23.3 s), one row per 1/20 s up to it (plus the
    end row), and the final flow below 10 tolerances per second (the documented criterion:
    checked on the stored rows' last difference quotient, which is a mean of the flow)."""
    m = hf.load(ROOT / "models" / "fig1_triangle.toml")
    tr = hf.simulate(m, t_final=1e6)
    assert tr.termination is Termination.CONVERGED
    t_end = tr.t[-1]
    assert 5.0 < t_end < 1e3
    assert len(tr.t) == math.floor(t_end * 20) + 1 + (1 if t_end * 20 % 1 else 0)
    assert "at rest" in tr.detail
    v = np.abs(tr.states[-1] - tr.states[-2]).max() / (tr.t[-1] - tr.t[-2])
    assert v <= 10 * (1e-12 + 1e-12 * np.abs(tr.states[-1]).max())


def test_stored_rows_are_bounded_by_thinning_older_rows():
    """The two-robot switch (one event) at 20 Hz over 250 s is 5003 rows; with max_rows = 1000
    older rows are thinned instead of failing. Reference: at most 1000 rows (plus one
    buffer's worth written before a thinning, 4096), times still non-decreasing, both rows
    of the switch kept, the first and last rows kept, and every kept row bitwise one of the
    full run's rows."""
    m = _pair(t_final=250.0)
    full = hf.simulate(m, stop_at_rest=False)
    thin = hf.simulate(m, stop_at_rest=False, max_rows=1000)
    assert len(full.t) == 5003 and len(thin.t) <= 1000 + 4096 and len(thin.t) < len(full.t)
    assert np.all(np.diff(thin.t) >= 0)
    te = full.events[0].t
    assert np.count_nonzero(thin.t == te) == 2
    assert thin.t[0] == 0.0 and thin.t[-1] == 250.0
    assert np.all(np.isin(thin.t, full.t))
    assert [(e.t, e.source, e.target) for e in thin.events] == [(e.t, e.source, e.target) for e in full.events]


# -- 5. sliding modes ----------------------------------------------------------------------

_U = math.sqrt(1.5) / 2  # half the separation on the surface s = 1.5
_Y, _EPS, _GB = 10.0, 0.05, 0.1


def _slide(sliding="filippov", t_final=12.0):
    """Two single integrators at (∓u, 0), u = √1.5 / 2, pulled by a goal at (0, 10) (unit gain,
    smoothing ε = 0.05). Formation a: Δ_a = 2, gain 0.001, offset −12; b: Δ_b = √2, gain 0.1.
    Then G_b − G_a = 8 s − 12 vanishes at s* = 1.5, where the robots start: a is active for
    s > s* and the goal's inward pull beats its weak outward push, b is active for s < s*
    and pushes out: both flows point into the surface (a sliding surface, the model of
    tests/test_simulate.py with the goal moved off the axis so that the team moves along it).

    Closed form on the surface. The formation flows act along x (the line of the robots);
    with s = 4u² they give u̇_j = −4 γ_j s (s − Δ_j²)/u (0.0245 for a, 0.490 for b), the goal
    gives u̇ = −u/q and ṙ = −r/q for r = 10 − y, q = sqrt(u² + r² + ε²). Filippov's α keeps
    u̇ = 0: α = (u/q − u̇_a)/(u̇_b − u̇_a); so u stays √1.5/2, r(t) solves F(10) − F(r) = t with
    F(r) = q − ε' ln((ε' + q)/r), ε'² = u² + ε² (the goal approach of tests/test_simulate.py
    with ε'), and α rises to 1 at q = u/u̇_b: the exit into b, at t = F(10) − F(r_exit)."""
    return hf.loads(_slide_text(sliding, t_final))


def _slide_text(sliding="filippov", t_final=12.0) -> str:
    """The model file of :func:`_slide`."""
    return f"""
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[{-_U!r}, 0.0], [{_U!r}, 0.0]]
[formations.a]
distances = [[1, 2, 2.0]]
gain = 0.001
cost_offset = -12.0
[formations.b]
distances = [[1, 2, 1.4142135623730951]]
gain = {_GB!r}
[goal]
position = [0.0, {_Y!r}]
stop_radius = 0.05
smoothing = {_EPS!r}
[switching]
sliding = "{sliding}"
[simulation]
t_final = {t_final!r}
"""


def _slide_closed_form():
    s = 1.5
    ua, ub = -4 * 0.001 * s * (s - 4) / _U, -4 * _GB * s * (s - 2) / _U
    ep = math.sqrt(_U * _U + _EPS * _EPS)

    def F(r):
        q = math.sqrt(r * r + ep * ep)
        return q - ep * math.log((ep + q) / r)

    r_exit = math.sqrt((_U / ub) ** 2 - ep * ep)
    return ua, ub, F, F(_Y) - F(r_exit)


def _r_at(F, t):
    """Distance r to the goal line at time t on the surface: F(10) − F(r) = t (brentq, 1e-15)."""
    return brentq(lambda r: F(_Y) - F(r) - t, 1e-9, _Y + 1.0, xtol=1e-15)


def test_filippov_sliding_follows_the_closed_form_sliding_motion():
    """Reference: the closed form of :func:`_slide`. One sliding interval between a and b,
    entered at once (the initial state is on the surface: the guard leaves its tie band,
    1e-12 of G ≈ 0.5, within ≈1e-12 s), left into b when α reaches 1 at the closed-form time
    (1e-9 s; measured 1.3e-12 s), then one switch a → b there; on the surface s stays 1.5 and
    y(t) = 10 − r(t) at every row (1e-9 m; rows between step ends, on steps of up to 1.2 s,
    come from DOP853's 7th-order dense output: measured 2.8e-11 m, where the cubic Hermite
    interpolant it replaced was off by 7.5e-6 m), and α at every step end (exact step
    states) is the closed form at that time (1e-9; measured 8e-13)."""
    ua, ub, F, t_exit = _slide_closed_form()
    tr = hf.simulate(_slide())
    assert len(tr.slides) == 1
    sl = tr.slides[0]
    assert (sl.source, sl.target, sl.exit) == ("a", "b", "b")
    assert 0 <= sl.start < 1e-9
    assert abs(sl.end - t_exit) < TOL_T
    assert [(e.source, e.target) for e in tr.events] == [("a", "b")] and tr.events[0].t == sl.end
    on = (tr.t > sl.start) & (tr.t < sl.end)
    assert np.count_nonzero(on) > 100
    s = np.sum((tr.points[on, 0] - tr.points[on, 1]) ** 2, axis=1)
    np.testing.assert_allclose(s, 1.5, atol=1e-9)
    for t, y in zip(tr.t[on], tr.points[on, 0, 1], strict=True):
        assert abs(y - (_Y - _r_at(F, t))) < 1e-9
    ts, al = np.array(sl.t_alpha), np.array(sl.alpha)
    assert len(al) > 10 and al[0] == pytest.approx((_U / math.sqrt(_U ** 2 + _Y ** 2 + _EPS ** 2) - ua) / (ub - ua),
                                                 abs=1e-9)
    assert abs(al[-1] - 1.0) < 1e-9
    for t, a in zip(ts[1:-1], al[1:-1], strict=True):
        q = math.sqrt(_U ** 2 + _r_at(F, t) ** 2 + _EPS ** 2)
        assert abs(a - (_U / q - ua) / (ub - ua)) < 1e-9


def test_sliding_stop_names_the_surface_and_the_fixes():
    """The same surface under sliding = "stop" (the default): the argmin rule chatters, the run
    stops with CHATTERING, and the message names both formations and every fix."""
    tr = hf.simulate(_slide("stop"))
    assert tr.termination is Termination.CHATTERING and tr.slides == ()
    assert "sliding surface between a and b" in tr.detail
    for fix in ("switching.hysteresis", "switching.min_dwell", 'switching.sliding = "filippov"'):
        assert fix in tr.detail


def test_filippov_needs_the_plain_argmin_rule():
    """Bad input: Filippov sliding with hysteresis is refused with a one-line message naming the
    file, the field, the value and the fix."""
    with pytest.raises(hf.ModelError, match=r"switching\.sliding: \"filippov\" with hysteresis = 0\.5.*fix: "):
        hf.loads("""
[team]
robots = 2
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.0, 0.0]]
[formations.a]
distances = [[1, 2, 1.0]]
[switching]
sliding = "filippov"
hysteresis = 0.5
""")


@pytest.mark.slow
def test_paper_law_fig5_slides_to_the_goal_under_filippov():
    """models/fig5_line_triangle_each.toml (every robot pulled to the goal point) with the
    paper's input map. Under sliding = "stop" the
    argmin rule chatters on a line/triangle surface and the run stops there (measured: t =
    12.23 s, before the goal); under "filippov" it slides along that surface and reaches the
    goal (measured 14.49 s). No closed form: the references are the sliding invariants —
    on every interval the surface holds (|G_target − G_source| ≤ 1e-9 · max G at every row
    strictly inside it: integration error, the costs are ≈1), α stays in [0, 1] (1e-9), and the
    exit is where α reached the end named by the exit formation (0 → source, 1 → target)."""
    import dataclasses

    from hybridform.model import Sliding

    base = hf.load(ROOT / "models" / "fig5_line_triangle_each.toml")
    paper = dataclasses.replace(base, team=dataclasses.replace(base.team, law=hf.InputLaw.PAPER))
    stop = hf.simulate(paper)
    assert stop.termination is Termination.CHATTERING and "between triangle and line" in stop.detail
    fil = hf.simulate(dataclasses.replace(paper, switching=dataclasses.replace(paper.switching,
                                                                               sliding=Sliding.FILIPPOV)))
    assert fil.termination is Termination.GOAL_REACHED and fil.t[-1] > stop.t[-1]
    assert len(fil.slides) >= 1
    for sl in fil.slides:
        inside = (fil.t > sl.start) & (fil.t < sl.end)
        assert np.count_nonzero(inside) >= 1
        gap = fil.costs[inside, sl.target_index] - fil.costs[inside, sl.source_index]
        assert np.all(np.abs(gap) <= 1e-9 * np.max(np.abs(fil.costs[inside]), axis=1))
        assert np.all((np.array(sl.alpha) >= -1e-9) & (np.array(sl.alpha) <= 1 + 1e-9))
        assert sl.exit in (sl.source, sl.target)
        assert abs(sl.alpha[-1] - (0.0 if sl.exit == sl.source else 1.0)) < 1e-9


def test_simulate_prints_and_writes_every_sliding_interval(tmp_path, capsys):
    """`hybridform simulate` names each sliding interval — the pair, start, end, exit and α
    range — and `--json` carries them (with alpha_min / alpha_max). Reference: the run's own
    Trajectory.slides (the closed form of _slide is checked above); premise: one interval."""
    import json

    from hybridform.cli import main

    path = tmp_path / "slide.toml"
    path.write_text(_slide_text())
    tr = hf.simulate(hf.load(path))
    assert len(tr.slides) == 1
    sl = tr.slides[0]
    out_json = tmp_path / "run.json"
    assert main(["simulate", str(path), "--json", str(out_json), "--no-samples"]) == 0
    text = capsys.readouterr().out
    lo, hi = sl.alpha_range
    assert f"sliding a | b: t = {sl.start:.9f} .. {sl.end:.9f} s" in text
    assert f"exit b, alpha {lo:.3g} .. {hi:.3g}" in text
    assert 0.0 <= lo < hi and abs(hi - 1.0) < 1e-9  # α rises to 1 at the exit into b
    data = json.loads(out_json.read_text())
    (js,) = data["sliding"]
    assert (js["from"], js["to"], js["exit"]) == ("a", "b", "b")
    assert js["start"] == sl.start and js["end"] == sl.end and (js["alpha_min"], js["alpha_max"]) == (lo, hi)
