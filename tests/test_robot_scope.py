"""Robot scope (``[switching] scope = "robot"``): one automaton per robot (Sec. 5–6).

References, each stated next to its assertion:

* **Team scope itself.** With every pair sensed and ``local_cost = "sensed"``, robot i's
  local costs G_j(V_j^i) are the team's G_j(V_j) and all robots share the team mode, so the
  run must be the team-scope run: every team switch is a switch of every robot, at the same
  time (1e-9 s, the project's event target; measured: bitwise equal on the models below).
* **An independent integrator.** ``_reference_robot_scope`` integrates the per-robot
  automaton of a single-integrator chain with scipy's ``solve_ivp`` (DOP853, rtol = atol =
  1e-12, one terminal event per robot, restarted after every switch), written here in
  numpy from the model's formulas (W_ik = 2 τ (‖x_i − x_k‖² − Δ²)², robot i's flow from the
  edges of its own mode that involve it, V_j^i the incident terms). It shares nothing with
  the compiled engine.
"""

from __future__ import annotations

import dataclasses as dc
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import hybridform as hf
from hybridform import ModelError
from hybridform.model.spec import LocalCost, Scope

# Event times of smooth problems are located to ≈1e-12 s (tests/test_events.py); 1e-9 s is
# the project's target and leaves three orders of magnitude for the reference's own error.
TOL_T = 1e-9

_CHAIN = """
name = "chain3-robot-scope"
[team]
robots = 3
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [0.4, 0.1], [1.9, -0.2]]
[formations.a]
distances = [[1, 2, 1.0], [2, 3, 1.0]]
gain = 0.1
[formations.b]
distances = [[1, 2, 1.0], [2, 3, 1.0]]
gain = 0.2
cost_scale = 0.5
cost_offset = 0.4
[switching]
{switching}
[simulation]
t_final = 3.0
{extra}
"""


def _chain(switching: str = 'scope = "robot"', extra: str = "") -> hf.Model:
    return hf.loads(_CHAIN.format(switching=switching, extra=extra))


def _robot(model: hf.Model, local: LocalCost = LocalCost.SENSED) -> hf.Model:
    return dc.replace(model, switching=dc.replace(model.switching, scope=Scope.ROBOT, local_cost=local))


def _team(model: hf.Model) -> hf.Model:
    return dc.replace(model, switching=dc.replace(model.switching, scope=Scope.TEAM))


def _assert_same_events(team: hf.Trajectory, robot: hf.Trajectory, n: int) -> None:
    """Every team switch is a switch of every robot at that time (in robot order)."""
    assert len(robot.events) == n * len(team.events)
    for q, e in enumerate(team.events):
        mine = robot.events[n * q:n * (q + 1)]
        assert [r.robot for r in mine] == list(range(n))
        for r in mine:
            assert (r.source, r.target) == (e.source, e.target)
            assert abs(r.t - e.t) <= TOL_T, (r.t, e.t)
    assert robot.termination is team.termination
    assert robot.disagreements == ()


@pytest.mark.parametrize("path, target", [("models/fig5_line_triangle.toml", None),
                                          ("models/fig5_line_triangle_each.toml", None),
                                          ("models/fig5_line_triangle.toml", "slots"),
                                          ("models/fig1_triangle.toml", None)])
def test_full_range_sensed_robot_scope_reproduces_team_scope(path, target):
    model = hf.load(path)
    if target is not None:  # slots: under robot scope each robot's slot in its own formation
        from hybridform.model.spec import GoalTarget

        model = dc.replace(model, goal=dc.replace(model.goal, target=GoalTarget(target)))
    team = hf.simulate(model)
    robot = hf.simulate(_robot(model))
    assert robot.scope == "robot" and team.scope == "team"
    _assert_same_events(team, robot, model.team.robots)
    # the rows are the team's rows, with (n − 1) extra row pairs at every switch instant
    assert len(robot.t) == len(team.t) + 2 * (model.team.robots - 1) * len(team.events)
    np.testing.assert_allclose(robot.points[-1], team.points[-1], rtol=0, atol=1e-9)
    # with every pair sensed each robot's local costs are the team's (bitwise: same sums)
    np.testing.assert_array_equal(robot.robot_costs[:, 0, :], robot.costs)


