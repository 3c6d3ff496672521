"""Certified gain *sets*: every gain vector in a set satisfies the level's claim with a stated margin.

Contract
--------
:func:`attach` adds a set to a certified point certificate (``certify(..., gain_set=True)``)
or re-decides the set read from a file (``--verify``); :func:`differences` compares the two.
File form (robots from 1, as ``pair_gains``), ``null`` when no set was asked:

``{"kind": "box", "lower": [[i, k, γ], ...], "upper": [[i, k, γ], ...], "margin": m}``
    band and global: every directed gain with ``lower ≤ γ_ik ≤ upper`` (one entry per
    directed pair of the formation) satisfies the claim with margin ``m``.
``{"kind": "face_box", ...}``
    global on graphs with cycles: see below.
``{"kind": "polyhedron", "inequalities": [{"coefficients": [[i, k, c], ...], "bound": b}, ...], "margin": m}``
    pointwise: the gains with ``Σ c·γ_ik ≤ b`` for every inequality are *exactly* the gains
    (within ``0 ≤ γ ≤ 2·γ⁰``) that satisfy the claim at the configuration with margin ``m``.

The box is **one relative radius** r around the certificate's gains, ``γ ∈ [(1 − r)γ⁰, (1 + r)γ⁰]``
(gains at 0 stay 0): one number a user can read as "every gain may be off by ±r·100 %", which
is what rounding, tuning and drift do; a per-gain box has no largest element (widening one gain
narrows another), so "the largest box" is only defined for one shape. r is the largest radius
whose worst-case margin over the box is :data:`KEEP` times the point margin, so that a set
never carries a margin at or below the floor (the radius at which the margin reaches 0 is
reported too, for information).

How each level decides a set (claims are linear in γ at fixed positions, so worst cases are
taken term by term; no enumeration of the 2^V corners):

band
    closed-form bounds: per edge ``margin_e(γ) = Σ_v R_ev γ_v`` (R = the LP's rows), whose
    minimum over a box is ``Σ_v min(R_ev l_v, R_ev u_v)`` exactly; re-checked by interval
    branch-and-bound with the gains as intervals (each gain enters one term of the edge's
    dW_e/dt, so the worst gain of each term is independent). Where the closed-form bounds fail
    (graphs with cycles) the interval bounds alone give the margin. A point proved only by the
    exact Putinar identity (the interval bounds cannot) gets no set. Where the point has an
    exact proof, the box gets one too (:func:`band_box_exact`, stored as
    ``gain_set.exact_proof``): dW_e/dt is affine in each neighbour gain and each enters one
    term, so the box claim holds iff the point claim holds at every corner of *that edge's*
    neighbour gains (with γ_ij + γ_ji at their lower bounds): one rational Putinar identity per
    edge and local corner (2^K for K neighbour gains, at most :data:`CORNER_MAX`), decided over
    ℚ; the set's margin is then the first of m, m(1 − 1e-6), m(1 − 1e-3) proven exactly.
global
    trees: ``sym Q(γ) ⪰ μ BᵀB`` with sym Q affine in γ; over the box
    ``λ_min(BᵀB; sym Q(γ)) ≥ μ(γ_c) − Σ_v h_v ‖L⁻¹ S_v L⁻ᵀ‖₂`` (γ_c the centre, h the half-widths,
    BᵀB = LLᵀ): Weyl's inequality term by term. Graphs with cycles: the face
    ``sym Q(γ) Z = 0`` makes every certifying set lower-dimensional (no box has interior
    there), so the set is certified *inside the face*: ``{"kind": "face_box", "lower", "upper",
    "determined", "margin"}`` bounds the face's free gains (its exact RREF parametrisation) by a
    relative box, the ``determined`` gains follow from them by the face equations, and Weyl's
    inequality is applied in the face's coordinates on range(Bᵀ). Gains off the face by any
    amount are not in the set.
pointwise
    the polyhedron above, from the same coefficient matrix as the level's LP.
local
    refused (not implemented).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from hybridform.certification import _exact, _exact_sos
from hybridform.certification._certificate import MARGIN_FLOOR, Certificate, Check, Level
from hybridform.certification._rational import exact_edges
from hybridform.certification._witness import _neighbours
from hybridform.certification.solvers._interval import Neighbour, prove_edge

__all__ = ["KEEP", "attach", "differences", "band_box_margin", "relative_box", "GainClaim"]

#: The certified box keeps this fraction of the point margin (its worst case over the box).
KEEP = 0.5

_BISECT = 12  # bisection steps of the radius where no closed form gives it (relative precision 2^-12)


def relative_box(gvec: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """``[(1 − r)γ, (1 + r)γ]``, r ≤ 1 (gains stay ≥ 0)."""
    return gvec * (1.0 - r), gvec * (1.0 + r)


def _floor(upper: np.ndarray) -> float:
    return MARGIN_FLOOR * max(float(np.max(np.abs(upper))) if upper.size else 0.0, 1e-300)


# -- band ---------------------------------------------------------------------------------
def _band_rows(ctx):
    g = ctx.graph
    a, Alpha, _ = g.band_coefficients(ctx.delta, ctx.band)
    Ssum = sp.csr_matrix((np.ones(g.V), (g.var_edge(), np.arange(g.V))), shape=(g.E, g.V))
    if np.any(a <= 0):
        return a, None
    R = -(sp.diags(1.0 / a) @ (Alpha - sp.diags(a) @ Ssum)).tocsr()  # margin_e(γ) = R γ (closed form)
    return a, R


def _closed_form(R, lower, upper) -> np.ndarray:
    """Per-edge worst case over the box of the closed-form margin (exact for that linear bound)."""
    Rp, Rn = R.maximum(0), R.minimum(0)
    return Rp @ lower + Rn @ upper


def _interval(ctx, a, lower, upper, claim=0.0) -> tuple[bool, float, int]:
    """Interval branch-and-bound with interval gains, proving ``dW_e/dt ≤ −claim·a_e·‖g_e‖`` on
    every edge: (every edge proved, margin ``min_e −upper_e/a_e`` of those bounds, edges proved)."""
    g = ctx.graph
    ups, proved = [], 0
    for e in range(g.E):
        _, nbs, _ = _neighbours(ctx, upper, e)
        _, nlo, _ = _neighbours(ctx, lower, e)
        nbs = [replace(nb, gi_lo=lo.gi, gj_lo=lo.gj) for nb, lo in zip(nbs, nlo)]
        S_lo = float(lower[2 * e] + lower[2 * e + 1])  # s_e ρ > 0 on the band (a_e > 0): worst at the lowest S_e
        p = prove_edge(S_lo, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band, offset=claim * float(a[e]))
        if not p.proved:
            return False, -math.inf, proved
        proved += 1
        ups.append(claim - p.upper / a[e])
    return True, float(min(ups)), proved


def band_box_margin(ctx, lower, upper, claim=None) -> tuple[float | None, str]:
    """The band claim's margin over the box ``[lower, upper]`` (None: not certified) and the route.

    Closed form first: its worst case term by term, confirmed by interval branch-and-bound with
    interval gains (every edge < 0). Where the closed form fails (cycles), the interval bounds
    decide the margin ``claim`` itself (every edge ``f + claim·a_e < 0``): the certified margin is
    then ``claim``. Above the floor or None."""
    a, R = _band_rows(ctx)
    if R is None:
        return None, "a desired length is at or above the band's lower end"
    fl = _floor(upper)
    E = ctx.graph.E
    cf = float(_closed_form(R, lower, upper).min())
    if cf > fl:
        ok, iv, n = _interval(ctx, a, lower, upper)
        if ok:
            return cf, (f"closed-form bounds, worst case term by term (margin {cf:.6g}), confirmed by interval "
                        f"branch-and-bound with interval gains on {E}/{E} edges")
        return None, (f"closed-form margin {cf:.6g}, but interval branch-and-bound with interval gains proves only "
                      f"{n}/{E} edges")
    if claim is None or not claim > fl:
        return None, (f"the closed-form bounds fail ({cf:.4g}) and no margin above the floor {fl:.3g} was given to the "
                      "interval bounds")
    ok, _, n = _interval(ctx, a, lower, upper, claim)
    if ok:
        return float(claim), (f"interval branch-and-bound with interval gains proves dW_e/dt <= -{claim:.6g}*a_e*|g_e| "
                              f"on {E}/{E} edges (the closed-form bounds fail on this graph: {cf:.4g})")
    return None, (f"interval branch-and-bound with interval gains proves margin {claim:.6g} on only {n}/{E} edges, "
                  f"and the closed-form margin over the box, {cf:.4g}, is not above the floor {fl:.3g}")


def _band_search(ctx, gvec, m0):
    """Largest relative radius r ≤ 1 whose box keeps KEEP·m0; (r, margin, route, r at margin 0 or None)."""
    a, R = _band_rows(ctx)
    target = KEEP * m0
    r0 = None
    if R is not None:
        P, N = R.maximum(0) @ gvec, -(R.minimum(0) @ gvec)  # margin_e(r) = (P − N)_e − r (P + N)_e
        cf0 = float((P - N).min())
        if cf0 > _floor(gvec):
            den = np.maximum(P + N, 1e-300)
            r0 = float(min(1.0, ((P - N) / den).min()))
            r = float(min(1.0, ((P - N - KEEP * cf0) / den).min()))
            for _ in range(8):  # the interval confirmation may run out of budget at the widest box: shrink
                m, how = band_box_margin(ctx, *relative_box(gvec, r))
                if m is not None:
                    return r, m, how, r0
                r *= 0.5
            return None, None, how, r0
    # interval bounds only: the worst case over the box grows with r (boxes are nested), so bisect
    m, how = band_box_margin(ctx, *relative_box(gvec, 1.0), claim=target)
    if m is not None:
        return 1.0, m, how, r0
    lo_r, hi_r, best = 0.0, 1.0, None
    for _ in range(_BISECT):
        mid = 0.5 * (lo_r + hi_r)
        m, h = band_box_margin(ctx, *relative_box(gvec, mid), claim=target)
        if m is not None:
            lo_r, best = mid, (m, h)
        else:
            hi_r, how = mid, h
    if best is None:
        return None, None, how, r0
    return lo_r, best[0], best[1], r0


# -- band: the exact proof of a box ------------------------------------------------------------
#: Most corners of one edge's neighbour gains proven exactly (2^K for K neighbour gains that vary).
CORNER_MAX = 64
#: Margins tried for the exact proof of a box's float margin m: m·(1 − r) (as for the point proof).
EXACT_STEPS = (0.0, 1e-6, 1e-3)


def _corners(ctx, lower, upper, e):
    """The corner gain sets of edge e's neighbours (each neighbour gain at its lower or upper
    bound, in a fixed order) as :class:`Neighbour` lists, and the neighbours' robot numbers.

    dW_e/dt is affine in each neighbour gain separately and each enters one term, so its
    maximum over the box at any positions is at one of these corners (with γ_ij + γ_ji at
    the lower bounds: its term is −(γ_ij + γ_ji)·s_e ρ with s_e ρ > 0 on the band); the box
    claim holds iff the point claim holds at every corner."""
    _, hi, ks = _neighbours(ctx, upper, e)
    _, lo, _ = _neighbours(ctx, lower, e)
    slots = []
    for n, (a, b) in enumerate(zip(lo, hi)):
        for side in ("i", "j"):
            ga, gb = getattr(a, "g" + side), getattr(b, "g" + side)
            if gb is not None:
                slots.append((n, side, (ga,) if ga == gb else (ga, gb)))
    combos = list(itertools.product(*[vals for *_, vals in slots]))
    out = []
    for combo in combos:
        nbs = list(hi)
        for (n, side, _), v in zip(slots, combo):
            nbs[n] = replace(nbs[n], **{"g" + side: float(v)})
        out.append([Neighbour(gi=nb.gi, ti=nb.ti, di=nb.di, gj=nb.gj, tj=nb.tj, dj=nb.dj) for nb in nbs])
    return out, ks


def _mutual(g, ks):
    pairs = set(g.edges)
    return tuple((c, d) for c in range(len(ks)) for d in range(c + 1, len(ks))
                 if (min(ks[c], ks[d]), max(ks[c], ks[d])) in pairs)


def band_box_exact(ctx, lower, upper, margin, stored=None):
    """Exact proof that every gain vector in the box satisfies the band claim with ``margin``:
    one rational Putinar identity per edge and corner (:func:`_corners`), found by Clarabel
    (``stored`` None) or read from the file, decided over ℚ by
    :func:`~hybridform.certification._exact_sos.check`. Returns ``(proved, data, how)``."""
    g = ctx.graph
    bits = stored["bits"] if stored else _exact_sos.BITS
    if stored is not None and (not isinstance(stored.get("edges"), list) or len(stored["edges"]) != g.E):
        return False, None, "the stored exact proof of the set does not have one entry per pair"
    edges, count = [], 0
    for e in range(g.E):
        corners, ks = _corners(ctx, lower, upper, e)
        if len(corners) > CORNER_MAX:
            return None, None, f"edge {e + 1} has {len(corners)} corners of its neighbour gains (> {CORNER_MAX})"
        mut = _mutual(g, ks)
        i, j = g.edges[e]
        pair = (float(lower[2 * e]), float(lower[2 * e + 1]))
        ent = stored["edges"][e] if stored else None
        if ent is not None and (ent.get("pair") != [i + 1, j + 1] or len(ent.get("corners", ())) != len(corners)):
            return False, None, f"edge {i + 1}-{j + 1}: the stored proof names another pair or corner count"
        proofs = []
        for c, nbs in enumerate(corners):
            def problem(use, nbs=nbs, pair=pair, e=e, mut=mut):
                return _exact_sos.edge_problem(pair, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band,
                                               margin, mut if use else ())
            if ent is None:
                ints, _, use, p = _exact_sos.find_cheapest(problem, bool(mut))
                if ints is None:
                    return None, None, f"edge {i + 1}-{j + 1}, corner {c + 1}: no strictly feasible Gram matrices"
            else:
                use, ints = bool(ent["corners"][c]["mutual"]), ent["corners"][c]["blocks"]
                p = problem(use)
            ok, how = _exact_sos.check(p, ints, bits)
            if not ok:
                return (False if stored else None), None, f"edge {i + 1}-{j + 1}, corner {c + 1}: {how}"
            proofs.append({"mutual": bool(use and mut), "blocks": ints})
            count += 1
        edges.append({"pair": [i + 1, j + 1], "corners": proofs})
    return True, {"method": "putinar-sos-rational-corners", "bits": bits, "edges": edges}, (
        f"{count} rational Putinar identities (every edge at every corner of its neighbour gains, gamma_ij + gamma_ji "
        "at the lower bounds) decided over the rationals")


def _band_exact_search(ctx, lower, upper, m):
    """The first margin m·(1 − r), r in EXACT_STEPS, whose box proof holds: (margin, data, how) or None."""
    how = ""
    for r in EXACT_STEPS:
        mm = m * (1.0 - r)
        if mm <= _floor(upper):
            break
        ok, data, how = band_box_exact(ctx, lower, upper, mm)
        if ok:
            return mm, data, how + ("" if r == 0.0 else f" at margin {m:.6g} x (1 - {r:g})")
    return None, None, how


# -- global (trees) -----------------------------------------------------------------------
def _global_parts(ctx):
    g = ctx.graph
    B = g.incidence().toarray()
    if np.linalg.matrix_rank(B) < g.E:
        return None
    L = np.linalg.cholesky(B.T @ B)
    Li = sla.solve_triangular(L, np.eye(g.E), lower=True)
    terms = g.sym_q_terms()
    norms = np.array([float(np.linalg.norm(Li @ S.toarray() @ Li.T, 2)) for S in terms])
    return Li, terms, norms


def global_box_margin(ctx, lower, upper, parts=None) -> tuple[float | None, str]:
    parts = _global_parts(ctx) if parts is None else parts
    if parts is None:
        return None, ("the graph has cycles: certifying gains lie in the face sym Q(gamma) Z = 0, a lower-dimensional "
                      "set with no box inside it; gain sets at the global level are certified on trees only")
    Li, terms, norms = parts
    c, h = 0.5 * (lower + upper), 0.5 * (upper - lower)
    M = ctx.graph.sym_q(c, terms)
    mu_c = float(np.linalg.eigvalsh(Li @ M @ Li.T)[0])
    m = mu_c - float(norms @ h)
    m -= 1e-12 * (abs(mu_c) + float(norms @ np.abs(c)))  # eigenvalue rounding, outwards
    if m <= _floor(upper):
        return None, f"margin over the box {m:.4g} is not above the floor {_floor(upper):.3g}"
    return m, (f"Weyl's inequality term by term: lambda_min at the box's centre {mu_c:.6g} minus "
               f"sum_v halfwidth_v |L^-1 S_v L^-T| = {float(norms @ h):.6g}")


def _global_search(ctx, gvec, m0):
    parts = _global_parts(ctx)
    if parts is None:
        return None, None, global_box_margin(ctx, gvec, gvec, parts)[1], None
    _, _, norms = parts
    s = float(norms @ gvec)
    r0 = min(1.0, m0 / s) if s > 0 else 1.0
    r = min(1.0, (1.0 - KEEP) * m0 / s) if s > 0 else 1.0
    m, how = global_box_margin(ctx, *relative_box(gvec, r), parts)
    return (r, m, how, r0) if m is not None else (None, None, how, r0)


# -- global on graphs with cycles: a box of the free gains inside the face ---------------------
def _face_parts(ctx):
    """The face {γ : sym Q(γ) Z = 0} parametrised exactly by its free gains (RREF): pivots, free,
    P (V × d, γ = P y), and F_j = Wnᵀ (Σ_v P_vj S_v) Wn on range(Bᵀ) normalised by BᵀB."""
    g = ctx.graph
    piv, free, R = _exact.face_basis(g)
    P = _exact.face_matrix(g.V, piv, free, R)
    B = g.incidence().toarray()
    lam, vec = np.linalg.eigh(B.T @ B)
    keep = lam > 1e-9 * lam.max()
    Wn = vec[:, keep] @ np.diag(lam[keep] ** -0.5)
    terms = g.sym_q_terms()
    F = []
    for j in range(P.shape[1]):
        Mj = sum((P[v, j] * terms[v] for v in range(g.V) if P[v, j] != 0.0), sp.csr_matrix((g.E, g.E)))
        F.append(Wn.T @ (Mj @ Wn))
    norms = np.array([float(np.linalg.norm(f, 2)) for f in F])
    return piv, free, P, F, norms


def face_box_margin(ctx, ylo, yhi, parts=None) -> tuple[float | None, str]:
    """Margin of ``sym Q(γ) ⪰ m BᵀB`` over every γ on the face whose free gains lie in ``[ylo, yhi]``
    (Weyl term by term in the face's coordinates)."""
    piv, free, P, F, norms = _face_parts(ctx) if parts is None else parts
    c, h = 0.5 * (ylo + yhi), 0.5 * (yhi - ylo)
    M = sum(cj * Fj for cj, Fj in zip(c, F))
    mu_c = float(np.linalg.eigvalsh(0.5 * (M + M.T))[0])
    m = mu_c - float(norms @ h) - 1e-12 * (abs(mu_c) + float(norms @ np.abs(c)))  # eigenvalue rounding, outwards
    fl = _floor(np.abs(P) @ np.maximum(np.abs(ylo), np.abs(yhi)))
    if m <= fl:
        return None, f"margin over the face box {m:.4g} is not above the floor {fl:.3g}"
    return m, (f"inside the face sym Q(gamma) Z = 0 ({len(free)} free gains, {len(piv)} determined by them exactly): "
               f"Weyl's inequality term by term, lambda_min at the box's centre {mu_c:.6g} minus "
               f"sum_j halfwidth_j |F_j| = {float(norms @ h):.6g}")


def _face_json(ctx, piv, free, ylo, yhi, margin) -> dict:
    rob, nei = ctx.graph.var_robot(), ctx.graph.var_neighbor()
    lst = lambda y: [[int(rob[v]) + 1, int(nei[v]) + 1, float(x)] for v, x in zip(free, y)]  # noqa: E731
    return {"kind": "face_box", "lower": lst(ylo), "upper": lst(yhi),
            "determined": [[int(rob[v]) + 1, int(nei[v]) + 1] for v in piv], "margin": float(margin)}


def _attach_face(ctx, cert, gvec, stored):
    if cert.check("in_face") is None or not cert.check("in_face").passed:
        return replace(cert, checks=cert.checks + (Check("gain_box", None, None, "no gain set: the gains are not "
                                                         "exactly on the face"),))
    parts = _face_parts(ctx)
    piv, free, P, F, norms = parts
    y0 = gvec[free]
    face_words = ("every gain vector on the face sym Q(gamma) Z = 0 (the set of certifying gains is lower-dimensional "
                  "on a graph with cycles: gains off the face by any amount are not certified) whose free gains ")
    if stored is not None:
        if stored.get("kind") != "face_box":
            return replace(cert, checks=cert.checks + (Check(
                "gain_box", False, None, f"on a graph with cycles the global level certifies a face_box, the file has "
                f"a {stored.get('kind')!r}"),))
        rob, nei = ctx.graph.var_robot(), ctx.graph.var_neighbor()
        names = [[int(rob[v]) + 1, int(nei[v]) + 1] for v in free]
        if [t[:2] for t in stored["lower"]] != names or [t[:2] for t in stored["upper"]] != names or \
                stored["determined"] != [[int(rob[v]) + 1, int(nei[v]) + 1] for v in piv]:
            return replace(cert, checks=cert.checks + (Check(
                "gain_box", False, None, "the file's face_box does not name this face's free and determined gains"),))
        ylo = np.array([t[2] for t in stored["lower"]], float)
        yhi = np.array([t[2] for t in stored["upper"]], float)
        if np.any(ylo > y0) or np.any(yhi < y0):
            return replace(cert, checks=cert.checks + (Check(
                "gain_box", False, None, "the file's box does not contain the certificate's gains"),))
        r = _radius(y0, ylo, yhi)
    else:
        s = float(norms @ y0)
        r = min(1.0, (1.0 - KEEP) * cert.margin / s) if s > 0 else 1.0
        ylo, yhi = relative_box(y0, r)
    m, how = face_box_margin(ctx, ylo, yhi, parts)
    if m is None:
        return replace(cert, checks=cert.checks + (Check("gain_box", False if stored else None, None,
                                                         f"the face box is not certified: {how}"),))
    chk = Check("gain_box", True, m, face_words + f"lie in [(1 - r) gamma, (1 + r) gamma], r = {r:.4g}, satisfies the "
                f"global claim with margin {m:.6g} ({m / cert.margin:.3g} x the point margin): {how}; float proof")
    return replace(cert, checks=cert.checks + (chk,), gain_set=_face_json(ctx, piv, free, ylo, yhi, m))


# -- pointwise (polyhedron) ---------------------------------------------------------------
def _pointwise_poly(ctx, x, gvec, margin):
    """The H-representation {γ : Σ_v A_ev γ_v / n_e ≤ −margin (active e); 0 ≤ γ_v ≤ 2γ⁰_v}."""
    g = ctx.graph
    # sensed and at rest decided exactly, as the pointwise level decides them (at rest: g_e = 0
    # exactly); an edge near rest keeps its inequality
    sensed, at_rest, _, _ = exact_edges(g, x, ctx.delta, np.zeros(g.V))
    G = g.grads(x)
    n2 = np.sum(G * G, axis=1)
    active = sensed & ~at_rest
    if np.any(n2[active] == 0.0):  # |g_e|^2 underflows in floats although g_e != 0: no float H-representation
        return None
    A = g.dwdt_matrix(G).tocsr()
    rows = []
    for e in np.flatnonzero(active):
        row = A[e]
        rows.append(([(int(v), float(c) / n2[e]) for v, c in zip(row.indices, row.data) if c != 0.0], -float(margin)))
    free = sensed[g.var_edge()]
    up = np.where(free, 2.0 * gvec, 0.0)
    for v in range(g.V):
        rows.append(([(v, 1.0)], float(up[v])))
        rows.append(([(v, -1.0)], 0.0))
    return rows


def _poly_json(ctx, rows, margin):
    rob, nei = ctx.graph.var_robot(), ctx.graph.var_neighbor()
    return {"kind": "polyhedron",
            "inequalities": [{"coefficients": [[int(rob[v]) + 1, int(nei[v]) + 1, c] for v, c in coef], "bound": b}
                             for coef, b in rows],
            "margin": float(margin)}


# -- file form ------------------------------------------------------------------------------
def _box_json(ctx, lower, upper, margin, exact_proof=None) -> dict:
    g = ctx.graph
    lst = lambda v: [[i + 1, k + 1, float(x)] for i, k, x in g.gain_list(v)]  # noqa: E731
    out = {"kind": "box", "lower": lst(lower), "upper": lst(upper), "margin": float(margin)}
    if exact_proof is not None:
        out["exact_proof"] = exact_proof  # band: the set's exact proof (see band_box_exact)
    return out


def _box_from_json(ctx, data) -> tuple[np.ndarray, np.ndarray] | str:
    g = ctx.graph
    idx = g.index()
    out = []
    for side in ("lower", "upper"):
        v = np.full(g.V, np.nan)
        for i, k, x in data[side]:
            key = (i - 1, k - 1)
            if key not in idx:
                return f"gain_set.{side}: gamma_{i}{k} is not a directed pair of the formation"
            if not np.isnan(v[idx[key]]):
                return f"gain_set.{side}: gamma_{i}{k} given twice"
            v[idx[key]] = x
        if np.isnan(v).any():
            m = int(np.flatnonzero(np.isnan(v))[0])
            return (f"gain_set.{side}: gamma_{g.var_robot()[m] + 1}{g.var_neighbor()[m] + 1} is missing (the set must "
                    "bound every directed gain of the formation)")
        out.append(v)
    return out[0], out[1]


def _radius(gvec, lower, upper) -> float:
    nz = gvec > 0
    if not nz.any():
        return 0.0
    return float(min(np.min((gvec[nz] - lower[nz]) / gvec[nz]), np.min((upper[nz] - gvec[nz]) / gvec[nz])))


# -- attach / re-decide ---------------------------------------------------------------------
def attach(ctx, cert: Certificate, request) -> Certificate:
    """Add the certified set to ``cert`` (``request`` True) or re-decide a file's set (a dict).

    Only a certified point gets a set; a set that cannot be certified leaves ``gain_set``
    None and says why in the check ``gain_box`` (informational)."""
    if not request:
        return cert
    stored = request if isinstance(request, dict) else None
    if not cert.certified:
        chk = Check("gain_box", None, None, "no gain set: the point gains are not certified")
        return replace(cert, checks=cert.checks + (chk,))
    gvec, _ = ctx.graph.gain_vector(cert.gains)
    lev = cert.level
    if lev is Level.POINTWISE:
        return _attach_pointwise(ctx, cert, gvec, stored)
    if lev is Level.GLOBAL and _global_parts(ctx) is None:
        return _attach_face(ctx, cert, gvec, stored)
    if lev is Level.LOCAL:
        chk = Check("gain_box", None, None, "no gain set: gain sets are certified at the band, global and pointwise "
                    "levels (the local level's second-order claim is not linear in the gains' box)")
        return replace(cert, checks=cert.checks + (chk,))
    if stored is not None:
        if stored.get("kind") != "box":
            chk = Check("gain_box", False, None, f"the {lev.value} level certifies boxes, the file has a "
                        f"{stored.get('kind')!r}")
            return replace(cert, checks=cert.checks + (chk,))
        box = _box_from_json(ctx, stored)
        if isinstance(box, str):
            return replace(cert, checks=cert.checks + (Check("gain_box", False, None, box),))
        lower, upper = box
        if np.any(lower > gvec) or np.any(upper < gvec):
            return replace(cert, checks=cert.checks + (Check(
                "gain_box", False, None, "the file's box does not contain the certificate's gains"),))
        r, r0 = _radius(gvec, lower, upper), None
        if lev is Level.BAND and stored.get("exact_proof") is not None:
            ok, data, how = band_box_exact(ctx, lower, upper, stored["margin"], stored["exact_proof"])
            if not ok:
                return replace(cert, checks=cert.checks + (Check(
                    "gain_box", False, None, f"the set's stored exact proof fails: {how}"),))
            chk = Check("gain_box", True, stored["margin"], f"every gain vector in the box (relative radius r = "
                        f"{r:.4g}) satisfies the band claim with margin {stored['margin']:.6g}, proven exactly: {how}")
            return replace(cert, checks=cert.checks + (chk,), gain_set=_box_json(ctx, lower, upper, stored["margin"],
                                                                                 data))
        m, how = (band_box_margin(ctx, lower, upper, claim=stored["margin"]) if lev is Level.BAND
                  else global_box_margin(ctx, lower, upper))
    else:
        search = _band_search if lev is Level.BAND else _global_search
        r, m, how, r0 = search(ctx, gvec, cert.margin)
        if r is None:
            chk = Check("gain_box", None, None, f"no gain set certified around these gains: {how}")
            return replace(cert, checks=cert.checks + (chk,))
        lower, upper = relative_box(gvec, r)
    if m is None:
        chk = Check("gain_box", False, None, f"the box is not certified: {how}")
        return replace(cert, checks=cert.checks + (chk,))
    extra = "" if r0 is None else f"; the closed-form margin reaches 0 at r = {r0:.4g}"
    exact, edata = "", None
    if cert.exact_proof is not None and lev is Level.BAND and stored is None:
        mx, edata, ehow = _band_exact_search(ctx, lower, upper, m)
        if mx is not None:
            m, exact = mx, f"; proven exactly: {ehow}"
        else:
            exact = f"; the exact proof covers the point gains only ({ehow}), the set's proof is in floats"
    chk = Check("gain_box", True, m,
                f"every gain vector in the box gamma_ik in [(1 - r) gamma_ik, (1 + r) gamma_ik], relative radius "
                f"r = {r:.4g} (gains at 0 stay 0), satisfies the {lev.value} claim with margin {m:.6g} "
                f"({m / cert.margin:.3g} x the point margin): {how}{extra}{exact}")
    return replace(cert, checks=cert.checks + (chk,), gain_set=_box_json(ctx, lower, upper, m, edata))


def _attach_pointwise(ctx, cert, gvec, stored):
    x = np.asarray(cert.configuration, dtype=float)
    margin = KEEP * cert.margin if stored is None else stored.get("margin")
    if stored is not None and stored.get("kind") != "polyhedron":
        return replace(cert, checks=cert.checks + (Check(
            "gain_box", False, None, f"the pointwise level certifies polyhedra, the file has a {stored.get('kind')!r}"),))
    up = 2.0 * float(np.max(gvec)) if gvec.size else 0.0
    if stored is not None and isinstance(margin, int | float) and margin > cert.margin:
        return replace(cert, checks=cert.checks + (Check(
            "gain_box", False, None, f"the set's margin {margin!r} is above the point margin {cert.margin!r}: the "
            "certificate's own gains are not in that set"),))
    if not isinstance(margin, int | float) or isinstance(margin, bool) or not margin > MARGIN_FLOOR * max(up, 1e-300):
        return replace(cert, checks=cert.checks + (Check(
            "gain_box", False, None, f"the set's margin {margin!r} is not above the floor"),))
    rows = _pointwise_poly(ctx, x, gvec, margin)
    if rows is None:
        return replace(cert, checks=cert.checks + (Check(
            "gain_box", False, None, "an edge is so near rest that |g_e|^2 underflows in floating point: the "
            "polyhedron cannot be written; move the configuration away from rest"),))
    data = _poly_json(ctx, rows, margin)
    chk = Check("gain_box", True, float(margin),
                f"the gains gamma with 0 <= gamma <= 2 gamma0 that satisfy every sensed edge's dW_e/dt <= "
                f"-{margin:.6g}*|g_e|^2 at this configuration are exactly the polyhedron of {len(rows)} inequalities "
                f"(gain_set.inequalities: one per sensed edge not at rest, coefficients A_e/|g_e|^2 of dW_e/dt = A_e "
                f"gamma, and the bounds); margin {KEEP:g} x the point margin")
    return replace(cert, checks=cert.checks + (chk,), gain_set=data)


def differences(stored: dict | None, rec: Certificate, rtol: float) -> list[str]:
    """What a file's ``gain_set`` claims that the re-decision does not give."""
    if stored is None:
        return []
    chk = rec.check("gain_box")
    if rec.gain_set is None:
        why = chk.detail if chk is not None else "no set re-decided"
        return [f"gain_set: the re-check does not certify the file's {stored['kind']} at margin {stored['margin']!r} "
                f"(a set wider than its proof covers, or a margin it does not have): {why}"]
    m, mr = stored["margin"], rec.gain_set["margin"]
    out = []
    if stored["kind"] == "polyhedron":
        if not _same_poly(stored["inequalities"], rec.gain_set["inequalities"], rtol):
            out.append("gain_set: the file's polyhedron is not the set of gains that satisfy the claim at this "
                       "configuration (its inequalities differ from the re-derived ones)")
    elif abs(m - mr) > rtol * max(abs(m), 1e-300):
        out.append(f"gain_set: the file says every gain in its box has margin {m!r}, the re-check of that box gives "
                   f"{mr!r}" + (": the box is wider than its proof covers" if mr < m else ""))
    return out


def _same_poly(a, b, rtol) -> bool:
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b):
        if len(ra["coefficients"]) != len(rb["coefficients"]):
            return False
        for (i, k, c), (i2, k2, c2) in zip(ra["coefficients"], rb["coefficients"]):
            if (i, k) != (i2, k2) or abs(c - c2) > rtol * max(abs(c), abs(c2), 1e-300):
                return False
        if abs(ra["bound"] - rb["bound"]) > rtol * max(abs(ra["bound"]), abs(rb["bound"]), 1e-300):
            return False
    return True


