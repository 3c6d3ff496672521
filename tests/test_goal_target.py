"""``[goal] target``: the approach-target behaviour of each robot, of the team's centroid, or
of each robot's slot, and the stop rule that follows it.

References: closed forms for single integrators (the smoothed approach law moves a point
radially with ṙ = −C_AT r / sqrt(r² + ε²)); the invariance of V under translations (the
formation flow of uniform gains sums to zero over the robots, so under ``"centroid"`` the
centroid moves exactly like a lone robot); an independent brute-force fit of the slot
rotation; and the model rules' one-line errors.
"""

from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest

import hybridform as hf
from hybridform.model import GoalTarget, geometry
from hybridform.simulation._runstats import goal_distance, run_stats
from hybridform.simulation._trajectory import Termination

C_AT, EPS, GOAL = 0.8, 0.3, (6.0, 4.0)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _F(r, eps):
    """Antiderivative of sqrt(r² + ε²)/r: from r0 the smoothed approach reaches r after
    (F(r0) − F(r)) / C_AT seconds."""
    q = math.sqrt(r * r + eps * eps)
    return q - eps * math.log((eps + q) / r)


def _r_of_t(t, r0):
    """Distance to the goal at time t (bisection on the monotone F to 1e-15 m)."""
    lo, hi, target = 1e-12, r0, _F(r0, EPS) - C_AT * t
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _F(mid, EPS) > target:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _team(initial, target, *, stop=0.2, distances=None, shape=None, extra=""):
    rows = ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in initial)
    if shape is not None:
        form = "shape = [" + ", ".join(f"[{x!r}, {y!r}]" for x, y in shape) + "]"
    elif distances is not None:
        form = "distances = [" + ", ".join(f"[{i}, {k}, {d!r}]" for i, k, d in distances) + "]"
    else:
        form = "distances = []"
    return hf.loads(f"""
[team]
robots = {len(initial)}
dynamics = "single_integrator"
radius = 0.05
initial = [{rows}]
[formations.f]
{form}
gain = 0.3
{extra}
[goal]
position = [{GOAL[0]!r}, {GOAL[1]!r}]
gain = {C_AT!r}
smoothing = {EPS!r}
stop_radius = {stop!r}
target = "{target}"
[simulation]
t_final = 60.0
""")


# the right triangle of the paper, deformed at the start (V_T ≈ 0.6): the formation flow
# is far from zero while the team travels
TRI = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]
TRI_D = [(1, 2, 1.0), (1, 3, math.sqrt(2.0)), (2, 3, 1.0)]
START = [(0.1, -0.2), (1.3, 0.1), (0.8, 1.2)]


