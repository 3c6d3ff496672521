"""Interval branch-and-bound for the boundary-band condition (independent re-check).

Contract
--------
For one edge e = (i, j) whose length ρ lies in the band ``[δ − ε, δ]``, put x_i = 0 and
x_j = (ρ, 0) (the flow is invariant under rigid motions). With ``s_ab = 8 τ_ab (‖x_a − x_b‖² −
Δ_ab²)``, the exact temporal difference (chain rule) divided by ``‖∂W_e/∂x_i‖ = s_e ρ > 0`` is

    f(ρ, x) = −(γ_ij + γ_ji) s_e(ρ) ρ
              − Σ_{k ∈ N(i)\\j} γ_ik s_ik(x_k) x_k1 − Σ_{k ∈ N(j)\\i} γ_jk s_jk(x_k) (ρ − x_k1),

a sum of one term per neighbouring robot k, each depending on (ρ, x_k) only. The other
robots' in-range constraints are ‖x_k‖ ≤ δ for k ∈ N(i) and ‖x_k − (ρ, 0)‖ ≤ δ for
k ∈ N(j); range constraints between two neighbours are dropped (a sound relaxation).
Hence ``max f ≤ max_ρ [first term + Σ_k max_{x_k} φ_k(ρ, x_k)]``, and :func:`prove_edge`
bounds that from above by interval arithmetic with outward rounding (every operation's
result is widened by at least one ulp), branching on ρ and on each x_k box.
``upper < 0`` proves dW_e/dt < 0 on the whole band. This uses no solver and none of the
Cauchy–Schwarz coefficients of the LP, so it checks the LP independently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridform.certification import _progress

__all__ = ["Neighbour", "EdgeProof", "prove_edge", "edge_value"]

_INF = np.inf


_EPS = 2.0 ** -52  # |v|·2⁻⁵² is between 1 and 2 ulp of v
_TINY = 5e-324  # smallest subnormal: moves 0 and subnormals outwards too


def _out(lo, hi):
    """Widen by at least one ulp each way: covers the ≤ ½ ulp rounding of the operation
    that produced (lo, hi) under round-to-nearest. (Same guarantee as ``np.nextafter``,
    which measured 2× slower for the whole branch-and-bound.)"""
    return lo - (np.abs(lo) * _EPS + _TINY), hi + (np.abs(hi) * _EPS + _TINY)


def _add(a, b):
    return _out(a[0] + b[0], a[1] + b[1])


def _sub(a, b):
    return _out(a[0] - b[1], a[1] - b[0])


def _mul(a, b):
    p = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    return _out(p.min(axis=0), p.max(axis=0))


def _sq(a):
    lo2, hi2 = a[0] * a[0], a[1] * a[1]
    zero = (a[0] <= 0) & (a[1] >= 0)
    lo = np.where(zero, 0.0, np.minimum(lo2, hi2))
    return _out(lo, np.maximum(lo2, hi2))


def _const(c):
    c = np.float64(c)
    return _out(c, c)


@dataclass(frozen=True)
class Neighbour:
    """A robot k next to edge (i, j): its pairs with i and/or j (None when not a pair).

    ``gi`` = γ_ik, ``ti`` = τ_ik, ``di`` = Δ_ik (and the same with j). With ``gi_lo`` (or
    ``gj_lo``) set, the gain is any value in the interval ``[gi_lo, gi]`` (a gain *set*):
    the bounds then hold for every gain in it, and point values are the largest over it
    (each gain enters one term of f, so the worst gain of each term is independent).
    """

    gi: float | None = None
    ti: float = 0.0
    di: float = 0.0
    gj: float | None = None
    tj: float = 0.0
    dj: float = 0.0
    gi_lo: float | None = None
    gj_lo: float | None = None

    def lo_i(self) -> float | None:
        return self.gi if self.gi_lo is None else self.gi_lo

    def lo_j(self) -> float | None:
        return self.gj if self.gj_lo is None else self.gj_lo


@dataclass(frozen=True)
class EdgeProof:
    """Outcome for one edge: ``proved`` iff ``upper < 0``; ``lower`` is the largest value of
    f found at a feasible point (a witness, ``witness_rho`` and ``witness_x`` (K, 2))."""

    proved: bool
    upper: float
    lower: float
    witness_rho: float
    witness_x: np.ndarray
    boxes: int
    exhausted: bool


def _phi_interval(nb: Neighbour, rho, x1, x2):
    """Interval enclosure of φ_k over boxes (ρ interval scalar pair, x arrays)."""
    tot = (np.zeros_like(x1[0]), np.zeros_like(x1[0]))
    if nb.gi is not None and (nb.gi != 0.0 or nb.lo_i() != 0.0):
        r2 = _add(_sq(x1), _sq(x2))
        s = _mul(_const(8.0 * nb.ti), _sub(r2, _const(nb.di * nb.di)))
        term = _mul(_gain(nb.lo_i(), nb.gi), _mul(s, x1))
        tot = _add(tot, term)
    if nb.gj is not None and (nb.gj != 0.0 or nb.lo_j() != 0.0):
        rlo = np.full_like(x1[0], rho[0])
        rhi = np.full_like(x1[0], rho[1])
        dx = _sub((rlo, rhi), x1)  # ρ − x_k1
        r2 = _add(_sq(dx), _sq(x2))
        s = _mul(_const(8.0 * nb.tj), _sub(r2, _const(nb.dj * nb.dj)))
        term = _mul(_gain(nb.lo_j(), nb.gj), _mul(s, dx))
        tot = _add(tot, term)
    return tot


def _gain(lo, hi):
    """The interval −[lo, hi] (negation is exact; widened anyway, as every operand)."""
    return _out(np.float64(-hi), np.float64(-lo))


def _feasible_interval(nb: Neighbour, rho, x1, x2, delta):
    """Boxes that may contain feasible points (interval lower bound of distance² ≤ δ²)."""
    ok = np.ones_like(x1[0], dtype=bool)
    d2 = delta * delta
    if nb.gi is not None:
        ok &= _add(_sq(x1), _sq(x2))[0] <= d2
    if nb.gj is not None:
        dx = _sub((np.full_like(x1[0], rho[0]), np.full_like(x1[0], rho[1])), x1)
        ok &= _add(_sq(dx), _sq(x2))[0] <= d2
    return ok


def _phi_point(nb: Neighbour, rho, x1, x2):
    v = np.zeros_like(x1)
    if nb.gi is not None:
        c = 8.0 * nb.ti * (x1 * x1 + x2 * x2 - nb.di ** 2) * x1
        v -= c * np.where(c > 0, nb.lo_i(), nb.gi)  # the largest −γ c over the gain interval
    if nb.gj is not None:
        dx = rho - x1
        c = 8.0 * nb.tj * (dx * dx + x2 * x2 - nb.dj ** 2) * dx
        v -= c * np.where(c > 0, nb.lo_j(), nb.gj)
    return v


def _feasible_point(nb: Neighbour, rho, x1, x2, delta):
    ok = np.ones_like(x1, dtype=bool)
    if nb.gi is not None:
        ok &= x1 * x1 + x2 * x2 <= delta * delta
    if nb.gj is not None:
        ok &= (rho - x1) ** 2 + x2 * x2 <= delta * delta
    return ok


def edge_value(S: float, tau: float, dist: float, neighbours, rho: float, x: np.ndarray) -> float:
    """f(ρ, x) at one point (float; used for witnesses and tests)."""
    v = -S * 8.0 * tau * (rho * rho - dist * dist) * rho
    for nb, xk in zip(neighbours, np.atleast_2d(x)):
        v += float(_phi_point(nb, rho, np.array([xk[0]]), np.array([xk[1]]))[0])
    return float(v)


class _Inner:
    """Boxes of one neighbour's position, refined while they matter."""

    def __init__(self, nb: Neighbour, rho_hi: float, delta: float, grid: int):
        self.nb = nb
        lo1 = -delta  # disk around x_i, or around x_j = (ρ, 0) with ρ ≥ 0
        hi1 = delta if nb.gi is not None else rho_hi + delta
        e1 = np.linspace(lo1, hi1, grid + 1)
        e2 = np.linspace(-delta, delta, grid + 1)
        a, b = np.meshgrid(np.arange(grid), np.arange(grid), indexing="ij")
        a, b = a.ravel(), b.ravel()
        self.x1 = (e1[a], e1[a + 1])
        self.x2 = (e2[b], e2[b + 1])
        # Boxes dropped because their bound lies below a feasible value found for the
        # current ρ interval: that value need not be reachable on a sub-interval, so the
        # largest dropped bound is carried down and still counts (soundness).
        self.floor = -_INF

    def copy(self):
        c = object.__new__(_Inner)
        c.nb, c.x1, c.x2, c.floor = self.nb, self.x1, self.x2, self.floor
        return c

    def bound(self, rho, delta, tol, max_boxes):
        """Upper bound of max φ over (ρ ∈ rho) × feasible boxes; best feasible point value."""
        best, best_x = -_INF, np.zeros(2)
        rmid = 0.5 * (rho[0] + rho[1])
        for _ in range(60):
            ok = _feasible_interval(self.nb, rho, self.x1, self.x2, delta)
            self.x1 = (self.x1[0][ok], self.x1[1][ok])
            self.x2 = (self.x2[0][ok], self.x2[1][ok])
            if self.x1[0].size == 0:
                return self.floor, -_INF, best_x
            ub = _phi_interval(self.nb, rho, self.x1, self.x2)[1]
            c1 = 0.5 * (self.x1[0] + self.x1[1])
            c2 = 0.5 * (self.x2[0] + self.x2[1])
            pv = _phi_point(self.nb, rmid, c1, c2)
            pv[~_feasible_point(self.nb, rmid, c1, c2, delta)] = -_INF
            m = int(np.argmax(pv))
            if pv[m] > best:
                best, best_x = float(pv[m]), np.array([c1[m], c2[m]])
            keep = ub >= best  # boxes below a feasible value cannot hold the maximum (on this ρ interval)
            if not keep.all():
                self.floor = max(self.floor, float(ub[~keep].max()))
            self.x1 = (self.x1[0][keep], self.x1[1][keep])
            self.x2 = (self.x2[0][keep], self.x2[1][keep])
            ub = ub[keep]
            top = max(float(ub.max()), self.floor)
            if top - best <= tol or 4 * ub.size > max_boxes:
                return top, best, best_x
            split = ub > best + tol
            # split every box that still matters into four
            a1, b1 = self.x1[0][split], self.x1[1][split]
            a2, b2 = self.x2[0][split], self.x2[1][split]
            m1, m2 = 0.5 * (a1 + b1), 0.5 * (a2 + b2)
            n1 = (np.concatenate([a1, a1, m1, m1]), np.concatenate([m1, m1, b1, b1]))
            n2 = (np.concatenate([a2, m2, a2, m2]), np.concatenate([m2, b2, m2, b2]))
            rest = ~split
            self.x1 = (np.concatenate([self.x1[0][rest], n1[0]]), np.concatenate([self.x1[1][rest], n1[1]]))
            self.x2 = (np.concatenate([self.x2[0][rest], n2[0]]), np.concatenate([self.x2[1][rest], n2[1]]))
        ub = _phi_interval(self.nb, rho, self.x1, self.x2)[1]
        return max(float(ub.max()), self.floor), best, best_x


