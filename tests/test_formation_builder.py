"""One formation builder serves the simulator and the certifier.

:func:`symbolic.parametric_formation` (Δ, τ and the cost as the input ``theta``: what the
simulator compiles) and :func:`symbolic.build_formation` (the numbers as constants: what the
certifier and ``symbolic.build`` use) must be the same functions. Checked here:

* they agree for every output at random configurations, pair gains, ranges and formation
  numbers (triangle, K4, K5 with non-uniform weights and a non-trivial cost);
* both agree with closed forms (``W_e = 2 τ (‖x_i − x_k‖² − Δ²)²``, ``∂V/∂x_i``, ``∂W_ik/∂x_i =
  8 τ (‖x_i − x_k‖² − Δ²)(x_i − x_k)``, the
  range-limited flow, ``V^i`` and the chain rule for ``dW_e/dt``) and with central finite
  differences for ``grad`` and ``dW``;
* only one code path builds the pair terms, and the simulator, ``symbolic.build`` and the
  certifier all go through it.

Tolerances (each assertion names its own):

* constant vs parametric: the constant functions are the parametric graph with the numbers
  substituted, so the same IEEE operations run in the same order; only ``2τ`` and ``Δ²`` are
  folded at build time instead of computed at run time, which is the same double product.
  The results are bit-identical today; we allow ``RTOL_SAME = 1e-14`` of the output's scale so
  that a CasADi simplification that reorders a sum (a few ulps) would not fail the test while
  any real difference in a formula (relative size ≥ 1e-3 on these draws) would.
* closed forms: same polynomials in a different operation order, agreement to a few ulps of
  the largest term; ``RTOL_CLOSED = 1e-11`` of the term scale (as in ``test_symbolic.py``).
* central differences with h = 1e-6 on O(1) geometry: truncation O(h²·|f'''|) ≈ 1e-12 and
  round-off O(eps·|f|/h) ≈ 1e-10 relative to the gradient scale; ``RTOL_FD = 1e-6`` leaves
  four orders of margin while a wrong factor (2 or 8 vs 4) fails by far.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

import hybridform as hf
from hybridform import Formation, symbolic
from hybridform.model import geometry
from hybridform.symbolic import _formation

RTOL_SAME = 1e-14
RTOL_CLOSED = 1e-11
RTOL_FD = 1e-6
FD_STEP = 1e-6


def _triangle():
    return Formation("triangle", ((0, 1), (0, 2), (1, 2)), (1.0, math.sqrt(2.0), 1.0))


def _k4():
    """K4 on the unit square (both diagonals), non-uniform weights and a non-trivial cost."""
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pairs = tuple(itertools.combinations(range(4), 2))
    return Formation("k4", pairs, tuple(float(np.linalg.norm(sq[i] - sq[k])) for i, k in pairs),
                     weights=(1.0, 0.5, 2.0, 1.5, 0.25, 1.0), cost_scale=2.0, cost_offset=-0.75)


def _k5():
    pts = geometry.named_shape("circle", 5, 1.0)
    pairs = tuple(geometry.pairwise_pairs(5))
    return Formation("k5", pairs, tuple(geometry.distances_of(pts, pairs)),
                     weights=tuple(0.5 + 0.1 * e for e in range(len(pairs))), cost_scale=0.3, cost_offset=1.25)


def _n(f):
    return 1 + max(max(p) for p in f.pairs)


def _random_numbers(f, rng):
    """``f`` with random Δ, τ and cost, so that the formation's own numbers are not special."""
    e = len(f.pairs)
    return dataclasses.replace(f, distances=tuple(rng.uniform(0.3, 2.0, e)), weights=tuple(rng.uniform(0.0, 3.0, e)),
                               cost_scale=float(rng.uniform(0.1, 4.0)), cost_offset=float(rng.uniform(-2.0, 2.0)))


def _draw(n, rng):
    """A configuration (N, 2), directed gains (N, N) ≥ 0 and a range δ cutting some pairs."""
    x = rng.normal(size=(n, 2)) * 1.2
    gamma = rng.uniform(0.0, 2.0, size=(n, n))
    dist = [np.linalg.norm(x[i] - x[k]) for i, k in itertools.combinations(range(n), 2)]
    delta = float(rng.uniform(min(dist), max(dist) * 1.1))  # some pairs in range, some not
    return x, gamma, delta


def _arrays(fn, args):
    return np.array(fn(*[args[name] for name in fn.name_in()]), dtype=float)


def _scale(a):
    return max(1.0, float(np.abs(a).max())) if a.size else 1.0


