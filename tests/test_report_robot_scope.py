"""Reports of robot-scope (decentralised) runs state what each robot did.

Under ``[switching] scope = "robot"`` every robot runs its own automaton: it switches on its
own local costs ``G_j(V_j^i)``, and hysteresis, min dwell and chattering act on its own
switches. The report's statistics must therefore be per robot (a "reversal" is the same
robot switching back; two robots switching 0.01 s apart is not chattering), the team view
(the formation most robots hold) must be labelled as such, and the "why it switched" panels
must show the guard the switching robot crossed: its local guard
``h^i = G_to(V_to^i) − G_from(V_from^i)``, which is 0 at its switch.

Reference for the local guard: recomputed here from the stored output points with plain
numpy, from the definitions in :mod:`hybridform.model.spec` — the pair term
``W_ik = 2 τ_ik (‖x_i − x_k‖² − Δ_ik²)²``, robot i's incident local potential
``V_j^i = Σ_{pairs (i, k) of j, ‖x_i − x_k‖ ≤ δ} W_ik`` and the cost
``G_j = cost_scale_j · V + cost_offset_j`` — not by the simulator's code.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import hybridform as hf
from hybridform.reporting import _plots as plots
from hybridform.simulation._runstats import run_stats

MODEL = "models/fig5_decentralised.toml"


@pytest.fixture(scope="module")
def run():
    model = hf.load(MODEL)
    return model, hf.simulate(model)


def _local_costs(model, x: np.ndarray, i: int) -> np.ndarray:
    """``G_j(V_j^i)`` of robot i at output points ``x`` (N, 2), one per formation."""
    delta = model.sensing.range
    out = []
    for f in model.formations:
        v = 0.0
        for (a, b), d, w in zip(f.pairs, f.distances, f.weights, strict=True):
            if i not in (a, b):
                continue
            r2 = float(np.sum((x[a] - x[b]) ** 2))
            if r2 <= delta * delta:
                v += 2.0 * w * (r2 - d * d) ** 2
        out.append(f.cost_scale * v + f.cost_offset)
    return np.array(out)


def _reference_stays(model, traj):
    """Each robot's stays [(robot, mode, start, end)] from its first row and its own events."""
    out = []
    for i in range(model.team.robots):
        mode, start = traj.mode_names[int(traj.robot_modes[0, i])], float(traj.t[0])
        for e in traj.events:
            if e.robot == i:
                out.append((i, mode, start, e.t))
                mode, start = e.target, e.t
        out.append((i, mode, start, float(traj.t[-1])))
    return out


def test_dwells_and_chattering_are_per_robot(run):
    model, traj = run
    assert traj.scope == "robot" and all(e.robot is not None for e in traj.events)
    win = model.switching.chatter_window
    # the situation the team-wide rule misread: two *different* robots switching within the
    # chatter window of each other (not chattering under the per-robot rule the simulator applies)
    close = [(a, b) for a, b in zip(traj.events, traj.events[1:], strict=False) if b.t - a.t < win]
    assert close and all(a.robot != b.robot for a, b in close)
    stats = run_stats(model, traj)
    ref = _reference_stays(model, traj)
    got = [(d.robot, d.mode, d.start, d.end) for d in stats.robot_dwells]
    assert got == ref  # exact: both are the stored event times
    done = [end - start for _, _, start, end in ref[:-1] if end != traj.t[-1]]
    assert stats.min_dwell == min(done) > win  # each robot's own stays are all longer than the window
    assert not stats.chattering
    assert all(not (f.rapid or f.reversal or f.burst) for f in stats.event_flags)
    # the team view is labelled: its stays follow Trajectory.modes (the formation most robots hold)
    assert [d.robot for d in stats.dwells] == [None] * len(stats.dwells)
    assert all(traj.mode_names[int(traj.modes[np.searchsorted(traj.t, (d.start + d.end) / 2)])] == d.mode
               for d in stats.dwells)
    assert stats.to_dict()["scope"] == "robot" and len(stats.to_dict()["robot_dwells"]) == len(ref)


