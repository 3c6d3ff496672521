"""The fixed-step Euler baseline of the simulation benchmarks (``bench_simulate.py``).

Explicit Euler with the argmin rule checked after every step, over the test suite's
independent numpy flow (``tests/reference.py``: closed-form gradients, numpy ray casting).
Switch times are only known to ±dt; this is the baseline the compiled event-exact
simulator is measured against, not something the package uses.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from reference import _sampled, costs, inputs, positions, rhs, sample  # noqa: E402  (the numpy oracle lives with the tests)

from hybridform.model import Model  # noqa: E402

__all__ = ["euler"]


def euler(model: Model, *, dt: float = 0.01, t_final: float | None = None):
    """Fixed-step explicit Euler with the argmin rule checked after every step.

    Returns ``(t, z, modes, switch_times)``; switch times are only known to ±dt. Stops
    at ``t_final`` or when every robot is within the goal's stop radius.
    """
    tf = model.simulation.t_final if t_final is None else t_final
    sw = model.switching
    z = np.array(model.team.initial, dtype=float)[:, :model.team.state_dim].ravel()
    g = costs(model, z)
    mode = int(np.argmin(g))
    sampled = _sampled(model)

    def resample(z, mode):
        h = sample(model, z)
        return np.concatenate([h, inputs(model, z, mode, h)]) if sampled else h

    held = resample(z, mode)
    rate = model.avoidance.rate if model.avoidance is not None and model.avoidance.rate else 20.0
    steps = int(math.ceil(tf / dt - 1e-9))
    ts, zs, ms, sw_t = [0.0], [z.copy()], [mode], []
    k_sample = 0
    for s in range(1, steps + 1):
        z = z + dt * rhs(model, z, mode, held)
        t = s * dt
        if math.floor(t * rate + 1e-9) > k_sample:
            k_sample = math.floor(t * rate + 1e-9)
            held = resample(z, mode)
        g = costs(model, z)
        k = int(np.argmin(g))
        if k != mode and g[k] < g[mode] - sw.hysteresis:
            mode = k
            sw_t.append(t)
            if sampled:
                sensors = held[:len(held) - 2 * model.team.robots]
                held = np.concatenate([sensors, inputs(model, z, mode, sensors)])
        ts.append(t)
        zs.append(z.copy())
        ms.append(mode)
        if model.goal is not None:
            _, pts, _ = positions(model, z)
            if np.all(np.sum((pts - np.asarray(model.goal.position)) ** 2, axis=1) < model.goal.stop_radius ** 2):
                break
    return np.asarray(ts), np.asarray(zs), np.asarray(ms), sw_t