# ---------------------------------------------------------------------------------------
# Constant and parametric versions: the same functions
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [_triangle, _k4, _k5])
def test_constant_and_parametric_agree_on_every_output(make):
    rng = np.random.default_rng(11)
    for draw in range(6):
        # Draw 0 keeps the declared numbers; the others use random Δ, τ and cost.
        f = make() if draw == 0 else _random_numbers(make(), rng)
        n = _n(f)
        const = symbolic.build_formation(f, n)
        par = symbolic.parametric_formation(f, n)
        assert par.pairs == const.pairs == tuple(f.pairs)
        theta = par.values(f)
        assert len(theta) == par.size
        for _ in range(5):
            x, gamma, delta = _draw(n, rng)
            args = {"x": x, "gamma": gamma, "delta": delta, "theta": theta}
            for key, cfn in const.functions().items():
                pfn = par.ranged_flow if key == "flow" else getattr(par, key)
                # Same ports apart from theta, in the same order.
                assert [p for p in pfn.name_in() if p != "theta"] == cfn.name_in()
                assert pfn.name_out() == cfn.name_out()
                c, p = _arrays(cfn, args), _arrays(pfn, args)
                assert c.shape == p.shape
                # RTOL_SAME (module docstring): the same graph with constants folded.
                np.testing.assert_allclose(p, c, rtol=0, atol=RTOL_SAME * _scale(c), err_msg=f"{f.name}.{key}")


@pytest.mark.parametrize("make", [_triangle, _k4])
def test_simulator_flow_with_its_mask_is_the_range_limited_flow(make):
    """The simulator calls ``flow`` with ``gamma`` times its own range mask; that must be the
    certifier's range-limited ``flow`` (range test ‖x_i − x_k‖ ≤ δ)."""
    rng = np.random.default_rng(12)
    f = _random_numbers(make(), rng)
    n = _n(f)
    const, par = symbolic.build_formation(f, n), symbolic.parametric_formation(f, n)
    theta = par.values(f)
    for _ in range(10):
        x, gamma, delta = _draw(n, rng)
        mask = np.array([[float(np.sum((x[i] - x[k]) ** 2) <= delta * delta) for k in range(n)] for i in range(n)])
        got = np.array(par.flow(x, theta, gamma * mask))
        ref = np.array(const.flow(x, gamma, delta))
        # RTOL_SAME: multiplying a gain by an exact 0/1 before or inside the graph is exact.
        np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL_SAME * _scale(ref))


def test_constant_version_has_no_theta_left_and_the_parametric_numbers_are_inputs():
    f = _k4()
    const, par = symbolic.build_formation(f, 4), symbolic.parametric_formation(f, 4)
    for key, fn in const.functions().items():
        assert "theta" not in fn.name_in(), key
        # Folding removes the theta-dependent arithmetic: never more nodes than the parametric one.
        pfn = par.ranged_flow if key == "flow" else getattr(par, key)
        assert fn.n_nodes() <= pfn.n_nodes(), key
    for fn in (par.V, par.grad, par.W, par.dW, par.G, par.V_local, par.flow, par.ranged_flow, par.dWdt):
        assert fn.name_in()[:2] == ["x", "theta"]


# ---------------------------------------------------------------------------------------
# Both versions against closed forms and finite differences
# ---------------------------------------------------------------------------------------

def _closed(f, x, gamma, delta):
    """Closed forms: W_e = 2τ(ρ² − Δ²)², ∂W_e/∂x_i = 8τ(ρ² − Δ²)(x_i − x_k), ∂V/∂x (their sums),
    V^i = Σ_{k in range} W_ik and the range-limited flow ẋ_i = −Σ_{k in range} γ_ik ∂W_ik/∂x_i."""
    n = x.shape[0]
    W, dW = [], []
    grad, flow, vloc = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n)
    for (i, k), d, tau in zip(f.pairs, f.distances, f.weights):
        r = x[i] - x[k]
        err = r @ r - d * d
        W.append(2.0 * tau * err ** 2)
        g = 8.0 * tau * err * r  # ∂W_ik/∂x_i; ∂V/∂x_i = 8 Σ_k τ_ik (‖x_i − x_k‖² − Δ²)(x_i − x_k)
        dW.append(g)
        grad[i] += g
        grad[k] -= g
        if r @ r <= delta * delta:
            vloc[i] += W[-1]
            vloc[k] += W[-1]
            flow[i] -= gamma[i, k] * g
            flow[k] += gamma[k, i] * g
    W, dW = np.array(W), np.array(dW)
    # dW_e/dt = ⟨∂W_e/∂x_i, ẋ_i⟩ + ⟨∂W_e/∂x_k, ẋ_k⟩ with ∂W_e/∂x_k = −∂W_e/∂x_i.
    dWdt = np.array([dW[e] @ (flow[i] - flow[k]) for e, (i, k) in enumerate(f.pairs)])
    V = W.sum()
    return {"V": V, "grad": grad, "W": W, "dW": dW, "G": f.cost_scale * V + f.cost_offset,
            "V_local": vloc, "flow": flow, "dWdt": dWdt}


