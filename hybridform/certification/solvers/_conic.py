"""Conic programs for the certifier: LPs and sparse LMIs, solved by Clarabel directly.

Contract
--------
* :func:`solve_conic` is the only place a solver is called; it maps Clarabel's status to
  our own vocabulary (:data:`OPTIMAL`, :data:`INACCURATE`, ...). Callers must treat only
  :data:`OPTIMAL` as a candidate certificate and re-check it independently (
  cvxpy's ``optimal_inaccurate`` and Clarabel's ``AlmostSolved``/iteration limits count as
  "solution present", which is not a proof). Tests monkeypatch this function.
* :func:`max_lp` — ``max t`` s.t. ``A_ub [y; t] ≤ b_ub``, box bounds on y.
* :func:`max_lmi` — ``max μ`` s.t. ``Σ_j y_j F_j − μ F_0 ⪰ 0`` and ``lo ≤ G y ≤ hi``.
  The PSD constraint is one cone over the whole (sparse) matrix; Clarabel's own chordal
  decomposition (Agler/Grone: a matrix with chordal pattern is PSD iff it is a sum of PSD
  matrices supported on the maximal cliques; exact, not a relaxation) splits it into many
  small cones, which is what makes the LMIs on sparse graphs fast. Its options are set
  explicitly (:data:`CLARABEL_OPTIONS`) and recorded with every result. (A hand-written
  decomposition along a minimum-degree chordal extension gave the same margins to 6 digits
  and was slower: 7.0 s against 2.95 s on a 100-robot Laman LMI.)

Nothing here knows about robots; the certifier builds the matrices.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hybridform.certification import _progress

__all__ = ["OPTIMAL", "INACCURATE", "NOT_NEEDED", "ConicResult", "solve_conic", "max_lp", "max_lmi",
           "CLARABEL_OPTIONS"]

OPTIMAL = "optimal"
INACCURATE = "optimal_inaccurate"
NOT_NEEDED = "not_needed"  # closed form or direct evaluation: no solver was called
LMI_TOL = 1e-7

#: Clarabel options set on every solve (the rest are Clarabel's defaults); recorded in results.
CLARABEL_OPTIONS = {
    "verbose": False,
    "chordal_decomposition_enable": True,  # split sparse PSD cones along a chordal extension
    "chordal_decomposition_merge_method": "clique_graph",  # merge small cliques (fewer, larger cones)
    "chordal_decomposition_compact": True,
    "chordal_decomposition_complete_dual": True,  # a full dual matrix, not only the clique blocks
}

_STATUS = {
    "Solved": OPTIMAL,
    "AlmostSolved": INACCURATE,
    "MaxIterations": "iteration_limit",
    "MaxTime": "time_limit",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
    "NumericalError": "numerical_error",
    "InsufficientProgress": "insufficient_progress",
}


@dataclass(frozen=True)
class ConicResult:
    """Solver outcome: ``x`` (None unless a point was returned), our status, wall time [s]."""

    x: np.ndarray | None
    status: str
    time_s: float
    solver: str = "clarabel"
    options: tuple[tuple[str, object], ...] = ()


def _clarabel_version() -> str:
    import clarabel  # loaded with the first solve, not with the certifier

    return getattr(clarabel, "__version__", "?")


def solve_conic(q: np.ndarray, A: sp.csc_matrix, b: np.ndarray, cones: list[tuple[str, int]], *,
                tol: float | None = None, chordal: bool = True) -> ConicResult:
    """``min qᵀx`` s.t. ``A x + s = b``, ``s`` in the product of ``cones``.

    ``cones`` is a list of ``("zero"|"nonneg"|"psd", size)``; a ``psd`` cone of size n takes
    ``n(n+1)/2`` rows: the upper triangle column by column, off-diagonals scaled by √2
    (Clarabel's convention, checked on this machine). ``tol`` sets Clarabel's gap and
    feasibility tolerances (default: Clarabel's 1e-8); ``chordal`` False turns Clarabel's
    chordal decomposition off (one dense cone, the reference in tests).
    """
    import clarabel  # loaded with the first solve, not with the certifier

    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "psd": clarabel.PSDTriangleConeT}
    cl = [kinds[k](n) for k, n in cones if n > 0]
    settings = clarabel.DefaultSettings()
    opts = dict(CLARABEL_OPTIONS, chordal_decomposition_enable=bool(chordal))
    if tol is not None:
        opts.update(tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    for key, value in opts.items():
        setattr(settings, key, value)
    n = len(q)
    P = sp.csc_matrix((n, n))
    t0 = time.perf_counter()
    sol = clarabel.DefaultSolver(P, np.asarray(q, float), sp.csc_matrix(A), np.asarray(b, float), cl, settings).solve()
    dt = time.perf_counter() - t0
    status = _STATUS.get(str(sol.status), str(sol.status).lower())
    x = np.array(sol.x) if sol.x is not None and len(sol.x) == n else None
    return ConicResult(x, status, dt, f"clarabel {_clarabel_version()}", tuple(sorted(opts.items())))


def max_lp(A_ub: sp.spmatrix, b_ub: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[ConicResult, np.ndarray | None, float | None]:
    """``max t`` over ``(y, t)`` s.t. ``A_ub @ [y; t] ≤ b_ub``, ``lo ≤ y ≤ hi``.

    Returns the raw result, ``y`` and ``t`` (None when no point came back).
    """
    _progress.stage(_progress.Stage.SOLVE_LP)
    p = len(lo)
    A_ub = sp.csc_matrix(A_ub)
    eye = sp.eye(p, p + 1, format="csc")
    A = sp.vstack([A_ub, eye, -eye], format="csc")
    b = np.concatenate([b_ub, hi, -lo])
    q = np.zeros(p + 1)
    q[-1] = -1.0
    res = solve_conic(q, A, b, [("nonneg", A.shape[0])])
    if res.x is None:
        return res, None, None
    return res, res.x[:p], float(res.x[-1])


def _svec_index(n: int) -> dict[tuple[int, int], int]:
    """Row of entry (r, c), r ≤ c, in Clarabel's PSD-triangle vector (column by column)."""
    return {(r, c): c * (c + 1) // 2 + r for c in range(n) for r in range(c + 1)}


def max_lmi(F: list[sp.spmatrix], F0: sp.spmatrix, G: sp.spmatrix, lo: np.ndarray, hi: np.ndarray,
            *, mu_cap: float, chordal: bool = True, tie_break: float = 0.0) -> tuple[ConicResult, np.ndarray | None, float | None, dict]:
    """``max μ`` over ``(y, μ)`` s.t. ``Σ_j y_j F_j − μ F_0 ⪰ 0``, ``lo ≤ G y ≤ hi``, ``|μ| ≤ mu_cap``.

    ``F_j`` and ``F_0`` are symmetric n×n. ``chordal`` lets Clarabel decompose the PSD cone
    (off: one dense cone). ``tie_break`` > 0 adds ``tie_break · mean(y)`` to the objective:
    the optimum of μ alone is often a whole face (a few weak edges fix μ, the other gains are
    free), which leaves Clarabel at ``AlmostSolved``. Returns the raw result, ``y``, ``μ`` and
    a dict of structure statistics (``matrix_size``, ``nonzeros`` of the aggregate pattern).
    """
    _progress.stage(_progress.Stage.SOLVE_LMI)
    p = len(F)
    n = F0.shape[0]
    F0 = sp.csc_matrix(F0)
    # congruence by diag(F_0)^(-1/2): same PSD cone and sparsity, unit diagonal in F_0
    d = F0.diagonal()
    sc = sp.diags(np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 1.0))
    F0 = sp.csc_matrix(sc @ F0 @ sc)
    Fs = [sp.csc_matrix(sc @ sp.csc_matrix(f) @ sc) for f in F]
    idx = _svec_index(n)
    m_psd = n * (n + 1) // 2
    rows, cols, vals = [], [], []
    # s = svec(Σ y_j F_j − μ F_0) = b − A x with b = 0: A = [−svec F_j, +svec F_0]
    for j, f in enumerate([*Fs, F0]):
        sign = -1.0 if j < p else 1.0
        fu = sp.triu(f).tocoo()
        for r, c, v in zip(fu.row, fu.col, fu.data):
            rows.append(idx[(int(r), int(c))])
            cols.append(j)
            vals.append(sign * v * (1.0 if r == c else math.sqrt(2.0)))
    A_psd = sp.csc_matrix((vals, (rows, cols)), shape=(m_psd, p + 1))
    G = sp.csc_matrix(G)
    Gy = sp.hstack([G, sp.csc_matrix((G.shape[0], 1))], format="csc")
    emu = sp.csc_matrix(([1.0], ([0], [p])), shape=(1, p + 1))
    A = sp.vstack([Gy, -Gy, emu, -emu, A_psd], format="csc")
    b = np.concatenate([hi, -lo, [mu_cap, mu_cap], np.zeros(m_psd)])
    cones = [("nonneg", 2 * G.shape[0] + 2), ("psd", n)]
    q = np.zeros(p + 1)
    q[p] = -1.0
    q[:p] = -tie_break / max(p, 1)  # optional: among (near-)optimal μ prefer larger y (uniqueness)
    # 1e-7: the normalised LMIs of long strips and random Laman frameworks have F_0 with
    # condition numbers 1e5–1e9 (near-flexes); at 1e-8 Clarabel stops at AlmostSolved. The
    # answer is re-checked by dense generalized eigenvalues anyway.
    res = solve_conic(q, A, b, cones, tol=LMI_TOL, chordal=chordal)
    stats = {"matrix_size": int(n), "nonzeros": int(len(set(rows))), "decomposition": "clarabel" if chordal else "none"}
    if res.x is None:
        return res, None, None, stats
    return res, res.x[:p], float(res.x[p]), stats
