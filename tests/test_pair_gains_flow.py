"""Declared ``pair_gains`` drive the simulated formation flow, with or without ``[sensing]``.

References:

* closed form on two single integrators with one pair (Δ = 1, τ = 1, directed gains
  γ_12 ≠ γ_21, no goal, no avoidance, unsaturated): with ``g = ∂W_12/∂x_1 = 8(s − Δ²) d``,
  ``d = x_1 − x_2``, ``s = ‖d‖²``, the flow is ``ẋ_1 = −γ_12 g``, ``ẋ_2 = +γ_21 g``, so the
  weighted point ``p* = (γ_21 x_1 + γ_12 x_2)/(γ_12 + γ_21)`` is fixed, ``d`` keeps its
  direction and ``s`` is logistic, ``ṡ = −16(γ_12 + γ_21)(s − Δ²) s``:
  ``s(t) = Δ² / (1 + (Δ²/s_0 − 1) e^{−16(γ_12 + γ_21) Δ² t})``. (With the uniform gain the
  midpoint would be fixed instead; p* and the midpoint differ by 0.19 m here.)
* the numpy oracle ``tests/reference.py`` (closed-form pair gradients, no CasADi) for the
  generated right-hand side of a model without ``[sensing]``.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import reference  # the numpy oracle, tests/reference.py
from compiled import Compiled

import hybridform as hf
from hybridform.reporting import write_report
from hybridform.simulation import _dynamics as dynamics

FIG1 = Path(__file__).resolve().parents[1] / "models" / "fig1_triangle.toml"
G12, G21 = 0.05, 0.01  # γ_12, γ_21: robot 1 pulls five times harder than robot 2
X1, X2 = np.array([0.0, 0.0]), np.array([1.2, 0.9])  # ‖d‖ = 1.5, Δ = 1


def _two(sensing: str = "") -> hf.Model:
    return hf.loads(f"""
