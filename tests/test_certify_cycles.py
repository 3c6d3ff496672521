"""Soundness of the `global` and `local` levels on graphs with cycles, in exact arithmetic.

Reference throughout: an exact rational evaluation written here from first principles
(independent of the package's numpy, CasADi and exact modules). For positions x (floats,
taken at their exact rational values), robot i moves with
``ẋ_i = −Σ_{k sensed} γ_ik · 8τ(ρ² − Δ²)(x_i − x_k)`` and
``dW_tot/dt = Σ_e 4τ_e(ρ_e² − Δ_e²) · d(ρ_e²)/dt`` with ``d(ρ²)/dt = 2⟨x_i − x_k, ẋ_i − ẋ_k⟩``
(the time derivative of ``W_e = 2τ(ρ² − Δ²)²`` by the chain rule on ρ², not through ∂W/∂x).
Exact arithmetic has no tolerance: a sign is a sign.

The false certificates these tests pin down: gains 3e-11 (relative) off the face
``sym Q(γ) z = 0`` passed a float tolerance of 1e-9, although next to a collinear
equilibrium of W_tot (∇W_tot = 0, edge gradients in the cycle space) W_tot grows.
"""

from __future__ import annotations

import math
from fractions import Fraction as Fr

import numpy as np
import pytest
from scipy.optimize import root

from hybridform.certification import certify
from hybridform.model import Dynamics, Formation, Model, Sensing, Team

S2 = math.sqrt(2.0)


def _model(n, pairs, dist, delta, shape=None):
    f = Formation(name="f", pairs=tuple(pairs), distances=tuple(dist), shape=shape)
    init = tuple((float(i), 0.0) for i in range(n)) if shape is None else shape
    team = Team(robots=n, initial=init, dynamics=Dynamics.SINGLE_INTEGRATOR, speed=None)
    return Model(name="t", team=team, formations=(f,), sensing=Sensing(range=delta, band=0.05 * delta))


TRIANGLE = ([(0, 1), (0, 2), (1, 2)], [1.0, 1.0, 1.0])  # equilateral, side 1
RIGHT = ([(0, 1), (0, 2), (1, 2)], [1.0, S2, 1.0])  # the paper's right triangle
K4 = ([(0, 1), (1, 2), (2, 3), (0, 3), (0, 2), (1, 3)], [1.0, 1.0, 1.0, 1.0, S2, S2])  # square and diagonals


def exact_rate(pairs, dist, x, gains, delta):
    """(dW_tot/dt, ‖∇W_tot‖², all in range), exact; ``gains`` maps (i, k) → γ_ik."""
    X = [(Fr(float(a)), Fr(float(b))) for a, b in x]
    n = len(X)
    d2 = Fr(delta) ** 2
    vel = [[Fr(0), Fr(0)] for _ in range(n)]
    grad = [[Fr(0), Fr(0)] for _ in range(n)]
    inr = True
    for (i, k), D in zip(pairs, dist):
        dx, dy = X[i][0] - X[k][0], X[i][1] - X[k][1]
        r2 = dx * dx + dy * dy
        s = 8 * (r2 - Fr(D) ** 2)
        for c, dc in ((0, dx), (1, dy)):
            grad[i][c] += s * dc
            grad[k][c] -= s * dc
        if r2 <= d2:
            for c, dc in ((0, dx), (1, dy)):
                vel[i][c] -= Fr(gains[(i, k)]) * s * dc
                vel[k][c] += Fr(gains[(k, i)]) * s * dc
        else:
            inr = False
    rate = Fr(0)
    for (i, k), D in zip(pairs, dist):
        dx, dy = X[i][0] - X[k][0], X[i][1] - X[k][1]
        r2 = dx * dx + dy * dy
        drho2 = 2 * (dx * (vel[i][0] - vel[k][0]) + dy * (vel[i][1] - vel[k][1]))
        rate += 4 * (r2 - Fr(D) ** 2) * drho2
    return rate, sum(a * a + b * b for a, b in grad), inr


def line_equilibria(pairs, dist, delta, seed=0, tries=30):
    """Collinear equilibria of W_tot (1-D gradient zero) with non-zero edge terms, edges in range."""
    pairs = np.array(pairs)
    D = np.array(dist)
    n = int(pairs.max()) + 1

    def grad(p):
        d = p[pairs[:, 0]] - p[pairs[:, 1]]
        s = 8 * (d * d - D * D) * d
        out = np.zeros(n)
        np.add.at(out, pairs[:, 0], s)
        np.add.at(out, pairs[:, 1], -s)
        return out

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(tries):
        sol = root(grad, rng.uniform(0, 2 * D.max(), n), method="lm", options={"xtol": 1e-15, "ftol": 1e-15})
        p = sol.x - sol.x.mean()
        d = np.abs(p[pairs[:, 0]] - p[pairs[:, 1]])
        if np.max(np.abs(grad(p))) < 1e-11 and np.max(np.abs(d * d - D * D)) > 1e-3 and np.all(d < delta):
            out.append(np.column_stack([p, np.zeros(n)]))
    return out


