"""The symbolic layer against closed forms (derived in the docstrings below) and finite differences.

Tolerances: CasADi evaluates the same polynomial expressions as the closed forms in a
different operation order, so agreement is to a few ulps of the largest term; we use
1e-11 relative to the term scale. Central finite differences with step h have
truncation error O(h²·|f'''|) and round-off O(eps·|f|/h); h = 1e-6 on O(1) geometry
gives ≈1e-9 relative, so those comparisons use 1e-6.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridform import Formation, Model, Team, symbolic
from hybridform.model import geometry

RTOL_CLOSED = 1e-11
RTOL_FD = 1e-6


def _model(formations, n):
    team = Team(robots=n, initial=tuple((float(i), 0.0, 0.0) for i in range(n)))
    return Model(name="t", team=team, formations=tuple(formations))


def _triangle():
    return Formation("triangle", ((0, 1), (0, 2), (1, 2)), (1.0, math.sqrt(2.0), 1.0))


def _k5():
    pts = geometry.named_shape("circle", 5, 1.0)
    pairs = tuple(geometry.pairwise_pairs(5))
    return Formation("k5", pairs, tuple(geometry.distances_of(pts, pairs)),
                     weights=tuple(0.5 + 0.1 * e for e in range(len(pairs))))


def _grad_closed(f: Formation, x):
    """∂V/∂x_i = 8 Σ_k τ_ik (‖x_i − x_k‖² − Δ²)(x_i − x_k): V = Σ_pairs W_ik with
    W_ik = 2 τ_ik (‖x_i − x_k‖² − Δ²)², whose gradient in x_i is 2 τ · 2(‖·‖² − Δ²) · 2(x_i − x_k)."""
    g = np.zeros_like(x)
    for (i, k), d, tau in zip(f.pairs, f.distances, f.weights):
        r = x[i] - x[k]
        c = 8.0 * tau * (r @ r - d * d)
        g[i] += c * r
        g[k] -= c * r
    return g


def _pair_grad(f: Formation, x, i, k):
    """∂W_ik/∂x_i (closed form), 0 when (i, k) is not a constrained pair."""
    key = (min(i, k), max(i, k))
    if key not in f.pairs:
        return np.zeros(2)
    e = f.pairs.index(key)
    r = x[i] - x[k]
    return 8.0 * f.weights[e] * (r @ r - f.distances[e] ** 2) * r


coords = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(coords, min_size=10, max_size=10))
def test_V_nonnegative_and_matches_double_sum(xs):
    f = _k5()
    fn = symbolic.build_formation(f, 5)
    x = np.array(xs).reshape(5, 2)
    v = float(fn.V(x))
    # Reference: the paper's double sum Σ_i Σ_{k≠i} τ_ik (‖x_i−x_k‖² − Δ²)² (each pair twice).
    ref = sum(f.weights[f.pairs.index((min(i, k), max(i, k)))]
              * (np.sum((x[i] - x[k]) ** 2) - f.distances[f.pairs.index((min(i, k), max(i, k)))] ** 2) ** 2
              for i in range(5) for k in range(5) if k != i)
    assert v >= 0.0
    assert v == pytest.approx(ref, rel=RTOL_CLOSED, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 2 * math.pi), st.floats(-5, 5), st.floats(-5, 5), st.booleans())
def test_V_zero_on_target_under_rigid_motions(angle, tx, ty, reflect):
    f = _k5()
    fn = symbolic.build_formation(f, 5)
    pts = geometry.named_shape("circle", 5, 1.0)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    if reflect:
        rot = rot @ np.diag([1.0, -1.0])
    x = pts @ rot.T + np.array([tx, ty])
    # Reference: V = 0 exactly on the target; round-off in ‖x_i − x_k‖² at |x| ≤ 7
    # is ~1e-14, squared and summed over 10 pairs stays below 1e-24.
    assert float(fn.V(x)) <= 1e-20


@pytest.mark.parametrize("make", [_triangle, _k5])
def test_gradient_closed_form_and_finite_differences(make):
    f = make()
    n = 1 + max(max(p) for p in f.pairs)
    fn = symbolic.build_formation(f, n)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(n, 2))
    g = np.array(fn.grad(x))
    ref = _grad_closed(f, x)
    np.testing.assert_allclose(g, ref, rtol=RTOL_CLOSED, atol=RTOL_CLOSED * np.abs(ref).max())
    h = 1e-6
    fd = np.zeros_like(x)
    for i, c in itertools.product(range(n), range(2)):
        e = np.zeros_like(x)
        e[i, c] = h
        fd[i, c] = (float(fn.V(x + e)) - float(fn.V(x - e))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=RTOL_FD, atol=RTOL_FD * np.abs(ref).max())


def test_pair_terms_and_pair_gradients():
    f = _k5()
    fn = symbolic.build_formation(f, 5)
    x = np.random.default_rng(2).normal(size=(5, 2))
    W = np.array(fn.W(x)).ravel()
    dW = np.array(fn.dW(x))
    for e, (i, k) in enumerate(f.pairs):
        r = x[i] - x[k]
        # Closed form W_e = 2 τ (ρ² − Δ²)² (one term per unordered pair).
        assert W[e] == pytest.approx(2 * f.weights[e] * (r @ r - f.distances[e] ** 2) ** 2, rel=RTOL_CLOSED)
        np.testing.assert_allclose(dW[e], _pair_grad(f, x, i, k), rtol=RTOL_CLOSED)
    assert W.sum() == pytest.approx(float(fn.V(x)), rel=RTOL_CLOSED)


def _gamma(n, rng, pairs):
    g = np.zeros((n, n))
    for i, k in pairs:
        g[i, k], g[k, i] = rng.uniform(0.1, 1.0, size=2)
    return g


def _dwdt_exact(f, x, gam):
    """The exact temporal difference on any graph, with g_ik = ∂W_ik/∂x_i (so g_ki = −g_ik,
    W_ik depending on x_i − x_k only) and the flow ẋ_i = −Σ_k γ_ik g_ik:
    dW_ij/dt = ⟨g_ij, ẋ_i⟩ + ⟨g_ji, ẋ_j⟩ = ⟨g_ij, ẋ_i − ẋ_j⟩
             = −(γ_ij+γ_ji)‖g_ij‖² − Σ_{k∈N(i)∖j} γ_ik⟨g_ij, g_ik⟩ + Σ_{k∈N(j)∖i} γ_jk⟨g_ij, g_jk⟩."""
    n = x.shape[0]
    out = []
    for i, j in f.pairs:
        gij = _pair_grad(f, x, i, j)
        v = -(gam[i, j] + gam[j, i]) * gij @ gij
        for k in range(n):
            if k not in (i, j):
                v -= gam[i, k] * gij @ _pair_grad(f, x, i, k)
                v += gam[j, k] * gij @ _pair_grad(f, x, j, k)
        out.append(v)
    return np.array(out)


def _dwdt_printed(f, x, gam):
    """The printed paper's form: −(γ_ij+γ_ji)‖g_ij‖² − Σ_k (γ_ik − γ_jk)⟨g_ij, g_ik + g_jk⟩."""
    n = x.shape[0]
    out = []
    for i, j in f.pairs:
        gij = _pair_grad(f, x, i, j)
        v = -(gam[i, j] + gam[j, i]) * gij @ gij
        for k in range(n):
            if k not in (i, j):
                v -= (gam[i, k] - gam[j, k]) * gij @ (_pair_grad(f, x, i, k) + _pair_grad(f, x, j, k))
        out.append(v)
    return np.array(out)