_GOLDEN_ENV = {
    "python": "3.11.7", "numpy": "2.4.6", "scipy": "1.17.1", "casadi": "3.8.2", "machine": "Linux-x86_64",
    "compiler": "x86_64-linux-gnu-gcc-12 (Debian 12.2.0-14+deb12u1) 12.2.0",
}


@pytest.mark.golden(recorded=_GOLDEN_ENV)
def test_fig5_switch_times_are_the_papers_under_both_scopes():
    """A lock, not a check: team scope is untouched by robot scope, Fig. 5's switch times as
    recorded by the team-scope engine (reports/fig5). Re-recorded when the stepper began to
    cross sampling intervals in equal steps and stopped growing the step right after a
    rejection: the second switch moved from 9.942775110000307 to 9.942775137226418 s, towards
    the tight references (DOP853 at rtol = atol = 1e-14 under either step policy, and DOPRI5
    there, give 9.94277513904-9.94277513987 s: the old value was 3.0e-8 s off, the new one is
    2.6e-9 s off; this switch is ill-conditioned, moving by ~7e-10 s per 1e-12 m of initial
    position); the first moved by 2.4e-12 s."""
    model = hf.load("models/fig5_line_triangle_each.toml")  # the point goal these times were recorded with
    for tr in (hf.simulate(model), hf.simulate(_robot(model))):
        times = sorted({e.t for e in tr.events})
        assert times == pytest.approx([4.038266679044678, 9.942775137226418], abs=TOL_T)


def test_a_range_that_covers_every_pair_reproduces_team_scope():
    """[sensing] with a range beyond every distance of the run: the held mask is all ones and
    the sensed relation is complete, so robot scope (sensed) is team scope again."""
    model = _team(_chain(extra="[sensing]\nrange = 100.0\nband = 1.0"))
    team = hf.simulate(model)
    assert len(team.events) == 1  # the chain switches once, from b to a
    _assert_same_events(team, hf.simulate(_robot(model)), 3)


# --- an independent reference -----------------------------------------------------------

def _reference_robot_scope(model: hf.Model, t_final: float, hysteresis: float = 0.0, dwell: float = 0.0):
    """Per-robot switching of a single-integrator team with incident local costs, in numpy
    and scipy (see the module docstring). Returns the switch list [(t, robot, from, to)].
    With ``dwell`` > 0 robot i's guards are left out for ``dwell`` seconds after its own
    switch (the integration stops at that instant); if one of them is negative when they
    come back, robot i switches there to its least local cost."""
    forms = model.formations
    n = model.team.robots
    x0 = np.array(model.team.initial, dtype=float)[:, :2].ravel()

    def pair_terms(x, f):
        x = x.reshape(n, 2)
        out = []
        for (i, k), dist, w in zip(f.pairs, f.distances, f.weights, strict=True):
            d = x[i] - x[k]
            r = d @ d - dist * dist
            out.append((i, k, 2 * w * r * r, 8 * w * r * d))  # W_ik and ∂W_ik/∂x_i
        return out

    def local_cost(x, i, j):
        f = forms[j]
        v = sum(W for a, b, W, _ in pair_terms(x, f) if i in (a, b))
        return f.cost_scale * v + f.cost_offset

    def flow(modes):
        def rhs(_t, x):
            xd = np.zeros((n, 2))
            for i in range(n):
                f = forms[modes[i]]
                for a, b, _W, g in pair_terms(x, f):
                    if a == i:
                        xd[i] -= f.gain * g
                    elif b == i:
                        xd[i] += f.gain * g
            return xd.ravel()
        return rhs

    def guards(modes, t):
        evs = []
        for i in range(n):
            if t < dwell_end[i]:  # robot i's own dwell time runs
                continue
            for j in range(len(forms)):
                if j == modes[i]:
                    continue

                def h(_t, x, i=i, j=j):
                    return local_cost(x, i, j) - local_cost(x, i, modes[i]) + hysteresis
                h.terminal, h.direction = True, -1
                evs.append((i, j, h))
        return evs

    modes = [int(np.argmin([local_cost(x0, i, j) for j in range(len(forms))])) for i in range(n)]
    dwell_end = [-np.inf] * n
    t, x, out = 0.0, x0, []
    while t < t_final:
        evs = guards(modes, t)
        t_stop = min([t_final] + [d for d in dwell_end if d > t])
        sol = solve_ivp(flow(modes), (t, t_stop), x, method="DOP853", rtol=1e-12, atol=1e-12,
                        events=[h for _, _, h in evs])
        hit = [(float(te[0]), q) for q, te in enumerate(sol.t_events) if len(te)]
        if hit:
            te, q = min(hit)
            i, j, _ = evs[q]
            out.append((te, i, modes[i], j))
            modes[i] = j
            dwell_end[i] = te + dwell if dwell > 0 else -np.inf
            t, x = te, sol.y_events[q][0]
            continue
        t, x = t_stop, sol.y[:, -1]
        for i in range(n):  # dwell times that end now: a guard already negative switches at once
            if dwell_end[i] == t:
                dwell_end[i] = -np.inf
                g = [local_cost(x, i, j) for j in range(len(forms))]
                j = int(np.argmin(g))
                if j != modes[i] and g[j] - g[modes[i]] + hysteresis < 0:
                    out.append((t, i, modes[i], j))
                    modes[i] = j
                    dwell_end[i] = t + dwell
    return out


