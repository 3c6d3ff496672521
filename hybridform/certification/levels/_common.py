"""What the four levels share: solver records, status wording, the connectivity check."""

from __future__ import annotations

import numpy as np

from hybridform.certification._certificate import Check, SolverInfo
from hybridform.certification._witness import (
    _fidx,
)
from hybridform.certification.solvers._conic import NOT_NEEDED, OPTIMAL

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


# -- connectivity and counterexample confirmation -----------------------------------------
def connectivity(ctx, x0, *, at_start: bool = True):
    """The sublevel test at ``x0``: the initial state (``at_start``) or, for the pointwise
    level, its configuration (then it says what holds from there on)."""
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
    w, when = ("W_tot(0)", "at t = 0") if at_start else ("W_tot(x)", "at the configuration x")
    detail = (f"{w} = {wt:.6g} {'<' if wt < thr else '>='} min_e 2 tau_e (delta^2 - Delta_e^2)^2 = {thr:.6g}"
              f"; all edges in range {when}: {inr}. One term per unordered pair (W_e = 2 tau (rho^2 - Delta^2)^2)."
              f" If it holds and W_tot is non-increasing (global level), no edge ever reaches delta"
              + ("" if at_start else " from x on") + ".")
    return Check("connectivity_sublevel", holds, wt, detail)