def _gain_map(cert):
    return {(i, k): g for i, k, g in cert.gains}


def assert_holds_near_equilibria(cert, pairs, dist, delta, seed=0):
    """The certified claim dW_tot/dt ≤ −m‖∇W_tot‖² at random points ε-close to each collinear
    equilibrium of W_tot (the configurations that exposed the false certificates), exactly."""
    assert cert.certified
    gains = _gain_map(cert)
    m = Fr(cert.margin)
    eqs = line_equilibria(pairs, dist, delta, seed=seed)
    assert eqs, "no collinear equilibrium found to test at"
    rng = np.random.default_rng(seed)
    for xs in eqs[:4]:
        for eps in (1e-3, 1e-7, 1e-11, 1e-14):
            x = xs + eps * rng.normal(size=xs.shape)
            rate, n2, inr = exact_rate(pairs, dist, x, gains, delta)
            if inr:
                assert rate <= -m * n2


def _nodewise(n, pairs, c):
    return [(i, k, c[i]) for i, k in pairs] + [(k, i, c[k]) for i, k in pairs]


@pytest.mark.parametrize("graph,delta", [(TRIANGLE, 1.2), (K4, 1.2 * S2)], ids=["triangle", "K4"])
def test_gains_off_the_face_by_3e_11_are_refused_with_an_exact_counterexample(graph, delta):
    pairs, dist = graph
    n = max(max(p) for p in pairs) + 1
    m = _model(n, pairs, dist, delta)
    rng = np.random.default_rng(3)
    c = [0.5, 0.7, 0.9, 0.6][:n]
    gains = [(i, k, g * (1 + 3e-11 * rng.standard_normal())) for i, k, g in _nodewise(n, pairs, c)]
    cert = certify(m, formation="f", level="global", gains=gains)
    assert not cert.certified
    face = cert.check("in_face")
    assert face.passed is False
    assert 0 < face.value < 1e-9  # what the old float tolerance (1e-9) let through
    assert cert.counterexample is not None
    rate, n2, inr = exact_rate(pairs, dist, cert.counterexample, dict(((i, k), g) for i, k, g in gains), delta)
    assert inr and rate > 0  # W_tot grows with every edge in range: the refused claim is false there
    # whether real robots fit there is stated (reference: pairwise distances); on the triangle
    # they do (the symmetric collinear equilibrium); K4's only collinear equilibria (square
    # with diagonals, searched from 300 starts) put two robots on one point, and the check says so
    x = np.array(cert.counterexample)
    closest = min(np.linalg.norm(x[a] - x[b]) for a in range(n) for b in range(a))
    bodies = cert.check("counterexample_bodies")
    assert bodies.passed == (closest >= 2 * m.team.radius)
    assert bodies.passed or n == 4
    # and the same node-wise gains without the perturbation are certified
    ok = certify(m, formation="f", level="global", gains=_nodewise(n, pairs, c))
    assert ok.certified and ok.check("in_face").passed and ok.check("margin_exact").passed
    assert_holds_near_equilibria(ok, pairs, dist, delta)


def test_asymmetric_gains_near_the_face_are_refused():
    # The triangle's face is 4-dimensional: with g_ik the gain robot i puts on k, it is
    # γ01 = γ02 + γ20 − γ21 and γ10 = γ12 + γ21 − γ20 (check: z = (1, −1, 1) on edges
    # (01, 02, 12) gives sym Q(γ) z = 0 exactly). A non-node-wise point with dyadic entries
    # (exact in floats) is certified; moved off the face by 1e-12 in one gain it is refused.
    pairs, dist = TRIANGLE
    m = _model(3, pairs, dist, 1.2)
    g02, g20, g21, g12 = 0.5, 0.625, 0.375, 0.75
    face = {(0, 1): g02 + g20 - g21, (1, 0): g12 + g21 - g20, (0, 2): g02, (2, 0): g20, (1, 2): g12, (2, 1): g21}
    gains = [(i, k, g) for (i, k), g in face.items()]
    onface = certify(m, formation="f", level="global", gains=gains)
    assert onface.certified and onface.check("in_face").passed and onface.check("margin_exact").passed
    assert_holds_near_equilibria(onface, pairs, dist, 1.2)
    bent = [(i, k, g * (1 + 1e-12) if (i, k) == (0, 1) else g) for i, k, g in gains]
    off = certify(m, formation="f", level="global", gains=bent)
    assert not off.certified and off.check("in_face").passed is False
    if off.counterexample is not None:  # when found, it must be a real one
        rate, _, inr = exact_rate(pairs, dist, off.counterexample, {(i, k): g for i, k, g in bent}, 1.2)
        assert inr and rate > 0