def test_disagreement_interval_against_scipy_reference():
    model = _chain()
    tr = hf.simulate(model)
    ref = _reference_robot_scope(model, model.simulation.t_final)
    got = [(e.t, e.robot, e.source_index, e.target_index) for e in tr.events]
    assert [g[1:] for g in got] == [r[1:] for r in ref]  # same robots, same switches, same order
    for g, r in zip(got, ref, strict=True):
        assert abs(g[0] - r[0]) <= TOL_T, (g, r)
    # robot 3 leaves b first and robot 2 last: one disagreement from the first to the last switch
    assert len(tr.disagreements) == 1
    d = tr.disagreements[0]
    assert abs(d.start - ref[0][0]) <= TOL_T and abs(d.end - ref[-1][0]) <= TOL_T and not d.open
    assert d.robots == (1, 2)  # robot 3 alone in a, then robot 2 alone in b (0-based)
    assert tr.disagreement_time == pytest.approx(ref[-1][0] - ref[0][0], abs=2 * TOL_T)


def test_hysteresis_applies_per_robot_against_scipy_reference():
    # each robot leaves b only when G_a(V_a^i) < G_b(V_b^i) − 0.2: later than without hysteresis
    model = _chain(switching='scope = "robot"\nhysteresis = 0.2')
    tr = hf.simulate(model)
    ref = _reference_robot_scope(model, model.simulation.t_final, hysteresis=0.2)
    assert [(e.robot, e.source_index, e.target_index) for e in tr.events] == [r[1:] for r in ref]
    for e, r in zip(tr.events, ref, strict=True):
        assert abs(e.t - r[0]) <= TOL_T, (e.t, r)
    plain = _reference_robot_scope(model, model.simulation.t_final)
    assert all(r[0] > p[0] for r, p in zip(sorted(ref, key=lambda v: v[1]), sorted(plain, key=lambda v: v[1]),
                                           strict=True))


def _chain3(dwell: float) -> hf.Model:
    """The chain with a third formation c (same distances, cost 0.25 V + 0.8): with incident
    costs robots 2 and 3 start in c, robot 1 in b, and each robot passes c → b → a as its
    own V^i falls (G_c = G_b at V^i = 1.6, G_b = G_a at V^i = 0.8)."""
    src = _CHAIN.replace("cost_offset = 0.4\n[switching]", "cost_offset = 0.4\n[formations.c]\n"
                         'distances = [[1, 2, 1.0], [2, 3, 1.0]]\ngain = 0.15\ncost_scale = 0.25\n'
                         "cost_offset = 0.8\n[switching]")
    return hf.loads(src.format(switching=f'scope = "robot"\nlocal_cost = "incident"\nmin_dwell = {dwell!r}',
                               extra=""))