def prove_edge(S: float, tau: float, dist: float, neighbours, delta: float, band: float, *,
               grid: int = 8, max_depth: int = 12, max_boxes: int = 40_000, max_nodes: int = 60,
               offset: float = 0.0) -> EdgeProof:
    """Bound ``max f`` over the band for edge (i, j) (see the module docstring).

    With ``offset`` c the function bounded is ``f + c`` (``proved``: f < −c on the band; a
    margin m is proven with c = m·a_e). Interval gains (:class:`Neighbour` ``gi_lo``) and
    ``S`` = the lowest γ_ij + γ_ji bound f over a gain box (s_e ρ > 0 on the band).

    ``S`` = γ_ij + γ_ji, ``tau``/``dist`` = τ_e/Δ_e, ``neighbours`` a list of
    :class:`Neighbour`. ρ intervals are split until each has ``upper < 0`` (proved), or a
    feasible point with ``f ≥ 0`` is found (refuted: the witness), or the bounds are tight
    around 0, or the budget runs out (``max_nodes`` ρ intervals: the proofs on the bundled
    models and on random trees needed fewer than 10; the budget bounds the time spent on
    edges that cannot be proved).
    """
    proof = _prove_edge(S, tau, dist, neighbours, delta, band, grid=grid, max_depth=max_depth, max_boxes=max_boxes,
                        max_nodes=max_nodes, offset=offset)
    _progress.edge_done()
    return proof