def test_a_robot_switching_back_is_a_reversal(run):
    """The same run with switch k+1 re-attributed to the robot of switch k (which then goes
    back to where it came from, within the window): by definition a rapid reversal."""
    model, traj = run
    win = model.switching.chatter_window
    k = next(k for k, (a, b) in enumerate(zip(traj.events, traj.events[1:], strict=False))
             if b.t - a.t < win and b.source == a.target and b.target == a.source)
    events = list(traj.events)
    events[k + 1] = dataclasses.replace(events[k + 1], robot=events[k].robot)
    stats = run_stats(model, dataclasses.replace(traj, events=tuple(events)))
    assert stats.event_flags[k + 1].rapid and stats.event_flags[k + 1].reversal
    assert stats.chattering


def test_guard_panels_show_the_switching_robots_local_guard(run):
    model, traj = run
    delta = model.sensing.range
    fig = plots.cost_plot(model, traj)
    panels = fig.axes[1:1 + min(len(traj.events), plots.GUARD_PANELS)]
    assert len(panels) == min(len(traj.events), plots.GUARD_PANELS) >= 3
    team_at_switch = []
    for k, ax in enumerate(panels):
        ev = traj.events[k]
        i, src, dst = ev.robot, ev.source_index, ev.target_index
        assert ax.get_title() == f"{k + 1}: robot {model.team.robot_name(i)}: {ev.source} → {ev.target}"
        line = ax.lines[0]
        ts, h = np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)
        # at the switch (its two rows) the plotted guard is the robot's own, which is 0 there
        # (hysteresis 0): recomputed from the event's positions; |h| ≤ 1e-9 · scale covers
        # the ≈1e-12 s event location times a guard rate of order 1
        g_ev = _local_costs(model, np.asarray(ev.positions), i)
        scale = max(1.0, *np.abs(g_ev))
        assert abs(g_ev[dst] - g_ev[src]) <= 1e-9 * scale
        at = np.flatnonzero(ts == ev.t)
        assert len(at) >= 1 and np.all(np.abs(h[at]) <= 1e-9 * scale)
        # everywhere in the window: the curve is the local guard recomputed from the samples,
        # except at samples with a pair within 0.2 m of the range (the sensed set is sampled
        # at 20 Hz and held, so it may lag the instantaneous one there)
        compared = 0
        for tk, hk in zip(ts, h, strict=True):
            row = int(np.flatnonzero(traj.t == tk)[0])
            x = np.asarray(traj.points[row])
            dist = [np.linalg.norm(x[a] - x[b]) for a, b in {p for f in model.formations for p in f.pairs}]
            if min(abs(d - delta) for d in dist) < 0.2:
                continue
            g = _local_costs(model, x, i)
            assert hk == pytest.approx(g[dst] - g[src], rel=1e-9, abs=1e-12)
            compared += 1
        assert compared >= 0.5 * len(ts)
        team = np.asarray(traj.costs[int(np.flatnonzero(traj.t == ev.t)[0])])
        team_at_switch.append(abs(team[dst] - team[src]))
    # what the panels used to show, the team guard, is far from 0 at these switches
    assert max(team_at_switch) > 0.1


def test_page_states_the_scope_and_the_per_robot_view(run, tmp_path):
    model, traj = run
    index = hf.write_report(model, traj, tmp_path / "r", figure_formats=("svg",))
    page = index.read_text(encoding="utf-8")
    md = (index.parent / "report.md").read_text(encoding="utf-8")
    stats = run_stats(model, traj)
    scope_cell = page.split('<td id="scope">', 1)[1].split("</td>", 1)[0]
    assert "robot (decentralised)" in scope_cell and 'local_cost = "incident"' in scope_cell
    assert '| switching scope | **robot (decentralised)**' in md and '"incident"' in md
    table = page.split('<table id="robot-dwells">', 1)[1].split("</table>", 1)[0]
    assert table.count("<tr>") == 1 + len(_reference_stays(model, traj))  # header + one row per stay
    assert "Team view" in page and "### Team view" in md
    short = stats.shortest_dwell
    assert f"robot {model.team.robot_name(short.robot)} in {short.mode}" in page
    outcome = page.split('<p id="outcome">', 1)[1].split("</p>", 1)[0]
    assert all(f"{e.t:.6f} s robot {model.team.robot_name(e.robot)} {e.source} → {e.target}" in outcome
               for e in traj.events)
    assert "chattering (per robot" in page and "YES" not in page.split('id="stats"', 1)[1].split("</table>", 1)[0]