def test_min_dwell_applies_per_robot_against_scipy_reference():
    """Robot i may not switch again until min_dwell after its own last switch. Without a dwell
    robots 3 and 2 go c → b → a within 0.06 s; with 0.3 s each one's b → a waits for the end
    of its own dwell, where its guard is already negative, so it switches at exactly
    t_{c→b} + 0.3 (dwell end = a step stop); robot 1's only switch (b → a) is a genuine
    crossing, moved only because the others' flows changed. Reference: the scipy integrator
    above, with the dwell as its own stop time (shares nothing with the engine)."""
    dwell = 0.3
    tr = hf.simulate(_chain3(dwell))
    ref = _reference_robot_scope(_chain3(dwell), 3.0, dwell=dwell)
    got = [(e.t, e.robot, e.source_index, e.target_index) for e in tr.events]
    assert [g[1:] for g in got] == [r[1:] for r in ref]  # same robots, same switches, same order
    for g, r in zip(got, ref, strict=True):
        assert abs(g[0] - r[0]) <= TOL_T, (g, r)
    for i in (1, 2):  # the second switch of robots 2 and 3 is the end of their own dwell
        first, second = [e for e in tr.events if e.robot == i]
        assert second.t - first.t == pytest.approx(dwell, abs=1e-12)  # rounding of t + dwell
    plain = _reference_robot_scope(_chain3(0.0), 3.0)
    assert len(plain) == len(ref)
    for i in (1, 2):  # without the dwell those second switches came well before it ended
        first, second = [r[0] for r in plain if r[1] == i]
        assert second - first < dwell / 2
    # the dwell is robot i's own: robot 1 (no earlier switch) crosses while the others dwell
    (r1,) = [e for e in tr.events if e.robot == 0]
    assert r1.t < min(e.t for e in tr.events if e.robot in (1, 2) and e.source == "b")


def test_min_dwell_under_robot_scope_with_full_range_reproduces_team_scope():
    """Every pair sensed, sensed costs: the team's dwell and each robot's own dwell run from
    the same switch instants, so the runs agree (team events, N robot events each)."""
    from cases import _sliding_model

    team = hf.simulate(_sliding_model(dwell=0.05, t_final=0.8))
    assert len(team.events) >= 5
    _assert_same_events(team, hf.simulate(_robot(_sliding_model(dwell=0.05, t_final=0.8))), 2)


def test_disagreement_intervals_add_up_with_the_mode_arrays():
    tr = hf.simulate(_chain())
    t, rm = tr.t, tr.robot_modes
    assert rm.shape == (len(t), 3) and tr.robot_costs.shape == (len(t), 3, 2)
    event_times = {e.t for e in tr.events}
    inside = np.zeros(len(t), dtype=bool)
    for d in tr.disagreements:
        inside |= (t > d.start) & (t < d.end)
    rows = np.array([ti not in event_times for ti in t])
    disagree = np.array([len(set(r)) > 1 for r in rm])
    np.testing.assert_array_equal(disagree[rows], inside[rows])
    # each robot's mode switches exactly at its events: its row before shows the source
    for e in tr.events:
        k = np.flatnonzero(t == e.t)
        assert rm[k[0], e.robot] == e.source_index and rm[k[-1], e.robot] == e.target_index
    # the robots' local costs at the rows: their own mode is the least (argmin rule, no hysteresis)
    own = np.take_along_axis(tr.robot_costs, rm[:, :, None], axis=2)[:, :, 0]
    assert np.all(own[rows] <= tr.robot_costs[rows].min(axis=2) * (1 + 1e-9) + 1e-12)


def test_json_events_carry_the_robot_numbered_from_one():
    tr = hf.simulate(_chain())
    out = json.loads(tr.to_json(samples=True))
    assert [e["robot"] for e in out["events"]] == [e.robot + 1 for e in tr.events]
    assert out["scope"] == "robot" and len(out["disagreements"]) == 1
    assert out["disagreements"][0]["robots"] == [2, 3]
    assert np.array(out["samples"]["robot_modes"]).shape == (len(tr.t), 3)
    team = json.loads(hf.simulate(_team(_chain())).to_json(samples=False))
    assert all("robot" not in e for e in team["events"]) and "scope" not in team


