"""The ``band`` level: every edge in the band below δ shrinks (closed-form LP; SOS gain search
where it fails on small formations; interval branch-and-bound and SOS re-checks; on small
formations an exact rational SOS proof of the certified margin, stored in the certificate).

``exact`` (argument of :func:`band`): ``False`` — no exact proof; ``True`` — search one
(cvxpy + Clarabel, :func:`~hybridform.certification._exact_sos.find`) and decide it exactly;
``Stored(margin, data)`` — decide a proof read from a certificate file, without a solver.
A certified verdict whose exact proof passed rests on that proof (``Certificate.proof``);
where the interval bounds cannot prove an edge (they drop the range constraint between two
neighbours that are themselves a pair, which the exact identity uses), an exact proof alone
certifies, with the margin it proves.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from hybridform.certification import _exact_sos, _progress
from hybridform.certification._certificate import Check, Level, SolverInfo
from hybridform.certification._witness import (
    _band_counterexample,
    _components,
    _neighbours,
)
from hybridform.certification.levels import _band_types
from hybridform.certification.levels._common import (
    _no_solver,
    _ok,
    _solver,
    _status_reason,
)
from hybridform.certification.solvers import _conic
from hybridform.certification.solvers._conic import INACCURATE, OPTIMAL
from hybridform.certification.solvers._interval import prove_edge
from hybridform.certification.solvers._sos import band_sos
from hybridform.certification.solvers._sos_search import search_band_sos

band_sos = _progress.staged(_progress.Stage.SOS, band_sos)  # reports the stage; the solver is unchanged


@dataclass(frozen=True)
class Stored:
    """An exact proof read from a file: the file's margin and its ``exact_proof`` (or None)."""

    margin: float | None
    data: dict | None
    #: The file's ``interval_bnb`` verdict (None: its certificate rests on the exact proof alone,
    #: so the re-check decides the stored proof first instead of re-running the branch-and-bound;
    #: a route order, not a claim: a stored proof that fails falls back to every other route).
    interval: bool | None = False


# -- band ---------------------------------------------------------------------------------
def band(ctx, *, sos: bool, sos_search: bool = False, exact=False, types: bool = False):
    """``types``: where the closed-form bounds fail, try the per-type route
    (:mod:`~hybridform.certification.levels._band_types`) when the formation has at most
    ``MAX_TYPES`` neighbourhood types. A stored per-type proof is decided as stored (no search)."""
    if isinstance(exact, Stored) and _band_types.is_typed(exact.data):
        return _band_types.stored(ctx, exact, _no_solver("per-type exact proof of fixed gains"))
    cert = _band(ctx, sos=sos, sos_search=sos_search, exact=exact, types=types)
    if cert.certified and cert.exact_proof is None and exact is not False:
        cert = _attach_exact(ctx, cert, exact)
    return cert


def _band(ctx, *, sos, sos_search, exact, types=False):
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
    if types and not lp_ok and _ok(solver.status):
        T = _band_types.typing(g)
        if T.count <= _band_types.MAX_TYPES:
            done = (_band_types.search(ctx, T, checks) if ctx.gains is None else
                    _band_types.fixed(ctx, T, gvec, checks, _no_solver("per-type exact proof of fixed gains")))
            if done is not None:
                return done
        else:
            checks.append(Check("band_types_search", None, float(T.count),
                                f"{T.count} neighbourhood types, above the {_band_types.MAX_TYPES} the per-type route "
                                "tries (its cost is per type): not tried"))
    if sos_search and not lp_ok and _ok(solver.status):
        done = _band_exact(ctx, a, gvec, solver, sos, checks, exact)
        if done is not None:
            return done
    # independent re-check: interval branch-and-bound on the exact edge-local expression.
    # When the closed-form bounds already fail, the verdict is "not certified" whatever
    # the re-check says; then only the worst edge is bounded (for its witness).
    todo = range(g.E) if lp_ok or not _ok(solver.status) else [int(np.argmin(per_edge))]
    proofs, seen = {}, {}
    for e in todo:
        S, nbs, _ = _neighbours(ctx, gvec, e)
        # equal inputs give equal bounds (the branch-and-bound is deterministic): bound each once
        key = (S, float(g.tau[e]), float(g.dist[e]), tuple(nbs))
        if key not in seen:
            seen[key] = prove_edge(S, key[1], key[2], nbs, ctx.delta, ctx.band)
        proofs[e] = seen[key]
    nproved = sum(p.proved for p in proofs.values())
    worst = max(p.upper for p in proofs.values())
    checks.append(Check("interval_bnb", nproved == g.E, worst,
                        f"{nproved}/{len(proofs)} edges proved" + ("" if len(proofs) == g.E else
                        " (only the edge with the worst closed-form bound was bounded: the bounds already fail)") +
                        ": max over those edges of the outward-rounded upper bound of dW_e/dt/|g_e| on the band "
                        "(must be < 0)"))
    if sos:
        checks.append(_sos_recheck(ctx, gvec))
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


