"""Known-answer battery for the solver layer (:mod:`hybridform.certification.solvers._programs`, the
certifier's one program builder), in the manner of cvxpy's ``solver_test_helpers``: small LPs, SDPs
and SOS programs with optima known in closed form, infeasible and unbounded ones, each through the
functions the certifier calls (:func:`solve`, :func:`max_lp`, :func:`max_lmi`, :func:`solve_identity`).

Tolerances: Clarabel's default gap/feasibility tolerance is 1e-8 (1e-7 for ``max_lmi``), so 1e-6
on O(1) optima is a safe bound that a wrong formulation (sign, √2 scaling, column order, bound
rows) misses by far more.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

from hybridform.certification.solvers._programs import (
    OPTIMAL,
    Identity,
    gram_triplets,
    max_lmi,
    max_lp,
    solve,
    solve_identity,
)

TOL = 1e-6


def test_lp_vertex_optimum():
    # min -x - y  s.t.  x + 2y <= 4, 3x + y <= 6, x, y >= 0: optimum (8/5, 6/5), value -14/5
    x = cp.Variable(2)
    prob = cp.Problem(cp.Minimize(-cp.sum(x)), [np.array([[1.0, 2.0], [3.0, 1.0]]) @ x <= [4.0, 6.0], x >= 0])
    res = solve(prob)
    assert res.status == OPTIMAL
    assert np.allclose(x.value, [1.6, 1.2], atol=TOL) and abs(prob.value + 2.8) <= TOL
    # the options are recorded with the result, with the solver and the modelling layer
    assert "cvxpy" in res.solver and dict(res.options)["chordal_decomposition_enable"] is True


def test_max_lp_known_margin():
    # max t  s.t.  t <= y1, t <= 2 y2, y1 + y2 <= 1, 0 <= y <= 1: t* = 2/3 at y = (2/3, 1/3)
    A = sp.csr_matrix([[-1.0, 0.0, 1.0], [0.0, -2.0, 1.0], [1.0, 1.0, 0.0]])
    res, y, t = max_lp(A, np.array([0.0, 0.0, 1.0]), np.zeros(2), np.ones(2))
    assert res.status == OPTIMAL
    assert abs(t - 2.0 / 3.0) <= TOL and np.allclose(y, [2.0 / 3.0, 1.0 / 3.0], atol=TOL)


def test_lp_infeasible():
    # x <= -1 and x >= 1: no point
    x = cp.Variable()
    assert solve(cp.Problem(cp.Minimize(x), [x <= -1.0, x >= 1.0])).status == "infeasible"


def test_max_lp_infeasible_is_not_optimal():
    # t <= y - 2 with 0 <= y <= 1 and t >= 0 (row -t <= 0): infeasible
    A = sp.csr_matrix([[-1.0, 1.0], [0.0, -1.0]])
    res, y, t = max_lp(A, np.array([-2.0, 0.0]), np.zeros(1), np.ones(1))
    assert res.status == "infeasible" and y is None and t is None


def test_lp_unbounded():
    # min -x  s.t.  x >= 0: x can grow without bound
    x = cp.Variable()
    assert solve(cp.Problem(cp.Minimize(-x), [x >= 0.0])).status == "unbounded"


def test_max_lp_unbounded():
    # max t with t in no row (y1 + y2 <= 1 only): t grows without bound
    res, y, t = max_lp(sp.csr_matrix([[1.0, 1.0, 0.0]]), np.array([1.0]), np.zeros(2), np.ones(2))
    assert res.status == "unbounded" and t is None


def test_sdp_smallest_eigenvalue_via_trace_one():
    # min <C, X>  s.t.  tr X = 1, X psd: optimum lambda_min(C) = -1 for C = [[1, 2], [2, 1]],
    # attained at the projector on its eigenvector (1, -1)/sqrt 2
    C = np.array([[1.0, 2.0], [2.0, 1.0]])
    X = cp.Variable((2, 2), PSD=True)
    prob = cp.Problem(cp.Minimize(cp.trace(C @ X)), [cp.trace(X) == 1.0])
    assert solve(prob).status == OPTIMAL
    assert abs(prob.value + 1.0) <= TOL
    assert np.allclose(X.value, 0.5 * np.array([[1.0, -1.0], [-1.0, 1.0]]), atol=1e-5)


def test_sdp_infeasible():
    # tr X = -1 with X psd: infeasible
    X = cp.Variable((2, 2), PSD=True)
    assert solve(cp.Problem(cp.Minimize(0), [cp.trace(X) == -1.0])).status == "infeasible"


@pytest.mark.parametrize("chordal", [True, False])
def test_max_lmi_known_generalized_eigenvalue(chordal):
    # max mu  s.t.  y1 F1 + y2 F2 - mu F0 psd, 0 <= y <= 1, with F1 = diag(2, 0, 1), F2 = diag(0, 3, 1),
    # F0 = diag(1, 1, 2): at y = (1, 1) the ratios are 2, 3, 1: mu* = 1 (the third diagonal caps it)
    F = [sp.diags([2.0, 0.0, 1.0]), sp.diags([0.0, 3.0, 1.0])]
    res, y, mu, st = max_lmi(F, sp.diags([1.0, 1.0, 2.0]), sp.eye(2), np.zeros(2), np.ones(2), mu_cap=10.0,
                             chordal=chordal)
    assert res.status == OPTIMAL
    assert abs(mu - 1.0) <= TOL and np.allclose(y, [1.0, 1.0], atol=1e-5)
    assert st["matrix_size"] == 3 and st["nonzeros"] == 3  # the diagonal only


def test_max_lmi_off_diagonal_scaling():
    # one dense 2x2 LMI: y [[2, 1], [1, 2]] - mu I psd, 0 <= y <= 1: mu* = lambda_min = 1 (tests the off-diagonals)
    res, y, mu, _ = max_lmi([sp.csr_matrix([[2.0, 1.0], [1.0, 2.0]])], sp.eye(2), sp.eye(1), np.zeros(1), np.ones(1),
                            mu_cap=10.0, chordal=False)
    assert res.status == OPTIMAL and abs(mu - 1.0) <= TOL and abs(y[0] - 1.0) <= 1e-5


def test_max_lmi_infeasible_bounds():
    # 2 <= y <= 1: no gains, whatever the LMI
    res, y, mu, _ = max_lmi([sp.eye(2)], sp.eye(2), sp.eye(1), np.full(1, 2.0), np.ones(1), mu_cap=10.0)
    assert res.status == "infeasible" and y is None and mu is None


def _univariate(blocks, target, lo=-np.inf, hi=np.inf, t_col=True):
    """``max t`` s.t. ``target − t = Σ_b m_bᵀ X_b m_b h_b`` in one variable x (monomials (k,))."""
    monos = {(0,): 0}
    rows, cols, vals, _, sizes, ns = gram_triplets(blocks, monos)
    for m in target:
        monos.setdefault(m, len(monos))
    c = np.zeros(len(monos))
    for m, v in target.items():
        c[monos[m]] = v
    if t_col:
        rows, cols, vals = np.append(rows, 0), np.append(cols, ns), np.append(vals, 1.0)
    return solve_identity(Identity(sizes, 1, rows, cols, vals, c, 0, np.full(1, lo), np.full(1, hi)))


def test_sos_minimum_of_a_univariate_quartic():
    # min x^4 - 2x^2 = -1 (at x = +-1); a univariate polynomial is >= 0 iff it is SOS, so t* = -1,
    # with the Gram matrix in the basis (1, x, x^2) of (x^2 - 1)^2: [[1, 0, -1], [0, 0, 0], [-1, 0, 1]]
    sol = _univariate([([(0,), (1,), (2,)], {(0,): 1.0})], {(4,): 1.0, (2,): -2.0})
    assert sol.result.status == OPTIMAL and abs(sol.u[0] + 1.0) <= TOL
    assert np.allclose(sol.grams[0], [[1.0, 0.0, -1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 1.0]], atol=1e-4)


def test_putinar_minimum_on_an_interval():
    # min x on [-1, 2] = -1, with g = (x + 1)(2 - x) >= 0: x + 1 = (x + 1)^2/3 + g/3 exactly, so t* = -1
    # in degree 2 (sigma_0 in the basis (1, x), sigma_1 a constant); the multiplier's coefficient is 1/3
    g = {(0,): 2.0, (1,): 1.0, (2,): -1.0}
    sol = _univariate([([(0,), (1,)], {(0,): 1.0}), ([(0,)], g)], {(1,): 1.0})
    assert sol.result.status == OPTIMAL and abs(sol.u[0] + 1.0) <= TOL
    assert abs(sol.grams[1][0, 0] - 1.0 / 3.0) <= 1e-5


def test_sos_infeasible():
    # -1 - x^2 = a Gram form in (1, x) with no free constant: impossible (its x^2 coefficient would be -1)
    sol = _univariate([([(0,), (1,)], {(0,): 1.0})], {(0,): -1.0, (2,): -1.0}, hi=1.0, t_col=False)
    assert sol.result.status == "infeasible" and sol.grams is None


def test_sos_unbounded():
    # x^2 + 1 - t: t enters no row (t_col False), so max t over the feasible Gram forms is unbounded
    sol = _univariate([([(0,), (1,)], {(0,): 1.0})], {(0,): 1.0, (2,): 1.0}, t_col=False)
    assert sol.result.status == "unbounded"