@pytest.mark.parametrize("make", [_triangle, _k5])
def test_temporal_difference_exact_formula_and_finite_differences(make):
    f = make()
    n = 1 + max(max(p) for p in f.pairs)
    fn = symbolic.build_formation(f, n)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(n, 2))
    gam = _gamma(n, rng, f.pairs)
    big = 1e6  # range larger than every distance: every pair is sensed
    dwdt = np.array(fn.dWdt(x, gam, big)).ravel()
    ref = _dwdt_exact(f, x, gam)
    scale = np.abs(ref).max()
    np.testing.assert_allclose(dwdt, ref, rtol=RTOL_CLOSED, atol=RTOL_CLOSED * scale)
    # Finite differences along the flow: (W(x + h ẋ) − W(x − h ẋ)) / 2h.
    xdot = np.array(fn.flow(x, gam, big))
    h = 1e-6
    fd = (np.array(fn.W(x + h * xdot)) - np.array(fn.W(x - h * xdot))).ravel() / (2 * h)
    np.testing.assert_allclose(dwdt, fd, rtol=RTOL_FD, atol=RTOL_FD * scale)


def test_printed_paper_formula_is_wrong_on_a_triangle():
    """The paper's printed form, with (γ_ik − γ_jk)⟨·, g_ik + g_jk⟩, is exact only on edges
    that lie in no triangle: on a triangle it misses the cross terms of the exact form
    above (the third robot is a neighbour of both ends), so the AD temporal difference wins."""
    f = _triangle()
    fn = symbolic.build_formation(f, 3)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(3, 2))
    gam = _gamma(3, rng, f.pairs)
    exact = np.array(fn.dWdt(x, gam, 1e6)).ravel()
    printed = _dwdt_printed(f, x, gam)
    rel = np.abs(printed - exact).max() / np.abs(exact).max()
    # Generic random state and gains: the cross terms are O(1) of the total; 1e-3 is
    # far above round-off (1e-14) and far below what was measured (≈0.1–2).
    assert rel > 1e-3


