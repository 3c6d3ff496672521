"""The local level on python-control: the linearisation's slowest rate against a closed form and a
simulated run, and the exact Lyapunov decision (which can refuse).

Closed form (equilateral triangle, side Δ, weight τ, every directed gain γ): near the target
ẋ = −γ∇W_tot, whose Hessian is 16τ RᵀR with R the rigidity matrix (rows b_e ⊗ d_e, |d_e| = Δ);
RRᵀ = Δ²(1.5 I + 0.5 J) has eigenvalues 1.5Δ², 1.5Δ², 3Δ², so the poles (rigid motions
quotiented out) are −24γτΔ² (twice) and −48γτΔ²: slowest rate 24γτΔ².
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

import hybridform as hf

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "models" / "triangle_limited_range.toml"


def _triangle():
    model = hf.load(TRIANGLE)
    cert = hf.certify(model, formation="triangle", level="local")
    f = model.formation("triangle")
    gam = {(i, k): v for i, k, v in cert.gains}
    assert len(set(gam.values())) == 1 and len(set(f.weights)) == 1 and len(set(f.distances)) == 1
    return model, cert, f, next(iter(gam.values())), f.weights[0], f.distances[0]


def test_slowest_rate_matches_the_rigid_triangle_closed_form_and_a_simulated_run():
    model, cert, f, gamma, tau, dist = _triangle()
    assert cert.certified
    rate = cert.check("convergence_rate").value
    want = 24.0 * gamma * tau * dist ** 2
    assert abs(rate - want) <= 1e-9 * want  # closed form above; Jacobian by CasADi AD, eigenvalues ~1e-14 relative
    assert f"time constant {1.0 / want:.4g} s" in cert.check("convergence_rate").detail
    # simulated run near the target, the flow written from its definition (not the toolkit's)
    x0 = np.array([[0.0, 0.0], [dist, 0.0], [0.5 * dist, np.sqrt(3) / 2 * dist]])
    rng = np.random.default_rng(0)
    x0 = x0 + 1e-4 * dist * rng.standard_normal(x0.shape)
    pairs = f.pairs

    def rhs(_, z):
        x = z.reshape(3, 2)
        v = np.zeros_like(x)
        for i, k in pairs:
            d = x[i] - x[k]
            s = 8.0 * tau * (d @ d - dist ** 2)
            v[i] -= gamma * s * d
            v[k] += gamma * s * d
        return v.ravel()

    t = np.linspace(0.0, 0.5 / want * 24.0, 201)
    sol = solve_ivp(rhs, (0, t[-1]), x0.ravel(), t_eval=t, rtol=1e-11, atol=1e-16, method="DOP853")
    X = sol.y.T.reshape(-1, 3, 2)
    err = np.linalg.norm([np.linalg.norm(X[:, i] - X[:, k], axis=1) - dist for i, k in pairs], axis=0)
    # late window: the fast mode (48) is e^-24t smaller relative to the slow one, < 1 % past t = 0.2·24/rate
    win = (t >= 0.25 * 24.0 / want) & (t <= 0.45 * 24.0 / want)
    slope = -np.polyfit(t[win], np.log(err[win]), 1)[0]
    # perturbation 1e-4 Δ: nonlinear terms change the rate by O(1e-4); 1 % covers the fast mode's remnant
    assert abs(slope - rate) <= 0.01 * rate, (slope, rate)


def test_lyapunov_decrease_is_proven_exactly_and_the_check_can_refuse():
    import control

    from hybridform.certification.levels._local import _lyapunov_exact

    _, cert, *_ = _triangle()
    assert cert.check("lyapunov_exact").passed is True
    assert cert.check("linearisation_max_real_part").value < 0
    # an unstable matrix claimed stable: lyap still solves, but P is indefinite and the exact test refuses
    bad = _lyapunov_exact(control, np.array([[0.1, 0.0], [0.0, -1.0]]), True)
    assert bad.passed is False and "negative pivot" in bad.detail
    # stable non-normal matrix: proven
    good = _lyapunov_exact(control, np.array([[-1.0, 50.0], [0.0, -2.0]]), True)
    assert good.passed is True