def _band_exact(ctx, a, gvec_lp, lp_solver, sos, checks, exact=False):
    """The closed-form bounds failed: decide the band claim edge by edge without them.

    Candidates: for a search, the gains of one joint SOS program
    (:mod:`~hybridform.certification.solvers._sos_search`, only if its status is
    ``optimal``), then the LP's gains; for fixed gains, the gains. The first candidate
    bounded below zero on every edge by interval branch-and-bound (and, for a search or with
    ``sos``, by the float-checked SOS bound at fixed gains) is certified, with margin ``min_e −upper_e / a_e``
    from the interval bounds, so a re-check of those gains without any solver reproduces
    verdict and margin. With ``exact`` (not False), candidates no interval bound proves get the
    exact route (:func:`_band_sos_only`): a search first adds the gains of a second joint SOS
    program with the neighbours' mutual range (and an ``optimal_inaccurate`` first program's
    gains: on this route a program only proposes). Returns ``None`` when no candidate passes
    (the caller then reports the closed-form failure); a search appends what it tried to ``checks``.
    """
    g = ctx.graph
    if isinstance(exact, Stored) and exact.data is not None and exact.interval is None and ctx.gains is not None:
        # cheapest sound proof first: the file's own (the interval bounds did not prove it at certification)
        cert = _band_sos_only(ctx, ctx.gains, checks, _no_solver("interval branch-and-bound of fixed gains"),
                              "the given gains", exact)
        if cert is not None:
            return cert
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
                          "gains from the joint SOS search", res.margin))
        cands.append((gvec_lp, lp_solver, "the LP's gains", None))
    else:
        cands.append((ctx.gains, _no_solver("interval branch-and-bound of fixed gains"), "the given gains", None))
    # searched gains always get the fixed-gain SOS re-check too (the program's status is not trusted);
    # fixed gains only when asked (a re-check of a file runs without solvers)
    for gvec, solver, src, _ in cands:
        cert = _band_exact_gains(ctx, a, gvec, sos or ctx.gains is None, checks, solver, src)
        if cert is not None:
            return cert
    if exact is not False:
        if ctx.gains is None:
            # the exact identity uses the neighbours' mutual range: search again with it. Nothing
            # of the program is trusted on this route (the exact check decides), so an inaccurate
            # status may still propose gains
            mres = search_band_sos(g, ctx.delta, ctx.band, a, np.full(g.V, ctx.lo), ctx.hi_vec, mutual=True)
            checks.append(Check("sos_search_mutual", None, mres.margin,
                                f"joint SOS gain search with the neighbours' mutual range ({mres.time_s:.2f} s): status "
                                f"{mres.status!r}; a proposal for the exact proof"))
            proposals = [(mres, " with the mutual range")] + ([] if ok else [(res, "")])  # (res is in cands if ok)
            for at, (r_, what) in enumerate(proposals):
                if r_.status in (OPTIMAL, INACCURATE) and r_.gains is not None and r_.margin is not None:
                    cands.insert(at, (r_.gains, SolverInfo(f"cvxpy+clarabel (joint SOS gain search{what})", r_.status,
                                                           r_.time_s),
                                      f"gains from the joint SOS search{what} (status {r_.status}: a proposal, decided "
                                      "exactly)", r_.margin))
        for gvec, solver, src, prog in cands:
            cert = _band_sos_only(ctx, gvec, checks, solver, src, exact, prog)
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
        out.append(_sos_recheck(ctx, gvec))
        sok = out[-1].passed
        if not sok:
            return None
    reason = (f"every edge shrinks in the band: dW_e/dt <= -{margin:.4g}*a_e*|g_e| (interval branch-and-bound on every "
              "edge" + (", confirmed by SOS at fixed gains" if sos else "") + f"; {src}; the closed-form bounds alone "
              "do not show it)")
    return ctx.base(Level.BAND, certified=True, margin=margin, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=out)