def test_centroid_of_a_triangle_moves_like_a_single_robot():
    """Single integrators, uniform gains: Σ_i ∂V/∂x_i = 0 (V is translation invariant), so
    under "centroid" ẋ̄ = B_AT(x̄) exactly, however deformed the triangle is — the
    centroid's path is a lone robot's path from x̄(0): the radial line to the goal with
    r(t) from F (closed form). Under "each" the centroid moves with the mean of three
    different vectors instead, which this comparison tells apart (checked below)."""
    tri = _team(START, "centroid", distances=TRI_D)
    c0 = np.mean(START, axis=0)
    tr = hf.simulate(tri)
    assert tr.termination is Termination.GOAL_REACHED
    g = np.asarray(GOAL)
    r0 = float(np.linalg.norm(g - c0))
    t_stop = (_F(r0, EPS) - _F(0.2, EPS)) / C_AT
    # the run stops when the centroid is 0.2 m from the goal, located as an event (1e-9 s:
    # the event tolerance the simulator's tests use on smooth problems)
    assert abs(tr.t[-1] - t_stop) < 1e-9
    cen = np.asarray(tr.points).mean(axis=1)
    u = (g - c0) / r0
    for k in range(0, len(tr.t), max(1, len(tr.t) // 40)):
        ref = g - _r_of_t(float(tr.t[k]), r0) * u
        # 1e-8 m: integration at rtol = atol = 1e-12 over ≈ 10 s of a smooth flow; the
        # formation terms cancel only to rounding (≈1e-16 per evaluation)
        assert np.linalg.norm(cen[k] - ref) < 1e-8
    # the formation converged on the way (V from ≈0.6 to below 1e-6) while the centroid ran straight
    v = np.asarray(tr.costs)[:, 0]
    assert v[0] > 0.1 and v[-1] < 1e-6

    each = hf.simulate(_team(START, "each", distances=TRI_D))
    ce = np.asarray(each.points).mean(axis=1)
    k = int(np.searchsorted(each.t, 3.0))
    off = np.linalg.norm(ce[k] - (g - _r_of_t(float(each.t[k]), r0) * u))
    assert off > 1e-4  # "each" is not a translation of the team: the comparison above can fail


def test_rigid_triangle_with_centroid_target_is_translated_exactly():
    """At the target shape (V = 0) the formation flow vanishes and every robot gets the same
    vector: the triangle is translated, its edges keep their lengths (to 1e-9 m) and it
    arrives undeformed; the centroid stops at 0.2 m at the closed-form time."""
    tr = hf.simulate(_team(TRI, "centroid", distances=TRI_D))
    p = np.asarray(tr.points)
    err = np.abs(p - p[:, :1] - (np.asarray(TRI) - TRI[0])).max(axis=(1, 2))
    # the exact-step state at the stop: 1e-12 m (rounding over ≈35 steps); rows in between
    # come from DOP853's dense output on steps of ≈0.3 s, limited by the formation modes'
    # stability (rate ≈ −10/s), whose interpolation error is measured ≈1e-8 m: 1e-7
    assert err[-1] < 1e-12 and err.max() < 1e-7
    r0 = float(np.linalg.norm(np.asarray(GOAL) - np.mean(TRI, axis=0)))
    assert abs(tr.t[-1] - (_F(r0, EPS) - _F(0.2, EPS)) / C_AT) < 1e-9
    assert tr.detail.endswith("the team's centroid within 0.2 m of the goal")


def _fit_by_angle(shape, start):
    """Independent reference for the slot rotation (no SVD): in the plane the rotation by a
    that best fits the centred shape S to the centred start P (least squares) is
    a = atan2(Σ s_i × p_i, Σ s_i · p_i); the mirror image (y → −y) is tried too and the
    better fit kept."""
    s = np.asarray(shape, float) - np.mean(shape, axis=0)
    p = np.asarray(start, float) - np.mean(start, axis=0)
    best = None
    for mirror in (1.0, -1.0):
        sm = s * [1.0, mirror]
        a = math.atan2(float(np.sum(sm[:, 0] * p[:, 1] - sm[:, 1] * p[:, 0])), float(np.sum(sm * p)))
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        fit = sm @ rot.T
        cost = float(np.sum((fit - p) ** 2))
        best = (cost, fit) if best is None or cost < best[0] else best
    return best[1]


def test_slots_are_the_target_shape_centred_on_the_goal_fitted_to_the_start():
    """geometry.goal_slots against an independent closed-form fit: the slots keep every
    target distance (to 1e-12 m), their centroid is the goal offset 0, and the rotation is
    the least-squares fit to the start (to 1e-12 m per slot: rounding)."""
    start = [(0.3, 0.2), (1.1, -0.4), (1.4, 0.9)]
    m = _team(start, "slots", distances=TRI_D)
    (off,) = geometry.goal_slots(m)
    assert np.allclose(off.mean(axis=0), 0.0, atol=1e-12)
    for i, k, d in TRI_D:
        assert abs(np.linalg.norm(off[i - 1] - off[k - 1]) - d) < 1e-12
    assert np.max(np.abs(off - _fit_by_angle(geometry.target_shape(m.formations[0], 3), start))) < 1e-12


def test_with_slots_every_robot_ends_within_tolerance_of_its_slot():
    """Single integrators start scattered (far from the triangle); under "slots" each is
    pulled to its own slot and the run stops when the farthest robot is within 0.05 m of its
    slot. Checked independently at the last sample: the distances to the slots computed by
    the closed-form fit, the formation error small, the stop rule named in the detail."""
    start = [(0.3, 0.2), (1.1, -0.4), (1.4, 0.9)]
    m = _team(start, "slots", distances=TRI_D, stop=0.05)
    tr = hf.simulate(m)
    assert tr.termination is Termination.GOAL_REACHED, tr.detail
    slots = np.asarray(GOAL) + _fit_by_angle(geometry.target_shape(m.formations[0], 3), start)
    dist = np.linalg.norm(np.asarray(tr.points)[-1] - slots, axis=1)
    # the event lands on the far side of the stop surface within a few ulp of t: the
    # farthest robot is at 0.05 m (1e-9 m: the event's landing, ≈ speed × 1e-9 s), the others closer
    assert dist.max() == pytest.approx(0.05, abs=1e-9)
    assert "of its slot" in tr.detail
    stats = run_stats(m, tr)
    assert stats.final_goal_distance == pytest.approx(0.05, abs=1e-9)
    assert stats.final_centroid_distance < 0.05
    # the three approach vectors differ, so the team has not been translated: the test of
    # "centroid" above would fail here (the centroid path is not a lone robot's)
    assert np.asarray(tr.costs)[-1, 0] < np.asarray(tr.costs)[0, 0]


def test_slots_follow_the_active_formation():
    """The Fig. 5 model under "slots" (stop radius 0.25 m) switches triangle → line →
    triangle → line (the team comes back from the line in the mirror image of its starting
    triangle, and the slots, fitted to the start, pull it through a line to the start's
    orientation) and stops in the line: the farthest robot is then 0.25 m (1e-9 m, the
    event's landing) from its slot *in the line*, not in the triangle. The slots per
    sample (goal_distance, numpy) and the compiled stop rule agree."""
    from dataclasses import replace

    base = hf.load(os.path.join(ROOT, "models", "fig5_line_triangle.toml"))
    m = replace(base, goal=replace(base.goal, target=GoalTarget.SLOTS, stop_radius=0.25))
    tr = hf.simulate(m)
    assert tr.termination is Termination.GOAL_REACHED, tr.detail
    assert tr.mode_sequence[-1] == "line" and len(tr.events) >= 2
    x = np.asarray(tr.points)[-1] - np.asarray(m.goal.position)
    line, tri = geometry.goal_slots(m)[m.formation_names.index("line")], geometry.goal_slots(m)[0]
    assert np.linalg.norm(x - line, axis=1).max() == pytest.approx(0.25, abs=1e-9)
    assert np.linalg.norm(x - tri, axis=1).max() > 0.3  # the triangle's slots would not have stopped it
    assert goal_distance(m, tr)[-1] == pytest.approx(0.25, abs=1e-9)


@pytest.mark.parametrize("target", list(GoalTarget))
def test_compiled_flow_matches_numpy_reference_for_every_target(target):
    """The Fig. 5 model (unicycles, sonar, two formations) with each target: the compiled
    right-hand side (kernels looped over in C) against tests/reference.py at random states,
    in both modes. Tolerance 1e-9 relative + 1e-12 absolute, as test_simulate_reference's
    (same formulas, different evaluation order)."""
    from dataclasses import replace

    import reference
    from compiled import Compiled

    base = hf.load(os.path.join(ROOT, "models", "fig5_line_triangle.toml"))
    m = replace(base, goal=replace(base.goal, target=target))
    rng = np.random.default_rng(4)
    z0 = np.array(m.team.initial, dtype=float)
    with Compiled(m) as f:
        for _ in range(8):
            u = rng.uniform(0, 6)
            z = (z0 + rng.normal(scale=0.5, size=z0.shape) + [u, u, 0.0]).ravel()
            held = f.sample(z)
            for j in range(len(m.formations)):
                np.testing.assert_allclose(f.rhs(z, j, held), reference.rhs(m, z, j, held), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("text, field, words", [
    ('target = "centriod"', "goal.target", "did you mean 'centroid'"),
    ("target = 3", "goal.target", "expected a string"),
])
def test_bad_goal_target_is_one_line_naming_the_field(text, field, words):
    src = f"""
[team]
robots = 2
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.0, 0.0]]
[formations.f]
distances = [[1, 2, 1.0]]
[goal]
position = [3.0, 0.0]
{text}
"""
    with pytest.raises(hf.ModelError) as ei:
        hf.loads(src, source="bad.toml")
    msg = str(ei.value)
    assert len(msg.splitlines()) == 1 and re.search(rf"bad\.toml(:\d+)?: {re.escape(field)}:", msg) and words in msg


def test_slots_with_a_formation_without_a_shape_is_an_error():
    """A chain 1–2–3 (two of three distances) has no unique shape: "slots" cannot place
    robots in it. The message names goal.target, the formation and both fixes."""
    src = """
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
[formations.chain]
distances = [[1, 2, 1.0], [2, 3, 1.0]]
[goal]
position = [3.0, 0.0]
target = "slots"
"""
    with pytest.raises(hf.ModelError) as ei:
        hf.loads(src, source="bad.toml")
    msg = str(ei.value)
    assert len(msg.splitlines()) == 1
    assert re.match(r"bad\.toml(:\d+)?: goal\.target:", msg) and "formations.chain" in msg and "shape" in msg
    assert 'target = "centroid"' in msg
    # the same chain is fine with the other targets
    for t in ("each", "centroid"):
        assert hf.loads(src.replace('"slots"', f'"{t}"')).goal.target is GoalTarget(t)


def test_python_built_goal_coerces_a_spelling_and_refuses_a_wrong_one():
    # the spec types coerce enum spellings (as Team(dynamics="unicycle") does); a spelling
    # that is no GoalTarget is left for validate to refuse
    m = _team(TRI, "each", distances=TRI_D)
    from dataclasses import replace

    assert replace(m.goal, target="centroid").target is GoalTarget.CENTROID
    bad = replace(m, goal=replace(m.goal, target="centre"))
    with pytest.raises(hf.ModelError, match=r"goal\.target: expected a GoalTarget"):
        hf.validate(bad)


def test_check_cli_shows_the_target_and_the_slots(tmp_path, capsys):
    from hybridform.cli import main

    p = tmp_path / "m.toml"
    rows = ", ".join(f"[{x!r}, {y!r}]" for x, y in TRI)
    p.write_text(f"""
[team]
robots = 3
dynamics = "single_integrator"
initial = [{rows}]
[formations.f]
distances = [[1, 2, 1.0], [1, 3, 1.4142135623730951], [2, 3, 1.0]]
[goal]
position = [6.0, 4.0]
target = "slots"
""")
    assert main(["check", str(p)]) == 0
    out = capsys.readouterr().out
    assert 'target "slots"' in out
    # the slots are the starting triangle moved onto the goal (its centroid (2/3, 1/3))
    assert "f: 1: (5.333, 3.667), 2: (6.333, 3.667), 3: (6.333, 4.667)" in out
    p.write_text(p.read_text().replace('"slots"', '"centriod"'))
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "goal.target" in err[0] and "centroid" in err[0]
