"""A plain-numpy restatement of the simulator's flow, and a fixed-step Euler loop.

Contract
--------
This is an *independent oracle*, not the simulator: the formation gradient is written
from its closed form (``W_ik = 2 τ (‖x_i − x_k‖² − Δ²)²``, so by the chain rule
``∂W_ik/∂x_i = 2 τ · 2 (‖x_i − x_k‖² − Δ²) · 2 (x_i − x_k) = 8 τ (‖x_i − x_k‖² − Δ²)(x_i − x_k)``)
rather than derived by CasADi, and the sonar is ray-cast in numpy. Tests compare it with
the generated right-hand side; ``analysis/bench_simulate.py`` times :func:`euler` as the
baseline the compiled engine must beat. It follows the same modelling choices as
:mod:`hybridform.simulation._dynamics` (sonar and range mask held between samples, the paper law's
ε, the goal smoothing, the goal target) so that the two agree to rounding. The slot offsets
of ``target = "slots"`` come from :func:`hybridform.model.geometry.goal_slots` (checked on
its own against a closed-form fit in tests/test_goal_target.py).

Slow by design (a Python loop); nothing else in the package uses it.
"""

from __future__ import annotations

import numpy as np

from hybridform.model import Dynamics, GoalTarget, InputLaw, Model, geometry

__all__ = ["positions", "sample", "rhs", "inputs", "costs"]


def positions(model: Model, z: np.ndarray):
    """Body centres (N, 2), output points (N, 2) and headings (N,) of flat state z."""
    t = model.team
    s = np.asarray(z, dtype=float).reshape(t.robots, t.state_dim)
    body = s[:, :2]
    if t.dynamics is Dynamics.UNICYCLE:
        th = s[:, 2]
        pts = body + t.offset * np.stack([np.cos(th), np.sin(th)], axis=1)
    else:
        th = np.zeros(t.robots)
        pts = body
    return body, pts, th


def _edge_offsets(model: Model) -> list[int]:
    """Index of each formation's first edge in the per-edge mask (declaration order)."""
    return list(np.cumsum([0] + [len(f.pairs) for f in model.formations]))


def sample(model: Model, z: np.ndarray) -> np.ndarray:
    """Held quantities ``[s (N·2); mask (E)]`` (layout of :mod:`hybridform.simulation._dynamics`:
    one mask value per edge of every formation, in declaration order)."""
    n = model.team.robots
    body, pts, th = positions(model, z)
    s = np.zeros((n, 2))
    av = model.avoidance
    if av is not None:
        D, C = av.safety_distance, av.gain
        ang = np.asarray(av.angles)
        for i in range(n):
            cen = [o.center for o in model.obstacles] + [body[k] for k in range(n) if k != i]
            rad = [o.radius for o in model.obstacles] + [model.team.radius] * (n - 1)
            cen, rad = np.asarray(cen, dtype=float).reshape(-1, 2), np.asarray(rad)
            u = np.stack([np.cos(th[i] + ang), np.sin(th[i] + ang)], axis=1)  # (k, 2)
            w = cen - body[i]  # (C, 2)
            b = u @ w.T  # (k, C)
            c = np.sum(w * w, axis=1) - rad ** 2
            disc = b * b - c
            hit = b - np.sqrt(np.maximum(disc, 0.0))
            hit = np.where((disc >= 0) & (hit > 0), hit, np.inf)
            d = np.minimum(hit.min(axis=1) if hit.size else np.full(len(ang), np.inf), D)
            r = np.where(d < D, C * (D - d) / (d * d), 0.0)
            s[i] = [np.sum(r * u[:, 0]), np.sum(r * u[:, 1])]  # world frame
    mask = [1.0 if model.sensing is None else
            float(np.sum((pts[i] - pts[k]) ** 2) <= model.sensing.range ** 2)
            for f in model.formations for i, k in f.pairs]
    return np.concatenate([s.ravel(), np.asarray(mask, dtype=float)])


def _pair_grad(f, pts, i, k, d, tau):
    diff = pts[i] - pts[k]
    return 8.0 * tau * (diff @ diff - d * d) * diff


def costs(model: Model, z: np.ndarray) -> np.ndarray:
    _, pts, _ = positions(model, z)
    out = []
    for f in model.formations:
        v = 0.0
        for (i, k), d, tau in zip(f.pairs, f.distances, f.weights, strict=True):
            diff = pts[i] - pts[k]
            v += 2.0 * tau * (diff @ diff - d * d) ** 2
        out.append(f.cost(v))
    return np.asarray(out)