# -- the claim as a function of the gains (what a report's slices shade) -------------------------
class GainClaim:
    """A certificate's claim evaluated at other gains: the level's own margin of the claim at each
    row of a gain matrix, by the formulas that decide the set (closed-form band bounds, Weyl's
    λ_min of sym Q(γ), the pointwise inequalities), so a picture of the set shows what the
    certifier decides and nothing re-derived.

    Attributes
    ----------
    level : Level
    kind : str
        ``"box"``, ``"face_box"`` or ``"polyhedron"`` (the set's kind in the file).
    variables : tuple of (int, int)
        The directed gains γ_ik (0-based robots) of the coordinates ``y`` the claim is a
        function of: every directed gain of the formation, or on the face (``face_box``) the
        face's free gains.
    center : ndarray
        The certificate's gains in those coordinates.
    lift : ndarray
        (V, d) map from the coordinates to every directed gain (identity off the face; on the
        face its exact RREF parametrisation: the determined gains follow the free ones).
    shading : str
        What :meth:`margins` evaluates, in words.
    """

    def __init__(self, ctx, level, kind, gvec, x=None):
        self.level, self.kind = level, kind
        g = ctx.graph
        rob, nei = g.var_robot(), g.var_neighbor()
        self._ctx = ctx
        if kind == "face_box":
            piv, free, P, F, _ = _face_parts(ctx)
            self._F = np.stack([0.5 * (f + f.T) for f in F]) if F else np.zeros((0, 0, 0))
            self.variables = tuple((int(rob[v]), int(nei[v])) for v in free)
            self.center, self.lift = gvec[free].copy(), P
            self.shading = ("the global level's margin inside the face sym Q(gamma) Z = 0: lambda_min of sym Q(gamma) "
                            "on range(B^T), normalised by B^T B (the determined gains follow the free ones)")
            return
        self.variables = tuple((int(r), int(k)) for r, k in zip(rob, nei))
        self.center, self.lift = gvec.copy(), np.eye(g.V)
        if level is Level.BAND:
            _, self._R = _band_rows(ctx)
            self.shading = ("the band level's closed-form margin min_e sum_v R_ev gamma_v (exact on trees; on graphs "
                            "with cycles a sufficient bound that the interval bounds may improve)")
        elif level is Level.GLOBAL:
            Li, terms, _ = _global_parts(ctx)
            self._Li, self._terms = Li, terms
            # the E x E terms stacked when they fit in ~80 MB, else summed per gain vector
            self._T = np.stack([Li @ S.toarray() @ Li.T for S in terms]) if g.V * g.E * g.E <= 10_000_000 else None
            self.shading = "the global level's margin lambda_min(B^T B; sym Q(gamma)) (exact: an eigenvalue)"
        else:
            sensed, at_rest, _, _ = exact_edges(g, x, ctx.delta, np.zeros(g.V))
            G = g.grads(x)
            n2 = np.sum(G * G, axis=1)
            active = sensed & ~at_rest
            A = g.dwdt_matrix(G).tocsr()
            self._A = sp.diags(1.0 / n2[active]) @ A[np.flatnonzero(active)]
            self.shading = ("the pointwise level's margin min_e -dW_e/dt / |g_e|^2 over the sensed edges at the "
                            "certificate's configuration (exact: dW_e/dt is linear in the gains there)")

    def margins(self, y: np.ndarray) -> np.ndarray:
        """The claim's margin at each row of ``y`` ((K, d) in :attr:`variables`' coordinates),
        in chunks of rows (memory stays O(chunk × size) for large formations)."""
        y = np.atleast_2d(np.asarray(y, dtype=float))
        return np.concatenate([self._margins(y[k:k + 256]) for k in range(0, len(y), 256)]) if len(y) else np.zeros(0)

    def _margins(self, y: np.ndarray) -> np.ndarray:
        if self.kind == "face_box":
            M = np.einsum("kj,jab->kab", y, self._F)
            return np.linalg.eigvalsh(M)[:, 0] if M.shape[1] else np.full(len(y), np.inf)
        if self.level is Level.BAND:
            if self._R is None:
                return np.full(len(y), -np.inf)
            return np.asarray((self._R @ y.T).min(axis=0)).ravel()
        if self.level is Level.GLOBAL:
            if self._T is None:
                g = self._ctx.graph
                return np.array([float(np.linalg.eigvalsh(self._Li @ g.sym_q(row, self._terms) @ self._Li.T)[0])
                                 for row in y])
            M = np.einsum("kv,vab->kab", y, self._T)
            return np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, 1, 2)))[:, 0]
        if self._A.shape[0] == 0:
            return np.full(len(y), np.inf)
        return np.asarray((-(self._A @ y.T)).min(axis=0)).ravel()
