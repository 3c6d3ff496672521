"""Symbolic formation layer: CasADi functions derived from the declared formations.

Contract
--------
Everything here is *derived* from a :class:`~hybridform.model.spec.Model` with CasADi's
algorithmic differentiation — no gradient, guard or temporal difference is written by
hand. Each quantity is a ``casadi.Function`` with named ports; positions enter as the
``(N, 2)`` matrix ``x`` (row i = robot i, 0-based). Calling a function with a numpy
array evaluates it numerically; calling it with CasADi SX symbols inlines it into a
larger expression (the simulator builds its right-hand side that way).

This module knows nothing of integration, solvers or reports.

Per formation j (pairs e = (i, k), i < k):

========== =================== ==================================================
function   inputs → outputs    meaning
========== =================== ==================================================
``V``      x → V               ``V_j = Σ_e W_e`` (= the paper's double sum)
``grad``   x → g (N, 2)        ``∂V_j/∂x``
``W``      x → W (E, 1)        ``W_e = 2 τ_e (‖x_i − x_k‖² − Δ_e²)²``
``dW``     x → dW (E, 2)       ``∂W_e/∂x_i`` (w.r.t. the *first* robot of the pair;
                               ``∂W_e/∂x_k = −∂W_e/∂x_i``)
``G``      x → G               ``G_j(V_j) = cost_scale · V_j + cost_offset``
``V_local`` x, delta → Vi (N,1) ``V^i = Σ_{k: ‖x_i−x_k‖ ≤ δ} W_ik`` (robot i's view)
``flow``   x, gamma, delta →   ``ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i`` over pairs in range;
           xdot (N, 2)          gamma (N, N) directed gains, γ_ik robot i on k
``dWdt``   x, gamma, delta →   ``dW_e/dt`` along ``flow`` (chain rule by AD; equals
           dWdt (E, 1)          the derived formula, *not* the printed paper one)
========== =================== ==================================================

:func:`build` hands them out as :class:`~hybridform.symbolic._ports.Port` s (``sm[name].V``,
``sm.costs``, ``sm.guards``, ``sm.guard(j, k)``): called with array-likes they return numpy
(a float for a scalar, a 1-D array for a column); with symbols, CasADi expressions.

Model-wide: ``costs`` x → (M, 1) every ``G_j``; ``guards`` x → (M, M) with entry
``(j, k) = h_jk = G_k − G_j`` — the guard from mode j to mode k is crossed when
``h_jk`` goes from positive to negative. ``guard(j, k)`` gives it as its own function.

One derivation serves both uses. ``_derive`` builds every quantity above once, with the
formation's numbers (Δ, τ, cost scale and offset) as a symbolic input ``theta``;
:func:`parametric_formation` wraps those expressions as functions of ``theta`` (what the
simulator compiles, so one library serves every value of them) and :func:`build_formation`
runs the same derivation with the declared numbers as a constant ``theta`` (what ``build`` and
the certifier use; CasADi folds the constants, so each graph is the parametric one with the
numbers substituted and nothing is computed twice at run time).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from hybridform.model.spec import Formation, Model
from hybridform.symbolic._casadi import ca
from hybridform.symbolic._names import function_name
from hybridform.symbolic._ports import FormationPorts, Port

__all__ = ["FormationFunctions", "ParametricFormation", "PairKernels", "pair_kernels", "SymbolicModel", "build", "build_formation",
           "parametric_formation", "positions_symbol"]


def positions_symbol(n: int, name: str = "x") -> ca.SX:
    """An ``(N, 2)`` SX matrix of robot positions."""
    return ca.SX.sym(name, n, 2)


def _pair_terms(pairs, x: ca.SX, distances: ca.SX, weights: ca.SX):
    """Squared distances and pair terms ``W_e = 2 τ_e (ρ_e² − Δ_e²)²``, one per unordered
    pair of ``pairs``, as lists of SX; ``distances`` and ``weights`` are the (E, 1) blocks of
    ``theta``."""
    # Δ² and 2τ as whole columns: two CasADi calls instead of 2E (the same nodes).
    d2 = ca.vertsplit(distances * distances) if pairs else []
    c = ca.vertsplit(2.0 * weights) if pairs else []
    rho2, w = [], []
    for q, (i, k) in enumerate(pairs):
        diff = x[i, :] - x[k, :]
        r2 = ca.dot(diff, diff)
        rho2.append(r2)
        w.append(c[q] * (r2 - d2[q]) ** 2)
    return rho2, w


def _cost(V, scale, offset):
    """``G_j(V) = cost_scale · V + cost_offset`` (the one place the cost is written)."""
    return scale * V + offset


def _descend(n: int, pairs, dW: list, gain_ik: list, gain_ki: list) -> ca.SX:
    """``ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i`` from the pair gradients ``dW[e] = ∂W_e/∂x_i``
    (``∂W_e/∂x_k = −dW[e]``: pair terms depend on ``x_i − x_k`` only)."""
    # One (1, 2) row per robot, stacked once: element access on an SX matrix costs a
    # Python round trip each, and the nodes are the same.
    rows = [ca.SX.zeros(1, 2) for _ in range(n)]
    for e, (i, k) in enumerate(pairs):
        rows[i] = rows[i] - gain_ik[e] * dW[e]
        rows[k] = rows[k] + gain_ki[e] * dW[e]
    return ca.vertcat(*rows)


def _derive(f: Formation, n: int, *, theta: ca.SX | None = None, all_sensed: bool = True) -> dict:
    """The one derivation of every formation quantity, with the formation's numbers as
    ``theta`` (layout of :meth:`ParametricFormation.values`).

    ``theta`` is the symbol ``theta`` by default (:func:`parametric_formation`);
    :func:`build_formation` passes the declared numbers as a constant SX column instead, and
    CasADi folds them while the graph is built (the same nodes as substituting them into the
    symbolic graph afterwards, without the second pass). Returns the symbols ``x`` (N, 2),
    ``theta``, ``gamma`` (N, N), ``delta`` and the SX expressions of
    :class:`ParametricFormation`'s functions (``flow``: range-limited; ``flow_all``: every pair
    sensed, ``None`` unless ``all_sensed``, which only the simulator needs)."""
    e = len(f.pairs)
    x = positions_symbol(n)
    xf = ca.vec(x)  # column-major flat view: x[i, c] ↔ xf[c * n + i]
    theta = ca.SX.sym("theta", 2 * e + 2) if theta is None else theta
    gamma = ca.SX.sym("gamma", n, n)
    delta = ca.SX.sym("delta")
    rho2, w = _pair_terms(f.pairs, x, theta[:e], theta[e:2 * e])
    W = ca.vertcat(*w) if w else ca.SX(0, 1)
    V = ca.sum1(W) if w else ca.SX(0.0)
    grad = ca.reshape(ca.gradient(V, xf), n, 2)
    dW_rows = [ca.reshape(ca.gradient(w[q], xf), n, 2)[i, :] for q, (i, _k) in enumerate(f.pairs)]
    dW = ca.vertcat(*dW_rows) if dW_rows else ca.SX(0, 2)
    G = _cost(V, theta[2 * e], theta[2 * e + 1])
    # Limited range: a pair is sensed iff ‖x_i − x_k‖ ≤ δ (compared squared: no sqrt
    # kink at coincident robots). Both robots see each other (equal ranges, Sec. 5).
    inrange = [ca.if_else(r2 <= delta * delta, 1.0, 0.0) for r2 in rho2]
    vloc = [ca.SX(0.0)] * n
    for q, (i, k) in enumerate(f.pairs):
        vloc[i] = vloc[i] + inrange[q] * w[q]
        vloc[k] = vloc[k] + inrange[q] * w[q]
    V_local = ca.vertcat(*vloc)
    ik = [gamma[i, k] for i, k in f.pairs]
    ki = [gamma[k, i] for i, k in f.pairs]
    # Range-limited flow: the gains of out-of-range pairs are multiplied by 0.
    flow = _descend(n, f.pairs, dW_rows, [s * g for s, g in zip(inrange, ik, strict=True)],
                    [s * g for s, g in zip(inrange, ki, strict=True)])
    # Every pair sensed (the simulator multiplies gamma by its own range mask).
    flow_all = _descend(n, f.pairs, dW_rows, ik, ki) if all_sensed else None
    dWdt = ca.jtimes(W, xf, ca.vec(flow)) if w else ca.SX(0, 1)
    return dict(x=x, theta=theta, gamma=gamma, delta=delta, V=V, grad=grad, W=W, dW=dW, G=G,
                V_local=V_local, flow_all=flow_all, flow=flow, dWdt=dWdt)


@dataclass(frozen=True)
class PairKernels:
    """One pair term and one cost, for engines that loop over a formation's edges at run
    time (the team's size, pair set and numbers are then data, not code).

    ``pair(xi, xk, dw) → (W, g)``: ``W_e = 2 τ (‖x_i − x_k‖² − Δ²)²`` and
    ``g = ∂W_e/∂x_i`` (``∂W_e/∂x_k = −g``) with ``dw = (Δ, τ)``; ``pair_w`` the same ``W``
    alone; ``cost(V, cw) → (G, dG/dV)`` with ``cw = (cost_scale, cost_offset)``. Summed over
    a formation's pairs they are exactly the quantities of :func:`parametric_formation`:
    both come from ``_pair_terms`` and ``_cost``, and the gradient is CasADi's."""

    pair: ca.Function
    pair_w: ca.Function
    cost: ca.Function


def pair_kernels(prefix: str = "") -> PairKernels:
    """The :class:`PairKernels` (function names prefixed by ``prefix``)."""
    xi, xk = ca.SX.sym("xi", 2), ca.SX.sym("xk", 2)
    dw = ca.SX.sym("dw", 2)
    _rho2, (w,) = _pair_terms(((0, 1),), ca.vertcat(xi.T, xk.T), dw[0], dw[1])
    g = ca.gradient(w, xi)
    V, cw = ca.SX.sym("V"), ca.SX.sym("cw", 2)
    G = _cost(V, cw[0], cw[1])
    return PairKernels(
        pair=ca.Function(prefix + "pair", [xi, xk, dw], [w, g], ["xi", "xk", "dw"], ["W", "g"]),
        pair_w=ca.Function(prefix + "pair_w", [xi, xk, dw], [w], ["xi", "xk", "dw"], ["W"]),
        cost=ca.Function(prefix + "cost", [V, cw], [G, ca.gradient(G, V)], ["V", "cw"], ["G", "dGdV"]))


@dataclass(frozen=True)
class FormationFunctions:
    """The derived functions of one formation (see the module table)."""

    name: str
    n: int
    pairs: tuple[tuple[int, int], ...]
    V: ca.Function
    grad: ca.Function
    W: ca.Function
    dW: ca.Function
    G: ca.Function
    V_local: ca.Function
    flow: ca.Function
    dWdt: ca.Function
    build_seconds: float = 0.0

    def functions(self) -> dict[str, ca.Function]:
        return {k: getattr(self, k) for k in ("V", "grad", "W", "dW", "G", "V_local", "flow", "dWdt")}


# Ports of each function after its ``theta`` input is fixed (shared by both builders).
_PORTS = {
    "V": (["x"], "V"), "grad": (["x"], "grad"), "W": (["x"], "W"), "dW": (["x"], "dW"), "G": (["x"], "G"),
    "V_local": (["x", "delta"], "V_local"), "flow": (["x", "gamma", "delta"], "xdot"),
    "dWdt": (["x", "gamma", "delta"], "dWdt"),
}


def build_formation(f: Formation, n: int) -> FormationFunctions:
    """Derive every function of formation ``f`` for a team of ``n`` robots, with its numbers
    (Δ, τ, cost scale and offset) as constants.

    These are the expressions of :func:`parametric_formation` (one derivation, ``_derive``)
    with ``theta = ParametricFormation.values(f)`` as constants; CasADi folds them, so each
    graph is the parametric one with the numbers substituted."""
    t0 = time.perf_counter()
    d = _derive(f, n, theta=ca.SX(ca.DM(ParametricFormation.values(f))), all_sensed=False)
    fns = {}
    for key, (ins, out) in _PORTS.items():
        fns[key] = ca.Function(function_name(key, f.name), [d[a] for a in ins], [d[key]], ins, [out])
    return FormationFunctions(name=f.name, n=n, pairs=tuple(f.pairs), **fns,
                              build_seconds=time.perf_counter() - t0)


@dataclass(frozen=True)
class ParametricFormation:
    """Formation functions with the numeric data as an input (for compiled code that serves
    every value of the parameters: :mod:`hybridform.simulation._dynamics`).

    ``theta = [Δ_e (E), τ_e (E), cost_scale, cost_offset]`` (pairs in :attr:`pairs` order;
    :meth:`values` packs it from a :class:`~hybridform.model.spec.Formation`). Each function
    is the :class:`FormationFunctions` one of the same name with ``theta`` as an extra input:

    ``V``, ``grad``, ``W``, ``dW``, ``G`` take ``(x, theta)``; ``V_local`` takes
    ``(x, theta, delta)``; ``ranged_flow`` and ``dWdt`` take ``(x, theta, gamma, delta)``
    (``ranged_flow`` is :attr:`FormationFunctions.flow`). ``flow(x, theta, gamma) → (N, 2)`` is
    the directed-gain flow with every pair sensed (the caller multiplies ``gamma`` by its
    range mask).
    """

    n: int
    pairs: tuple[tuple[int, int], ...]
    grad: ca.Function
    G: ca.Function
    flow: ca.Function
    V: ca.Function
    W: ca.Function
    dW: ca.Function
    V_local: ca.Function
    ranged_flow: ca.Function
    dWdt: ca.Function

    @property
    def size(self) -> int:
        return 2 * len(self.pairs) + 2

    @staticmethod
    def values(f: Formation) -> list[float]:
        return [*map(float, f.distances), *map(float, f.weights), float(f.cost_scale), float(f.cost_offset)]


def parametric_formation(f: Formation, n: int) -> ParametricFormation:
    """The functions of :class:`ParametricFormation` for formation ``f`` (only its pair
    set is used; Δ, τ and the cost are inputs)."""
    d = _derive(f, n, all_sensed=True)
    mk = lambda fn, ins, out, expr: ca.Function(  # noqa: E731
        function_name(fn, f.name), [d[a] for a in ins], [expr], ins, [out])
    fns = {key: mk(key + "p", [ins[0], "theta", *ins[1:]], out, d[key])
           for key, (ins, out) in _PORTS.items() if key != "flow"}
    fns["ranged_flow"] = mk("ranged_flowp", ["x", "theta", "gamma", "delta"], "xdot", d["flow"])
    fns["flow"] = mk("flowp", ["x", "theta", "gamma"], "xdot", d["flow_all"])
    return ParametricFormation(n=n, pairs=tuple(f.pairs), **fns)


@dataclass(frozen=True)
class SymbolicModel:
    """All derived functions of a model: one :class:`FormationFunctions` per formation
    (declaration order) plus the model-wide ``costs`` and ``guards``."""

    n: int
    formations: tuple[FormationFunctions, ...]
    costs: Port
    guards: Port
    build_seconds: float = 0.0
    _guard_cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.formations)

    def __getitem__(self, name: str) -> FormationPorts:
        """Formation ``name``'s functions as :class:`~hybridform.symbolic._ports.Port` s:
        ``sm["triangle"].V([[0, 0], [1, 0], [0, 1]])`` is a float."""
        for f in self.formations:
            if f.name == name:
                return FormationPorts(f)
        raise KeyError(f"no formation {name!r}; known: {', '.join(self.names)}")

    def guard(self, j: int, k: int) -> Port:
        """``h_jk(x) = G_k(V_k(x)) − G_j(V_j(x))``: leave mode j for k when it turns negative."""
        if j == k:
            raise ValueError("a guard joins two different modes")
        key = (j, k)
        if key not in self._guard_cache:
            x = positions_symbol(self.n)
            h = self.formations[k].G(x) - self.formations[j].G(x)
            self._guard_cache[key] = Port(ca.Function(
                function_name("h", self.names[j], self.names[k]), [x], [h], ["x"], ["h"]))
        return self._guard_cache[key]


def build(model: Model) -> SymbolicModel:
    """Derive the symbolic automaton data of ``model`` (formations, costs, guards)."""
    t0 = time.perf_counter()
    n = model.team.robots
    fs = tuple(build_formation(f, n) for f in model.formations)
    x = positions_symbol(n)
    g = ca.vertcat(*[f.G(x) for f in fs])
    m = len(fs)
    h = ca.SX.zeros(m, m)
    for j in range(m):
        for k in range(m):
            if j != k:
                h[j, k] = g[k] - g[j]
    costs = Port(ca.Function("costs", [x], [g], ["x"], ["G"]))
    guards = Port(ca.Function("guards", [x], [h], ["x"], ["h"]))
    return SymbolicModel(n=n, formations=fs, costs=costs, guards=guards,
                         build_seconds=time.perf_counter() - t0)
