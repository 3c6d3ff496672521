"""Gain search for the boundary-band condition by one joint sum-of-squares program (cvxpy + Clarabel).

Contract
--------
Same edge-local problem and Putinar form as :mod:`hybridform.certification.solvers._sos`
(read its docstring), with the gains as decision variables. For fixed positions the
scaled band expression f̃_e(r, y; γ) = f_e/δ³ is linear in γ, so every coefficient of

    −f̃_e(·; γ) − m a_e/δ³ = q_0(r) + Σ_k q_k(r, y_k)      (one identity per edge e)

is affine in (γ, m), and the identities with Gram matrices ⪰ 0 are an SDP. ``a_e`` is the
edge's smallest ‖g_e‖ on the band (:meth:`Graph.band_coefficients`), so ``m`` is in the
margin units of the band level: a solution gives ``dW_e/dt ≤ −m a_e ‖g_e‖`` on the band.

:func:`search_band_sos` solves **one joint SDP** over all edges: the gains are shared
between the edges' identities and the objective is the *common* margin, a max–min that an
edge-by-edge iteration could only approach (each edge alone would want its own gains as
large as possible and its neighbours' as small as possible); the edges' Gram blocks are
independent given γ, so the joint program is block-sparse and stays small (E ≤ 30: a
few hundred 10×10 and 4×4 blocks). Unlike the closed-form LP and the interval bounds, the
identity also uses the range constraint ``‖y_c − y_d‖ ≤ 1`` between two neighbours c, d of
the edge that are themselves a formation pair (one 21×21 and one 6×6 block per such pair over
(r, y_c, y_d)) when ``mutual`` is set: the band claim's domain has every formation pair in
range. Those blocks make the program harder for Clarabel (more often ``optimal_inaccurate``),
so the band level runs it only where the plain program's gains cannot be proved.

Nothing here is a certificate. The returned gains must be re-checked at fixed values
(interval branch-and-bound and the float-checked SOS bound); only a status of
``optimal`` makes them a candidate.
"""

from __future__ import annotations

import itertools
import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hybridform.certification.solvers._conic import INACCURATE, OPTIMAL
from hybridform.certification.solvers._sos import _const, _mono_basis, _padd, _pmul, _var

__all__ = ["SOSSearch", "search_band_sos"]


@dataclass(frozen=True)
class SOSSearch:
    """Outcome of the joint program: ``gains`` (V,) and ``margin`` are the solver's values."""

    status: str
    gains: np.ndarray | None
    margin: float | None
    time_s: float
    size: int  # total Gram dimension


def _edge_identity(graph, e, delta, band, mutual=False):
    """Blocks and the gain-linear target of edge e's identity.

    Returns ``(blocks, nv, polys)``: blocks as in :func:`band_sos`, the number of variables,
    and ``polys`` = {gain variable v: coefficient dict of −f̃ per unit γ_v} (f̃ is linear in γ).
    """
    i, j = graph.edges[e]
    nbr = graph.neighbours()
    idx = graph.index()
    eid = {p: m for m, p in enumerate(graph.edges)}
    ks = sorted((nbr[i] | nbr[j]) - {i, j})
    nv = 1 + 2 * len(ks)
    r = _var(nv, 0)
    one = _const(nv, 1.0)
    rlo = (delta - band) / delta
    polys: dict[int, dict] = {}

    def add(v, p):
        polys[v] = _padd(polys.get(v, {}), p)

    tau, dist = float(graph.tau[e]), float(graph.dist[e])
    first = _pmul(_const(nv, 8.0 * tau), _pmul(_padd(_pmul(r, r), _const(nv, -(dist / delta) ** 2)), r))
    add(2 * e, first)
    add(2 * e + 1, first)
    g_band = _pmul(_padd(r, _const(nv, -rlo)), _padd(one, r, -1.0))
    gb_bound = ((1.0 - rlo) / 2.0) ** 2
    blocks = [(_mono_basis(nv, [0], 2), one, 1.0), (_mono_basis(nv, [0], 1), g_band, gb_bound)]
    for c, k in enumerate(ks):
        y1, y2 = _var(nv, 1 + 2 * c), _var(nv, 2 + 2 * c)
        dx = _padd(r, y1, -1.0)
        idxs = [0, 1 + 2 * c, 2 + 2 * c]
        blocks.append((_mono_basis(nv, idxs, 2), one, 1.0))
        blocks.append((_mono_basis(nv, idxs, 1), g_band, gb_bound))
        if k in nbr[i]:
            f = eid[(min(i, k), max(i, k))]
            s = _pmul(_const(nv, 8.0 * graph.tau[f]),
                      _padd(_padd(_pmul(y1, y1), _pmul(y2, y2)), _const(nv, -(graph.dist[f] / delta) ** 2)))
            add(idx[(i, k)], _pmul(s, y1))
            blocks.append((_mono_basis(nv, idxs, 1), _padd(one, _padd(_pmul(y1, y1), _pmul(y2, y2)), -1.0), 1.0))
        if k in nbr[j]:
            f = eid[(min(j, k), max(j, k))]
            s = _pmul(_const(nv, 8.0 * graph.tau[f]),
                      _padd(_padd(_pmul(dx, dx), _pmul(y2, y2)), _const(nv, -(graph.dist[f] / delta) ** 2)))
            add(idx[(j, k)], _pmul(s, dx))
            blocks.append((_mono_basis(nv, idxs, 1), _padd(one, _padd(_pmul(dx, dx), _pmul(y2, y2)), -1.0), 1.0))
    # two neighbours that are themselves a pair are in range of each other: ‖y_c − y_d‖ ≤ 1
    pairs = set(graph.edges) if mutual else set()
    for c, d in itertools.combinations(range(len(ks)), 2):
        if (min(ks[c], ks[d]), max(ks[c], ks[d])) not in pairs:
            continue
        u = _padd(_var(nv, 1 + 2 * c), _var(nv, 1 + 2 * d), -1.0)
        w = _padd(_var(nv, 2 + 2 * c), _var(nv, 2 + 2 * d), -1.0)
        idxs = [0, 1 + 2 * c, 2 + 2 * c, 1 + 2 * d, 2 + 2 * d]
        blocks.append((_mono_basis(nv, idxs, 2), one, 1.0))
        blocks.append((_mono_basis(nv, idxs, 1), _padd(one, _padd(_pmul(u, u), _pmul(w, w)), -1.0), 1.0))
    return blocks, nv, polys