name = "two-directed"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[{X1[0]}, {X1[1]}], [{X2[0]}, {X2[1]}]]
[formations.pair]
distances = [[1, 2, 1.0]]
gain = 0.5
pair_gains = [[1, 2, {G12}], [2, 1, {G21}]]
{sensing}
[simulation]
t_final = 4.0
""")


def _closed_form(t: np.ndarray) -> np.ndarray:
    """Output points (T, 2, 2) of the two-robot directed flow (module docstring)."""
    d0 = X1 - X2
    s0, a, gs = d0 @ d0, 1.0, G12 + G21
    s = a / (1.0 + (a / s0 - 1.0) * np.exp(-16.0 * gs * a * t))
    d = np.sqrt(s / s0)[:, None] * d0
    p = (G21 * X1 + G12 * X2) / gs
    return np.stack([p + G12 / gs * d, p - G21 / gs * d], axis=1)


# Tolerances: the runs use rtol = atol = 1e-12 (DOP853) over 4 s and the closed form is
# exact. Step end points (the final time; every row under [sensing], whose 20 Hz mask
# samples end steps) agree to 1e-10 m (measured 4e-16). Output rows between steps come
# from the cubic Hermite interpolant, O(h⁴) with h ≈ 1 s here: 1e-6 m (measured 2e-7).
# Ignoring the declared gains (uniform γ = 0.5) misses by 0.13 m, far outside both.
TOL_STEP, TOL_ROW = 1e-10, 1e-6


def test_two_robots_without_sensing_follow_the_declared_directed_gains():
    traj = hf.simulate(_two(), rtol=1e-12, atol=1e-12)
    assert traj.termination.key == "final_time"
    assert len(traj.t) > 10
    np.testing.assert_allclose(traj.points, _closed_form(traj.t), rtol=0, atol=TOL_ROW)
    np.testing.assert_allclose(traj.points[-1], _closed_form(traj.t[-1:])[0], rtol=0, atol=TOL_STEP)
    # the invariant of the directed flow, not the midpoint of the uniform one
    pstar = (G21 * traj.points[:, 0] + G12 * traj.points[:, 1]) / (G12 + G21)
    np.testing.assert_allclose(pstar, np.broadcast_to(pstar[0], pstar.shape), rtol=0, atol=TOL_ROW)
    mid = traj.points.mean(axis=1)
    assert np.linalg.norm(mid[-1] - mid[0]) > 0.05  # the midpoint moves at the known rate


def test_sensing_covering_every_pair_gives_the_same_trajectory():
    """Same gains, ``[sensing]`` with δ = 10 m ≫ ‖x_1 − x_2‖ ≤ 1.5 m: every pair is sensed, so
    the flow is the same function; the runs step differently (the range mask is sampled),
    so they agree to the integration tolerance, checked against the closed form and at
    the final time against each other."""
    a = hf.simulate(_two(), rtol=1e-12, atol=1e-12)
    b = hf.simulate(_two("[sensing]\nrange = 10.0\nband = 0.1"), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.points, _closed_form(b.t), rtol=0, atol=TOL_STEP)
    assert a.t[-1] == b.t[-1]
    np.testing.assert_allclose(a.points[-1], b.points[-1], rtol=0, atol=TOL_STEP)


def test_generated_flow_without_sensing_matches_numpy_reference():
    """Right-hand side of a full-information model with asymmetric ``pair_gains`` (one
    direction left undeclared: it keeps ``gain``) against the numpy oracle at random
    states. Tolerance 1e-12 relative + 1e-14 absolute: the same polynomial evaluated in
    different orders (terms ≲ 10³)."""
    m = hf.load(FIG1)
    tri = replace(m.formations[0], pair_gains=((0, 1, 0.3), (1, 0, 0.05), (2, 1, 0.2)))
    m = replace(m, formations=(tri,))
    assert m.sensing is None
    n = m.team.robots
    rng = np.random.default_rng(3)
    with Compiled(m) as f:
        for _ in range(20):
            z = rng.normal(scale=2.0, size=2 * n)
            held = f.sample(z)
            got = f.rhs(z, 0, held)
            np.testing.assert_allclose(got, reference.rhs(m, z, 0, np.concatenate([held, np.zeros(2 * n)])),
                                       rtol=1e-12, atol=1e-14)
            uniform = reference.rhs(replace(m, formations=(replace(tri, pair_gains=()),)), z, 0,
                                    np.concatenate([held, np.zeros(2 * n)]))
            assert not np.allclose(got, uniform, rtol=1e-6)  # the declared gains matter here


def test_gain_values_stay_run_time_data():
    """Directed gains are numbers in ``k``: declaring them, or not, does not change the
    structure (every formation runs ``−Σ_k γ_ik ∂W_ik/∂x_i`` over its edges)."""
    a, b = _two(), _two()
    b = replace(b, formations=(replace(b.formations[0], pair_gains=((0, 1, 0.7),)),))
    uni = replace(a, formations=(replace(a.formations[0], pair_gains=()),))
    assert dynamics.structure(a) == dynamics.structure(b) == dynamics.structure(uni)
    pa = dynamics.parameters(a)
    assert pa["gik"][0] == G12 and pa["gki"][0] == G21
    pu = dynamics.parameters(uni)
    assert pu["gik"][0] == pu["gki"][0] == uni.formations[0].gain


def _md(s: str) -> str:
    return s.replace("_", "\\_")


def test_the_report_states_the_gains_that_ran(tmp_path):
    m = _two()
    traj = hf.simulate(m)
    want = f"declared pair_gains γ_12 = {G12:g}, γ_21 = {G21:g}"
    write_report(m, traj, tmp_path / "r", figure_formats=("svg",))
    md = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    page = (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    ev = json.loads((tmp_path / "r" / "events.json").read_text(encoding="utf-8"))
    assert _md(want) in md  # Markdown escapes "_" (renders as `want`)
    assert want in page
    assert ev["gains"] == {"pair": want}
    assert ev["provenance"]["gains"] == {"pair": want}

    fig1 = hf.load(FIG1)
    traj = hf.simulate(fig1, t_final=0.5)
    write_report(fig1, traj, tmp_path / "u", figure_formats=("svg",))
    want = f"uniform gain γ = {fig1.formations[0].gain:g}"
    assert _md(want) in (tmp_path / "u" / "report.md").read_text(encoding="utf-8")
    assert want in (tmp_path / "u" / "index.html").read_text(encoding="utf-8")
    assert json.loads((tmp_path / "u" / "events.json").read_text(encoding="utf-8"))["gains"] == {"triangle": want}


@pytest.mark.parametrize("gains", [((0, 1, 0.3),)])
def test_partly_declared_gains_say_what_the_other_direction_used(gains):
    m = _two()
    m = replace(m, formations=(replace(m.formations[0], pair_gains=gains),))
    traj = hf.simulate(m, t_final=0.2)
    assert traj.gains == (("pair", "declared pair_gains γ_12 = 0.3; other directions γ = 0.5"),)
    assert not math.isnan(traj.t[-1])
