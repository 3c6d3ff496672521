"""Known-answer battery for the solver layer (:mod:`hybridform.certification.solvers._conic`), in the
manner of cvxpy's ``solver_test_helpers``: small LPs and SDPs with optima known in closed form,
an infeasible and an unbounded one, each through the functions the certifier calls.

Tolerances: Clarabel's default gap/feasibility tolerance is 1e-8 (1e-7 for ``max_lmi``), so 1e-6
on O(1) optima is a safe bound that a wrong formulation (sign, √2 scaling, bound rows) misses by
far more.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp

from hybridform.certification.solvers._conic import OPTIMAL, max_lmi, max_lp, solve_conic

TOL = 1e-6


def test_lp_vertex_optimum():
    # min -x - y  s.t.  x + 2y <= 4, 3x + y <= 6, x, y >= 0: optimum (8/5, 6/5), value -14/5
    A = sp.csc_matrix([[1.0, 2.0], [3.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    res = solve_conic(np.array([-1.0, -1.0]), A, np.array([4.0, 6.0, 0.0, 0.0]), [("nonneg", 4)])
    assert res.status == OPTIMAL
    assert np.allclose(res.x, [1.6, 1.2], atol=TOL)
    assert abs(-res.x.sum() + 2.8) <= TOL


def test_max_lp_known_margin():
    # max t  s.t.  t <= y1, t <= 2 y2, y1 + y2 <= 1, 0 <= y <= 1: t* = 2/3 at y = (2/3, 1/3)
    A = sp.csr_matrix([[-1.0, 0.0, 1.0], [0.0, -2.0, 1.0], [1.0, 1.0, 0.0]])
    res, y, t = max_lp(A, np.array([0.0, 0.0, 1.0]), np.zeros(2), np.ones(2))
    assert res.status == OPTIMAL
    assert abs(t - 2.0 / 3.0) <= TOL and np.allclose(y, [2.0 / 3.0, 1.0 / 3.0], atol=TOL)


def test_lp_infeasible():
    # x <= -1 and -x <= -1 (x >= 1): no point
    A = sp.csc_matrix([[1.0], [-1.0]])
    res = solve_conic(np.array([1.0]), A, np.array([-1.0, -1.0]), [("nonneg", 2)])
    assert res.status == "infeasible"


def test_max_lp_infeasible_is_not_optimal():
    # t <= y - 2 with 0 <= y <= 1 and t >= 0 (row -t <= 0): infeasible
    A = sp.csr_matrix([[-1.0, 1.0], [0.0, -1.0]])
    res, _, _ = max_lp(A, np.array([-2.0, 0.0]), np.zeros(1), np.ones(1))
    assert res.status == "infeasible"


def test_lp_unbounded():
    # min -x  s.t.  -x <= 0: x can grow without bound
    res = solve_conic(np.array([-1.0]), sp.csc_matrix([[-1.0]]), np.array([0.0]), [("nonneg", 1)])
    assert res.status == "unbounded"


def test_sdp_smallest_eigenvalue_via_trace_one():
    # min <C, X>  s.t.  tr X = 1, X psd: optimum lambda_min(C) = -1 for C = [[1, 2], [2, 1]]
    # variables s = svec(X) = (X00, sqrt2 X01, X11) (Clarabel's triangle, column by column)
    C = np.array([[1.0, 2.0], [2.0, 1.0]])
    q = np.array([C[0, 0], math.sqrt(2.0) * C[0, 1], C[1, 1]])
    A = sp.vstack([sp.csc_matrix([[1.0, 0.0, 1.0]]), -sp.eye(3)], format="csc")
    b = np.array([1.0, 0.0, 0.0, 0.0])
    res = solve_conic(q, A, b, [("zero", 1), ("psd", 2)])
    assert res.status == OPTIMAL
    assert abs(q @ res.x + 1.0) <= TOL
    X = np.array([[res.x[0], res.x[1] / math.sqrt(2)], [res.x[1] / math.sqrt(2), res.x[2]]])
    assert np.allclose(X, 0.5 * np.array([[1.0, -1.0], [-1.0, 1.0]]), atol=1e-5)  # the eigenvector of -1


def test_sdp_infeasible():
    # tr X = -1 with X psd: infeasible
    A = sp.vstack([sp.csc_matrix([[1.0, 0.0, 1.0]]), -sp.eye(3)], format="csc")
    res = solve_conic(np.zeros(3), A, np.array([-1.0, 0.0, 0.0, 0.0]), [("zero", 1), ("psd", 2)])
    assert res.status == "infeasible"


@pytest.mark.parametrize("chordal", [True, False])
def test_max_lmi_known_generalized_eigenvalue(chordal):
    # max mu  s.t.  y1 F1 + y2 F2 - mu F0 psd, 0 <= y <= 1, with F1 = diag(2, 0, 1), F2 = diag(0, 3, 1),
    # F0 = diag(1, 1, 2): at y = (1, 1) the ratios are 2, 3, 1: mu* = 1 (the third diagonal caps it)
    F = [sp.diags([2.0, 0.0, 1.0]), sp.diags([0.0, 3.0, 1.0])]
    res, y, mu, _ = max_lmi(F, sp.diags([1.0, 1.0, 2.0]), sp.eye(2), np.zeros(2), np.ones(2), mu_cap=10.0,
                            chordal=chordal)
    assert res.status == OPTIMAL
    assert abs(mu - 1.0) <= TOL and np.allclose(y, [1.0, 1.0], atol=1e-5)


def test_max_lmi_off_diagonal_scaling():
    # one dense 2x2 LMI: y [[2, 1], [1, 2]] - mu I psd, 0 <= y <= 1: mu* = lambda_min = 1 (tests the sqrt2 rows)
    res, y, mu, _ = max_lmi([sp.csr_matrix([[2.0, 1.0], [1.0, 2.0]])], sp.eye(2), sp.eye(1), np.zeros(1), np.ones(1),
                            mu_cap=10.0, chordal=False)
    assert res.status == OPTIMAL and abs(mu - 1.0) <= TOL and abs(y[0] - 1.0) <= 1e-5