def test_printed_paper_formula_holds_on_a_chain_without_triangles():
    """On a path (no triangles) the printed form agrees with the exact one."""
    f = Formation("chain", ((0, 1), (1, 2), (2, 3)), (1.0, 1.0, 1.0))
    fn = symbolic.build_formation(f, 4)
    rng = np.random.default_rng(5)
    x = rng.normal(size=(4, 2))
    gam = _gamma(4, rng, f.pairs)
    exact = np.array(fn.dWdt(x, gam, 1e6)).ravel()
    np.testing.assert_allclose(_dwdt_printed(f, x, gam), exact, rtol=RTOL_CLOSED, atol=RTOL_CLOSED * np.abs(exact).max())


def test_three_robot_chain_sum_matches_closed_form():
    """dW12/dt + dW23/dt = −[a;b]ᵀ(M ⊗ I₂)[a;b], a = g_12, b = g_23,
    M = [[γ12+γ21, −(γ21+γ23)/2], [−(γ21+γ23)/2, γ23+γ32]] (robot 3 uses γ32, the printed
    paper γ31). With ẋ1 = −γ12 a, ẋ2 = γ21 a − γ23 b, ẋ3 = γ32 b:
    dW12/dt = ⟨a, ẋ1 − ẋ2⟩ = −(γ12+γ21)‖a‖² + γ23⟨a, b⟩ and
    dW23/dt = ⟨b, ẋ2 − ẋ3⟩ = −(γ23+γ32)‖b‖² + γ21⟨a, b⟩; the cross terms sum to
    (γ21+γ23)⟨a, b⟩, the off-diagonal −(γ21+γ23)/2 of M on both sides."""
    f = Formation("chain", ((0, 1), (1, 2)), (1.0, 1.2))
    fn = symbolic.build_formation(f, 3)
    rng = np.random.default_rng(6)
    for _ in range(5):
        x = rng.normal(size=(3, 2))
        g12, g21, g23, g32 = rng.uniform(0.1, 2.0, size=4)
        gam = np.zeros((3, 3))
        gam[0, 1], gam[1, 0], gam[1, 2], gam[2, 1] = g12, g21, g23, g32
        total = float(np.array(fn.dWdt(x, gam, 1e6)).sum())
        a = _pair_grad(f, x, 0, 1)
        b = _pair_grad(f, x, 1, 2)
        m = np.array([[g12 + g21, -(g21 + g23) / 2], [-(g21 + g23) / 2, g23 + g32]])
        ab = np.concatenate([a, b])
        ref = -ab @ np.kron(m, np.eye(2)) @ ab
        assert total == pytest.approx(ref, rel=RTOL_CLOSED, abs=RTOL_CLOSED * abs(ref))


def test_limited_range_error_and_flow_drop_unsensed_pairs():
    f = _triangle()
    fn = symbolic.build_formation(f, 3)
    x = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])  # robot 3 far from both
    delta = 2.0
    vloc = np.array(fn.V_local(x, delta)).ravel()
    W = np.array(fn.W(x)).ravel()
    # Only pair (1, 2) is within δ = 2: V^1 = V^2 = W_12, V^3 = 0 (exact: same terms).
    np.testing.assert_allclose(vloc, [W[0], W[0], 0.0], rtol=RTOL_CLOSED)
    gam = np.ones((3, 3))
    xdot = np.array(fn.flow(x, gam, delta))
    assert np.all(xdot[2] == 0.0)
    np.testing.assert_allclose(xdot[0], -_pair_grad(f, x, 0, 1), rtol=RTOL_CLOSED)


def test_costs_and_guards_are_derived_from_formations():
    tri = _triangle()
    line = Formation("line", ((0, 1), (0, 2), (1, 2)), (0.5, 1.0, 0.5), cost_scale=2.0, cost_offset=0.25)
    sm = symbolic.build(_model([tri, line], 3))
    x = np.random.default_rng(7).normal(size=(3, 2))
    vt = float(sm["triangle"].V(x))
    vl = float(sm["line"].V(x))
    g = np.array(sm.costs(x)).ravel()
    np.testing.assert_allclose(g, [vt, 2.0 * vl + 0.25], rtol=RTOL_CLOSED)
    h = np.array(sm.guards(x))
    assert h[0, 1] == pytest.approx(g[1] - g[0], rel=RTOL_CLOSED)
    assert h[1, 0] == pytest.approx(g[0] - g[1], rel=RTOL_CLOSED)
    assert float(sm.guard(0, 1)(x)) == pytest.approx(g[1] - g[0], rel=RTOL_CLOSED)
    with pytest.raises(KeyError, match="no formation 'wedge'"):
        sm["wedge"]


def test_functions_have_named_ports():
    fn = symbolic.build_formation(_triangle(), 3)
    assert fn.dWdt.name_in() == ["x", "gamma", "delta"]
    assert fn.dWdt.name_out() == ["dWdt"]
    assert fn.V.size_in(0) == (3, 2)