def _sos_recheck(ctx, gvec) -> Check:
    """The fixed-gain SOS (Putinar) bound of every edge, as one check."""
    g = ctx.graph
    srs = []
    for e in range(g.E):
        S, nbs, _ = _neighbours(ctx, gvec, e)
        srs.append(band_sos(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band))
    ub = max((r.upper_safe for r in srs if r.upper_safe is not None), default=None)
    return Check("sos_putinar", all(r.proved for r in srs), ub,
                 f"{sum(r.proved for r in srs)}/{g.E} edges proved by a degree-4 Putinar certificate at fixed gains "
                 f"(cvxpy + Clarabel, statuses {sorted({r.status for r in srs})}, {sum(r.time_s for r in srs):.2f} s); "
                 "value = max safe upper bound")


# -- exact rational proofs ------------------------------------------------------------------
def _mutual(g, ks) -> tuple[tuple[int, int], ...]:
    """Positions (c, d) in the neighbour list ``ks`` of two neighbours that are a formation pair."""
    pairs = set(g.edges)
    return tuple((c, d) for c in range(len(ks)) for d in range(c + 1, len(ks))
                 if (min(ks[c], ks[d]), max(ks[c], ks[d])) in pairs)


def _exact_edges(ctx, gvec, margin, exact) -> tuple[Check, dict | None]:
    """Exact proof of ``dW_e/dt ≤ −margin·a_e·‖g_e‖`` on every edge: found (``exact`` True) or
    read (:class:`Stored`), then decided by :func:`~hybridform.certification._exact_sos.check`.

    Returns the check ``band_exact`` (passed True: proven; False: a stored proof fails; None:
    no proof found at this margin, informational) and the proof data when it passed."""
    _progress.stage(_progress.Stage.EXACT)
    g = ctx.graph
    t0 = time.perf_counter()
    stored = exact.data if isinstance(exact, Stored) else None
    if isinstance(exact, Stored):
        if stored is None:
            return None, None
        bad = _exact_sos.malformed(stored, g)
        if bad:
            return Check("band_exact", False, None, f"the stored exact proof is malformed: {bad}"), None
    bits = stored["bits"] if stored else _exact_sos.BITS
    edges, nmut = [], 0
    for e in range(g.E):
        _, nbs, ks = _neighbours(ctx, gvec, e)
        mut = _mutual(g, ks)
        i, j = g.edges[e]

        def problem(use, nbs=nbs, mut=mut, e=e):
            pair = (float(gvec[2 * e]), float(gvec[2 * e + 1]))  # γ_ij + γ_ji summed exactly, not in floats
            return _exact_sos.edge_problem(pair, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band, margin,
                                           mut if use else ())
        if stored is None:
            ints, lam, use, p = _exact_sos.find_cheapest(problem, bool(mut))
            if ints is None:
                return Check("band_exact", None, None,
                             f"no exact proof at margin {margin:.6g}: edge {i + 1}-{j + 1}'s SOS program found no "
                             f"strictly feasible Gram matrices (smallest eigenvalue {lam!r})"), None
        else:
            use, ints = stored["edges"][e]["mutual"], stored["edges"][e]["blocks"]
            p = problem(use)
        nmut += len(mut) if use else 0
        ok, how = _exact_sos.check(p, ints, bits)
        if not ok:
            return Check("band_exact", False if stored else None, None,
                         f"edge {i + 1}-{j + 1}: the exact check refuses the proof: {how}"), None
        edges.append({"pair": [i + 1, j + 1], "mutual": bool(use and mut), "blocks": ints})
    data = {"method": "putinar-sos-rational", "bits": bits, "edges": edges}
    return Check("band_exact", True, None,
                 f"{g.E}/{g.E} edges proved exactly at margin {margin!r}: per edge a Putinar identity "
                 "-f/delta^3 - margin*a_e/delta^3 = sum of (Gram-matrix squares) x (band, range and, for "
                 f"{nmut} neighbour pairs, mutual-range multipliers), with the Gram matrices stored as integers x 2^-{bits}; "
                 "decided over the rationals: the residual projected into the h = 1 blocks (Peyrl-Parrilo), "
                 f"identity zero, every block PSD by LDL^T ({time.perf_counter() - t0:.2f} s)"), data


#: Margins tried for the exact proof of a float-certified margin m: m·(1 − r) for r here. Where
#: the float margin is tight (the closed-form LP is exact on trees) no strictly feasible Gram
#: matrices exist at m itself; the first margin proven exactly becomes the certificate's.
EXACT_STEPS = (0.0, 1e-6, 1e-3)


