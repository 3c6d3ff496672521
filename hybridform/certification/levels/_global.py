"""The ``global`` level: ``dW_tot/dt ≤ −m‖∇W_tot‖²`` for every state with the edges in range
(LMI after facial reduction; on cycles the face condition and the margin decided exactly)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from hybridform.certification import _exact, _progress
from hybridform.certification._certificate import Check, Level
from hybridform.certification._witness import (
    _confirm_total,
    _equilibrium_counterexample,
    _eval,
    _realise_tree,
    _search,
)
from hybridform.certification.levels._common import (
    _UNIFORM,
    _lmi_check,
    _no_solver,
    _ok,
    _solver,
    _status_reason,
)
from hybridform.certification.solvers import _programs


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
            res, y, _, st = _programs.max_lmi(terms, sp.csr_matrix(BtB), sp.eye(g.V), np.full(g.V, ctx.lo), ctx.hi_vec,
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
    P = _exact.face_matrix(g.V, piv, free, R)
    F = []
    for j in range(P.shape[1]):
        Mj = sum(P[v, j] * terms[v] for v in range(g.V) if P[v, j] != 0.0)
        F.append(sp.csr_matrix(Wn.T @ (Mj @ Wn)))
    lo = np.full(g.V, ctx.lo) * (1 + 1e-6)
    hi = ctx.hi_vec * (1 - 1e-6)
    res, y, _, _ = _programs.max_lmi(F, sp.eye(Wn.shape[1]), sp.csr_matrix(P), lo, hi,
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