def test_incident_costs_on_fig5_make_robots_disagree():
    """Fig. 5 under robot scope with the paper's incident V^i: the robots no longer switch
    together (no reference: this records the behaviour the comparison study reports)."""
    model = _robot(hf.load("models/fig5_line_triangle.toml"), LocalCost.INCIDENT)
    tr = hf.simulate(model)
    assert tr.termination is hf.Termination.GOAL_REACHED
    assert len({e.robot for e in tr.events}) == 3 and tr.disagreements
    assert all(0 < d.duration for d in tr.disagreements)


# --- hostile inputs ------------------------------------------------------------------

@pytest.mark.parametrize("switching, extra, field, fix", [
    ('scope = "robots"', "", "switching.scope", "did you mean 'robot'"),
    ('scope = "robot"\nlocal_cost = "incidental"', "", "switching.local_cost", "did you mean 'incident'"),
    ('scope = "robot"\nsliding = "filippov"', "", "switching.sliding", "per-robot Filippov sliding is not supported"),
    ("", '[sensing]\nrange = 2.0\nrate = "sometimes"', "sensing.rate", "rate"),
    ("", "[sensing]\nrange = 2.0\nrate = -1.0", "sensing.rate", "positive"),
    ("", '[sensing]\nrange = 2.0\nrate = "continuous"\n[avoidance]\nsensors = 4',
     "sensing.rate", "not supported together with sonar"),
    ("", "[sensing]\nrange = 2.0\nrate = 10.0\n[avoidance]\nsensors = 4\nrate = 20.0",
     "sensing.rate", "one sampling clock"),
])
def test_hostile_inputs_name_the_field(switching, extra, field, fix):
    with pytest.raises(ModelError) as err:
        _chain(switching=switching, extra=extra)
    text = str(err.value)
    assert field in text and fix in text, text


# --- range events (continuous sensing) ---------------------------------------------------

def _leaving_pair(rate: str) -> hf.Model:
    """Two single integrators at distance 1 pulled apart towards Δ = 2 by one pair, range 1.5."""
    return hf.loads(f"""
name = "leaving-pair"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [1.0, 0.0]]
[formations.apart]
distances = [[1, 2, 2.0]]
gain = 0.1
[sensing]
range = 1.5
rate = {rate}
[simulation]
t_final = 1.0
""")


def test_an_edge_leaves_range_at_its_closed_form_time():
    # s = ‖x1 − x2‖² obeys ṡ = −32 γ s (s − Δ²) while the pair is sensed (tests/test_events.py),
    # s(t) = a s0 / (s0 + (a − s0) e^{−k a t}) with a = Δ², k = 32 γ: it reaches δ² at
    # t* = −ln((a s0/δ² − s0)/(a − s0)) / (k a). After that the pair is out of range and the
    # formation term is masked: both robots stop at distance δ.
    a, s0, k, d2 = 4.0, 1.0, 32 * 0.1, 1.5 ** 2
    t_star = -np.log((a * s0 / d2 - s0) / (a - s0)) / (k * a)
    tr = hf.simulate(_leaving_pair('"continuous"'), stop_at_rest=False)
    assert len(tr.range_events) == 1
    ev = tr.range_events[0]
    assert (ev.i, ev.k, ev.entered) == (0, 1, False)
    assert abs(ev.t - t_star) <= TOL_T, (ev.t, t_star)
    sep = np.linalg.norm(tr.points[-1, 0] - tr.points[-1, 1])
    # frozen beyond the surface: the landing is a few ulp past δ, and nothing moves after it
    assert sep == pytest.approx(1.5, abs=1e-9) and sep >= 1.5
    out = json.loads(tr.to_json(samples=False))
    assert out["range_events"] == [{"t": ev.t, "pair": [1, 2], "entered": False}]
    # sampled at 20 Hz the same exit is seen at the first sampling instant after t*
    held = hf.simulate(_leaving_pair("20.0"), stop_at_rest=False)
    assert held.range_events == ()
    sep_h = np.linalg.norm(held.points[-1, 0] - held.points[-1, 1])
    assert sep_h > 1.5 + 1e-3  # it kept moving until the sample


