"""The ``pointwise`` level: at one configuration every sensed edge not at rest decreases (an LP
over the gains; fixed gains evaluated directly and cross-checked with CasADi AD)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from hybridform.certification._certificate import Check, Level
from hybridform.certification._witness import (
    _eval,
)
from hybridform.certification.levels._common import (
    _no_solver,
    _ok,
    _solver,
    _status_reason,
)
from hybridform.certification.solvers import _conic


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