def _prove_edge(S, tau, dist, neighbours, delta, band, *, grid, max_depth, max_boxes, max_nodes, offset=0.0) -> EdgeProof:
    rlo, rhi = delta - band, delta
    neighbours = list(neighbours)
    stack = [((rlo, rhi), [_Inner(nb, rhi, delta, grid) for nb in neighbours], 0)]
    worst_upper, best_lower = -_INF, -_INF
    wit_rho, wit_x = rhi, np.zeros((len(neighbours), 2))
    nodes, exhausted, total_boxes = 0, False, 0
    while stack:
        (a, b), inners, depth = stack.pop()
        nodes += 1
        rho = _out(np.float64(a), np.float64(b))
        first = _mul(_const(-S), _mul(_mul(_const(8.0 * tau), _sub(_sq(rho), _const(dist * dist))), rho))
        if offset != 0.0:
            first = _add(first, _const(offset))
        first = first[1]
        rmid = 0.5 * (a + b)
        first_mid = -S * 8.0 * tau * (rmid * rmid - dist * dist) * rmid + offset
        span = abs(first_mid - offset) + 1e-300  # the scale of the first term (without the offset)
        up, low, xs = float(first), first_mid, []
        for inn in inners:
            # inner tolerance halves with each ρ split, so thin margins are reached eventually
            u, lo_, x = inn.bound(rho, delta, 1e-3 * 0.5 ** depth * span / max(len(inners), 1), max_boxes)
            up = float(_out(np.float64(up + u), np.float64(up + u))[1])  # sums of upper bounds rounded outwards too
            low += lo_
            xs.append(x)
            total_boxes += inn.x1[0].size
        if low > best_lower:
            best_lower, wit_rho = low, rmid
            wit_x = np.array(xs).reshape(len(neighbours), 2)
        if up < 0:
            worst_upper = max(worst_upper, up)
            continue
        if low >= 0:  # a feasible point violates the claim: stop, it is refuted
            worst_upper = max(worst_upper, up)
            return EdgeProof(False, worst_upper, best_lower, wit_rho, wit_x, total_boxes, False)
        if up - low <= 1e-5 * span:  # bounds are tight and straddle 0: the relaxed max is ≈ 0, give up
            worst_upper = max(worst_upper, up)
            return EdgeProof(False, worst_upper, best_lower, wit_rho, wit_x, total_boxes, False)
        if depth >= max_depth or nodes >= max_nodes:
            worst_upper = max(worst_upper, up)
            exhausted = True
            continue
        m = 0.5 * (a + b)
        stack.append(((a, m), [i.copy() for i in inners], depth + 1))
        stack.append(((m, b), [i.copy() for i in inners], depth + 1))
    proved = worst_upper < 0 and not exhausted
    return EdgeProof(proved, worst_upper, best_lower, wit_rho, wit_x, total_boxes, exhausted)