def test_continuous_sensing_with_sampled_control_is_refused():
    model = hf.loads(_CHAIN.format(switching='scope = "robot"', extra='[sensing]\nrange = 2.0\nrate = "continuous"')
                     .replace('dynamics = "single_integrator"', 'dynamics = "single_integrator"\ncontrol = "sampled"'))
    with pytest.raises(hf.SimulationError, match='sensing.rate = "continuous" with sampled control'):
        hf.simulate(model)


def test_sensing_graph_disconnection_is_reported():
    # the leaving pair: the graph of two robots disconnects exactly at the range event
    tr = hf.simulate(_leaving_pair('"continuous"'), stop_at_rest=False)
    assert tr.disconnected == ((tr.range_events[0].t, tr.t[-1]),)
    assert json.loads(tr.to_json(samples=False))["sensing_disconnected"] == [[tr.range_events[0].t, tr.t[-1]]]
    # sampled: judged at the rows, the first row beyond δ (within one sampling period of t*)
    held = hf.simulate(_leaving_pair("20.0"), stop_at_rest=False)
    (start, end), = held.disconnected
    assert 0 <= start - tr.range_events[0].t <= 1 / 20 + 1e-12 and end == held.t[-1]
    # without [sensing] nothing is reported
    assert hf.simulate(_chain()).disconnected == ()


def test_leaving_range_switches_robots_at_the_range_event():
    """Robot scope, incident costs: when the pair leaves range each robot's V^i drops to 0,
    so G_a = 0 < G_b = 0.4 and both robots switch at the range event itself (in robot
    order), at the closed-form time of the previous test."""
    model = hf.loads("""
name = "leaving-pair-robot-scope"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [1.0, 0.0]]
[formations.a]
distances = [[1, 2, 2.0]]
gain = 0.1
[formations.b]
distances = [[1, 2, 2.0]]
gain = 0.1
cost_scale = 0.5
cost_offset = 0.4
[switching]
scope = "robot"
local_cost = "incident"
[sensing]
range = 1.5
rate = "continuous"
[simulation]
t_final = 1.0
""")
    a, s0, k, d2 = 4.0, 1.0, 32 * 0.1, 1.5 ** 2
    t_star = -np.log((a * s0 / d2 - s0) / (a - s0)) / (k * a)  # as in the previous test
    tr = hf.simulate(model, stop_at_rest=False)
    assert [int(m) for m in tr.robot_modes[0]] == [1, 1]  # both start in b (G_b = 9.4 < G_a = 18)
    assert len(tr.range_events) == 1 and abs(tr.range_events[0].t - t_star) <= TOL_T
    assert [(e.robot, e.source, e.target) for e in tr.events] == [(0, "b", "a"), (1, "b", "a")]
    assert all(e.t == tr.range_events[0].t for e in tr.events)
    assert tr.disagreements == ()  # they switch at one instant: never in different formations


def test_bundled_decentralised_models():
    fig5 = hf.load("models/fig5_decentralised.toml")
    assert fig5.switching.scope is Scope.ROBOT and fig5.switching.local_cost is LocalCost.INCIDENT
    # the same scenario as Fig. 5: under team scope it is the Fig. 5 run
    base = hf.load("models/fig5_line_triangle.toml")
    a, b = hf.simulate(_team(fig5)), hf.simulate(base)
    assert [(e.t, e.target) for e in a.events] == [(e.t, e.target) for e in b.events]
    wedge = hf.load("models/wedge7_column.toml")
    assert 7 <= wedge.team.robots <= 10 and wedge.switching.scope is Scope.ROBOT


def test_report_of_a_robot_scope_run(tmp_path):
    from hybridform.reporting import write_report

    model = _chain()
    tr = hf.simulate(model)
    write_report(model, tr, tmp_path / "rep", figure_formats=("svg",))
    ev = json.loads((tmp_path / "rep" / "events.json").read_text())
    assert [e["robot"] for e in ev["events"]] == [e.robot + 1 for e in tr.events]
    assert ev["disagreements"][0]["robots"] == [2, 3]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "robot 3: b" in md  # the event table names the robot that switched
    from hybridform.reporting import _plots

    ax = _plots.mode_timeline(model, tr).axes[0]  # under robot scope: one lane per robot
    assert [lab.get_text() for lab in ax.get_yticklabels()] == ["robot 1", "robot 2", "robot 3"]


