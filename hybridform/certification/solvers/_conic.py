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
  The PSD constraint is split along a chordal extension of the aggregate sparsity pattern
  (Agler/Grone: a matrix with chordal pattern is PSD iff it is a sum of PSD matrices
  supported on the maximal cliques). Many small PSD cones instead of one big one is what
  makes the LMIs on sparse graphs fast: Clarabel's KKT system carries a dense block per
  PSD cone, ``(n(n+1)/2)²`` for an n×n cone. The decomposition is exact (not a relaxation)
  because the extension is chordal.

Nothing here knows about robots; the certifier builds the matrices.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["OPTIMAL", "INACCURATE", "NOT_NEEDED", "ConicResult", "solve_conic", "max_lp", "max_lmi",
           "chordal_cliques"]

OPTIMAL = "optimal"
INACCURATE = "optimal_inaccurate"
NOT_NEEDED = "not_needed"  # closed form or direct evaluation: no solver was called
LMI_TOL = 1e-7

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


def _clarabel_version() -> str:
    import clarabel

    return getattr(clarabel, "__version__", "?")


def solve_conic(q: np.ndarray, A: sp.csc_matrix, b: np.ndarray, cones: list[tuple[str, int]], *,
                tol: float | None = None) -> ConicResult:
    """``min qᵀx`` s.t. ``A x + s = b``, ``s`` in the product of ``cones``.

    ``cones`` is a list of ``("zero"|"nonneg"|"psd", size)``; a ``psd`` cone of size n takes
    ``n(n+1)/2`` rows: the upper triangle column by column, off-diagonals scaled by √2
    (Clarabel's convention, checked on this machine). ``tol`` sets Clarabel's gap and
    feasibility tolerances (default: Clarabel's 1e-8).
    """
    import clarabel

    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "psd": clarabel.PSDTriangleConeT}
    cl = [kinds[k](n) for k, n in cones if n > 0]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    if tol is not None:
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    n = len(q)
    P = sp.csc_matrix((n, n))
    t0 = time.perf_counter()
    sol = clarabel.DefaultSolver(P, np.asarray(q, float), sp.csc_matrix(A), np.asarray(b, float), cl, settings).solve()
    dt = time.perf_counter() - t0
    status = _STATUS.get(str(sol.status), str(sol.status).lower())
    x = np.array(sol.x) if sol.x is not None and len(sol.x) == n else None
    return ConicResult(x, status, dt, f"clarabel {_clarabel_version()}")


