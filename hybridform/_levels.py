"""The four certificate levels (see :mod:`hybridform.certify` for the claims).

Each level: (1) fixed gains are evaluated directly, or gains are searched by an LP/LMI
(:mod:`hybridform._conic`); (2) an independent floating-point re-check recomputes the
margin by another route (CasADi AD, dense eigenvalues, interval branch-and-bound);
(3) failing gains get a counterexample configuration, confirmed with the CasADi functions
of :mod:`hybridform.symbolic` at the real range δ.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from . import _conic
from ._conic import NOT_NEEDED, OPTIMAL
from ._interval import Neighbour, prove_edge

__all__ = ["pointwise", "global_", "band", "local", "connectivity", "confirm"]


_UNIFORM = ("closed form: with one gain bound for all, the margin is at most (gamma_ie + gamma_ke)/2 <= max gain "
            "(test vector on one edge) and uniform maximal gains attain it; verify directed gains with pair_gains")


def _lmi_check(stats):
    Check, _ = _checks()
    return Check("lmi_structure", None, float(stats["cliques"]),
                 f"PSD constraint of size {stats['matrix_size']} split along a chordal extension into {stats['cliques']} "
                 f"cliques (largest {stats['largest_clique']})")


def _level():
    from .certify import Level

    return Level


def _checks():
    from .certify import Check, SolverInfo

    return Check, SolverInfo


def _fidx(ctx) -> np.ndarray:
    pairs = ctx.model.formation(ctx.name).pairs
    return np.array([pairs.index(e) for e in ctx.graph.edges], int)


def _solver(res) -> object:
    _, SolverInfo = _checks()
    return SolverInfo(res.solver, res.status, res.time_s)


def _no_solver(what: str):
    _, SolverInfo = _checks()
    return SolverInfo(f"none ({what})", NOT_NEEDED, 0.0)


def _ok(status: str) -> bool:
    return status in (OPTIMAL, NOT_NEEDED)


def _status_reason(status: str) -> str:
    return (f"solver status {status!r} is not 'optimal': a solution may be present but it is not a proof, "
            "so nothing is certified")


def _eval(ctx, x, gvec, delta=None):
    """CasADi: dW_e/dt (graph edges), ∂W_e/∂x_i (E, 2), W_e at x."""
    fns = ctx.functions()
    fi = _fidx(ctx)
    G = ctx.graph.gain_matrix(gvec)
    d = ctx.delta if delta is None else delta
    dwdt = np.array(fns.dWdt(x, G, d)).ravel()[fi]
    dW = np.array(fns.dW(x)).reshape(-1, 2)[fi]
    W = np.array(fns.W(x)).ravel()[fi]
    return dwdt, dW, W


def _in_range(ctx, x) -> bool:
    return bool(np.all(ctx.graph.lengths(x) <= ctx.delta))


# -- pointwise ----------------------------------------------------------------------------
def pointwise(ctx, x):
    Check, _ = _checks()
    L = _level()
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
        return ctx.base(L.POINTWISE, certified=False, margin=None, gains=g.gain_list(np.zeros(g.V)) if ctx.gains is None else g.gain_list(ctx.gains),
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
            return ctx.base(L.POINTWISE, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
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
    return ctx.base(L.POINTWISE, certified=certified, margin=margin, gains=g.gain_list(geff), reason=reason,
                    solver=solver, checks=checks, configuration=conf,
                    counterexample=conf if (bad and not certified) else None)


# -- global -------------------------------------------------------------------------------
def global_(ctx):
    Check, _ = _checks()
    L = _level()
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
        Z = _cycle_basis(g)  # sparse (E, cyc), entries ±1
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
                F = []
                for j in range(P.shape[1]):
                    Mj = sum(P[v, j] * terms[v] for v in range(g.V) if P[v, j] != 0.0)
                    F.append(sp.csr_matrix(Wn.T @ (Mj @ Wn)))
                res, y, _, _ = _conic.max_lmi(F, sp.eye(Wn.shape[1]), sp.csr_matrix(P), np.full(g.V, ctx.lo),
                                              ctx.hi_vec, mu_cap=10.0 * ctx.hi * g.E, chordal=False)
                solver = _solver(res)
                if y is None:
                    return _global_fail(ctx, solver, checks)
                gvec = P @ y
        else:
            gvec, solver = ctx.gains, _no_solver("eigenvalues of fixed gains")
        M = g.sym_q(gvec, terms)
        face_res = float(np.linalg.norm(M @ Z.toarray()) / max(np.linalg.norm(M) * np.sqrt(Z.shape[1]), 1e-300))
        in_face = face_res <= 1e-9
        checks.append(Check("in_face", in_face, face_res, "|sym Q(gamma) Z| / |sym Q(gamma)| (tol 1e-9)"))
        mu_re = float(np.linalg.eigvalsh(Wn.T @ M @ Wn)[0]) if in_face else None
    cons = _consistency(ctx, gvec, terms)
    checks.append(cons)
    certified = bool(_ok(solver.status) and in_face and mu_re is not None and mu_re > ctx.floor(gvec) and cons.passed)
    cx = None
    if certified:
        reason = f"dW_tot/dt <= -{mu_re:.4g}*|grad W_tot|^2 for every state with the edges in range" + extra
    elif not _ok(solver.status):
        reason = _status_reason(solver.status)
    else:
        if not in_face:
            reason = ("sym Q(gamma) does not vanish on the cycle space, so no mu > 0 exists for these gains: "
                      + why + extra)
        else:
            reason = f"normalised LMI margin {mu_re:.4g} is not positive" + extra
        cx = _global_counterexample(ctx, gvec, terms, BtB, cyc)
        reason += ("; counterexample: W_tot grows at the given positions" if cx is not None else
                   "; no realisable counterexample found (the LMI treats gradients as free, which is conservative on cycles)")
    return ctx.base(L.GLOBAL, certified=certified, margin=mu_re, gains=g.gain_list(gvec), reason=reason,
                    solver=solver, checks=checks, counterexample=cx)


def _cycle_basis(g) -> sp.csr_matrix:
    """Fundamental cycles of a BFS spanning forest: sparse (E, E − rank B), B z = 0."""
    parent = {}
    pedge = {}
    inc = g.incident()
    for root in range(g.n):
        if root in parent:
            continue
        parent[root] = None
        queue = [root]
        while queue:
            a = queue.pop(0)
            for e in inc[a]:
                i, k = g.edges[e]
                b = k if a == i else i
                if b not in parent:
                    parent[b], pedge[b] = a, e
                    queue.append(b)
    tree = set(pedge.values())

    def path(v):  # edges from v up to its root, with orientation signs of walking upwards
        out = []
        while parent[v] is not None:
            e = pedge[v]
            i, _ = g.edges[e]
            out.append((e, v, 1.0 if v == i else -1.0))  # walking v → parent
            v = parent[v]
        return out

    rows, cols, vals = [], [], []
    c = 0
    for e, (i, k) in enumerate(g.edges):
        if e in tree:
            continue
        # cycle: i → k along e (z_e = +1: B z adds +1 at i, −1 at k), then k → root → i
        coef = {e: 1.0}
        for f, _v, sgn in path(k):
            coef[f] = coef.get(f, 0.0) + sgn
        for f, _v, sgn in path(i):
            coef[f] = coef.get(f, 0.0) - sgn
        for f, v in coef.items():
            if v != 0.0:
                rows.append(f)
                cols.append(c)
                vals.append(v)
        c += 1
    return sp.csr_matrix((vals, (rows, cols)), shape=(g.E, c))


def _global_fail(ctx, solver, checks):
    L = _level()
    return ctx.base(L.GLOBAL, certified=False, margin=None, gains=(), reason=_status_reason(solver.status),
                    solver=solver, checks=checks)


def _consistency(ctx, gvec, terms):
    """−gᵀ(sym Q ⊗ I)g against Σ_e dW_e/dt from CasADi at three random in-range states (small N only)."""
    Check, _ = _checks()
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


def _realise_tree(ctx, gtarget: np.ndarray) -> np.ndarray | None:
    """Positions with ∂W_e/∂x_i = gtarget[e] (E, 2) on a tree, edges in range, or None."""
    g = ctx.graph
    d = np.zeros((g.E, 2))
    for e in range(g.E):
        m = float(np.linalg.norm(gtarget[e]))
        tau, dist = g.tau[e], g.dist[e]
        if m == 0:
            d[e] = [dist, 0.0]
            continue
        roots = np.roots([8 * tau, 0.0, -8 * tau * dist * dist, -m])  # 8τ(r² − Δ²) r = m, r > Δ
        r = max(float(z.real) for z in roots if abs(z.imag) < 1e-9 and z.real > dist)
        d[e] = r * gtarget[e] / m
    x = np.full((g.n, 2), np.nan)
    inc = g.incident()
    for start in range(g.n):
        if not np.isnan(x[start, 0]):
            continue
        x[start] = 0.0
        stack = [start]
        while stack:
            a = stack.pop()
            for e in inc[a]:
                i, k = g.edges[e]
                b = k if a == i else i
                if np.isnan(x[b, 0]):
                    x[b] = x[a] - d[e] if a == i else x[a] + d[e]
                    stack.append(b)
    return x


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
    return _search(ctx, gvec, "total", None)


def _confirm_total(ctx, gvec, x) -> bool:
    if not _in_range(ctx, x):
        return False
    dwdt, _, W = _eval(ctx, x, gvec)
    return float(np.sum(dwdt)) > 1e-12 * max(float(np.sum(np.abs(dwdt))), 1e-300)


def _search(ctx, gvec, kind: str, edge: int | None, seeds=()):
    """Maximise dW_tot/dt (kind "total") or dW_e/dt (kind "band", edge e in the band) over
    configurations with every edge in range (CasADi + Ipopt, a few starts). Returns a
    confirmed counterexample (tuple of positions) or None."""
    import casadi as ca

    g = ctx.graph
    n = g.n
    fns = ctx.functions()
    fi = _fidx(ctx)
    X = ca.SX.sym("x", n, 2)
    dw = fns.dWdt(X, ca.DM(g.gain_matrix(gvec)), 1e12)  # all pairs active; the constraints keep them in range
    obj = ca.sum1(dw[fi.tolist()]) if kind == "total" else dw[int(fi[edge])]
    cons = []
    for i, k in g.edges:
        dd = X[i, :] - X[k, :]
        cons.append(ca.dot(dd, dd))
    lbg = [0.0] * g.E
    ubg = [ctx.delta ** 2] * g.E
    if kind == "band":
        i, k = g.edges[edge]
        dd = X[i, :] - X[k, :]
        cons.append(ca.dot(dd, dd))
        lbg.append((ctx.delta - ctx.band) ** 2)
        ubg.append(ctx.delta ** 2)
    scale = float(8 * np.max(g.tau) * ctx.delta ** 3) ** 2 * max(float(np.max(gvec)), 1e-12)
    nlp = {"x": ca.vec(X), "f": -obj / scale, "g": ca.vertcat(*cons)}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 300}
    solver = ca.nlpsol("counterexample", "ipopt", nlp, opts)
    rng = np.random.default_rng(ctx.seed)
    starts = list(seeds)
    shape = ctx.model.formation(ctx.name).shape
    base = np.asarray(shape, float) if shape is not None else _initial_positions(ctx)
    for _ in range(6):
        starts.append(base * rng.uniform(0.6, 1.2) + rng.normal(scale=0.15 * ctx.delta, size=(n, 2)))
    for x0 in starts:
        sol = solver(x0=np.asarray(x0, float).ravel(order="F"), lbg=lbg, ubg=ubg)
        x = np.array(sol["x"]).reshape(n, 2, order="F")
        if kind == "total" and _confirm_total(ctx, gvec, x):
            return tuple(map(tuple, x.tolist()))
        if kind == "band" and _confirm_band(ctx, gvec, x, edge):
            return tuple(map(tuple, x.tolist()))
    return None


def _initial_positions(ctx) -> np.ndarray:
    return np.array([r[:2] for r in ctx.model.team.initial], float)


# -- band ---------------------------------------------------------------------------------
def _neighbours(ctx, gvec, e):
    g = ctx.graph
    i, j = g.edges[e]
    nbr = g.neighbours()
    idx = g.index()
    eid = {p: m for m, p in enumerate(g.edges)}
    out, ks = [], []
    for k in sorted((nbr[i] | nbr[j]) - {i, j}):
        kw = {}
        if k in nbr[i]:
            f = eid[(min(i, k), max(i, k))]
            kw.update(gi=float(gvec[idx[(i, k)]]), ti=float(g.tau[f]), di=float(g.dist[f]))
        if k in nbr[j]:
            f = eid[(min(j, k), max(j, k))]
            kw.update(gj=float(gvec[idx[(j, k)]]), tj=float(g.tau[f]), dj=float(g.dist[f]))
        out.append(Neighbour(**kw))
        ks.append(k)
    S = float(gvec[2 * e] + gvec[2 * e + 1])
    return S, out, ks


def band(ctx, *, sos: bool):
    Check, _ = _checks()
    L = _level()
    g = ctx.graph
    a, Alpha, lens = g.band_coefficients(ctx.delta, ctx.band)
    Ssum = sp.csr_matrix((np.ones(g.V), (g.var_edge(), np.arange(g.V))), shape=(g.E, g.V))
    checks = [Check("lens_bounds", None, float(sum(lens)), "neighbour terms bounded over the lens (adjacent to both ends)")]
    bad = np.flatnonzero(a <= 0)
    if bad.size:
        names = ", ".join(f"{g.edges[e][0] + 1}-{g.edges[e][1] + 1} (Delta {g.dist[e]:g})" for e in bad)
        gl = g.gain_list(ctx.gains if ctx.gains is not None else np.zeros(g.V))
        return ctx.base(L.BAND, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
                        reason=f"desired length at or above the band's lower end delta - band = {ctx.delta - ctx.band:g} for "
                               f"{names}: the edge rests inside the band, so W_e cannot strictly decrease there")
    rows = (sp.diags(1.0 / a) @ (Alpha - sp.diags(a) @ Ssum)).tocsr()  # (Alpha γ − a S γ)/a ≤ −m
    lp_margin = None
    if ctx.gains is None:
        A_ub = sp.hstack([rows, np.ones((g.E, 1))])
        res, y, lp_margin = _conic.max_lp(A_ub, np.zeros(g.E), np.full(g.V, ctx.lo), ctx.hi_vec)
        solver = _solver(res)
        if y is None:
            return ctx.base(L.BAND, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
                            solver=solver, checks=checks)
        gvec = np.clip(y, ctx.lo, ctx.hi_vec)
    else:
        gvec, solver = ctx.gains, _no_solver("closed-form bounds of fixed gains")
    per_edge = -(rows @ gvec)
    margin = float(per_edge.min())
    if lp_margin is not None:
        checks.append(Check("lp_margin", None, lp_margin, "solver's margin; re-evaluated in floats below"))
    lp_ok = _ok(solver.status) and margin > ctx.floor(gvec)
    # independent re-check: interval branch-and-bound on the exact edge-local expression
    proofs = []
    for e in range(g.E):
        S, nbs, _ = _neighbours(ctx, gvec, e)
        proofs.append(prove_edge(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band))
    nproved = sum(p.proved for p in proofs)
    worst = max(p.upper for p in proofs)
    checks.append(Check("interval_bnb", nproved == g.E, worst,
                        f"{nproved}/{g.E} edges proved: max over edges of the outward-rounded upper bound of "
                        "dW_e/dt/|g_e| on the band (must be < 0)"))
    if sos:
        from ._sos import band_sos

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
        e = int(np.argmin(per_edge)) if margin <= 0 else int(np.argmax([p.upper for p in proofs]))
        i, j = g.edges[e]
        reason = (f"edge {i + 1}-{j + 1}: bound margin {per_edge[e]:.4g}" +
                  ("" if proofs[e].proved else f", interval upper bound {proofs[e].upper:.4g} not < 0"))
        if margin > 0 and nproved < g.E:
            reason += " (the closed-form bounds pass but the branch-and-bound could not confirm within its budget)"
        elif ctx.gains is None and margin <= 0:
            tree = g.E == g.n - len(_components(g))
            reason += ("; the LP is exact on trees, so no gains within the bounds satisfy the band condition" if tree else
                       "; these are the LP's best gains — the LP is conservative on graphs with cycles, so other gains "
                       "might still pass (verify them with pair_gains)")
        cx = _band_counterexample(ctx, gvec, e, proofs[e])
        reason += ("; counterexample: that edge grows at the given positions" if cx is not None
                   else "; no realisable counterexample found")
    return ctx.base(L.BAND, certified=certified, margin=margin, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=checks, counterexample=cx)


def _components(g) -> list[set[int]]:
    seen, comps = set(), []
    nb = g.neighbours()
    for r in range(g.n):
        if r in seen:
            continue
        comp, stack = set(), [r]
        while stack:
            a = stack.pop()
            if a in comp:
                continue
            comp.add(a)
            stack.extend(nb[a] - comp)
        seen |= comp
        comps.append(comp)
    return comps


def _witness_point(tau, dist, delta, rho, lens):
    """Maximiser (in the frame of the robot, u = +x towards the edge's other end) of the
    neighbour term bounded by :func:`band_alpha`."""
    r = dist / math.sqrt(3.0)
    rep = (dist ** 2 - r * r) * r if r <= delta else 0.0
    if lens:
        c = delta ** 2 - rho ** 2
        u = (dist ** 2 + c) / 2.0
        attr = ((c - dist ** 2) / 2.0) ** 2 / (2 * rho) if c > dist ** 2 else 0.0
        if attr > rep:
            rr = math.sqrt(u)
            cphi = max(-1.0, (u + rho ** 2 - delta ** 2) / (2 * rr * rho))
            return np.array([rr * cphi, rr * math.sqrt(max(0.0, 1 - cphi ** 2))])
    else:
        attr = (delta ** 2 - dist ** 2) * delta if delta > dist else 0.0
        if attr > rep:
            return np.array([-delta, 0.0])
    return np.array([r, 0.0])


def _band_counterexample(ctx, gvec, e, proof):
    g = ctx.graph
    i, j = g.edges[e]
    S, nbs, ks = _neighbours(ctx, gvec, e)
    rho = ctx.delta - ctx.band
    seeds = []
    if proof.lower >= 0 and ks:
        seeds.append((proof.witness_rho, proof.witness_x))
    # closed-form maximisers of the dominating term of each neighbour
    xs = []
    for nb in nbs:
        ci = (nb.gi or 0.0) * (8 * nb.ti) if nb.gi is not None else -1.0
        cj = (nb.gj or 0.0) * (8 * nb.tj) if nb.gj is not None else -1.0
        lens = nb.gi is not None and nb.gj is not None
        if ci >= cj:
            xs.append(_witness_point(nb.ti, nb.di, ctx.delta, rho, lens))
        else:
            p = _witness_point(nb.tj, nb.dj, ctx.delta, rho, lens)
            xs.append(np.array([rho - p[0], p[1]]))
    seeds.append((rho, np.array(xs).reshape(-1, 2)))
    full = []
    for r, xk in seeds:
        x = _complete(ctx, {i: np.zeros(2), j: np.array([r, 0.0]), **{k: xk[m] for m, k in enumerate(ks)}})
        if _confirm_band(ctx, gvec, x, e):
            return tuple(map(tuple, x.tolist()))
        full.append(x)
    return _search(ctx, gvec, "band", e, seeds=full)


def _complete(ctx, placed: dict) -> np.ndarray:
    """Place the remaining robots at their desired distance from a placed neighbour
    (exact on trees; on graphs with cycles a seed for the search)."""
    g = ctx.graph
    x = np.full((g.n, 2), np.nan)
    for k, p in placed.items():
        x[k] = p
    rng = np.random.default_rng(ctx.seed)
    inc = g.incident()
    changed = True
    while changed:
        changed = False
        for e, (a, b) in enumerate(g.edges):
            for p, q in ((a, b), (b, a)):
                if not np.isnan(x[p, 0]) and np.isnan(x[q, 0]):
                    ang = rng.uniform(0, 2 * np.pi)
                    x[q] = x[p] + min(g.dist[e], ctx.delta) * np.array([np.cos(ang), np.sin(ang)])
                    changed = True
    del inc
    x[np.isnan(x[:, 0])] = 0.0
    return x


def _confirm_band(ctx, gvec, x, e) -> bool:
    if not _in_range(ctx, x):
        return False
    rho = ctx.graph.lengths(x)[e]
    if rho < ctx.delta - ctx.band:
        return False
    dwdt, dW, _ = _eval(ctx, x, gvec)
    return float(dwdt[e]) > 1e-12 * float(np.sum(dW * dW)) * max(float(np.max(gvec)), 1e-300)


# -- local --------------------------------------------------------------------------------
def local(ctx):
    import casadi as ca

    from . import geometry

    Check, _ = _checks()
    L = _level()
    g = ctx.graph
    f = ctx.model.formation(ctx.name)
    xs = np.asarray(f.shape, float) if f.shape is not None else geometry.realise(g.n, f.pairs, f.distances).points
    rig = geometry.rigidity(xs, list(g.edges))
    checks = [Check("rigidity", rig.rigid, float(rig.rank), rig.explain())]
    gl = g.gain_list(ctx.gains if ctx.gains is not None else np.zeros(g.V))
    far = [e for e in range(g.E) if g.dist[e] > ctx.delta]
    if not rig.rigid or far:
        why = rig.explain() if not rig.rigid else "some desired distances exceed delta, so those pairs are not sensed at the target"
        return ctx.base(L.LOCAL, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
                        reason=f"no local certificate: {why}", configuration=tuple(map(tuple, xs.tolist())))
    import control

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
        return ctx.base(L.LOCAL, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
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
            return ctx.base(L.LOCAL, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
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
    return ctx.base(L.LOCAL, certified=certified, margin=mu_re, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=checks, counterexample=cx, configuration=tuple(map(tuple, xs.tolist())))


# -- connectivity and counterexample confirmation -----------------------------------------
def connectivity(ctx, x0):
    Check, _ = _checks()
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


def confirm(ctx, cert, x) -> tuple[bool, str]:
    from .certify import Level

    g = ctx.graph
    x = np.asarray(x, float)
    if x.shape != (g.n, 2):
        return False, f"expected {g.n} positions"
    gvec, _ = g.gain_vector(cert.gains)
    if cert.level in (Level.GLOBAL, Level.LOCAL):
        return (_confirm_total(ctx, gvec, x), "dW_tot/dt > 0 with every edge in range")
    if cert.level is Level.BAND:
        ok = any(_confirm_band(ctx, gvec, x, e) for e in range(g.E))
        return ok, "some edge in the band grows with every edge in range"
    dwdt, dW, _ = _eval(ctx, x, gvec)
    sensed = g.lengths(x) <= ctx.delta
    n2 = np.sum(dW * dW, axis=1)
    ok = bool(np.any(sensed & (n2 > 0) & (dwdt >= 0)))
    return ok, "some sensed edge with non-zero gradient does not decrease"
