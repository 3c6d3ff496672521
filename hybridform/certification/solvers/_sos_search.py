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
from dataclasses import dataclass

import numpy as np

from hybridform.certification.solvers import _programs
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
    V, d3 = graph.V, delta ** 3
    lo_v = np.broadcast_to(np.asarray(lo, float), (V,))
    hi_v = np.broadcast_to(np.asarray(hi, float), (V,))
    if share is None:  # one variable per directed gain
        col_of, nu, u_lo, u_hi = np.arange(V), V, lo_v, hi_v
    else:  # one variable per colour, bounded by the tightest bounds of its gains
        col_of = np.asarray(share, int)
        nu = int(col_of.max()) + 1
        u_lo, u_hi = np.full(nu, -np.inf), np.full(nu, np.inf)
        np.maximum.at(u_lo, col_of, lo_v)
        np.minimum.at(u_hi, col_of, hi_v)
    grams, ucols, sizes = [], [], []  # triplets over [vec X...] and over u = (γ or θ, m), row-offset per edge
    nrow = ncol = 0
    for e in (range(graph.E) if edges is None else edges):
        blocks, nv, polys = _edge_identity(graph, e, delta, band, mutual)
        monos: dict = {(0,) * nv: 0}
        rows, cols, vals, _, sz, ns = _programs.gram_triplets([(basis, g) for basis, g, _ in blocks], monos)
        # −T γ + m a_e/δ³ e_0 (polys hold −f̃ per unit gain, the identity's left side); gains of one
        # colour share a column, whose entries add
        tr = [monos.setdefault(mo, len(monos)) for p in polys.values() for mo in p]
        tc = [int(col_of[v]) for v, p in polys.items() for _ in p]
        tv = [-val for p in polys.values() for val in p.values()]
        grams.append((rows + nrow, cols + ncol, vals))
        ucols.append((np.array([*tr, 0]) + nrow, np.array([*tc, nu]), np.array([*tv, float(a[e]) / d3])))
        sizes += sz
        nrow += len(monos)
        ncol += ns
    cat = lambda k, parts: np.concatenate([pt[k] for pt in parts])  # noqa: E731
    idn = _programs.Identity(tuple(sizes), nu + 1, np.concatenate([cat(0, grams), cat(0, ucols)]),
                             np.concatenate([cat(1, grams), cat(1, ucols) + ncol]),
                             np.concatenate([cat(2, grams), cat(2, ucols)]), np.zeros(nrow), nu,
                             np.append(u_lo, -np.inf), np.append(u_hi, np.inf), reuse=False)
    sol = _programs.solve_identity(idn)
    size = sum(sizes)
    if sol.u is None:
        return SOSSearch(sol.result.status, None, None, sol.result.time_s, size)
    gv = np.clip(sol.u[:nu], u_lo, u_hi)[col_of]  # per colour first, so gains of one colour stay equal
    return SOSSearch(sol.result.status, np.clip(gv, lo, hi), float(sol.u[nu]), sol.result.time_s, size)
