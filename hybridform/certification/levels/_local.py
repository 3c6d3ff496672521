"""The ``local`` level: ``W_tot`` is a local Lyapunov function at the target shape (LMI in edge
coordinates), and the linearisation on python-control.

The linearisation of the formation's limited-range flow at its target, with the three rigid
motions (translations, rotation about the centroid) quotiented out, is a ``control.StateSpace``
(dimension 2N − 3, no inputs); the certificate reports its poles' largest real part, the
slowest convergence rate ``−max Re(pole)`` and its time constant, and a quadratic Lyapunov
function ``V(z) = zᵀPz`` with ``ĀᵀP + PĀ = −I`` from ``control.lyap``, whose decrease is then
decided in exact rational arithmetic (python-flint): P rounded to integers × 2⁻⁴⁰ and the
float Jacobian Ā taken at its exact binary value, ``P ≻ 0`` and ``−(ĀᵀP + PĀ) ≻ 0`` by exact
LDLᵀ (check ``lyapunov_exact``). This proves exponential stability of the linearisation
*as evaluated in floats* (the Jacobian's own rounding, ~1e-16 relative, is not covered).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from hybridform.certification import _exact
from hybridform.certification._certificate import Check, Level
from hybridform.certification._witness import (
    _confirm_total,
    _fidx,
)
from hybridform.certification.levels._common import (
    _UNIFORM,
    _lmi_check,
    _no_solver,
    _ok,
    _solver,
    _status_reason,
)
from hybridform.certification.solvers import _conic
from hybridform.model import geometry


# -- the linearisation on python-control -------------------------------------------------------
def _quotient(xs: np.ndarray) -> np.ndarray:
    """Orthonormal basis (2N, 2N − 3) of the motions orthogonal to the rigid ones at ``xs``
    (translations, rotation about the centroid), in the column-major vec(X) of the Jacobians."""
    n = xs.shape[0]
    c = xs - xs.mean(axis=0)
    T = np.column_stack([np.r_[np.ones(n), np.zeros(n)], np.r_[np.zeros(n), np.ones(n)], np.r_[-c[:, 1], c[:, 0]]])
    T, _ = np.linalg.qr(T)
    return sla.null_space(T.T)


def _state_space(ctx, gvec, xs, Pc):
    """The flow's Jacobian A at ``xs`` (CasADi), Ā = Pcᵀ A Pc, ``control.ss(Ā, 0, 0, 0)`` and its poles."""
    import control  # here, not at the top: importing it (scipy.signal, matplotlib) takes seconds

    g = ctx.graph
    X = ca.SX.sym("x", g.n, 2)
    G = ca.DM(g.gain_matrix(gvec))
    A = np.array(ca.Function("A", [X], [ca.jacobian(ca.vec(ctx.functions().flow(X, G, ctx.delta)), ca.vec(X))])(xs))
    Abar = Pc.T @ A @ Pc
    sysm = control.ss(Abar, np.zeros((Abar.shape[0], 1)), np.zeros((1, Abar.shape[0])), 0)
    return A, Abar, sysm, np.asarray(sysm.poles())


def _target(ctx) -> np.ndarray:
    f = ctx.model.formation(ctx.name)
    g = ctx.graph
    return np.asarray(f.shape, float) if f.shape is not None else geometry.realise(g.n, f.pairs, f.distances).points


@dataclass(frozen=True)
class Linearisation:
    """The linearisation of a formation's limited-range flow at its target, rigid motions quotiented out.

    Attributes
    ----------
    state_space : control.StateSpace
        ``ż = Ā z`` (2N − 3 states, no inputs), as the local level builds it.
    poles : ndarray
        Its poles (``state_space.poles()``), complex.
    target : ndarray
        (N, 2) the target configuration the flow is linearised at.
    """

    state_space: object
    poles: np.ndarray
    target: np.ndarray

    @property
    def A(self) -> np.ndarray:
        return np.asarray(self.state_space.A)

    @property
    def max_real_part(self) -> float:
        return float(np.max(self.poles.real)) if self.poles.size else -np.inf

    @property
    def rate(self) -> float | None:
        """The slowest convergence rate −max Re(pole) [1/s] (None: not exponentially stable)."""
        return -self.max_real_part if self.max_real_part < 0 else None

    @property
    def time_constant(self) -> float | None:
        return None if self.rate is None else 1.0 / self.rate