def test_face_search_with_per_robot_bounds_returns_gains_exactly_on_the_face():
    pairs, dist = RIGHT
    m = _model(3, pairs, dist, 1.5 * S2)
    cert = certify(m, formation="f", level="global", robot_gain_max=[0.5, 0.8, 1.0])
    assert cert.certified and cert.gains_source == "search"
    assert cert.check("in_face").passed and cert.check("face_point_bounds").passed
    assert all(0.05 <= g <= [0.5, 0.8, 1.0][i] for i, _, g in cert.gains)
    assert_holds_near_equilibria(cert, pairs, dist, 1.5 * S2)


@pytest.mark.parametrize("graph,scale", [(TRIANGLE, 1.2), (TRIANGLE, 1.5), (TRIANGLE, 2.0), (RIGHT, 1.2), (RIGHT, 2.0),
                                         (K4, 1.2), (K4, 1.5)],
                         ids=["tri-1.2", "tri-1.5", "tri-2", "right-1.2", "right-2", "K4-1.2", "K4-1.5"])
def test_every_global_certificate_on_a_cycle_holds_at_the_equilibria(graph, scale):
    pairs, dist = graph
    n = max(max(p) for p in pairs) + 1
    delta = scale * max(dist)
    cert = certify(_model(n, pairs, dist, delta), formation="f", level="global")
    assert_holds_near_equilibria(cert, pairs, dist, delta)


def test_strip_nodewise_certificate_holds_at_the_equilibria():
    p = [[0.5 * i, (i % 2) * math.sqrt(3) / 2] for i in range(6)]
    pairs = [(i, i + 1) for i in range(5)] + [(i, i + 2) for i in range(4)]
    m = _model(6, pairs, [1.0] * 9, 1.5, shape=tuple(map(tuple, p)))
    cert = certify(m, formation="f", level="global", robot_gain_max=[0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    assert cert.check("nodewise_collapse").passed
    assert_holds_near_equilibria(cert, pairs, [1.0] * 9, 1.5)


def test_local_needs_every_target_edge_strictly_inside_the_range():
    # sides 1 and range 1.0: stretch edge 1-2 just past δ (no longer sensed) and compress the
    # other two slightly: robots 1 and 2 are pushed apart and W_tot grows, as close to the
    # target as we like (exact check). The local level must refuse.
    pairs, dist = TRIANGLE
    m = _model(3, pairs, dist, 1.0, shape=((0.0, 0.0), (1.0, 0.0), (0.5, math.sqrt(3) / 2)))
    cert = certify(m, formation="f", level="local")
    assert not cert.certified
    assert "strictly below delta" in cert.reason and "1-2" in cert.reason
    gains = {(i, k): 1.0 for i in range(3) for k in range(3) if i != k}
    for eps in (1e-2, 1e-4, 1e-6):
        h = math.sqrt((1 - eps / 10) ** 2 - ((1 + eps) / 2) ** 2)
        x = [(0.0, 0.0), (1 + eps, 0.0), ((1 + eps) / 2, h)]
        rate, _, inr = exact_rate(pairs, dist, x, gains, 1.0)
        assert not inr and rate > 0
    # with the range strictly above every desired distance the level certifies
    ok = certify(_model(3, pairs, dist, 1.05, shape=m.formations[0].shape), formation="f", level="local")
    assert ok.certified


def test_a_counterexample_with_overlapping_bodies_says_so():
    from hybridform.certification._certifier import _bodies

    m = _model(3, *TRIANGLE, 1.2)
    near = _bodies(m, [(0.0, 0.0), (0.15, 0.0), (1.0, 0.0)])  # 0.15 m < 2 × 0.1 m
    assert near.passed is False and "overlap" in near.detail and near.value == pytest.approx(0.15)
    assert _bodies(m, [(0.0, 0.0), (0.25, 0.0), (1.0, 0.0)]).passed
