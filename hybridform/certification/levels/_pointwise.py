"""The ``pointwise`` level: at one configuration every sensed edge decreases (an LP over the
gains; fixed gains evaluated directly), decided over the rationals.

The configuration, the distances, the weights, δ and the gains are floats, i.e. exact dyadic
rationals. Which edges are sensed (``ρ_e² ≤ δ²``), which are at rest (``g_e = ∂W_e/∂x_i = 0``
*exactly*: ``ρ_e² = Δ_e²`` or the two robots coincide), every ``dW_e/dt`` and every
``‖g_e‖²`` are computed exactly (python-flint ``fmpq``), and the certified margin is the exact
``min_e −(dW_e/dt)/‖g_e‖²`` over the sensed edges not at rest, rounded down to a float. An edge
exactly at rest has ``dW_e/dt = 0`` and satisfies the claim with equality; an edge 1e-12 from
rest is *not* at rest and must decrease like any other (no relative threshold decides it).
The float evaluation (numpy, cross-checked with CasADi AD) is kept as a check of the formulas.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hybridform.certification._certificate import Check, Level
from hybridform.certification._rational import exact_edges, floor_float
from hybridform.certification._witness import (
    _eval,
)
from hybridform.certification.levels._common import (
    _no_solver,
    _ok,
    _solver,
    _status_reason,
)
from hybridform.certification.solvers import _programs

__all__ = ["pointwise", "exact_edges"]  # exact_edges: see hybridform.certification._rational


# -- pointwise ----------------------------------------------------------------------------
def pointwise(ctx, x):
    g = ctx.graph
    with np.errstate(all="ignore"):  # huge coordinates are refused by the caller; nothing here may warn
        return _pointwise(ctx, g, np.asarray(x, float))


def _pointwise(ctx, g, x):
    sensed, at_rest, _, _ = exact_edges(g, x, ctx.delta, np.zeros(g.V))
    active = sensed & ~at_rest
    G = g.grads(x)
    n2 = np.sum(G * G, axis=1)
    free = sensed[g.var_edge()]
    conf = tuple(map(tuple, x.tolist()))
    rest = [f"{i + 1}-{k + 1}" for (i, k), s, r in zip(g.edges, sensed, at_rest) if s and r]
    checks = [Check("sensed_edges", None, float(sensed.sum()),
                    "out of range (no gain): " + (", ".join(f"{i + 1}-{k + 1}" for (i, k), s in zip(g.edges, sensed) if not s) or "none")
                    + "; exactly at rest (g_e = 0 over the rationals, dW_e/dt = 0): " + (", ".join(rest) or "none"))]
    if not active.any():
        return ctx.base(Level.POINTWISE, certified=False, margin=None, gains=g.gain_list(np.zeros(g.V)) if ctx.gains is None else g.gain_list(ctx.gains),
                        reason="no sensed edge has a non-zero gradient here (all exactly at rest or out of range): nothing can decrease",
                        solver=_no_solver("nothing to solve"), checks=checks, configuration=conf)
    A = g.dwdt_matrix(G).tocsr()
    lp_margin = None
    if ctx.gains is None:
        rows = sp.diags(1.0 / np.maximum(n2[active], 1e-300)) @ A[np.flatnonzero(active)]
        A_ub = sp.hstack([rows, np.ones((rows.shape[0], 1))])
        lo = np.where(free, ctx.lo, 0.0)
        hi = np.where(free, ctx.hi_vec, 0.0)
        res, y, lp_margin = _programs.max_lp(A_ub, np.zeros(rows.shape[0]), lo, hi)
        solver = _solver(res)
        if y is None:
            return ctx.base(Level.POINTWISE, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
                            solver=solver, checks=checks, configuration=conf)
        gvec = np.clip(y, lo, hi)
    else:
        gvec = ctx.gains
        solver = _no_solver("direct evaluation of fixed gains")
    geff = gvec * free
    # the verdict: exact dW_e/dt and ‖g_e‖² at the stored floats
    _, _, dq, nq = exact_edges(g, x, ctx.delta, geff)
    ratios = {e: -dq[e] / nq[e] for e in np.flatnonzero(active)}
    mq = min(ratios.values())
    margin = floor_float(mq)
    bad = [f"{g.edges[e][0] + 1}-{g.edges[e][1] + 1}" for e, r in ratios.items() if r <= 0]
    worst = min(ratios, key=ratios.get)
    checks.append(Check("pointwise_exact", bool(mq > 0), margin,
                        f"min over sensed edges not at rest of -(dW_e/dt)/|g_e|^2, over the rationals at the stored floats "
                        f"(edge {g.edges[worst][0] + 1}-{g.edges[worst][1] + 1}: exact dW_e/dt = {float(dq[worst]):.6g}, "
                        f"|g_e|^2 = {float(nq[worst]):.6g}); the certified margin is this number rounded down"))
    # the float cross-check of the formulas (numpy's A(x) gamma against CasADi AD)
    dwdt, dW, _ = _eval(ctx, x, gvec)
    mine = A @ geff
    scale = np.abs(A) @ np.abs(geff) + 1e-300
    cons = float(np.max(np.abs(mine - dwdt) / scale))
    checks.append(Check("numpy_vs_casadi_dWdt", cons < 1e-9, cons,
                        "max |A(x) gamma - dWdt_AD| / sum|terms|: the LP's coefficients against CasADi AD (tol 1e-9)"))
    if lp_margin is not None:
        checks.append(Check("lp_margin", None, lp_margin, "solver's margin; the certificate uses the exact one"))
    certified = _ok(solver.status) and margin > ctx.floor(gvec) and cons < 1e-9
    if certified:
        reason = (f"every sensed edge decreases: dW_e/dt <= -{margin:.4g}*|g_e|^2, decided over the rationals"
                  + (f" (exactly at rest, dW_e/dt = 0: {', '.join(rest)})" if rest else ""))
    elif not _ok(solver.status):
        reason = _status_reason(solver.status)
    elif bad:
        reason = ("no gains within the bounds" if ctx.gains is None else "these gains do not") + \
            f" make every sensed edge decrease here (exact dW_e/dt >= 0 with g_e != 0); non-decreasing: {', '.join(bad)}"
    elif cons >= 1e-9:
        reason = f"the float formulas disagree with CasADi AD ({cons:.3g} relative): nothing is certified"
    else:
        reason = f"margin {margin:.3g} is not above the floor {ctx.floor(gvec):.3g}"
    return ctx.base(Level.POINTWISE, certified=certified, margin=margin, gains=g.gain_list(geff), reason=reason,
                    solver=solver, checks=checks, configuration=conf,
                    counterexample=conf if (bad and not certified) else None)
