"""The linear algebra behind the certificates, against closed forms and CasADi AD."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridform.certification._gainsets import Graph, band_alpha
from hybridform.certification.solvers import _conic
from hybridform.certification.solvers._interval import Neighbour, _phi_point, edge_value, prove_edge
from hybridform.model import Dynamics, Formation, Model, Sensing, Team
from hybridform.symbolic._formation import build_formation


def _model(n, pairs, dist, delta=1.5, band=0.1, shape=None):
    f = Formation(name="f", pairs=tuple(pairs), distances=tuple(dist), shape=shape)
    init = tuple((float(i), 0.0) for i in range(n)) if shape is None else shape
    team = Team(robots=n, initial=init, dynamics=Dynamics.SINGLE_INTEGRATOR, speed=None)
    return Model(name="t", team=team, formations=(f,), sensing=Sensing(range=delta, band=band))


TRIANGLE = [(0, 1), (0, 2), (1, 2)]


def _random_gains(rng, g):
    return rng.uniform(0.05, 1.0, size=g.V)


def test_exact_dwdt_matches_casadi_and_printed_formula_does_not_on_a_triangle():
    # Reference: CasADi AD of W_e along the flow (symbolic.dWdt). The numpy assembly
    # (dW_ij/dt = ⟨g_ij, ẋ_i − ẋ_j⟩ expanded over both ends' neighbours) must agree to
    # round-off (1e-10 relative: a handful of products of O(10) numbers); the printed paper
    # formula misses the cross terms of the third robot (relative errors up to 2 measured on
    # triangles and K5), so it must differ by far more than 1e-3.
    rng = np.random.default_rng(1)
    f = Formation(name="f", pairs=tuple(TRIANGLE), distances=(1.0, 1.2, 0.9))
    g = Graph.of(f, 3)
    fns = build_formation(f, 3)
    worst_printed = 0.0
    for _ in range(5):
        x = rng.normal(size=(3, 2))
        gam = _random_gains(rng, g)
        G = g.gain_matrix(gam)
        ad = np.array(fns.dWdt(x, G, 1e9)).ravel()
        mine = g.dwdt_matrix(g.grads(x)) @ gam
        assert np.allclose(mine, ad, rtol=1e-10, atol=1e-10 * np.abs(ad).max())
        # printed: −(γij+γji)‖g_ij‖² − Σ_k (γik − γjk)⟨g_ij, g_ik + g_jk⟩, g_ab = ∂W_ab/∂x_a
        def gab(a, b, x=x):
            return 8 * (np.sum((x[a] - x[b]) ** 2) - f.distances[f.pairs.index((min(a, b), max(a, b)))] ** 2) * (x[a] - x[b])
        for e, (i, j) in enumerate(TRIANGLE):
            k = 3 - i - j
            pr = -(G[i, j] + G[j, i]) * gab(i, j) @ gab(i, j) - (G[i, k] - G[j, k]) * gab(i, j) @ (gab(i, k) + gab(j, k))
            worst_printed = max(worst_printed, abs(pr - ad[e]) / abs(ad[e]))
    assert worst_printed > 1e-3


def test_cycle_obstruction_no_positive_mu_for_identity_normalisation_on_a_5_cycle():
    # Closed form: a cycle vector z (Bz = 0) gives zᵀ Q(γ) z = (Bz)ᵀ C z = 0 for all γ, so
    # sym Q(γ) ⪰ μ I forces μ ≤ 0. Checked exactly (1e-12: sums of ±γ) and by the solver
    # (μ* ≤ 1e-6: Clarabel's 1e-7 tolerance scaled by the O(1) matrix entries).
    pairs = [(0, 1), (1, 2), (2, 3), (3, 4), (0, 4)]
    f = Formation(name="c5", pairs=tuple(pairs), distances=(1.0,) * 5)
    g = Graph.of(f, 5)
    z = np.array([1.0, 1.0, 1.0, 1.0, -1.0])
    assert np.allclose(g.incidence() @ z, 0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        M = g.sym_q(_random_gains(rng, g))
        assert abs(z @ M @ z) < 1e-12
    res, y, mu, _ = _conic.max_lmi(g.sym_q_terms(), sp.eye(5), sp.eye(g.V), np.full(g.V, 0.05), np.ones(g.V), mu_cap=100)
    assert res.status == _conic.OPTIMAL
    assert mu <= 1e-6


def _strip(n):
    p = np.array([[0.5 * i, (i % 2) * math.sqrt(3) / 2] for i in range(n)])
    pairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)]
    return p, pairs


def test_nodewise_collapse_on_a_laman_graph():
    # A triangulated strip with 6 robots is minimally rigid (E = 2N − 3 = 9). The global
    # level's face {γ : sym Q(γ) Z = 0} must be exactly the 6-dimensional node-wise space.
    from hybridform.certification import certify

    p, pairs = _strip(6)
    m = _model(6, pairs, [1.0] * len(pairs), delta=1.5, shape=tuple(map(tuple, p.tolist())))
    c = certify(m, formation="f", level="global")
    assert c.check("face_dim").value == 6
    assert c.check("nodewise_collapse").passed
    assert "node-wise" in c.reason
    assert c.certified
    # directed (non-node-wise) gains are outside the face: refused
    g = Graph.of(m.formations[0], 6)
    gam = np.full(g.V, 0.5)
    gam[0] = 1.0  # robot 1 weighs neighbour 2 differently from neighbour 3
    c2 = certify(m, formation="f", level="global", gains=g.gain_list(gam))
    assert not c2.certified
    assert not c2.check("in_face").passed


def test_triangle_face_is_larger_than_nodewise():
    # Measured fact (not a collapse): on a single triangle the face has dimension 4 > 3.
    from hybridform.certification import certify

    m = _model(3, TRIANGLE, [1.0, 1.0, 1.0], delta=1.6)
    c = certify(m, formation="f", level="global")
    assert c.check("face_dim").value == 4
    assert not c.check("nodewise_collapse").passed


@pytest.mark.parametrize("lens", [False, True])
def test_band_alpha_is_the_maximum_of_the_neighbour_term(lens):
    # Reference: a fine polar grid of the neighbour term −s(x)·x_1 over the disk (or the
    # lens with the other end at (ρ_lo, 0)). The closed form must bound the grid maximum and
    # be attained up to the grid resolution (2e-3 relative for 2000 radii × 2000 angles) —
    # except the lens attraction part, which is a deliberate upper bound (only soundness).
    tau, dist, delta, rlo = 1.0, 1.0, 1.5, 1.4
    r = np.linspace(0, delta, 2000)[:, None]
    phi = np.linspace(-np.pi, np.pi, 2000)[None, :]
    x1, x2 = r * np.cos(phi), r * np.sin(phi)
    val = -8 * tau * (r ** 2 - dist ** 2) * x1
    ok = np.ones_like(val, bool)
    if lens:
        ok &= (x1 - rlo) ** 2 + x2 ** 2 <= delta ** 2
    grid = val[ok].max()
    a = band_alpha(tau, dist, delta, rlo, lens)
    assert a >= grid
    if not lens:
        assert a <= grid * (1 + 2e-3)


def test_band_lp_is_exact_on_the_chain_against_its_witness():
    # Trees: the closed-form band bound (Cauchy–Schwarz on each cross term) is attained:
    # with no cycle the neighbours can align their gradients with the edge's. At ρ = δ − ε with the
    # neighbour at its maximiser, f(ρ, x) equals −(S a − Σ α γ) to round-off (1e-9 relative).
    g_ = Formation(name="c", pairs=((0, 1), (1, 2)), distances=(1.0, 1.0))
    g = Graph.of(g_, 3)
    delta, band = 1.5, 0.1
    a, Alpha, _ = g.band_coefficients(delta, band)
    gam = np.array([0.3, 0.2, 0.6, 0.4])  # γ01, γ10, γ12, γ21
    S = gam[0] + gam[1]
    lp = S * a[0] - (Alpha @ gam)[0]
    # edge 0 = (0, 1): robot 1 (the j end) has neighbour 2 with γ12 = 0.6; attraction dominates,
    # worst point is x_2 = x_1 + δ (away from robot 0) i.e. (ρ + δ, 0)
    rho = delta - band
    val = edge_value(S, 1.0, 1.0, [Neighbour(gj=gam[2], tj=1.0, dj=1.0)], rho, np.array([[rho + delta, 0.0]]))
    assert val == pytest.approx(-lp, rel=1e-9)


def test_interval_bound_encloses_a_grid_maximum():
    # Reference: the maximum of f over a grid of feasible points (ρ, x_k). The interval
    # upper bound must lie above it (soundness) and within 5 % of |max| (tightness of the
    # branch-and-bound at its default tolerance, 1e-3 of the leading term per neighbour).
    nbs = [Neighbour(gi=0.4, ti=1.0, di=1.0, gj=0.3, tj=1.0, dj=1.0)]
    S, delta, band = 1.5, 1.5, 0.1
    p = prove_edge(S, 1.0, 1.0, nbs, delta, band)
    rhos = np.linspace(delta - band, delta, 21)
    xs = np.linspace(-delta, 2 * delta, 121)
    gmax = -np.inf
    for rho in rhos:
        for x1 in xs:
            for x2 in np.linspace(-delta, delta, 61):
                if x1 ** 2 + x2 ** 2 <= delta ** 2 and (x1 - rho) ** 2 + x2 ** 2 <= delta ** 2:
                    gmax = max(gmax, edge_value(S, 1.0, 1.0, nbs, rho, np.array([[x1, x2]])))
    assert p.upper >= gmax
    assert p.upper <= gmax + 0.05 * abs(gmax)
    assert p.proved == (gmax < 0 and p.upper < 0)


def test_sos_bound_against_a_grid_maximum_on_the_chain():
    # Reference: grid maximum of f for the chain edge (one neighbour at the j end). The SOS
    # (Putinar, degree 4) safe bound must be ≥ the grid max (soundness) and, for this
    # 3-variable cubic, within 2 % of it (measured: the degree-4 relaxation is tight here).
    from hybridform.certification.solvers._sos import band_sos

    nbs = [Neighbour(gj=0.1, tj=1.0, dj=1.0)]
    S, delta, band = 1.1, 1.5, 0.1
    r = band_sos(S, 1.0, 1.0, nbs, delta, band)
    assert r.status == _conic.OPTIMAL and r.proved
    rho, x1, x2 = np.meshgrid(np.linspace(delta - band, delta, 41), np.linspace(-delta, 2 * delta, 181),
                              np.linspace(-delta, delta, 121), indexing="ij")
    ok = (x1 - rho) ** 2 + x2 ** 2 <= delta ** 2
    f = -S * 8 * (rho ** 2 - 1.0) * rho + _phi_point(nbs[0], rho, x1, x2)
    gmax = f[ok].max()
    # the vectorised grid uses the same formula as edge_value (checked at the argmax)
    j = np.argmax(np.where(ok, f, -np.inf))
    assert edge_value(S, 1.0, 1.0, nbs, rho.flat[j], np.array([[x1.flat[j], x2.flat[j]]])) == pytest.approx(gmax, rel=1e-12)
    assert r.upper_safe >= gmax
    assert r.upper_safe <= gmax + 0.02 * abs(gmax)


def test_chordal_lmi_matches_dense_lmi():
    # Reference: the same LMI as one dense PSD cone (Clarabel's chordal decomposition off).
    # The decomposition is exact, so the optima agree to the solver's tolerance (1e-7 →
    # 1e-5 relative on μ ~ 0.3), and the options used are the ones recorded.
    p, pairs = _strip(12)
    m = _model(12, pairs, [1.0] * len(pairs), shape=tuple(map(tuple, p.tolist())))
    g = Graph.of(m.formations[0], 12)
    D = p[[i for i, _ in g.edges]] - p[[k for _, k in g.edges]]
    K = D @ D.T
    B = g.incidence()
    F = [sp.csr_matrix(S.multiply(K)) for S in g.sym_q_terms()]
    F0 = sp.csr_matrix((B.T @ B).multiply(K))
    hv = np.random.default_rng(3).uniform(0.3, 1.0, 12)[g.var_robot()]
    r1, y1, mu1, st = _conic.max_lmi(F, F0, sp.eye(g.V), np.full(g.V, 0.05), hv, mu_cap=100)
    r2, y2, mu2, _ = _conic.max_lmi(F, F0, sp.eye(g.V), np.full(g.V, 0.05), hv, mu_cap=100, chordal=False)
    assert st["matrix_size"] == g.E and st["decomposition"] == "clarabel"
    assert dict(r1.options)["chordal_decomposition_enable"] is True
    assert dict(r2.options)["chordal_decomposition_enable"] is False
    assert r1.status == r2.status == _conic.OPTIMAL
    assert mu1 == pytest.approx(mu2, rel=1e-5)


@st.composite
def _graph_state(draw):
    n = draw(st.integers(3, 6))
    allp = [(i, k) for i in range(n) for k in range(i + 1, n)]
    pairs = draw(st.lists(st.sampled_from(allp), min_size=1, max_size=len(allp), unique=True))
    dist = draw(st.lists(st.floats(0.5, 2.0), min_size=len(pairs), max_size=len(pairs)))
    seed = draw(st.integers(0, 2 ** 31))
    return n, sorted(pairs), dist, seed


@settings(max_examples=25, deadline=None)
@given(_graph_state())
def test_gain_algebra_matches_casadi_on_random_graphs(case):
    # Reference: CasADi AD (symbolic.dWdt). Per edge, A(x) γ must equal dW_e/dt, and
    # −gᵀ(sym Q(γ) ⊗ I)g must equal Σ_e dW_e/dt; tolerance 1e-9 relative to the sum of
    # absolute terms (round-off of O(E) products of O(10³) numbers).
    n, pairs, dist, seed = case
    rng = np.random.default_rng(seed)
    f = Formation(name="f", pairs=tuple(pairs), distances=tuple(dist))
    g = Graph.of(f, n)
    fns = build_formation(f, n)
    x = rng.normal(scale=1.5, size=(n, 2))
    gam = rng.uniform(0.0, 1.0, g.V)
    ad = np.array(fns.dWdt(x, g.gain_matrix(gam), 1e9)).ravel()
    A = g.dwdt_matrix(g.grads(x))
    scale = float(np.abs(A) @ np.abs(gam) @ np.ones(g.E)) + 1e-12
    assert np.max(np.abs(A @ gam - ad)) <= 1e-9 * scale
    gr = g.grads(x)
    total = -float(np.sum(gr * (g.sym_q(gam) @ gr)))
    assert abs(total - ad.sum()) <= 1e-9 * scale


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False), min_size=4, max_size=4))
def test_interval_operations_enclose_the_exact_result(v):
    # Reference: exact rational arithmetic (fractions.Fraction of the float inputs). Each
    # outward-rounded interval operation must contain the exact result (no tolerance).
    from fractions import Fraction

    from hybridform.certification.solvers import _interval as iv

    a0, a1 = sorted(v[:2])
    b0, b1 = sorted(v[2:])
    A = (np.array([a0]), np.array([a1]))
    Bv = (np.array([b0]), np.array([b1]))
    Fa = [Fraction(a0), Fraction(a1)]
    Fb = [Fraction(b0), Fraction(b1)]
    for (lo, hi), exact in (
        (iv._add(A, Bv), [x + y for x in Fa for y in Fb]),
        (iv._sub(A, Bv), [x - y for x in Fa for y in Fb]),
        (iv._mul(A, Bv), [x * y for x in Fa for y in Fb]),
        (iv._sq(A), [x * x for x in Fa] + ([Fraction(0)] if a0 <= 0 <= a1 else [])),
    ):
        assert Fraction(float(lo[0])) <= min(exact) and max(exact) <= Fraction(float(hi[0]))


def test_interval_bound_with_interval_gains_encloses_every_corner_and_the_offset_shifts_it():
    # Reference: for gains in intervals, the maximum over a grid of feasible points of the
    # largest f over the four gain corners (f is affine in each gain; the corner values are
    # evaluated at fixed gains with edge_value, which does not use the interval code path).
    # The bound must lie above it; proving f + c < 0 must be proving f < -c.
    lo_i, hi_i, lo_j, hi_j = 0.3, 0.5, 0.2, 0.4
    nbs = [Neighbour(gi=hi_i, ti=1.0, di=1.0, gj=hi_j, tj=1.0, dj=1.0, gi_lo=lo_i, gj_lo=lo_j)]
    S, delta, band = 1.5, 1.5, 0.1
    p = prove_edge(S, 1.0, 1.0, nbs, delta, band)
    corners = [[Neighbour(gi=a, ti=1.0, di=1.0, gj=b, tj=1.0, dj=1.0)] for a in (lo_i, hi_i) for b in (lo_j, hi_j)]
    gmax = -np.inf
    for rho in np.linspace(delta - band, delta, 11):
        for x1 in np.linspace(-delta, 2 * delta, 61):
            for x2 in np.linspace(-delta, delta, 31):
                if x1 ** 2 + x2 ** 2 <= delta ** 2 and (x1 - rho) ** 2 + x2 ** 2 <= delta ** 2:
                    x = np.array([[x1, x2]])
                    gmax = max(gmax, max(edge_value(S, 1.0, 1.0, c, rho, x) for c in corners))
    assert p.upper >= gmax
    # the corner maximum is above each fixed-gain maximum: the set's bound is not the point's
    assert p.upper > prove_edge(S, 1.0, 1.0, corners[0], delta, band).upper
    # point values of the interval neighbour are the largest over its gains
    x = np.array([[0.3, 1.2]])
    assert edge_value(S, 1.0, 1.0, nbs, 1.45, x) == pytest.approx(
        max(edge_value(S, 1.0, 1.0, c, 1.45, x) for c in corners), rel=1e-12)
    # offset: f + c < 0 proven iff the bound of f is below -c (up to the bound's slack)
    c = 0.5 * abs(p.upper)
    assert prove_edge(S, 1.0, 1.0, nbs, delta, band, offset=c).proved == (p.upper + c < 0)
    assert not prove_edge(S, 1.0, 1.0, nbs, delta, band, offset=2.0 * abs(gmax)).proved