def max_lp(A_ub: sp.spmatrix, b_ub: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[ConicResult, np.ndarray | None, float | None]:
    """``max t`` over ``(y, t)`` s.t. ``A_ub @ [y; t] ≤ b_ub``, ``lo ≤ y ≤ hi``.

    Returns the raw result, ``y`` and ``t`` (None when no point came back).
    """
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


# -- chordal decomposition -------------------------------------------------------------
def chordal_cliques(pattern: sp.spmatrix) -> list[np.ndarray]:
    """Maximal cliques of a chordal extension of the symmetric ``pattern`` (n×n).

    Ordering: greedy minimum degree; the elimination game gives the filled graph; each
    vertex with its neighbours at elimination is a clique, and the maximal ones are kept.
    """
    S = sp.csr_matrix(pattern)
    S = ((abs(S) + abs(S.T)) > 0).astype(np.int8).tocsr()
    n = S.shape[0]
    if n == 0:
        return []
    adj = [set() for _ in range(n)]
    rows, cols = S.nonzero()
    for r, c in zip(rows, cols):
        if r != c:
            adj[r].add(c)
    # greedy minimum-degree elimination (ties: lowest index); records each vertex's
    # neighbours at elimination time, which with the vertex form a clique of the fill
    alive = set(range(n))
    later = []
    while alive:
        v = min(alive, key=lambda u: (len(adj[u]), u))
        nb = set(adj[v])
        later.append((v, nb))
        for a in nb:
            adj[a].discard(v)
            adj[a].update(nb - {a})
        alive.discard(v)
        adj[v] = set()
    cliques = [frozenset({v} | nb) for v, nb in later]
    cliques.sort(key=len, reverse=True)
    kept: list[frozenset] = []
    for c in cliques:
        if not any(c <= k for k in kept):
            kept.append(c)
    return [np.array(sorted(c)) for c in kept]


def max_lmi(F: list[sp.spmatrix], F0: sp.spmatrix, G: sp.spmatrix, lo: np.ndarray, hi: np.ndarray,
            *, mu_cap: float, chordal: bool = True, tie_break: float = 0.0) -> tuple[ConicResult, np.ndarray | None, float | None, dict]:
    """``max μ`` over ``(y, μ)`` s.t. ``Σ_j y_j F_j − μ F_0 ⪰ 0``, ``lo ≤ G y ≤ hi``, ``|μ| ≤ mu_cap``.

    ``F_j`` and ``F_0`` are symmetric n×n. ``tie_break`` > 0 adds ``tie_break · mean(y)`` to
    the objective: the optimum of μ alone is often a whole face (a few weak edges fix μ, the
    other gains are free), which leaves Clarabel at ``AlmostSolved``. Returns the raw result, ``y``, ``μ`` and a dict of
    structure statistics (``cliques``, ``largest_clique``).
    """
    p = len(F)
    n = F0.shape[0]
    F0 = sp.csc_matrix(F0)
    # congruence by diag(F_0)^(-1/2): same PSD cone and sparsity, unit diagonal in F_0
    d = F0.diagonal()
    sc = sp.diags(np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 1.0))
    F0 = sp.csc_matrix(sc @ F0 @ sc)
    Fs = [sp.csc_matrix(sc @ sp.csc_matrix(f) @ sc) for f in F]
    pattern = abs(F0)
    for f in Fs:
        pattern = pattern + abs(f)
    pattern = pattern + sp.eye(n)
    cliques = chordal_cliques(pattern) if chordal else [np.arange(n)]
    # entries (r, c), r ≤ c, of the filled pattern, numbered
    entry = {}
    for cl in cliques:
        for bi, c in enumerate(cl):
            for r in cl[:bi + 1]:
                if (r, c) not in entry:
                    entry[(r, c)] = len(entry)
    m_eq = len(entry)
    nz = sum(len(c) * (len(c) + 1) // 2 for c in cliques)
    nvar = p + 1 + nz
    rows, cols, vals = [], [], []
    # Σ_k Z_k[r, c] − Σ_j y_j F_j[r, c] + μ F_0[r, c] = 0
    for j, f in enumerate(Fs):
        fu = sp.triu(f).tocoo()
        for r, c, v in zip(fu.row, fu.col, fu.data):
            rows.append(entry[(r, c)])
            cols.append(j)
            vals.append(-v)
    f0 = sp.triu(F0).tocoo()
    for r, c, v in zip(f0.row, f0.col, f0.data):
        rows.append(entry[(r, c)])
        cols.append(p)
        vals.append(v)
    off = p + 1
    psd_rows = []
    for cl in cliques:
        for bi, c in enumerate(cl):
            for ai, r in enumerate(cl[:bi + 1]):
                k = off + bi * (bi + 1) // 2 + ai
                rows.append(entry[(r, c)])
                cols.append(k)
                vals.append(1.0 if ai == bi else 1.0 / math.sqrt(2.0))
        psd_rows.append(len(cl))
        off += len(cl) * (len(cl) + 1) // 2
    A_eq = sp.csc_matrix((vals, (rows, cols)), shape=(m_eq, nvar))
    G = sp.csc_matrix(G)
    Gy = sp.hstack([G, sp.csc_matrix((G.shape[0], nvar - p))], format="csc")
    emu = sp.csc_matrix(([1.0], ([0], [p])), shape=(1, nvar))
    # PSD slacks: s = z  ⇔  −z + s = 0
    A_psd = sp.hstack([sp.csc_matrix((nz, p + 1)), -sp.eye(nz, format="csc")], format="csc")
    A = sp.vstack([A_eq, Gy, -Gy, emu, -emu, A_psd], format="csc")
    b = np.concatenate([np.zeros(m_eq), hi, -lo, [mu_cap, mu_cap], np.zeros(nz)])
    cones = [("zero", m_eq), ("nonneg", 2 * G.shape[0] + 2)] + [("psd", s) for s in psd_rows]
    q = np.zeros(nvar)
    q[p] = -1.0
    q[:p] = -tie_break / max(p, 1)  # optional: among (near-)optimal μ prefer larger y (uniqueness)
    # 1e-7: the normalised LMIs of long strips and random Laman frameworks have F_0 with
    # condition numbers 1e5–1e9 (near-flexes); at 1e-8 Clarabel stops at AlmostSolved. The
    # answer is re-checked by dense generalized eigenvalues anyway.
    res = solve_conic(q, A, b, cones, tol=LMI_TOL)
    stats = {"cliques": len(cliques), "largest_clique": int(max((len(c) for c in cliques), default=0)),
             "matrix_size": int(n)}
    if res.x is None:
        return res, None, None, stats
    return res, res.x[:p], float(res.x[p]), stats
