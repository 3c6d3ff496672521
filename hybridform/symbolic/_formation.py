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

Model-wide: ``costs`` x → (M, 1) every ``G_j``; ``guards`` x → (M, M) with entry
``(j, k) = h_jk = G_k − G_j`` — the guard from mode j to mode k is crossed when
``h_jk`` goes from positive to negative. ``guard(j, k)`` gives it as its own function.

:func:`parametric_formation` derives ``grad``, ``G`` and ``flow`` by the same formulas with
the formation's numbers (Δ, τ, cost scale and offset) as an input ``theta`` instead of
constants — what the simulator compiles, so one library serves every value of them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca

from hybridform.model.spec import Formation, Model
from hybridform.symbolic._names import function_name

__all__ = ["FormationFunctions", "ParametricFormation", "SymbolicModel", "build", "build_formation",
           "parametric_formation", "positions_symbol"]


def positions_symbol(n: int, name: str = "x") -> ca.SX:
    """An ``(N, 2)`` SX matrix of robot positions."""
    return ca.SX.sym(name, n, 2)


def _pair_terms(f: Formation, x: ca.SX, distances=None, weights=None):
    """Squared-distance errors and pair terms, one per unordered pair, as SX.

    ``distances`` / ``weights`` default to the declared Δ_e / τ_e (numbers); the
    parametric functions pass SX symbols instead, so the formula exists once."""
    distances = f.distances if distances is None else distances
    weights = f.weights if weights is None else weights
    rho2, w = [], []
    for (i, k), d, tau in zip(f.pairs, distances, weights, strict=True):
        diff = x[i, :] - x[k, :]
        r2 = ca.dot(diff, diff)
        rho2.append(r2)
        w.append(2.0 * tau * (r2 - d * d) ** 2)
    return rho2, w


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


def build_formation(f: Formation, n: int) -> FormationFunctions:
    """Derive every function of formation ``f`` for a team of ``n`` robots."""
    t0 = time.perf_counter()
    x = positions_symbol(n)
    xf = ca.vec(x)  # column-major flat view: x[i, c] ↔ xf[c * n + i]
    delta = ca.SX.sym("delta")
    gamma = ca.SX.sym("gamma", n, n)
    rho2, w = _pair_terms(f, x)
    W = ca.vertcat(*w)
    V = ca.sum1(W)
    grad = ca.reshape(ca.gradient(V, xf), n, 2)
    dW_rows = []
    for e, (i, _k) in enumerate(f.pairs):
        g = ca.reshape(ca.gradient(w[e], xf), n, 2)
        dW_rows.append(g[i, :])
    dW = ca.vertcat(*dW_rows)
    G = f.cost_scale * V + f.cost_offset
    # Limited range: a pair is sensed iff ‖x_i − x_k‖ ≤ δ (compared squared: no sqrt
    # kink at coincident robots). Both robots see each other (equal ranges, Sec. 5).
    inrange = [ca.if_else(r2 <= delta * delta, 1.0, 0.0) for r2 in rho2]
    vloc = [0] * n
    for e, (i, k) in enumerate(f.pairs):
        vloc[i] = vloc[i] + inrange[e] * w[e]
        vloc[k] = vloc[k] + inrange[e] * w[e]
    V_local = ca.vertcat(*[ca.SX(v) if isinstance(v, int) else v for v in vloc])
    # Directed-gain flow: robot i descends each sensed pair term with its own gain.
    xdot = ca.SX.zeros(n, 2)
    for e, (i, k) in enumerate(f.pairs):
        gi = dW[e, :]  # ∂W_e/∂x_i ; ∂W_e/∂x_k = −gi (pair terms depend on x_i − x_k)
        xdot[i, :] = xdot[i, :] - inrange[e] * gamma[i, k] * gi
        xdot[k, :] = xdot[k, :] + inrange[e] * gamma[k, i] * gi
    dWdt = ca.jtimes(W, xf, ca.vec(xdot))
    mk = lambda fn, ins, outs, ni, no: ca.Function(function_name(fn, f.name), ins, outs, ni, no)  # noqa: E731
    out = FormationFunctions(
        name=f.name, n=n, pairs=tuple(f.pairs),
        V=mk("V", [x], [V], ["x"], ["V"]),
        grad=mk("grad", [x], [grad], ["x"], ["grad"]),
        W=mk("W", [x], [W], ["x"], ["W"]),
        dW=mk("dW", [x], [dW], ["x"], ["dW"]),
        G=mk("G", [x], [G], ["x"], ["G"]),
        V_local=mk("V_local", [x, delta], [V_local], ["x", "delta"], ["V_local"]),
        flow=mk("flow", [x, gamma, delta], [xdot], ["x", "gamma", "delta"], ["xdot"]),
        dWdt=mk("dWdt", [x, gamma, delta], [dWdt], ["x", "gamma", "delta"], ["dWdt"]),
        build_seconds=time.perf_counter() - t0,
    )
    return out