def _sampled(model: Model) -> bool:
    from hybridform.simulation._dynamics import control_mode

    return control_mode(model) == "sampled"


def rhs(model: Model, z: np.ndarray, mode: int, held: np.ndarray) -> np.ndarray:
    """Flow in ``mode``. ``held`` = sensor block of :func:`sample`, followed under sampled
    control by the held inputs of :func:`inputs`."""
    t = model.team
    n = t.robots
    if _sampled(model):
        u = np.asarray(held[2 * n + _edge_offsets(model)[-1]:], dtype=float).reshape(n, 2)
        if t.dynamics is Dynamics.SINGLE_INTEGRATOR:
            return u.ravel()
        th = np.asarray(z, dtype=float).reshape(n, 3)[:, 2]
        return np.stack([u[:, 0] * np.cos(th), u[:, 0] * np.sin(th), u[:, 1]], axis=1).ravel()
    return _flow(model, z, mode, held, inputs_only=False)


def inputs(model: Model, z: np.ndarray, mode: int, held: np.ndarray) -> np.ndarray:
    """The input map's output (u1, u2) per unicycle or (vx, vy) per single integrator."""
    return _flow(model, z, mode, held, inputs_only=True)


def _flow(model: Model, z, mode, held, *, inputs_only):
    t = model.team
    n = t.robots
    body, pts, th = positions(model, z)
    B = np.zeros((n, 2))
    f = model.formations[mode]
    e0 = _edge_offsets(model)[mode]
    mask = held[2 * n + e0:2 * n + e0 + len(f.pairs)]
    gam = {}
    for i, k in f.pairs:
        gam[(i, k)] = gam[(k, i)] = f.gain
    for i, k, g in f.pair_gains:
        gam[(i, k)] = g
    for q, ((i, k), d, tau) in enumerate(zip(f.pairs, f.distances, f.weights, strict=True)):
        g = _pair_grad(f, pts, i, k, d, tau)
        if model.sensing is None and not f.pair_gains:  # uniform gain: ẋ_i = −γ ∂V/∂x_i
            B[i] -= f.gain * g
            B[k] += f.gain * g
        else:  # directed gains ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i (mask all ones without [sensing])
            B[i] -= mask[q] * gam[(i, k)] * g
            B[k] += mask[q] * gam[(k, i)] * g
    if model.goal is not None:
        # the point the approach-target vector is computed for (goal.target)
        if model.goal.target is GoalTarget.CENTROID:
            ref = np.broadcast_to(pts.mean(axis=0), pts.shape)
        elif model.goal.target is GoalTarget.SLOTS:  # pulled to goal + o_i: x_g − (x_i − o_i)
            ref = pts - geometry.goal_slots(model)[mode]
        else:
            ref = pts
        dv = np.asarray(model.goal.position) - ref
        eps = model.goal.smoothing
        if eps > 0:
            B += model.goal.gain * dv / np.sqrt(np.sum(dv * dv, axis=1) + eps * eps)[:, None]
        else:
            phi = np.arctan2(dv[:, 1], dv[:, 0])
            B += model.goal.gain * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    if model.avoidance is not None:
        s = (sample(model, z) if model.avoidance.rate is None else held)[:2 * n].reshape(n, 2)
        B -= s
    if t.dynamics is Dynamics.SINGLE_INTEGRATOR:
        return (_sat(B, t.speed) if t.speed is not None else B).ravel()
    out = np.zeros((n, 3))
    c, si = np.cos(th), np.sin(th)
    if t.law is InputLaw.OFFSET:
        v = _sat(B, t.speed) if t.speed is not None else B
        u1 = c * v[:, 0] + si * v[:, 1]
        u2 = (-si * v[:, 0] + c * v[:, 1]) / t.offset
    else:
        r2 = np.sum(B * B, axis=1)
        rb = np.sqrt(r2)
        u1 = np.where(rb * t.speed > 1.0, 1.0 / np.maximum(rb, 1e-300), t.speed)
        err = np.arctan2(c * B[:, 1] - si * B[:, 0], c * B[:, 0] + si * B[:, 1])
        eps = t.paper_epsilon
        u2 = t.heading_gain * err * (r2 / (r2 + eps * eps) if eps > 0 else 1.0)
    if inputs_only:
        return np.stack([u1, u2], axis=1).ravel()
    out[:, 0], out[:, 1], out[:, 2] = u1 * c, u1 * si, u2
    return out.ravel()


def _sat(B, vmax):
    n = np.sqrt(np.sum(B * B, axis=1))
    return B * np.where(n > vmax, vmax / np.maximum(n, 1e-300), 1.0)[:, None]
