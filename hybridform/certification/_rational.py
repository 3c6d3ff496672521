"""Exact (rational) arithmetic of the directed-gain flow at one configuration.

Contract
--------
:func:`exact_edges` computes, over the rationals (python-flint ``fmpq``) at the given floats,
which edges are sensed (``ρ_e² ≤ δ²``), which are at rest (``g_e = ∂W_e/∂x_i = 0`` exactly),
and every ``dW_e/dt`` and ``‖g_e‖²``; :func:`floor_float` rounds a rational down to a float.
Used by the pointwise level (its verdict) and by counterexample confirmation. No CasADi.
"""

from __future__ import annotations

import math

import flint
import numpy as np

__all__ = ["exact_edges", "floor_float", "q"]


def q(v: float) -> flint.fmpq:
    """A float as the exact rational it is."""
    return flint.fmpq(*float(v).as_integer_ratio())


def floor_float(r: flint.fmpq) -> float:
    """The largest float ≤ ``r`` (``float(r)`` rounds to nearest)."""
    f = float(r)
    if math.isfinite(f) and q(f) > r:
        f = math.nextafter(f, -math.inf)
    return f


def exact_edges(graph, x: np.ndarray, delta: float, gvec: np.ndarray):
    """Exact sensing, rest, ``dW_e/dt`` and ``‖g_e‖²`` of every edge at ``x`` for gains ``gvec``.

    Returns ``(sensed, at_rest, dwdt, n2)``: two boolean arrays and two lists of ``fmpq``.
    Gains of unsensed edges count as 0 (the robots do not see each other). With
    ``ẋ_r = −Σ_{e ∋ r} γ_{r,e} B_{r,e} g_e`` and ``dW_f/dt = ⟨g_f, ẋ_i − ẋ_k⟩`` for f = (i, k)
    (the chain rule: ∂W_f/∂x_k = −g_f).
    """
    X = [[q(a), q(b)] for a, b in np.asarray(x, float).tolist()]
    d2 = q(delta) ** 2
    E = graph.E
    d, g = [], []
    sensed = np.zeros(E, bool)
    at_rest = np.zeros(E, bool)
    for e, (i, k) in enumerate(graph.edges):
        dv = [X[i][0] - X[k][0], X[i][1] - X[k][1]]
        r2 = dv[0] * dv[0] + dv[1] * dv[1]
        s = 8 * q(graph.tau[e]) * (r2 - q(graph.dist[e]) ** 2)
        ge = [s * dv[0], s * dv[1]]
        sensed[e] = r2 <= d2
        at_rest[e] = ge[0] == 0 and ge[1] == 0
        d.append(dv)
        g.append(ge)
    zero = flint.fmpq(0)
    xdot = [[zero, zero] for _ in range(graph.n)]
    for v, (r, e) in enumerate(zip(graph.var_robot().tolist(), graph.var_edge().tolist())):
        if not sensed[e] or gvec[v] == 0.0:
            continue
        c = q(gvec[v]) * (1 if graph.edges[e][0] == r else -1)
        xdot[r][0] -= c * g[e][0]
        xdot[r][1] -= c * g[e][1]
    dwdt, n2 = [], []
    for e, (i, k) in enumerate(graph.edges):
        dwdt.append(g[e][0] * (xdot[i][0] - xdot[k][0]) + g[e][1] * (xdot[i][1] - xdot[k][1]))
        n2.append(g[e][0] * g[e][0] + g[e][1] * g[e][1])
    return sensed, at_rest, dwdt, n2
