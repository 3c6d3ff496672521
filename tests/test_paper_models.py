"""The bundled reproductions of the paper's figures behave as the paper describes.

Qualitative patterns and invariants only (mode sequences, goal reached, no contact,
V_T non-increasing in Fig. 1) — exact switch times belong to the simulator's tests.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib

import numpy as np
import pytest

import hybridform as hf
from hybridform.simulation import summarize

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROOT_PATH = pathlib.Path(ROOT)


def _load(name):
    return hf.load(os.path.join(ROOT, "models", name))


def _repro():
    spec = importlib.util.spec_from_file_location("reproduce_paper", os.path.join(ROOT, "analysis", "reproduce_paper.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["fig1_triangle.toml", "fig1_triangle_unicycle.toml"])
def test_fig1_converges_to_the_triangle_with_V_non_increasing(name):
    tr = hf.simulate(_load(name))
    v = np.asarray(tr.costs)[:, 0]
    assert tr.termination is hf.Termination.FINAL_TIME and not tr.events
    # Gradient descent of the offset points (the saturation only rescales −γ∇V by a
    # positive factor), so dV/dt ≤ 0 exactly; integrated at rtol = 1e-12, sample-to-sample
    # increases stay below 1e-9·V(0) (round-off and local error of the integrator).
    assert np.all(np.diff(v) <= 1e-9 * v[0])
    # Converged: from V(0) ≈ 50 to below 1e-6 in 10 s (measured ≈ 1e-9; the flow is
    # exponential near the rigid triangle, so 1e-6 has ample margin).
    assert v[0] > 10 and v[-1] < 1e-6


def test_fig3_deforms_at_the_wall_and_recovers():
    m = _load("fig3_wall.toml")
    tr = hf.simulate(m)
    assert tr.termination is hf.Termination.GOAL_REACHED
    v = np.asarray(tr.costs)[:, 0]
    x = np.asarray(tr.points)[:, :, 0].mean(axis=1)
    wall_x = m.obstacles[0].center[0]
    before = v[x < wall_x - 1.5]
    near = v[np.abs(x - wall_x) < 1.0]
    after = v[(x > wall_x + 2.0) & (x < wall_x + 4.0)]
    # The triangle is kept before the wall (V small), deformed while passing (V at least
    # 10x larger than before and after), and recovered afterwards.
    assert before.max() < 0.05
    assert near.max() > 10 * max(before.max(), after.min())
    assert after.min() < 0.05
    assert summarize(m, tr).min_clearance > 0  # no body touches an obstacle or another body
    # The team goal: V_T stays small to the end (with every robot pulled to the goal point it
    # rose to 0.3 on the final approach; measured now ≈1e-25), and the run ends when the
    # centroid has arrived (0.25 m; the stop event lands within 1e-9 m of the surface).
    assert m.goal.target is hf.GoalTarget.CENTROID and m.goal.stop_radius <= 0.25
    assert v[x > wall_x + 2.0].max() < 0.05
    c_end = np.asarray(tr.points)[-1].mean(axis=0)
    assert np.linalg.norm(c_end - m.goal.position) <= m.goal.stop_radius + 1e-9


def test_fig5_triangle_line_triangle_without_contact_or_chattering():
    m = _load("fig5_line_triangle.toml")
    assert m.switching.hysteresis == 0 and m.switching.min_dwell == 0  # the paper's argmin rule
    tr = hf.simulate(m)
    assert tr.mode_sequence == ("triangle", "line", "triangle") and len(tr.events) == 2  # no third switch
    assert tr.termination is hf.Termination.GOAL_REACHED
    # arrival in the triangle: the team goal with a stop radius that means arrival (the
    # centroid within 0.25 m, a third of the triangle's circumradius), the run ends in the
    # triangle with V_T small (measured 1.3e-10; 1e-3 is a triangle to a millimetre)
    assert m.goal.target is hf.GoalTarget.CENTROID and m.goal.stop_radius <= 0.25
    c_end = np.asarray(tr.points)[-1].mean(axis=0)
    assert np.linalg.norm(c_end - m.goal.position) <= m.goal.stop_radius + 1e-9
    assert tr.mode_names[int(tr.modes[-1])] == "triangle" and tr.costs[-1, 0] < 1e-3
    assert summarize(m, tr).min_clearance > 0
    t_line = tr.events[0]
    # The first switch happens at the passage (robots' centroid within 1 m of its centre
    # (3, 3)), the second near the obstacle at (5, 5).
    c1 = np.mean(np.asarray(t_line.positions), axis=0)
    c2 = np.mean(np.asarray(tr.events[1].positions), axis=0)
    assert np.linalg.norm(c1 - [3.0, 3.0]) < 1.0
    assert np.linalg.norm(c2 - [5.0, 5.0]) < 1.0


def test_fig5_with_every_robot_pulled_to_the_goal_point_switches_a_third_time():
    """The comparison model (target = "each"): it keeps the pattern only because its 1.5 m
    stop radius ends the run early, with the centroid far from the goal; with the team
    goal's 0.25 m the goal point squeezes the triangle into a third switch."""
    from dataclasses import replace

    m = _load("fig5_line_triangle_each.toml")
    assert m.goal.target is hf.GoalTarget.EACH
    tr = hf.simulate(m)
    assert tr.mode_sequence == ("triangle", "line", "triangle") and tr.termination is hf.Termination.GOAL_REACHED
    assert np.linalg.norm(np.asarray(tr.points)[-1].mean(axis=0) - m.goal.position) > 0.5
    tight = hf.simulate(replace(m, goal=replace(m.goal, stop_radius=0.25)))
    assert tight.mode_sequence[:4] == ("triangle", "line", "triangle", "line")