def _attach_exact(ctx, cert, exact):
    """A certified verdict from the float route: add its exact proof when one is found, at the
    first margin of :data:`EXACT_STEPS` (found), or at the file's margin (:class:`Stored`;
    taken as the margin only when it is the float margin times one of those steps)."""
    gvec, _ = ctx.graph.gain_vector(cert.gains)
    if isinstance(exact, Stored):
        m = exact.margin if exact.margin is not None else cert.margin
        if m <= ctx.floor(gvec):  # the file's margin proves nothing at or below the floor
            chk = Check("band_exact", False, None, f"the file's margin {m:.6g} is not above the floor "
                        f"{ctx.floor(gvec):.3g}: an identity at that margin does not show that any edge shrinks")
            return replace(cert, certified=False, checks=cert.checks + (chk,),
                           reason=cert.reason + "; but the file's margin is not above the floor")
        chk, data = _exact_edges(ctx, gvec, m, exact)
        if chk is None:
            return cert
        if chk.passed is False:  # a stored proof that does not decide: the file's claim is not proven
            return replace(cert, certified=False, checks=cert.checks + (chk,),
                           reason=cert.reason + "; but its stored exact proof fails: " + chk.detail)
        # the file's margin is the float margin times one of the steps (up to its last bits), or it is not
        # this re-check's margin and the caller's comparison names the difference
        step = any(abs(m - cert.margin * (1.0 - r)) <= 1e-12 * abs(m) for r in EXACT_STEPS)
        return replace(cert, checks=cert.checks + (chk,), exact_proof=data, margin=m if step else cert.margin)
    for r in EXACT_STEPS:
        m = cert.margin * (1.0 - r)
        chk, data = _exact_edges(ctx, gvec, m, exact)
        if chk.passed:
            note = "" if r == 0.0 else (f"; margin {cert.margin:.6g} x (1 - {r:g}) = {m:.6g}, the largest of those "
                                        "tried that is proven exactly (the float bound is tight here)")
            return replace(cert, checks=cert.checks + (chk,), exact_proof=data, margin=m, reason=cert.reason + note)
    return replace(cert, checks=cert.checks + (chk,))


def _band_sos_only(ctx, gvec, checks, solver, src, exact, program_margin=None):
    """Gains that interval branch-and-bound cannot prove: certified if an exact SOS proof
    (with the neighbours' mutual range) holds on every edge. The margin is the file's
    (:class:`Stored`), else (1 − 1e-3) × the joint program's common margin (gains from the
    SOS search), else (1 − 1e-3) × the smallest per-edge SOS optimum. The 1e-3 leaves the
    Gram matrices a strictly positive smallest eigenvalue to survive rounding."""
    g = ctx.graph
    if isinstance(exact, Stored):
        margin = exact.margin
        # a file's margin is a claim like any other: at or below the floor it says nothing
        # (a Putinar identity at t < 0 proves f̃ <= |t|, not that the edge shrinks)
        if margin is None or exact.data is None or margin <= ctx.floor(gvec):
            return None
    elif program_margin is not None:
        margin = (1.0 - 1e-3) * program_margin
        if margin <= ctx.floor(gvec):
            return None
    else:
        best = []
        for e in range(g.E):
            _, nbs, ks = _neighbours(ctx, gvec, e)
            pair = (float(gvec[2 * e]), float(gvec[2 * e + 1]))
            p = _exact_sos.edge_problem(pair, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band, None,
                                        _mutual(g, ks))
            t = _exact_sos.max_t(p)
            if t is None:
                return None
            unit = _exact_sos.edge_problem(pair, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band, 1.0).t
            best.append(t / _exact_sos.to_float(unit))
        margin = (1.0 - 1e-3) * min(best)
        if margin <= ctx.floor(gvec):
            return None
    chk, data = _exact_edges(ctx, gvec, margin, exact)
    if chk is None or not chk.passed:
        return None
    out = list(checks)
    out.append(Check("interval_bnb", None, None, "the interval bounds (which drop the range constraint between two "
                     "neighbours) could not prove every edge at these gains; not needed: the exact proof below"))
    out.append(chk)
    reason = (f"every edge shrinks in the band: dW_e/dt <= -{margin:.4g}*a_e*|g_e|, proved exactly on every edge by a "
              f"rational Putinar SOS identity (using the neighbours' mutual range; {src}; the closed-form and interval "
              "bounds do not show it)")
    return ctx.base(Level.BAND, certified=True, margin=float(margin), gains=g.gain_list(gvec), reason=reason,
                    solver=solver, checks=out, exact_proof=data)
