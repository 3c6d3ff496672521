"""Counterexamples and direct evaluations for the certificate levels.

Contract
--------
Everything that evaluates a claim at concrete positions lives here: the CasADi
evaluation of ``dW_e/dt`` (:func:`_eval`, the symbolic layer's AD at the real range δ),
the confirmation of a counterexample (:func:`confirm`: every edge in range and the
level's inequality violated), closed-form witnesses (trees; the maximisers of the band
bounds) and a CasADi + Ipopt search from several starts when no closed form applies.
A configuration is only ever returned after :func:`confirm`-style evaluation.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.optimize import root

from hybridform.certification import _exact, _progress
from hybridform.certification._certificate import Level
from hybridform.certification._rational import exact_edges
from hybridform.certification.solvers._interval import Neighbour

__all__ = ["confirm"]  # the rest is the certifier's private toolbox


def _fidx(ctx) -> np.ndarray:
    pairs = ctx.model.formation(ctx.name).pairs
    return np.array([pairs.index(e) for e in ctx.graph.edges], int)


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


def _realise_tree(ctx, gtarget: np.ndarray) -> np.ndarray | None:
    """Positions with ∂W_e/∂x_i = gtarget[e] (E, 2) on a tree, edges in range, or None."""
    _progress.stage(_progress.Stage.COUNTEREXAMPLE)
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


def _confirm_total(ctx, gvec, x) -> bool:
    """dW_tot/dt > 0 with every edge in range: by CasADi in floats (a clear violation), else
    in exact rational arithmetic from first principles (violations far below float
    resolution, as next to equilibria of W_tot)."""
    if not _in_range(ctx, x):
        return False
    dwdt, _, W = _eval(ctx, x, gvec)
    if float(np.sum(dwdt)) > 1e-12 * max(float(np.sum(np.abs(dwdt))), 1e-300):
        return True
    rate, _, inrange = _exact.total_rate(ctx.graph, x, gvec, ctx.delta)
    return inrange and rate > 0


def _line_equilibria(ctx, tries: int = 16):
    """Collinear equilibria of W_tot (∇W_tot = 0) whose edge gradients do not vanish and whose
    edges are strictly in range: positions (N, 2) on the x-axis. Newton (Levenberg–Marquardt)
    on the 1-D gradient from seeded random starts."""
    g = ctx.graph
    ii = np.array([i for i, _ in g.edges], int)
    kk = np.array([k for _, k in g.edges], int)
    B = g.incidence()

    def grad(p):
        d = p[ii] - p[kk]
        return B @ (8.0 * g.tau * (d * d - g.dist ** 2) * d)

    def hess(p):
        d = p[ii] - p[kk]
        w = 8.0 * g.tau * (3.0 * d * d - g.dist ** 2)
        return (B @ sp.diags(w) @ B.T).toarray()

    rng = np.random.default_rng(ctx.seed + 7)
    span = float(np.max(g.dist))
    found = []
    for _ in range(tries):
        p0 = rng.uniform(0.0, span * max(1.0, g.n / 2.0), size=g.n)
        sol = root(grad, p0, jac=hess, method="lm", options={"xtol": 1e-15, "ftol": 1e-15})
        p = sol.x - sol.x.mean()
        d = np.abs(p[ii] - p[kk])
        s = 8.0 * g.tau * (d * d - g.dist ** 2)
        scale = float(np.max(np.abs(s * d))) if d.size else 0.0
        if scale <= 1e-6 * float(np.max(8.0 * g.tau * g.dist ** 3)):
            continue  # at rest: every edge at its length
        if np.max(np.abs(grad(p))) > 1e-12 * scale or np.any(d >= ctx.delta):
            continue
        found.append(np.column_stack([p, np.zeros(g.n)]))
    return found


def _equilibrium_counterexample(ctx, gvec):
    """Off the face, W_tot grows next to an equilibrium x* of W_tot whose edge gradients g*
    lie in the cycle space: there g*ᵀ sym Q g* = 0 and sym Q g* ≠ 0, so moving x* by ε
    along −Jᵀ sym Q g* (J = ∂g/∂x) makes dW_tot/dt = −gᵀ sym Q g ≈ 2ε‖Jᵀ sym Q g*‖ > 0 while
    ‖∇W_tot‖² = O(ε²). Tries a ladder of ε; each candidate is confirmed exactly."""
    _progress.stage(_progress.Stage.COUNTEREXAMPLE)
    g = ctx.graph
    M = g.sym_q(gvec)
    ii = np.array([i for i, _ in g.edges], int)
    kk = np.array([k for _, k in g.edges], int)
    def closest(xs):
        p = xs[:, 0]
        return float(np.min(np.abs(p[:, None] - p[None, :])[np.triu_indices(len(p), 1)]))

    # prefer equilibria whose robots are far apart (bodies of radius team.radius fit)
    for xs in sorted(_line_equilibria(ctx), key=closest, reverse=True):
        p = xs[:, 0]
        d = p[ii] - p[kk]
        gs = 8.0 * g.tau * (d * d - g.dist ** 2) * d
        v = M @ gs
        if not np.any(v):
            continue
        # J (E, N): ∂g_e,x/∂x_i,x = s_e + 16 τ d²  at robot i, its negative at k
        jd = 8.0 * g.tau * (d * d - g.dist ** 2) + 16.0 * g.tau * d * d
        J = np.zeros((g.E, g.n))
        J[np.arange(g.E), ii] = jd
        J[np.arange(g.E), kk] = -jd
        step = -(J.T @ v)
        if not np.any(step):
            continue
        step /= np.max(np.abs(step))
        size = float(np.max(np.abs(p))) + float(np.max(g.dist))
        for eps in 10.0 ** -np.arange(2, 16):
            x = xs.copy()
            x[:, 0] += eps * size * step
            rate, _, inrange = _exact.total_rate(g, x, gvec, ctx.delta)
            if inrange and rate > 0:
                return tuple(map(tuple, x.tolist()))
    return None


def _search(ctx, gvec, kind: str, edge: int | None, seeds=()):
    """Maximise dW_tot/dt (kind "total") or dW_e/dt (kind "band", edge e in the band) over
    configurations with every edge in range (CasADi + Ipopt, a few starts). Returns a
    confirmed counterexample (tuple of positions) or None."""
    _progress.stage(_progress.Stage.COUNTEREXAMPLE)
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
    _progress.stage(_progress.Stage.COUNTEREXAMPLE)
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


def confirm(ctx, cert, x) -> tuple[bool, str]:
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
    sensed, rest, dwdt, _ = exact_edges(g, x, ctx.delta, gvec)
    ok = any(s and not r and q >= 0 for s, r, q in zip(sensed, rest, dwdt))
    return ok, "some sensed edge with non-zero gradient does not decrease (decided over the rationals)"