def test_robustness_rows_follow_the_sweep_summaries():
    """A row of the page's robustness table is the run of that seed, checked against the
    perturbed model simulated on its own (hf.perturb, then hf.simulate) and reduced here:
    the formations visited (the trajectory's first mode, then each event's target), the
    Fig. 5 pattern as the page defines it (triangle → line → triangle, no more, no less),
    and the smallest body gap over the samples, recomputed with numpy from the body centres
    (to each obstacle surface, and between bodies minus 2 radii)."""
    rep = _repro()
    m = _load("fig5_line_triangle.toml")
    pert = rep._perturbation(0.2)
    (s,) = hf.sweep(m, [3], pert)
    row = rep._row(s)
    pm = hf.perturb(m, 3, pert)
    tr = hf.simulate(pm)
    visited = (tr.mode_names[int(tr.modes[0])], *(e.target for e in tr.events))
    assert row["sequence"] == visited
    assert row["pattern"] == (visited == ("triangle", "line", "triangle"))
    assert row["termination"] == tr.termination.key and row["t_end"] == float(tr.t[-1])
    p = np.asarray(tr.states)[..., :2]  # body centres (T, N, 2)
    r = pm.team.radius
    gaps = [np.linalg.norm(p - np.asarray(o.center), axis=-1) - o.radius - r for o in pm.obstacles]
    n = p.shape[1]
    gaps += [np.linalg.norm(p[:, i] - p[:, k], axis=-1) - 2 * r for i in range(n) for k in range(i + 1, n)]
    assert row["clearance"] == pytest.approx(min(float(np.min(g)) for g in gaps), rel=1e-12)


# The environment reports/paper/README.md was last verified against (byte-identical regeneration);
# the golden test skips elsewhere (tests/conftest.py). Update it when regenerating the page.
_PAGE_ENV = {
    "python": "3.11.7", "numpy": "2.4.6", "scipy": "1.17.1", "casadi": "3.8.2", "machine": "Linux-x86_64",
    "compiler": "x86_64-linux-gnu-gcc-12 (Debian 12.2.0-14+deb12u1) 12.2.0",
}


@pytest.mark.slow
@pytest.mark.golden(recorded=_PAGE_ENV)
def test_committed_reproduction_page_matches_a_regeneration(tmp_path):
    """reports/paper/README.md is what analysis/reproduce_paper.py writes now (same seed,
    same sample count): every number on the page comes from this code, not from an
    older run. Regenerate the page when this fails."""
    rep = _repro()
    out = tmp_path / "paper"
    assert rep.main(["--out", str(out)]) == 0
    committed = (ROOT_PATH / "reports" / "paper" / "README.md").read_text(encoding="utf-8")
    assert (out / "README.md").read_text(encoding="utf-8") == committed
    assert {p.name for p in out.iterdir()} == {p.name for p in (ROOT_PATH / "reports" / "paper").iterdir()}