@dataclass(frozen=True)
class ParametricFormation:
    """Formation functions with the numeric data as an input (for compiled code that serves
    every value of the parameters: :mod:`hybridform.simulation._dynamics`).

    ``theta = [Δ_e (E), τ_e (E), cost_scale, cost_offset]`` (pairs in :attr:`pairs` order;
    :meth:`values` packs it from a :class:`~hybridform.model.spec.Formation`). Same formulas and
    the same AD derivation as :func:`build_formation`:

    ``grad(x, theta) → (N, 2)`` ∂V/∂x; ``G(x, theta) → G``;
    ``flow(x, theta, gamma) → (N, 2)`` the directed-gain flow with every pair sensed
    (the caller multiplies ``gamma`` by its range mask).
    """

    n: int
    pairs: tuple[tuple[int, int], ...]
    grad: ca.Function
    G: ca.Function
    flow: ca.Function

    @property
    def size(self) -> int:
        return 2 * len(self.pairs) + 2

    @staticmethod
    def values(f: Formation) -> list[float]:
        return [*map(float, f.distances), *map(float, f.weights), float(f.cost_scale), float(f.cost_offset)]


def parametric_formation(f: Formation, n: int) -> ParametricFormation:
    """The functions of :class:`ParametricFormation` for formation ``f`` (only its pair
    set is used; Δ, τ and the cost are inputs)."""
    e = len(f.pairs)
    x = positions_symbol(n)
    xf = ca.vec(x)
    theta = ca.SX.sym("theta", 2 * e + 2)
    gamma = ca.SX.sym("gamma", n, n)
    _rho2, w = _pair_terms(f, x, [theta[q] for q in range(e)], [theta[e + q] for q in range(e)])
    V = ca.sum1(ca.vertcat(*w)) if w else ca.SX(0.0)
    grad = ca.reshape(ca.gradient(V, xf), n, 2)
    G = theta[2 * e] * V + theta[2 * e + 1]
    xdot = ca.SX.zeros(n, 2)
    for q, (i, k) in enumerate(f.pairs):
        gi = ca.reshape(ca.gradient(w[q], xf), n, 2)[i, :]
        xdot[i, :] = xdot[i, :] - gamma[i, k] * gi
        xdot[k, :] = xdot[k, :] + gamma[k, i] * gi
    return ParametricFormation(
        n=n, pairs=tuple(f.pairs),
        grad=ca.Function(function_name("gradp", f.name), [x, theta], [grad], ["x", "theta"], ["grad"]),
        G=ca.Function(function_name("Gp", f.name), [x, theta], [G], ["x", "theta"], ["G"]),
        flow=ca.Function(function_name("flowp", f.name), [x, theta, gamma], [xdot], ["x", "theta", "gamma"],
                         ["xdot"]))


@dataclass(frozen=True)
class SymbolicModel:
    """All derived functions of a model: one :class:`FormationFunctions` per formation
    (declaration order) plus the model-wide ``costs`` and ``guards``."""

    n: int
    formations: tuple[FormationFunctions, ...]
    costs: ca.Function
    guards: ca.Function
    build_seconds: float = 0.0
    _guard_cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.formations)

    def __getitem__(self, name: str) -> FormationFunctions:
        for f in self.formations:
            if f.name == name:
                return f
        raise KeyError(f"no formation {name!r}; known: {', '.join(self.names)}")

    def guard(self, j: int, k: int) -> ca.Function:
        """``h_jk(x) = G_k(V_k(x)) − G_j(V_j(x))``: leave mode j for k when it turns negative."""
        if j == k:
            raise ValueError("a guard joins two different modes")
        key = (j, k)
        if key not in self._guard_cache:
            x = positions_symbol(self.n)
            h = self.formations[k].G(x) - self.formations[j].G(x)
            self._guard_cache[key] = ca.Function(
                function_name("h", self.names[j], self.names[k]), [x], [h], ["x"], ["h"])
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
    costs = ca.Function("costs", [x], [g], ["x"], ["G"])
    guards = ca.Function("guards", [x], [h], ["x"], ["h"])
    return SymbolicModel(n=n, formations=fs, costs=costs, guards=guards,
                         build_seconds=time.perf_counter() - t0)