def search_band_sos(graph, delta: float, band: float, a: np.ndarray, lo: np.ndarray, hi: np.ndarray, *,
                    mutual: bool = False, edges=None, share=None) -> SOSSearch:
    """Maximise the common band margin m over gains ``lo ≤ γ ≤ hi`` (V,) by one joint SDP.

    ``a`` (E,) are the band's smallest ‖g_e‖ (all > 0); ``mutual``: also use the range
    constraint between neighbours that are a pair (larger, harder program). See the module docstring.

    Per type (:mod:`~hybridform.certification._types`): ``share`` (V,) maps each directed gain
    to its colour (γ_v = θ_share[v], one variable per colour, bounded by the tightest bounds of
    its gains) and ``edges`` lists one edge per type: the identities of those edges alone are
    constrained, one block per type (every other edge's identity is one of them).
    """
    import cvxpy as cp  # heavy (≈1 s to import): loaded only when the SOS search runs

    if share is None:
        gam = cp.Variable(graph.V)
        cons = [gam >= lo, gam <= hi]
    else:
        share = np.asarray(share, int)
        nc = int(share.max()) + 1
        th_lo = np.full(nc, -np.inf)
        th_hi = np.full(nc, np.inf)
        np.maximum.at(th_lo, share, lo)
        np.minimum.at(th_hi, share, hi)
        theta = cp.Variable(nc)
        P = sp.csr_matrix((np.ones(graph.V), (np.arange(graph.V), share)), shape=(graph.V, nc))
        gam = P @ theta
        cons = [theta >= th_lo, theta <= th_hi]
    m = cp.Variable()
    size = 0
    d3 = delta ** 3
    for e in (range(graph.E) if edges is None else edges):
        blocks, nv, polys = _edge_identity(graph, e, delta, band, mutual)
        monos: dict = {(0,) * nv: 0}

        def row(mo, monos=monos):
            if mo not in monos:
                monos[mo] = len(monos)
            return monos[mo]

        mats = []
        for basis, g, _ in blocks:
            nb = len(basis)
            rr, cc, vv = [], [], []
            for p, q in itertools.product(range(nb), range(nb)):
                base = tuple(x + y for x, y in zip(basis[p], basis[q]))
                for ge, gv in g.items():
                    rr.append(row(tuple(x + y for x, y in zip(base, ge))))
                    cc.append(q * nb + p)  # column-major vec(X)
                    vv.append(gv)
            mats.append((rr, cc, vv, nb))
        tr, tc, tv = [], [], []
        for v, p in polys.items():
            for mo, val in p.items():
                tr.append(row(mo))
                tc.append(v)
                tv.append(val)  # polys hold −f̃ per unit gain (the identity's left side)
        nm = len(monos)
        T = sp.csr_matrix((tv, (tr, tc)), shape=(nm, graph.V))
        lhs = 0
        for rr, cc, vv, nb in mats:
            X = cp.Variable((nb, nb), PSD=True)
            size += nb
            lhs = lhs + sp.csr_matrix((vv, (rr, cc)), shape=(nm, nb * nb)) @ cp.vec(X, order="F")
        e0 = np.zeros(nm)
        e0[0] = float(a[e]) / d3
        cons.append(lhs + m * e0 == T @ gam)
    prob = cp.Problem(cp.Maximize(m), cons)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # "may be inaccurate": the status is read instead
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return SOSSearch("solver_error", None, None, time.perf_counter() - t0, size)
    dt = time.perf_counter() - t0
    status = {"optimal": OPTIMAL, "optimal_inaccurate": INACCURATE}.get(prob.status, prob.status)
    if gam.value is None or m.value is None:
        return SOSSearch(status, None, None, dt, size)
    gv = np.asarray(gam.value, float)
    if share is not None:  # clip per colour, so that gains of one colour stay exactly equal
        gv = np.clip(np.asarray(theta.value, float), th_lo, th_hi)[share]
    return SOSSearch(status, np.clip(gv, lo, hi), float(m.value), dt, size)