# -- local --------------------------------------------------------------------------------
def local(ctx):
    g = ctx.graph
    f = ctx.model.formation(ctx.name)
    xs = np.asarray(f.shape, float) if f.shape is not None else geometry.realise(g.n, f.pairs, f.distances).points
    rig = geometry.rigidity(xs, list(g.edges))
    checks = [Check("rigidity", rig.rigid, float(rig.rank), rig.explain())]
    gl = g.gain_list(ctx.gains if ctx.gains is not None else np.zeros(g.V))
    # strictly inside: an edge with Delta_e = delta leaves the range arbitrarily close to the
    # target (stretched past delta it is no longer sensed, and W_tot can grow there)
    far = [e for e in range(g.E) if g.dist[e] >= ctx.delta]
    if not rig.rigid or far:
        why = rig.explain() if not rig.rigid else (
            "the desired distance of " + ", ".join(f"{g.edges[e][0] + 1}-{g.edges[e][1] + 1} ({g.dist[e]:g})" for e in far)
            + f" is not strictly below delta = {ctx.delta:g}: arbitrarily close to the target such an edge can be "
            "stretched out of range, stop being sensed and W_tot can grow; fix: a range above the longest desired distance")
        return ctx.base(Level.LOCAL, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
                        reason=f"no local certificate: {why}", configuration=tuple(map(tuple, xs.tolist())))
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
    Pc = _quotient(xs)
    lam, vec = np.linalg.eigh(Pc.T @ (0.5 * (N0 + N0.T)) @ Pc)
    if lam[0] <= 0:
        return ctx.base(Level.LOCAL, certified=False, margin=None, gains=gl, solver=_no_solver("not attempted"), checks=checks,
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
            return ctx.base(Level.LOCAL, certified=False, margin=None, gains=(), reason=_status_reason(res.status),
                            solver=solver, checks=checks)
        gvec = np.clip(y, ctx.lo, ctx.hi_vec)
    else:
        gvec, solver = ctx.gains, _no_solver("eigenvalues of fixed gains")
    M = Ghat.T @ np.kron(I2, g.sym_q(gvec, terms)) @ Ghat
    Mn = Wn.T @ M @ Wn
    wv, vv = np.linalg.eigh(0.5 * (Mn + Mn.T))
    mu_re = float(wv[0])
    # linearisation of the limited-range flow at the target (CasADi Jacobian), trivial motions quotiented out
    A, Abar, sysm, poles = _state_space(ctx, gvec, xs, Pc)
    import control  # already imported by _state_space

    maxre = float(np.max(poles.real)) if poles.size else -np.inf
    scale = float(np.max(np.abs(A))) if A.size else 1.0
    stable = maxre < -1e-9 * scale
    checks.append(Check("linearisation_max_real_part", stable, maxre,
                        "python-control poles of the flow's Jacobian at the target with the 3 trivial motions "
                        "quotiented out; < 0 means locally exponentially stable (tol 1e-9 * |A|)"))
    if stable:
        rate = -maxre
        checks.append(Check("convergence_rate", None, rate,
                            f"slowest convergence rate -max Re(pole) of the linearisation (control.StateSpace, "
                            f"{Abar.shape[0]} states) [1/s]: shape errors decay like exp(-{rate:.4g} t) near the "
                            f"target; time constant {1.0 / rate:.4g} s"))
    checks.append(_lyapunov_exact(control, Abar, stable))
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
    return ctx.base(Level.LOCAL, certified=certified, margin=mu_re, gains=g.gain_list(gvec), reason=reason, solver=solver,
                    checks=checks, counterexample=cx, configuration=tuple(map(tuple, xs.tolist())))


#: Largest linearisation whose Lyapunov decrease is decided exactly (fmpq LDLᵀ is O(n³) with
#: growing bit sizes).
LYAP_EXACT_MAX = 80
_LYAP_BITS = 40


def _lyapunov_exact(control, Abar, stable) -> Check:
    """P from ``control.lyap(Āᵀ, I)`` (ĀᵀP + PĀ + I = 0), decided exactly: P ≻ 0 and −(ĀᵀP + PĀ) ≻ 0."""
    n = Abar.shape[0]
    if not stable:
        return Check("lyapunov_exact", None, None, "the linearisation is not exponentially stable: no quadratic "
                     "Lyapunov function exists")
    if n > LYAP_EXACT_MAX:
        return Check("lyapunov_exact", None, None, f"{n} states: above {LYAP_EXACT_MAX}, the exact decision is skipped")
    P = np.asarray(control.lyap(Abar.T, np.eye(n)), float)
    P = 0.5 * (P + P.T)
    import flint

    den = flint.fmpz(2) ** _LYAP_BITS
    Pq = [[flint.fmpq(int(round(P[i, j] * 2.0 ** _LYAP_BITS)), den) for j in range(n)] for i in range(n)]
    Aq = [[_exact.q(float(Abar[i, j])) for j in range(n)] for i in range(n)]
    # C = −(ĀᵀP + PĀ), exactly
    PA = [[sum((Pq[i][k] * Aq[k][j] for k in range(n)), flint.fmpq(0)) for j in range(n)] for i in range(n)]
    C = [[-(PA[j][i] + PA[i][j]) for j in range(n)] for i in range(n)]
    okP, whyP = _exact._ldl_psd([row[:] for row in Pq])
    okC, whyC = _exact._ldl_psd(C)
    passed = okP and okC and whyP == "positive definite" and whyC == "positive definite"
    lam = np.linalg.eigvalsh(P)
    return Check("lyapunov_exact", passed, None,
                 f"V(z) = z^T P z with A^T P + P A = -I (control.lyap; eigenvalues of P in [{lam[0]:.4g}, {lam[-1]:.4g}]), "
                 f"P rounded to integers x 2^-{_LYAP_BITS}: P {whyP}, -(A^T P + P A) {whyC}, decided over the rationals "
                 "(LDL^T, python-flint) for the float Jacobian at its exact binary value; dV/dt <= -|z|^2 <= "
                 f"-V/{lam[-1]:.4g} near the target")
