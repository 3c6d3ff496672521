"""Sum-of-squares (Putinar) bound for the boundary-band condition (the program: cvxpy + Clarabel,
:func:`~hybridform.certification.solvers._programs.solve_identity`).

Contract
--------
Same edge-local problem as :mod:`hybridform.certification.solvers._interval` (read its docstring): bound
``max f(ρ, x)`` over the band from above. Scaling ρ = δ r, x_k = δ y_k, f = δ³ f̃ with f̃
a cubic polynomial that is a sum of one term in r and one term per neighbour in
(r, y_k). We maximise t subject to

    −f̃ − t = q_0(r) + Σ_k q_k(r, y_k),
    q_0 = σ_00 + σ_01 g_band,   q_k = σ_k0 + σ_k1 g_band + σ_k2 g_i + σ_k3 g_j,

with σ SOS (Gram matrices ⪰ 0; degree 4 in total), ``g_band = (r − r_lo)(1 − r)``,
``g_i = 1 − ‖y_k‖²``, ``g_j = 1 − ‖y_k − (r, 0)‖²`` (only the constraints that apply to k).
Each q_k is non-negative on the feasible set, so ``f ≤ −t δ³`` there: correlative sparsity
keeps the Gram matrices at 10×10 however many neighbours the edge has.

The solver's t is not trusted: :func:`band_sos` recomputes the coefficient residual of the
identity and the smallest Gram eigenvalues in floating point and subtracts their worst
effect on the domain (|r| ≤ 1, |y_k1| ≤ 2, |y_k2| ≤ 1), giving ``t_safe``. Proved iff the
status is ``optimal`` and ``t_safe > 0``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hybridform.certification.solvers import _programs
from hybridform.certification.solvers._programs import OPTIMAL

__all__ = ["SOSResult", "band_sos"]


@dataclass(frozen=True)
class SOSResult:
    """``upper`` = −t·δ³ (solver), ``upper_safe`` = −t_safe·δ³ (after the float re-check)."""

    status: str
    upper: float | None
    upper_safe: float | None
    proved: bool
    time_s: float
    size: int


def _padd(p, q, s=1.0):
    out = dict(p)
    for k, v in q.items():
        out[k] = out.get(k, 0.0) + s * v
    return out


def _pmul(p, q):
    out = {}
    for (a, u), (b, v) in itertools.product(p.items(), q.items()):
        k = tuple(x + y for x, y in zip(a, b))
        out[k] = out.get(k, 0.0) + u * v
    return out


def _var(nv, j):
    e = [0] * nv
    e[j] = 1
    return {tuple(e): 1.0}


def _const(nv, c):
    return {(0,) * nv: float(c)}


def _mono_basis(nv, idx, deg):
    """Monomials of degree ≤ deg in the variables ``idx`` (as global exponent tuples)."""
    out = []
    for d in range(deg + 1):
        for comb in itertools.combinations_with_replacement(idx, d):
            e = [0] * nv
            for j in comb:
                e[j] += 1
            out.append(tuple(e))
    return out


def band_sos(S, tau, dist, neighbours, delta, band) -> SOSResult:
    """Putinar bound of the band problem for one edge (see the module docstring)."""
    K = len(neighbours)
    nv = 1 + 2 * K
    r = _var(nv, 0)
    rlo = (delta - band) / delta
    one = _const(nv, 1.0)
    d3 = delta ** 3
    # −f̃
    negf = _pmul(_const(nv, S * 8.0 * tau), _pmul(_padd(_pmul(r, r), _const(nv, -(dist / delta) ** 2)), r))
    g_band = _pmul(_padd(r, _const(nv, -rlo)), _padd(one, r, -1.0))
    blocks = []  # (basis, multiplier poly, multiplier bound on the domain)
    gb_bound = ((1.0 - rlo) / 2.0) ** 2
    blocks.append((_mono_basis(nv, [0], 2), one, 1.0))
    blocks.append((_mono_basis(nv, [0], 1), g_band, gb_bound))
    for k, nb in enumerate(neighbours):
        y1, y2 = _var(nv, 1 + 2 * k), _var(nv, 2 + 2 * k)
        if nb.gi is not None and nb.gi != 0.0:
            s = _pmul(_const(nv, 8.0 * nb.ti), _padd(_padd(_pmul(y1, y1), _pmul(y2, y2)), _const(nv, -(nb.di / delta) ** 2)))
            negf = _padd(negf, _pmul(_const(nv, nb.gi), _pmul(s, y1)))
        dx = _padd(r, y1, -1.0)
        if nb.gj is not None and nb.gj != 0.0:
            s = _pmul(_const(nv, 8.0 * nb.tj), _padd(_padd(_pmul(dx, dx), _pmul(y2, y2)), _const(nv, -(nb.dj / delta) ** 2)))
            negf = _padd(negf, _pmul(_const(nv, nb.gj), _pmul(s, dx)))
        idx = [0, 1 + 2 * k, 2 + 2 * k]
        blocks.append((_mono_basis(nv, idx, 2), one, 1.0))
        blocks.append((_mono_basis(nv, idx, 1), g_band, gb_bound))
        if nb.gi is not None:
            blocks.append((_mono_basis(nv, idx, 1), _padd(one, _padd(_pmul(y1, y1), _pmul(y2, y2)), -1.0), 1.0))
        if nb.gj is not None:
            blocks.append((_mono_basis(nv, idx, 1), _padd(one, _padd(_pmul(dx, dx), _pmul(y2, y2)), -1.0), 1.0))
    monos: dict = {(0,) * nv: 0}
    rows, cols, vals, _, sizes, ns = _programs.gram_triplets([(basis, g) for basis, g, _ in blocks], monos)
    for m in negf:
        monos.setdefault(m, len(monos))
    nm = len(monos)
    target = np.zeros(nm)
    for m, v in negf.items():
        target[monos[m]] += v
    # Σ_b M_b vec(X_b) + t e_0 = −f̃: the t column is the constant monomial's row
    idn = _programs.Identity(sizes, 1, np.append(rows, 0), np.append(cols, ns), np.append(vals, 1.0), target, 0,
                             np.full(1, -np.inf), np.full(1, np.inf))
    sol = _programs.solve_identity(idn)
    status, dt, size = sol.result.status, sol.result.time_s, sum(sizes)
    if sol.grams is None:
        return SOSResult(status, None, None, False, dt, size)
    tv = float(sol.u[0])
    # float re-check: residual of the identity and Gram eigenvalue deficits, bounded on the domain
    M = sp.csr_matrix((vals, (rows, cols)), shape=(nm, ns))
    resid = target - tv * (np.arange(nm) == 0) - M @ np.concatenate([X.ravel(order="F") for X in sol.grams])
    penalty = 0.0
    for X, (basis, _, gbound) in zip(sol.grams, blocks):
        lam = float(np.linalg.eigvalsh(X)[0])
        if lam < 0:
            bb = sum(_mono_bound(b) ** 2 for b in basis)
            penalty += -lam * bb * gbound
    inv = {v: k for k, v in monos.items()}
    penalty += sum(abs(resid[j]) * _mono_bound(inv[j]) for j in range(nm))
    t_safe = tv - penalty
    proved = status == OPTIMAL and t_safe > 0
    return SOSResult(status, -tv * d3, -t_safe * d3, proved, dt, size)


def _mono_bound(m) -> float:
    """Bound of |monomial| on the scaled domain: |r| ≤ 1, |y_k1| ≤ 2, |y_k2| ≤ 1."""
    b = 1.0
    for j, e in enumerate(m):
        if j > 0 and j % 2 == 1:
            b *= 2.0 ** e
    return b
