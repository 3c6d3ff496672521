"""Every LP and SDP the certifier solves, formulated once, in cvxpy (Clarabel underneath).

Contract
--------
* :func:`solve` is the only place a solver is called: cvxpy compiles the problem and hands
  it to Clarabel with the options of :data:`CLARABEL_OPTIONS` (recorded with every result,
  with the canonicalisation backend), and cvxpy's status is mapped to our vocabulary
  (:data:`OPTIMAL`, :data:`INACCURATE`, ...). Callers must treat only :data:`OPTIMAL` as a
  candidate certificate and re-check it independently (``optimal_inaccurate`` means
  "solution present", which is not a proof). Tests monkeypatch this function.
* :func:`max_lp` — ``max t`` s.t. ``A_ub [y; t] ≤ b_ub``, box bounds on y (the band and
  pointwise levels' gain LPs).
* :func:`max_lmi` — ``max μ`` s.t. ``Σ_j y_j F_j − μ F_0 ⪰ 0`` and ``lo ≤ G y ≤ hi`` (the
  global and local levels). The PSD constraint is one cone over the whole sparse matrix,
  written as one sparse affine map of (y, μ); Clarabel's chordal decomposition
  (Agler/Grone: a matrix with chordal pattern is PSD iff it is a sum of PSD matrices
  supported on the maximal cliques; exact, not a relaxation) splits it into small cones.
* :func:`identity_program` — the Putinar/SOS identities of the band level (the float
  re-check, the gain search and the exact route's search): ``max u_k`` s.t.
  ``Σ_b M_b vec(X_b) + N u = c``, ``X_b ⪰ 0``, ``lo ≤ u ≤ hi``, one row per monomial
  (:class:`Identity`). Its cvxpy problem is **parametrised** (DPP): it is built and compiled
  once per structure (block sizes, sparsity pattern of ``[M | N]``, which bounds are
  finite) and re-solved with new coefficients, so a formation whose edges share a
  neighbourhood shape pays cvxpy's compilation once.

Everything is vectorised: each program is a handful of sparse affine expressions, with no
Python loop over matrix entries in the formulation. Nothing here knows about robots.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from hybridform.certification import _progress

__all__ = ["OPTIMAL", "INACCURATE", "NOT_NEEDED", "LMI_TOL", "CLARABEL_OPTIONS", "CANON_BACKEND", "ConicResult",
           "solve", "max_lp", "max_lmi", "Identity", "IdentitySolution", "identity_program", "solve_identity",
           "gram_triplets", "svec"]

OPTIMAL = "optimal"
INACCURATE = "optimal_inaccurate"
NOT_NEEDED = "not_needed"  # closed form or direct evaluation: no solver was called
#: 1e-7 for the LMIs: the normalised LMIs of long strips and random Laman frameworks have F_0
#: with condition numbers 1e5–1e9 (near-flexes); at 1e-8 Clarabel stops at AlmostSolved. The
#: answer is re-checked by dense generalized eigenvalues anyway.
LMI_TOL = 1e-7

#: Clarabel options set on every solve (the rest are Clarabel's defaults); recorded in results.
CLARABEL_OPTIONS = {
    "verbose": False,
    "chordal_decomposition_enable": True,  # split sparse PSD cones along a chordal extension
    "chordal_decomposition_merge_method": "clique_graph",  # merge small cliques (fewer, larger cones)
    "chordal_decomposition_compact": True,
    "chordal_decomposition_complete_dual": True,  # a full dual matrix, not only the clique blocks
}
#: cvxpy's canonicalisation backend (measured by analysis/bench_sos_builders.py).
CANON_BACKEND = "COO"

_STATUS = {"optimal": OPTIMAL, "optimal_inaccurate": INACCURATE, "user_limit": "iteration_limit"}


@dataclass(frozen=True)
class ConicResult:
    """Solver outcome: our status, wall time [s] (cvxpy's compilation + Clarabel), the solver
    and the options set; ``solve_s`` is Clarabel's own time (None when it did not run)."""

    status: str
    time_s: float
    solver: str = "clarabel"
    options: tuple[tuple[str, object], ...] = ()
    solve_s: float | None = None


def _versions() -> str:
    import clarabel
    import cvxpy as cp

    return f"clarabel {getattr(clarabel, '__version__', '?')} via cvxpy {cp.__version__}"


def solve(prob, *, tol: float | None = None, chordal: bool = True) -> ConicResult:
    """Solve the cvxpy problem ``prob`` with Clarabel; the variables hold the point afterwards.

    ``tol`` sets Clarabel's gap and feasibility tolerances (default: Clarabel's 1e-8);
    ``chordal`` False turns Clarabel's chordal decomposition off (one dense cone).
    """
    import cvxpy as cp  # heavy (≈1 s to import): loaded with the first program

    opts = dict(CLARABEL_OPTIONS, chordal_decomposition_enable=bool(chordal))
    if tol is not None:
        opts.update(tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    recorded = tuple(sorted([*opts.items(), ("canon_backend", CANON_BACKEND)]))
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # "may be inaccurate": the status is read instead
            warnings.simplefilter("ignore", UserWarning)
            # cvxpy reads sparse parameters through `.value` itself (and says it is discouraged)
            warnings.filterwarnings("ignore", "Reading from a sparse CVXPY expression", RuntimeWarning)
            prob.solve(solver=cp.CLARABEL, canon_backend=CANON_BACKEND, **opts)
    except cp.error.SolverError:
        return ConicResult("solver_error", time.perf_counter() - t0, _versions(), recorded)
    dt = time.perf_counter() - t0
    st = getattr(prob, "solver_stats", None)
    return ConicResult(_STATUS.get(prob.status, prob.status), dt, _versions(), recorded,
                       getattr(st, "solve_time", None))


# -- LP -----------------------------------------------------------------------------------
def max_lp(A_ub: sp.spmatrix, b_ub: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[ConicResult, np.ndarray | None, float | None]:
    """``max t`` over ``(y, t)`` s.t. ``A_ub @ [y; t] ≤ b_ub``, ``lo ≤ y ≤ hi``.

    Returns the solver result, ``y`` and ``t`` (None when no point came back).
    """
    import cvxpy as cp

    _progress.stage(_progress.Stage.SOLVE_LP)
    p = len(lo)
    x = cp.Variable(p + 1)
    prob = cp.Problem(cp.Maximize(x[p]), [sp.csr_matrix(A_ub) @ x <= np.asarray(b_ub, float),
                                          x[:p] >= np.asarray(lo, float), x[:p] <= np.asarray(hi, float)])
    res = solve(prob)
    if x.value is None or res.status in ("infeasible", "unbounded", "solver_error"):
        return res, None, None
    xv = np.asarray(x.value, float)
    return res, xv[:p], float(xv[p])


# -- LMI ----------------------------------------------------------------------------------
def max_lmi(F: list[sp.spmatrix], F0: sp.spmatrix, G: sp.spmatrix, lo: np.ndarray, hi: np.ndarray,
            *, mu_cap: float, chordal: bool = True, tie_break: float = 0.0) -> tuple[ConicResult, np.ndarray | None, float | None, dict]:
    """``max μ`` over ``(y, μ)`` s.t. ``Σ_j y_j F_j − μ F_0 ⪰ 0``, ``lo ≤ G y ≤ hi``, ``|μ| ≤ mu_cap``.

    ``F_j`` and ``F_0`` are symmetric n×n. ``chordal`` lets Clarabel decompose the PSD cone
    (off: one dense cone). ``tie_break`` > 0 adds ``tie_break · mean(y)`` to the objective:
    the optimum of μ alone is often a whole face (a few weak edges fix μ, the other gains are
    free), which leaves Clarabel at ``AlmostSolved``. Returns the solver result, ``y``, ``μ``
    and a dict of structure statistics (``matrix_size``, ``nonzeros`` of the aggregate
    pattern's triangle, ``decomposition``).
    """
    import cvxpy as cp

    _progress.stage(_progress.Stage.SOLVE_LMI)
    p = len(F)
    n = F0.shape[0]
    F0 = sp.csc_matrix(F0)
    # congruence by diag(F_0)^(-1/2): same PSD cone and sparsity, unit diagonal in F_0
    d = F0.diagonal()
    sc = sp.diags(np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 1.0))
    mats = [sc @ sp.csc_matrix(f) @ sc for f in F] + [-(sc @ F0 @ sc)]
    # K's column j is vec(F_j) (column-major; the last one −vec F_0): Σ y_j F_j − μ F_0 = mat(K x)
    cols = [sp.csc_matrix(m).reshape((n * n, 1), order="F") for m in mats]
    K = sp.hstack(cols, format="csr")
    K.eliminate_zeros()
    x = cp.Variable(p + 1)
    S = cp.reshape(K @ x, (n, n), order="F")
    G = sp.csr_matrix(G)
    cons = [S >> 0, G @ x[:p] >= np.asarray(lo, float), G @ x[:p] <= np.asarray(hi, float),
            cp.abs(x[p]) <= float(mu_cap)]
    obj = x[p] + (tie_break / max(p, 1)) * cp.sum(x[:p]) if tie_break else x[p]
    prob = cp.Problem(cp.Maximize(obj), cons)
    res = solve(prob, tol=LMI_TOL, chordal=chordal)
    r, c = np.divmod(np.unique(K.nonzero()[0]), n)  # vec index = col·n + row
    stats = {"matrix_size": int(n), "nonzeros": int(np.count_nonzero(c <= r)),
             "decomposition": "clarabel" if chordal else "none"}
    if x.value is None or res.status in ("infeasible", "unbounded", "solver_error"):
        return res, None, None, stats
    xv = np.asarray(x.value, float)
    return res, xv[:p], float(xv[p]), stats


# -- SOS identities -----------------------------------------------------------------------
@dataclass(frozen=True)
class Identity:
    """``max u[objective]`` s.t. ``[M_1 … M_B | N] [vec X_1; …; vec X_B; u] = target``,
    ``X_b ⪰ 0`` (``sizes[b]`` × ``sizes[b]``, vec column-major), ``lo ≤ u ≤ hi`` (±inf: no
    bound). ``rows``, ``cols``, ``vals`` are the triplets of the sparse matrix (duplicates add).

    ``reuse`` (default) compiles a parametrised problem once per structure and re-solves it;
    a program solved once (the joint gain search over all edges) sets it False: cvxpy reads a
    sparse parameter back as a dense matrix on every solve, which only pays for small ones."""

    sizes: tuple[int, ...]
    nu: int
    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    target: np.ndarray
    objective: int
    lo: np.ndarray
    hi: np.ndarray
    reuse: bool = True  # False: a one-off program, built with constant data and not cached

    def matrix(self) -> sp.csr_matrix:
        """``[M | N]`` with duplicates summed (the pattern keeps explicit zeros)."""
        nz = sum(n * n for n in self.sizes) + self.nu
        return sp.csr_matrix((self.vals, (self.rows, self.cols)), shape=(len(self.target), nz))

    def key(self, A: sp.csr_matrix) -> tuple:
        """The structure the compiled problem depends on (not the values), given :meth:`matrix`."""
        return (self.sizes, self.nu, A.shape, self.objective, A.indptr.tobytes(), A.indices.tobytes(),
                np.isfinite(self.lo).tobytes(), np.isfinite(self.hi).tobytes())


@dataclass(frozen=True)
class IdentitySolution:
    """Outcome: the solver result and, when a point came back, the Gram matrices and ``u``."""

    result: ConicResult
    grams: tuple[np.ndarray, ...] | None
    u: np.ndarray | None


@dataclass(frozen=True)
class _Compiled:
    prob: object
    Xs: tuple
    u: object
    vals: object
    target: object
    lo: object
    hi: object
    lock: object = field(default_factory=threading.Lock)  # values set + solve + read: one caller at a time


_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 256
_CACHE_LOCK = threading.Lock()


def _lookup(idn: Identity) -> tuple[_Compiled, sp.csr_matrix]:
    A = idn.matrix()
    if not idn.reuse:
        return _build(idn, A, constant=True), A
    key = idn.key(A)
    with _CACHE_LOCK:
        comp = _CACHE.get(key)
        if comp is not None:
            _CACHE.move_to_end(key)
            return comp, A
    comp = _build(idn, A)
    with _CACHE_LOCK:
        comp = _CACHE.setdefault(key, comp)
        if len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return comp, A


def _set_values(comp: _Compiled, idn: Identity, A: sp.csr_matrix) -> None:
    if comp.vals is None:  # constant data (reuse False)
        return
    comp.vals.value_sparse = A.tocoo()
    comp.target.value = np.asarray(idn.target, float)
    if comp.lo is not None:
        comp.lo.value = idn.lo[np.isfinite(idn.lo)]
    if comp.hi is not None:
        comp.hi.value = idn.hi[np.isfinite(idn.hi)]


def identity_program(idn: Identity) -> _Compiled:
    """The parametrised cvxpy problem of ``idn``'s structure (built once, cached), with
    ``idn``'s values set. ``[M | N]`` is one sparse :class:`cvxpy.Parameter` with the
    identity's sparsity pattern, so compiling it costs about as much as compiling the
    constant matrix (measured in analysis/bench_sos_builders.py) and a re-solve only
    substitutes the values. (Not for concurrent use: :func:`solve_identity` is.)"""
    comp, A = _lookup(idn)
    _set_values(comp, idn, A)
    return comp


def _build(idn: Identity, A: sp.csr_matrix, constant: bool = False) -> _Compiled:
    import cvxpy as cp

    Xs = tuple(cp.Variable((n, n), PSD=True) for n in idn.sizes)
    u = cp.Variable(idn.nu)
    z = cp.hstack([*(cp.vec(X, order="F") for X in Xs), u])
    flo, fhi = np.flatnonzero(np.isfinite(idn.lo)), np.flatnonzero(np.isfinite(idn.hi))
    if constant:
        cons = [A @ z == np.asarray(idn.target, float)]
        if flo.size:
            cons.append(u[flo] >= idn.lo[flo])
        if fhi.size:
            cons.append(u[fhi] <= idn.hi[fhi])
        return _Compiled(cp.Problem(cp.Maximize(u[idn.objective]), cons), Xs, u, None, None, None, None)
    pat = A.tocoo()
    v = cp.Parameter(A.shape, sparsity=(pat.row, pat.col))
    c = cp.Parameter(A.shape[0])
    cons = [v @ z == c]
    lo = hi = None
    if flo.size:
        lo = cp.Parameter(flo.size)
        cons.append(u[flo] >= lo)
    if fhi.size:
        hi = cp.Parameter(fhi.size)
        cons.append(u[fhi] <= hi)
    prob = cp.Problem(cp.Maximize(u[idn.objective]), cons)
    return _Compiled(prob, Xs, u, v, c, lo, hi)


def solve_identity(idn: Identity) -> IdentitySolution:
    """Solve ``idn`` (its cached problem with ``idn``'s values, then :func:`solve`); safe to
    call from several threads (one solve per compiled problem at a time)."""
    comp, A = _lookup(idn)
    with comp.lock:
        _set_values(comp, idn, A)
        res = solve(comp.prob)
        if comp.u.value is None or any(X.value is None for X in comp.Xs) \
                or res.status in ("infeasible", "unbounded", "solver_error"):
            return IdentitySolution(res, None, None)
        grams = tuple(0.5 * (np.asarray(X.value, float) + np.asarray(X.value, float).T) for X in comp.Xs)
        return IdentitySolution(res, grams, np.asarray(comp.u.value, float))


def gram_triplets(blocks, monos: dict, conv=float):
    """Triplets ``(rows, cols, vals)`` of ``Σ_b m_bᵀ X_b m_b · h_b`` over ``[vec X_1; …]``.

    ``blocks``: pairs ``(basis, mult)``: the monomial basis (exponent tuples) and the
    multiplier ``h_b`` ({exponent tuple: coefficient}, converted by ``conv``). ``monos`` maps
    a monomial to its row and is extended with new monomials. Returns the triplets, a mask of
    the triplets that come from diagonal entries, the block sizes and the length of
    ``[vec X_1; …]``.
    """
    monos_in, cols, vals, diag, sizes = [], [], [], [], []
    off = 0
    for basis, mult in blocks:  # one pass per block and multiplier term, the entries as arrays
        n = len(basis)
        B = np.asarray(basis, dtype=np.int64)  # (n, nv)
        pair = (B[:, None, :] + B[None, :, :]).reshape(n * n, -1)  # entry (a, c) at a·n + c
        a_idx, c_idx = np.divmod(np.arange(n * n), n)
        col = off + c_idx * n + a_idx  # vec(X) column-major: (a, c) at c·n + a
        for ge, gv in mult.items():
            monos_in.append(pair + np.asarray(ge, np.int64))
            cols.append(col)
            vals.append(np.full(n * n, conv(gv)))
            diag.append(a_idx == c_idx)
        sizes.append(n)
        off += n * n

    def cat(xs, dt):
        return np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)

    if not monos_in:
        return np.zeros(0, np.int64), cat(cols, np.int64), cat(vals, float), cat(diag, bool), tuple(sizes), off
    # rows: the known monomials keep theirs, new ones are numbered in order of first appearance
    known = np.array(list(monos), dtype=np.int64).reshape(len(monos), -1)
    allm = np.vstack([known, *monos_in])
    uniq, first, inv = np.unique(allm, axis=0, return_index=True, return_inverse=True)
    rank = np.empty(len(uniq), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(uniq))
    new = np.flatnonzero(rank >= len(monos))
    for u in new[np.argsort(rank[new])]:  # one step per new monomial (not per entry), in row order
        monos[tuple(int(e) for e in uniq[u])] = int(rank[u])
    rows = rank[inv.ravel()[len(known):]]
    return rows, cat(cols, np.int64), cat(vals, float), cat(diag, bool), tuple(sizes), off


def svec(X: np.ndarray) -> np.ndarray:
    """Upper triangle of symmetric ``X`` column by column, off-diagonals times √2 (Clarabel's
    PSD-triangle convention, in which the exact route's candidates are stored)."""
    c, r = np.tril_indices(X.shape[0])
    return X[r, c] * np.where(r == c, 1.0, np.sqrt(2.0))
