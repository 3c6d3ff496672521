"""The four certificate levels (see :mod:`hybridform.certification._certifier` for the claims).

Each level: (1) fixed gains are evaluated directly, or gains are searched by an LP/LMI
(:mod:`hybridform.certification.solvers._conic`); (2) an independent floating-point re-check recomputes the
margin by another route (CasADi AD, dense eigenvalues, interval branch-and-bound);
(3) failing gains get a counterexample configuration, confirmed with the CasADi functions
of :mod:`hybridform.symbolic` at the real range δ.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from hybridform.certification import _exact, _progress
from hybridform.certification._certificate import Check, Level, SolverInfo
from hybridform.certification._witness import (
    _band_counterexample,
    _components,
    _confirm_total,
    _equilibrium_counterexample,
    _eval,
    _fidx,
    _neighbours,
    _realise_tree,
    _search,
    confirm,
)
from hybridform.certification.solvers import _conic
from hybridform.certification.solvers._conic import NOT_NEEDED, OPTIMAL
from hybridform.certification.solvers._interval import prove_edge
from hybridform.certification.solvers._sos import band_sos
from hybridform.certification.solvers._sos_search import search_band_sos
from hybridform.model import geometry

__all__ = ["pointwise", "global_", "band", "local", "connectivity", "confirm"]

band_sos = _progress.staged(_progress.Stage.SOS, band_sos)  # reports the stage; the solver is unchanged


_UNIFORM = ("closed form: with one gain bound for all, the margin is at most (gamma_ie + gamma_ke)/2 <= max gain "
            "(test vector on one edge) and uniform maximal gains attain it; verify directed gains with pair_gains")


def _lmi_check(stats):
    return Check("lmi_structure", None, float(stats["matrix_size"]),
                 f"one PSD constraint of size {stats['matrix_size']} ({stats['nonzeros']} structurally nonzero entries "
                 f"of its triangle), decomposed by {stats['decomposition']} chordal decomposition")


def _solver(res) -> object:
    return SolverInfo(res.solver, res.status, res.time_s, res.options)


def _no_solver(what: str):
    return SolverInfo(f"none ({what})", NOT_NEEDED, 0.0)


def _ok(status: str) -> bool:
    return status in (OPTIMAL, NOT_NEEDED)


def _status_reason(status: str) -> str:
    return (f"solver status {status!r} is not 'optimal': a solution may be present but it is not a proof, "
            "so nothing is certified")


# -- pointwise ----------------------------------------------------------------------------
def pointwise(ctx, x):
    g = ctx.graph
    rho = g.lengths(x)
    sensed = rho <= ctx.delta
    G = g.grads(x)
    n2 = np.sum(G * G, axis=1)
    active = sensed & (n2 > 1e-24 * max(float(n2.max()), 1e-300))
    free = sensed[g.var_edge()]
    conf = tuple(map(tuple, x.tolist()))
    checks = [Check("sensed_edges", None, float(sensed.sum()),
                    "out of range (no gain): " + (", ".join(f"{i + 1}-{k + 1}" for (i, k), s in zip(g.edges, sensed) if not s) or "none"))]
    if not active.any():
        return ctx.base(Level.POINTWISE, certified=False, margin=None, gains=g.gain_list(np.zeros(g.V)) if ctx.gains is None else g.gain_list(ctx.gains),
                        reason="no sensed edge has a non-zero gradient here (all at rest or out of range): nothing can decrease",
                        solver=_no_solver("nothing to solve"), checks=checks, configuration=conf)
    A = g.dwdt_matrix(G).tocsr()
    lp_margin = None
    if ctx.gains is None:
        rows = sp.diags(1.0 / n2[active]) @ A[np.flatnonzero(active)]
        A_ub = sp.hstack([rows, np.ones((rows.shape[0], 1))])
        lo = np.where(free, ctx.lo, 0.0)
        hi = np.where(free, ctx.hi_vec, 0.0)
        res, y, lp_margin = _conic.max_lp(A_ub, np.zeros(rows.shape[0]), lo, hi)
        solver = _solver(res)
        if y is None:
            return ctx.base(Level.POINTWISE, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
                            solver=solver, checks=checks, configuration=conf)
        gvec = np.clip(y, lo, hi)
    else:
        gvec = ctx.gains
        solver = _no_solver("direct evaluation of fixed gains")
    geff = gvec * free
    dwdt, dW, _ = _eval(ctx, x, gvec)
    n2c = np.sum(dW * dW, axis=1)
    per_edge = np.full(g.E, np.inf)
    per_edge[active] = -dwdt[active] / n2c[active]
    margin = float(per_edge.min())
    mine = A @ geff
    scale = np.abs(A) @ np.abs(geff) + 1e-300
    cons = float(np.max(np.abs(mine - dwdt) / scale))
    checks.append(Check("numpy_vs_casadi_dWdt", cons < 1e-9, cons,
                        "max |A(x) gamma - dWdt_AD| / sum|terms|: the LP's coefficients against CasADi AD (tol 1e-9)"))
    if lp_margin is not None:
        checks.append(Check("lp_margin", None, lp_margin, "solver's margin; the certificate uses the re-checked one"))
    certified = _ok(solver.status) and margin > ctx.floor(gvec) and cons < 1e-9
    bad = [f"{i + 1}-{k + 1}" for (i, k), m in zip(g.edges, per_edge) if m <= 0]
    if certified:
        reason = f"every sensed edge decreases: dW_e/dt <= -{margin:.4g}*|g_e|^2 (re-checked with CasADi)"
    elif not _ok(solver.status):
        reason = _status_reason(solver.status)
    elif bad:
        reason = ("no gains within the bounds" if ctx.gains is None else "these gains do not") + \
            f" make every sensed edge decrease here; non-decreasing: {', '.join(bad)}"
    else:
        reason = f"margin {margin:.3g} is not above the floor {ctx.floor(gvec):.3g}"
    return ctx.base(Level.POINTWISE, certified=certified, margin=margin, gains=g.gain_list(geff), reason=reason,
                    solver=solver, checks=checks, configuration=conf,
                    counterexample=conf if (bad and not certified) else None)


# -- global -------------------------------------------------------------------------------
def global_(ctx):
    g = ctx.graph
    B = g.incidence().toarray()
    terms = g.sym_q_terms()
    BtB = B.T @ B
    rank = np.linalg.matrix_rank(B)
    cyc = g.E - rank
    checks = [Check("cycle_space_dim", None, float(cyc), "E - rank B: independent cycles of the formation graph")]
    in_face, mu_re, face_res = True, None, 0.0
    extra, why = "", ""
    if cyc == 0:
        checks.append(Check("gain_set", None, float(g.V), "tree: B^T B is positive definite, the LMI's gain set is full-dimensional"))
        if ctx.gains is None and ctx.uniform:
            gvec, solver = np.full(g.V, ctx.hi), _no_solver(_UNIFORM)
        elif ctx.gains is None:
            res, y, _, st = _conic.max_lmi(terms, sp.csr_matrix(BtB), sp.eye(g.V), np.full(g.V, ctx.lo), ctx.hi_vec,
                                           mu_cap=10.0 * ctx.hi * max(g.E, 1))
            solver = _solver(res)
            checks.append(_lmi_check(st))
            if y is None:
                return _global_fail(ctx, solver, checks)
            gvec = np.clip(y, ctx.lo, ctx.hi_vec)
        else:
            gvec, solver = ctx.gains, _no_solver("eigenvalues of fixed gains")
        M = g.sym_q(gvec, terms)
        mu_re = float(sla.eigh(M, BtB, eigvals_only=True)[0])
    else:
        Z = g.cycle_basis()  # sparse (E, cyc), entries ±1
        lam, vec = np.linalg.eigh(BtB)
        keep = lam > 1e-9 * lam.max()
        Wn = vec[:, keep] @ np.diag(lam[keep] ** -0.5)  # orthonormal range(Bᵀ), scaled: Wnᵀ BᵀB Wn = I
        A_face = sp.hstack([sp.csr_matrix((S @ Z).reshape(-1, 1)) for S in terms]).tocsc()
        gram = (A_face.T @ A_face).toarray()
        lg, vg = np.linalg.eigh(gram)
        P = vg[:, lg <= 1e-10 * max(lg.max(), 1e-300)]
        Nw = g.nodewise_basis()
        resid = np.linalg.norm(Nw - P @ (P.T @ Nw)) / max(np.linalg.norm(Nw), 1e-300)
        collapse = P.shape[1] == Nw.shape[1] and resid < 1e-8
        why = (f"every cycle vector z (Bz = 0) gives z^T Q(gamma) z = 0 for all gains, so sym Q(gamma) >= mu B^T B forces "
               f"sym Q(gamma) z = 0: {A_face.shape[0]} linear conditions on the {g.V} directed gains leave a "
               f"{P.shape[1]}-dimensional face")
        if collapse:
            extra = ("; on this graph that face is exactly the node-wise gains gamma_ij = c_i (each robot one gain for "
                     "all its neighbours): per-pair directed gains cannot be certified at this level")
        checks.append(Check("face_dim", None, float(P.shape[1]), why + extra))
        checks.append(Check("nodewise_collapse", collapse, float(Nw.shape[1]), "dimension of the node-wise gain space"))
        if ctx.gains is None:
            if collapse or ctx.uniform:
                # node-wise D = diag(c): lambda_min of D on 1-perp grows with every c_i, so c_i = its upper bound
                gvec = ctx.hi_vec.copy()
                solver = _no_solver(_UNIFORM if ctx.uniform else "closed form: node-wise gains at their upper bounds")
            else:
                gvec, solver = _face_search(ctx, terms, Wn, checks)
                if gvec is None:
                    return _global_fail(ctx, solver, checks)
        else:
            gvec, solver = ctx.gains, _no_solver("eigenvalues of fixed gains")
        # the face condition is decided exactly: a float tolerance certified gains 3e-11 off
        # the face, and those make W_tot grow next to equilibria of W_tot (g_e in the cycle space)
        _progress.stage(_progress.Stage.EXACT)
        nnz, face_res = _exact.face_residual(g, gvec, Z)
        in_face = nnz == 0
        checks.append(Check("in_face", in_face, face_res,
                            "sym Q(gamma) Z = 0 decided in exact rational arithmetic on the gains' float values: "
                            + ("every entry is exactly 0" if in_face else
                               f"{nnz} nonzero entries, largest |entry| {face_res:.3g}")))
        M = g.sym_q(gvec, terms)
        mu_re = float(np.linalg.eigvalsh(Wn.T @ M @ Wn)[0]) if in_face else None
    cons = _consistency(ctx, gvec, terms)
    checks.append(cons)
    margin, exact = _exact_margin(ctx, gvec, mu_re) if (in_face and mu_re is not None and mu_re > ctx.floor(gvec)) \
        else (mu_re, None)
    if exact is not None:
        checks.append(exact)
    certified = bool(_ok(solver.status) and in_face and margin is not None and margin > ctx.floor(gvec) and cons.passed
                     and (exact is None or exact.passed is not False))
    cx = None
    if certified:
        reason = f"dW_tot/dt <= -{margin:.4g}*|grad W_tot|^2 for every state with the edges in range" + extra
        if exact is not None and exact.passed is None:
            reason += " (margin from float eigenvalues: too large for the exact factorisation)"
    elif not _ok(solver.status):
        reason = _status_reason(solver.status)
    else:
        if not in_face:
            reason = ("sym Q(gamma) does not vanish exactly on the cycle space, so no mu > 0 exists for these gains "
                      f"(largest entry of sym Q(gamma) Z: {face_res:.3g}); near an equilibrium of W_tot where the edge "
                      "gradients lie in the cycle space, W_tot grows: " + why + extra)
        elif exact is not None and exact.passed is False:
            reason = (f"float eigenvalues give margin {mu_re:.4g}, but the exact factorisation does not confirm "
                      "any margin above the floor")
        else:
            reason = f"normalised LMI margin {mu_re:.4g} is not positive" + extra
        cx = _global_counterexample(ctx, gvec, terms, BtB, cyc)
        reason += ("; counterexample: W_tot grows at the given positions" if cx is not None else
                   "; no realisable counterexample found (the LMI treats gradients as free, which is conservative on cycles)")
    return ctx.base(Level.GLOBAL, certified=certified, margin=margin, gains=g.gain_list(gvec), reason=reason,
                    solver=solver, checks=checks, counterexample=cx)


def _global_fail(ctx, solver, checks):
    return ctx.base(Level.GLOBAL, certified=False, margin=None, gains=(), reason=_status_reason(solver.status),
                    solver=solver, checks=checks)


def _face_search(ctx, terms, Wn, checks):
    """max mu over gains on the face, parametrised exactly (RREF) so the result lies on it exactly.

    The solver works on the free gains; they are rounded to multiples of 2^-40 and the
    pivot gains recomputed from them in exact arithmetic. Bounds are tightened by a relative
    1e-6 so the rounding cannot leave them; gains whose exact pivots are not floats or leave
    the bounds are reported, never clipped (clipping would leave the face).
    """
    g = ctx.graph
    piv, free, R = _exact.face_basis(g)
    P = np.zeros((g.V, len(free)))
    for b, v in enumerate(free):
        P[v, b] = 1.0
    for a, v in enumerate(piv):
        for b in range(len(free)):
            P[v, b] = -_exact.to_float(R[a][b])
    F = []
    for j in range(P.shape[1]):
        Mj = sum(P[v, j] * terms[v] for v in range(g.V) if P[v, j] != 0.0)
        F.append(sp.csr_matrix(Wn.T @ (Mj @ Wn)))
    lo = np.full(g.V, ctx.lo) * (1 + 1e-6)
    hi = ctx.hi_vec * (1 - 1e-6)
    res, y, _, _ = _conic.max_lmi(F, sp.eye(Wn.shape[1]), sp.csr_matrix(P), lo, hi,
                                  mu_cap=10.0 * ctx.hi * g.E, chordal=False)
    solver = _solver(res)
    if y is None:
        return None, solver
    gvec = _exact.face_point(piv, free, R, y, g.V)
    bad = np.flatnonzero((gvec < ctx.lo) | (gvec > ctx.hi_vec))
    checks.append(Check("face_point_bounds", bad.size == 0, float(bad.size),
                        "gains rebuilt exactly on the face from the solver's free gains (rounded to 2^-40) that "
                        "leave the gain bounds"))
    return gvec, solver


def _exact_margin(ctx, gvec, mu):
    """The largest of mu·(1 − 1e-10), mu·(1 − 1e-6) for which sym Q − m BᵀB ⪰ 0 holds exactly."""
    _progress.stage(_progress.Stage.EXACT)
    g = ctx.graph
    for rel in (1e-10, 1e-6):
        m = float(mu * (1.0 - rel))
        ok, how = _exact.global_margin_holds(g, gvec, m)
        if ok is None:
            return mu, Check("margin_exact", None, mu, how + "; the margin is the float eigenvalue")
        if ok:
            return m, Check("margin_exact", True, m, f"sym Q(gamma) - m B^T B >= 0 proven at m = {m!r}: " + how)
    return mu, Check("margin_exact", False, mu, f"not proven at m = mu*(1 - 1e-6) (mu = {mu!r}): " + how)


def _consistency(ctx, gvec, terms):
    """−gᵀ(sym Q ⊗ I)g against Σ_e dW_e/dt from CasADi at three random in-range states (small N only)."""
    g = ctx.graph
    if g.n > 40:
        return Check("numpy_vs_casadi_dWtot", True, None, "skipped for N > 40 (tested in the suite)")
    rng = np.random.default_rng(ctx.seed)
    M = g.sym_q(gvec, terms)
    worst = 0.0
    for _ in range(3):
        x = rng.normal(scale=ctx.delta, size=(g.n, 2))
        gr = g.grads(x)
        mine = -float(np.sum(gr * (M @ gr)))
        ad = float(np.sum(_eval(ctx, x, gvec, delta=1e12)[0]))
        worst = max(worst, abs(mine - ad) / (abs(ad) + np.sum(np.abs(M)) * np.sum(gr * gr) * 1e-3 + 1e-300))
    return Check("numpy_vs_casadi_dWtot", worst < 1e-9, worst,
                 "-g^T (sym Q kron I) g against the CasADi sum of dW_e/dt at 3 random states (rel tol 1e-9)")


def _global_counterexample(ctx, gvec, terms, BtB, cyc):
    g = ctx.graph
    M = g.sym_q(gvec, terms)
    if cyc == 0:
        w, V = sla.eigh(M, BtB)
        v = V[:, 0]
        if w[0] < 0:
            # g_e = v_e (1, 0), scaled so each edge length lies in (Δ, δ]
            cap = np.array([8 * t * (((d + ctx.delta) / 2) ** 2 - d * d) * (d + ctx.delta) / 2 for t, d in zip(g.tau, g.dist)])
            s = float(np.min(cap / np.maximum(np.abs(v), 1e-300)))
            if np.all(g.dist < ctx.delta):
                x = _realise_tree(ctx, np.outer(v * s, [1.0, 0.0]))
                if x is not None and _confirm_total(ctx, gvec, x):
                    return tuple(map(tuple, x.tolist()))
    if cyc > 0:
        cx = _equilibrium_counterexample(ctx, gvec)
        if cx is not None:
            return cx
    return _search(ctx, gvec, "total", None)


# -- band ---------------------------------------------------------------------------------
def band(ctx, *, sos: bool, sos_search: bool = False):
    _progress.expect_edges(ctx.graph.E)
    g = ctx.graph
    a, Alpha, lens = g.band_coefficients(ctx.delta, ctx.band)
    Ssum = sp.csr_matrix((np.ones(g.V), (g.var_edge(), np.arange(g.V))), shape=(g.E, g.V))
    checks = [Check("lens_bounds", None, float(sum(lens)), "neighbour terms bounded over the lens (adjacent to both ends)")]
    bad = np.flatnonzero(a <= 0)
    if bad.size:
        names = ", ".join(f"{g.edges[e][0] + 1}-{g.edges[e][1] + 1} (Delta {g.dist[e]:g})" for e in bad)
        gl = g.gain_list(ctx.gains if ctx.gains is not None else np.zeros(g.V))
        return ctx.base(Level.BAND, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
                        reason=f"desired length at or above the band's lower end delta - band = {ctx.delta - ctx.band:g} for "
                               f"{names}: the edge rests inside the band, so W_e cannot strictly decrease there")
    rows = (sp.diags(1.0 / a) @ (Alpha - sp.diags(a) @ Ssum)).tocsr()  # (Alpha γ − a S γ)/a ≤ −m
    lp_margin = None
    if ctx.gains is None:
        A_ub = sp.hstack([rows, np.ones((g.E, 1))])
        res, y, lp_margin = _conic.max_lp(A_ub, np.zeros(g.E), np.full(g.V, ctx.lo), ctx.hi_vec)
        solver = _solver(res)
        if y is None:
            return ctx.base(Level.BAND, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
                            solver=solver, checks=checks)
        gvec = np.clip(y, ctx.lo, ctx.hi_vec)
    else:
        gvec, solver = ctx.gains, _no_solver("closed-form bounds of fixed gains")
    per_edge = -(rows @ gvec)
    margin = float(per_edge.min())
    if lp_margin is not None:
        checks.append(Check("lp_margin", None, lp_margin, "solver's margin; re-evaluated in floats below"))
    lp_ok = _ok(solver.status) and margin > ctx.floor(gvec)
    if sos_search and not lp_ok and _ok(solver.status):
        exact = _band_exact(ctx, a, gvec, solver, sos, checks)
        if exact is not None:
            return exact
    # independent re-check: interval branch-and-bound on the exact edge-local expression.
    # When the closed-form bounds already fail, the verdict is "not certified" whatever
    # the re-check says; then only the worst edge is bounded (for its witness).
    todo = range(g.E) if lp_ok or not _ok(solver.status) else [int(np.argmin(per_edge))]
    proofs = {}
    for e in todo:
        S, nbs, _ = _neighbours(ctx, gvec, e)
        proofs[e] = prove_edge(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band)
    nproved = sum(p.proved for p in proofs.values())
    worst = max(p.upper for p in proofs.values())
    checks.append(Check("interval_bnb", nproved == g.E, worst,
                        f"{nproved}/{len(proofs)} edges proved" + ("" if len(proofs) == g.E else
                        " (only the edge with the worst closed-form bound was bounded: the bounds already fail)") +
                        ": max over those edges of the outward-rounded upper bound of dW_e/dt/|g_e| on the band "
                        "(must be < 0)"))
    if sos:
        srs = []
        for e in range(g.E):
            S, nbs, _ = _neighbours(ctx, gvec, e)
            srs.append(band_sos(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band))
        ok = all(r.proved for r in srs)
        ub = max((r.upper_safe for r in srs if r.upper_safe is not None), default=None)
        checks.append(Check("sos_putinar", ok, ub,
                            f"{sum(r.proved for r in srs)}/{g.E} edges proved by a degree-4 Putinar certificate "
                            f"(cvxpy + Clarabel, statuses {sorted({r.status for r in srs})}, "
                            f"{sum(r.time_s for r in srs):.2f} s); value = max safe upper bound"))
    certified = bool(lp_ok and nproved == g.E)
    cx = None
    if certified:
        reason = (f"every edge shrinks in the band: dW_e/dt <= -{margin:.4g}*a_e*|g_e| (closed-form bounds), "
                  "confirmed by interval branch-and-bound")
    elif not _ok(solver.status):
        reason = _status_reason(solver.status)
    else:
        e = int(np.argmin(per_edge)) if not lp_ok else max(proofs, key=lambda k: proofs[k].upper)
        i, j = g.edges[e]
        reason = (f"edge {i + 1}-{j + 1}: bound margin {per_edge[e]:.4g}" +
                  ("" if proofs[e].proved else f", interval upper bound {proofs[e].upper:.4g} not < 0"))
        if lp_ok and nproved < g.E:
            reason += " (the closed-form bounds pass but the branch-and-bound could not confirm within its budget)"
        elif ctx.gains is None and margin <= 0:
            tree = g.E == g.n - len(_components(g))
            reason += ("; the LP is exact on trees, so no gains within the bounds satisfy the band condition" if tree else
                       "; these are the LP's best gains — the LP is conservative on graphs with cycles, so other gains "
                       "might still pass (verify them with pair_gains)")
        cx = _band_counterexample(ctx, gvec, e, proofs[e])
        reason += ("; counterexample: that edge grows at the given positions" if cx is not None
                   else "; no realisable counterexample found")
    return ctx.base(Level.BAND, certified=certified, margin=margin, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=checks, counterexample=cx)


def _band_exact(ctx, a, gvec_lp, lp_solver, sos, checks):
    """The closed-form bounds failed: decide the band claim edge by edge without them.

    Candidates: for a search, the gains of one joint SOS program
    (:mod:`~hybridform.certification.solvers._sos_search`, only if its status is
    ``optimal``), then the LP's gains; for fixed gains, the gains. The first candidate
    bounded below zero on every edge by interval branch-and-bound (and, for a search or with
    ``sos``, by the float-checked SOS bound at fixed gains) is certified, with margin ``min_e −upper_e / a_e``
    from the interval bounds, so a re-check of those gains without any solver reproduces
    verdict and margin. Returns ``None`` when no candidate passes (the caller then reports the
    closed-form failure); a search appends what it tried to ``checks``.
    """
    g = ctx.graph
    cands = []
    if ctx.gains is None:
        res = search_band_sos(g, ctx.delta, ctx.band, a, np.full(g.V, ctx.lo), ctx.hi_vec)
        ok = res.status == OPTIMAL and res.gains is not None and res.margin > ctx.floor(res.gains)
        checks.append(Check("sos_search", ok, res.margin,
                            f"joint SOS gain search over {g.E} edges (degree-4 Putinar, Gram size {res.size}, cvxpy + "
                            f"Clarabel, {res.time_s:.2f} s): status {res.status!r}; value = the program's common margin "
                            "(not trusted: its gains are re-checked edge by edge)"))
        if ok:
            cands.append((res.gains, SolverInfo("cvxpy+clarabel (joint SOS gain search)", res.status, res.time_s),
                          "gains from the joint SOS search"))
        cands.append((gvec_lp, lp_solver, "the LP's gains"))
    else:
        cands.append((ctx.gains, _no_solver("interval branch-and-bound of fixed gains"), "the given gains"))
    # searched gains always get the fixed-gain SOS re-check too (the program's status is not trusted);
    # fixed gains only when asked (a re-check of a file runs without solvers)
    for gvec, solver, src in cands:
        cert = _band_exact_gains(ctx, a, gvec, sos or ctx.gains is None, checks, solver, src)
        if cert is not None:
            return cert
    return None


def _band_exact_gains(ctx, a, gvec, sos, checks, solver, src):
    g = ctx.graph
    proofs = []
    for e in range(g.E):
        S, nbs, _ = _neighbours(ctx, gvec, e)
        p = prove_edge(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band)
        if not p.proved:
            return None
        proofs.append(p)
    margin = float(min(-p.upper / a[e] for e, p in enumerate(proofs)))
    if margin <= ctx.floor(gvec):
        return None
    out = list(checks)
    out.append(Check("interval_bnb", True, max(p.upper for p in proofs),
                     f"{g.E}/{g.E} edges proved: max over the edges of the outward-rounded upper bound of dW_e/dt/|g_e| "
                     "on the band (must be < 0); the closed-form bounds fail at these gains, so the margin is taken "
                     "from these bounds"))
    if sos:
        srs = []
        for e in range(g.E):
            S, nbs, _ = _neighbours(ctx, gvec, e)
            srs.append(band_sos(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band))
        sok = all(r.proved for r in srs)
        ub = max((r.upper_safe for r in srs if r.upper_safe is not None), default=None)
        out.append(Check("sos_putinar", sok, ub,
                         f"{sum(r.proved for r in srs)}/{g.E} edges proved by a degree-4 Putinar certificate at fixed "
                         f"gains (cvxpy + Clarabel, statuses {sorted({r.status for r in srs})}, "
                         f"{sum(r.time_s for r in srs):.2f} s); value = max safe upper bound"))
        if not sok:
            return None
    reason = (f"every edge shrinks in the band: dW_e/dt <= -{margin:.4g}*a_e*|g_e| (interval branch-and-bound on every "
              "edge" + (", confirmed by SOS at fixed gains" if sos else "") + f"; {src}; the closed-form bounds alone "
              "do not show it)")
    return ctx.base(Level.BAND, certified=True, margin=margin, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=out)


# -- local --------------------------------------------------------------------------------
def local(ctx):
    g = ctx.graph
    f = ctx.model.formation(ctx.name)
    xs = np.asarray(f.shape, float) if f.shape is not None else geometry.realise(g.n, f.pairs, f.distances).points
    rig = geometry.rigidity(xs, list(g.edges))
    checks = [Check("rigidity", rig.rigid, float(rig.rank), rig.explain())]
    gl = g.gain_list(ctx.gains if ctx.gains is not None else np.zeros(g.V))
    # strictly inside: an edge with Delta_e = delta leaves the range arbitrarily close to the
    # target (stretched past delta it is no longer sensed, and W_tot can grow there)
    far = [e for e in range(g.E) if g.dist[e] >= ctx.delta]
    if not rig.rigid or far:
        why = rig.explain() if not rig.rigid else (
            "the desired distance of " + ", ".join(f"{g.edges[e][0] + 1}-{g.edges[e][1] + 1} ({g.dist[e]:g})" for e in far)
            + f" is not strictly below delta = {ctx.delta:g}: arbitrarily close to the target such an edge can be "
            "stretched out of range, stop being sensed and W_tot can grow; fix: a range above the longest desired distance")
        return ctx.base(Level.LOCAL, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
                        reason=f"no local certificate: {why}", configuration=tuple(map(tuple, xs.tolist())))
    fns = ctx.functions()
    fi = _fidx(ctx)
    X = ca.SX.sym("x", g.n, 2)
    dW = fns.dW(X)[fi.tolist(), :]
    Ghat = np.array(ca.Function("J", [X], [ca.jacobian(ca.vec(dW), ca.vec(X))])(xs))  # (2E, 2N), column-major vecs
    terms = g.sym_q_terms()
    B = g.incidence().toarray()
    I2 = np.eye(2)
    N0 = Ghat.T @ np.kron(I2, B.T @ B) @ Ghat
    # quotient by the exact trivial motions (translations, rotation about the centroid), not
    # by a numerical null space: near-flexes of long or random frameworks give N0
    # eigenvalues 1e-9 below the largest, and dropping them would hide where the LMI fails
    c = xs - xs.mean(axis=0)
    T = np.column_stack([np.r_[np.ones(g.n), np.zeros(g.n)], np.r_[np.zeros(g.n), np.ones(g.n)], np.r_[-c[:, 1], c[:, 0]]])
    T, _ = np.linalg.qr(T)
    Pc = sla.null_space(T.T)
    lam, vec = np.linalg.eigh(Pc.T @ (0.5 * (N0 + N0.T)) @ Pc)
    if lam[0] <= 0:
        return ctx.base(Level.LOCAL, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
                        reason="no local certificate: |grad W_tot|^2 vanishes to second order along a non-trivial motion "
                               "(numerically flexible target)", configuration=tuple(map(tuple, xs.tolist())))
    Wn = Pc @ vec @ np.diag(lam ** -0.5)
    checks.append(Check("normalisation_condition", None, float(lam[-1] / lam[0]),
                        "condition number of the normaliser |grad W_tot|^2 near the target (large = near-flexible)"))
    minimal = g.E == rig.rank
    if ctx.gains is None and ctx.uniform and minimal:
        gvec, solver = np.full(g.V, ctx.hi), _no_solver(_UNIFORM)
    elif ctx.gains is None:
        if minimal:
            # w-coordinates (g_e = d_e w_e): S_v ∘ K with K_ef = <d_e, d_f>, line-graph sparsity
            ii = [i for i, _ in g.edges]
            kk = [k for _, k in g.edges]
            D = xs[ii] - xs[kk]
            K = D @ D.T
            F = [sp.csr_matrix(S.multiply(K)) for S in terms]
            F0 = sp.csr_matrix(sp.csr_matrix(B.T @ B).multiply(K))
            res, y, _, st = _conic.max_lmi(F, F0, sp.eye(g.V), np.full(g.V, ctx.lo), ctx.hi_vec,
                                           mu_cap=10.0 * ctx.hi * g.E)
            checks.append(_lmi_check(st))
        else:
            F = [sp.csr_matrix(Wn.T @ (Ghat.T @ np.kron(I2, S.toarray()) @ Ghat) @ Wn) for S in terms]
            res, y, _, _ = _conic.max_lmi(F, sp.eye(Wn.shape[1]), sp.eye(g.V), np.full(g.V, ctx.lo), ctx.hi_vec,
                                          mu_cap=10.0 * ctx.hi * g.E, chordal=False)
        solver = _solver(res)
        if y is None:
            return ctx.base(Level.LOCAL, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
                            solver=solver, checks=checks)
        gvec = np.clip(y, ctx.lo, ctx.hi_vec)
    else:
        gvec, solver = ctx.gains, _no_solver("eigenvalues of fixed gains")
    M = Ghat.T @ np.kron(I2, g.sym_q(gvec, terms)) @ Ghat
    Mn = Wn.T @ M @ Wn
    wv, vv = np.linalg.eigh(0.5 * (Mn + Mn.T))
    mu_re = float(wv[0])
    # linearisation of the limited-range flow at the target (CasADi Jacobian), trivial motions quotiented out
    G = ca.DM(g.gain_matrix(gvec))
    A = np.array(ca.Function("A", [X], [ca.jacobian(ca.vec(fns.flow(X, G, ctx.delta)), ca.vec(X))])(xs))
    Abar = Pc.T @ A @ Pc
    import control  # here, not at the top: importing it (scipy.signal, matplotlib) takes seconds

    sysm = control.ss(Abar, np.zeros((Abar.shape[0], 1)), np.zeros((1, Abar.shape[0])), 0)
    poles = np.asarray(sysm.poles())
    maxre = float(np.max(poles.real)) if poles.size else -np.inf
    scale = float(np.max(np.abs(A))) if A.size else 1.0
    stable = maxre < -1e-9 * scale
    checks.append(Check("linearisation_max_real_part", stable, maxre,
                        "python-control poles of the flow's Jacobian at the target with the 3 trivial motions "
                        "quotiented out; < 0 means locally exponentially stable (tol 1e-9 * |A|)"))
    certified = bool(_ok(solver.status) and mu_re > ctx.floor(gvec))
    cx = None
    if certified:
        reason = f"W_tot is a local Lyapunov function: dW_tot/dt <= -{mu_re:.4g}*|grad W_tot|^2 near the target"
        if not stable:
            reason += " (but the linearisation is not exponentially stable: check the eigenvalues)"
    elif not _ok(solver.status):
        reason = _status_reason(solver.status)
    else:
        reason = f"W_tot is not a local Lyapunov function for these gains (normalised margin {mu_re:.4g})"
        reason += ("; the linearisation is nevertheless exponentially stable (another Lyapunov function exists)"
                   if stable else "; the linearisation is not exponentially stable either")
        if mu_re < 0:
            dx = (Wn @ vv[:, 0]).reshape(g.n, 2, order="F")
            dx /= np.max(np.abs(dx))
            size = float(np.max(g.dist))
            for h in (1e-2, 3e-3, 1e-3, 3e-4, 1e-4):
                x = xs + h * size * dx
                if _confirm_total(ctx, gvec, x):
                    cx = tuple(map(tuple, x.tolist()))
                    break
            reason += ("; counterexample near the target: W_tot grows there" if cx else "; no counterexample confirmed")
    return ctx.base(Level.LOCAL, certified=certified, margin=mu_re, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=checks, counterexample=cx, configuration=tuple(map(tuple, xs.tolist())))


# -- connectivity and counterexample confirmation -----------------------------------------
def connectivity(ctx, x0):
    g = ctx.graph
    rho = g.lengths(x0)
    inr = bool(np.all(rho <= ctx.delta))
    fns = ctx.functions()
    W = np.array(fns.W(x0)).ravel()[_fidx(ctx)]
    wt = float(np.sum(W))
    thr_e = 2.0 * g.tau * (ctx.delta ** 2 - g.dist ** 2) ** 2
    ok_e = g.dist < ctx.delta
    thr = float(np.min(thr_e[ok_e])) if ok_e.all() else 0.0
    holds = inr and ok_e.all() and wt < thr
    detail = (f"W_tot(0) = {wt:.6g} {'<' if wt < thr else '>='} min_e 2 tau_e (delta^2 - Delta_e^2)^2 = {thr:.6g}"
              f"; all edges in range at t = 0: {inr}. One term per unordered pair (W_e = 2 tau (rho^2 - Delta^2)^2)."
              " If it holds and W_tot is non-increasing (global level), no edge ever reaches delta.")
    return Check("connectivity_sublevel", holds, wt, detail)