def _both(f, n):
    const, par = symbolic.build_formation(f, n), symbolic.parametric_formation(f, n)
    theta = par.values(f)
    return const, par, theta


@pytest.mark.parametrize("make", [_triangle, _k4])
def test_every_output_matches_the_closed_forms(make):
    rng = np.random.default_rng(13)
    f = _random_numbers(make(), rng)
    n = _n(f)
    const, par, theta = _both(f, n)
    for _ in range(10):
        x, gamma, delta = _draw(n, rng)
        ref = _closed(f, x, gamma, delta)
        args = {"x": x, "gamma": gamma, "delta": delta, "theta": theta}
        for key, cfn in const.functions().items():
            pfn = par.ranged_flow if key == "flow" else getattr(par, key)
            want = np.asarray(ref[key], dtype=float)
            # dWdt is a product of two O(scale) closed forms, so its term scale is the square.
            scale = _scale(want) if key != "dWdt" else _scale(ref["dW"]) ** 2 * max(1.0, float(gamma.max()))
            for fn in (cfn, pfn):
                got = _arrays(fn, args).reshape(want.shape)
                # RTOL_CLOSED: same polynomial, different operation order.
                np.testing.assert_allclose(got, want, rtol=0, atol=RTOL_CLOSED * scale, err_msg=f"{f.name}.{key}")


def _central(fun, x, h=FD_STEP):
    out = np.zeros_like(x)
    for i, c in itertools.product(range(x.shape[0]), range(2)):
        e = np.zeros_like(x)
        e[i, c] = h
        out[i, c] = (fun(x + e) - fun(x - e)) / (2 * h)
    return out


@pytest.mark.parametrize("make", [_triangle, _k4])
def test_grad_and_dW_against_finite_differences(make):
    rng = np.random.default_rng(14)
    f = _random_numbers(make(), rng)
    n = _n(f)
    const, par, theta = _both(f, n)
    for _ in range(3):
        x = rng.normal(size=(n, 2))
        for V, grad, W, dW in ((const.V, const.grad, const.W, const.dW),
                               (lambda y: par.V(y, theta), lambda y: par.grad(y, theta),
                                lambda y: par.W(y, theta), lambda y: par.dW(y, theta))):
            g = np.array(grad(x))
            fd = _central(lambda y, V=V: float(V(y)), x)
            # RTOL_FD (module docstring) of the gradient's scale.
            np.testing.assert_allclose(g, fd, rtol=0, atol=RTOL_FD * _scale(g))
            d = np.array(dW(x))
            for e, (i, _k) in enumerate(f.pairs):
                fd_e = _central(lambda y, e=e, W=W: float(np.array(W(y))[e, 0]), x)
                np.testing.assert_allclose(d[e], fd_e[i], rtol=0, atol=RTOL_FD * _scale(d))


# ---------------------------------------------------------------------------------------
# One code path
# ---------------------------------------------------------------------------------------

def _callers_of(name):
    """Functions of the formation module whose code refers to ``name``."""
    return sorted(obj.__name__ for obj in vars(_formation).values()
                  if callable(obj) and getattr(obj, "__module__", None) == _formation.__name__
                  and hasattr(obj, "__code__") and name in obj.__code__.co_names)


def test_pair_terms_are_built_in_one_place():
    # Structurally: only the one derivation refers to the pair terms, and both public
    # builders refer to that derivation.
    assert _callers_of("_pair_terms") == ["_derive", "pair_kernels"]
    assert {"build_formation", "parametric_formation"} <= set(_callers_of("_derive"))


def test_both_builders_and_every_consumer_go_through_the_one_derivation(monkeypatch):
    calls = []
    real = _formation._derive

    def spy(f, n, **kw):
        calls.append(f.name)
        return real(f, n, **kw)

    monkeypatch.setattr(_formation, "_derive", spy)
    f = _triangle()
    symbolic.build_formation(f, 3)
    symbolic.parametric_formation(f, 3)
    assert calls == ["triangle", "triangle"]

    model = hf.load("models/chain3_limited_range.toml")
    names = [g.name for g in model.formations]
    calls.clear()
    symbolic.build(model)
    assert calls == names  # symbolic.build
    calls.clear()
    from hybridform.simulation import _dynamics
    pair_calls = []
    real_terms = _formation._pair_terms
    monkeypatch.setattr(_formation, "_pair_terms", lambda pairs, *a: (pair_calls.append(tuple(pairs)),
                                                                     real_terms(pairs, *a))[1])
    _dynamics.build(_dynamics.structure(model))
    # what the simulator compiles: one pair term (the engine loops over the edges), from
    # the same _pair_terms the derivation uses
    assert calls == [] and pair_calls == [((0, 1),)]
    calls.clear()
    from hybridform.certification import certify
    certify(model, formation=names[0], level="pointwise")
    assert calls and set(calls) == {names[0]}  # the certifier's functions