def test_report_plots_each_robots_local_errors(tmp_path):
    """The per-robot V_j^i figure of a robot-scope report shows what each robot switches on.
    Reference: V_j^i recomputed here from the run's positions with the incident rule (the
    pair terms W_ik = 2 w (‖x_i − x_k‖² − Δ²)² of the pairs of formation j that involve i,
    every pair sensed: no [sensing]), not from the engine's costs."""
    from hybridform.reporting import _plots, write_report

    model = _chain3(0.3)
    tr = hf.simulate(model)
    fig = _plots.robot_cost_plot(model, tr)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["robot 1", "robot 2", "robot 3"]
    x = tr.points
    for i, ax in enumerate(panels):
        lines = ax.get_lines()
        for j, f in enumerate(model.formations):
            ref = np.zeros(len(tr.t))
            for (a, b), dist, w in zip(f.pairs, f.distances, f.weights, strict=True):
                if i in (a, b):
                    d = x[:, a] - x[:, b]
                    ref += 2 * w * ((d * d).sum(axis=1) - dist * dist) ** 2
            np.testing.assert_array_equal(lines[j].get_xdata(), tr.t)
            # 1e-9 relative: the engine's costs and this sum round differently (a few ulp),
            # and the plot reads V back through the affine cost map (one more rounding)
            np.testing.assert_allclose(lines[j].get_ydata(), np.maximum(ref, _plots.LOG_FLOOR), rtol=1e-9, atol=1e-15)
        # its own switches are marked, and only those
        marks = sorted(float(ln.get_xdata()[0]) for ln in lines[len(model.formations):])
        assert marks == sorted(e.t for e in tr.events if e.robot == i)
    index = write_report(model, tr, tmp_path / "rep", figure_formats=("svg",))
    assert 'id="robot-costs"' in index.read_text() and (tmp_path / "rep" / "figures" / "robot_costs.svg").exists()
    team = _team(model)
    index = write_report(team, hf.simulate(team), tmp_path / "team", figure_formats=("svg",))
    assert 'id="robot-costs"' not in index.read_text()  # team scope: no per-robot figure


def test_chattering_is_per_robot_and_names_the_robot():
    """The sliding pair of tests/test_simulate.py (G_a = G_b at s* = 1.5, each flow pushing
    onto it) under robot scope with incident costs: both robots see the same pair, so both
    chatter; the burst counts one robot's switches (6 within 0.1 s), and the detail names it."""
    from cases import _sliding_model

    model = _robot(_sliding_model(), LocalCost.INCIDENT)
    tr = hf.simulate(model)
    assert tr.termination is hf.Termination.CHATTERING
    last = tr.events[-1]
    mine = [e for e in tr.events if e.robot == last.robot and e.t > last.t - 0.1]
    assert len(mine) >= 6  # chatter_count = 6 of this robot's own switches in the window
    assert tr.detail.startswith(f"robot {last.robot + 1}: 6 switches within 0.1 s")


def test_sensing_graph_connectivity_of_every_row_against_union_find():
    """The batched breadth-first search that judges connectivity per output row, against a
    plain union-find over the pairs within range (an independent algorithm), on random
    clouds from 2 to 40 robots, some rows connected and some not."""
    from hybridform.simulation import _simulator

    rng = np.random.default_rng(7)
    for n, side in ((2, 2.0), (3, 2.5), (7, 3.5), (40, 6.5)):  # sides that give both outcomes
        pts = rng.uniform(0.0, side, size=(150, n, 2))
        want = []
        for p in pts:
            parent = list(range(n))

            def root(a, parent=parent):
                while parent[a] != a:
                    a = parent[a]
                return a

            for i in range(n):
                for k in range(i + 1, n):
                    if math.dist(p[i], p[k]) <= 1.5:
                        parent[root(i)] = root(k)
            want.append(len({root(i) for i in range(n)}) == 1)
        got = _simulator._connected_rows(pts, 1.5 ** 2)
        assert got.tolist() == want and 0 < sum(want) < len(want), n
