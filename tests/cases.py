"""Recurring test models and independent oracles, shared by several test modules.

Contract
--------
Test modules import what they share from here, never from each other. Each oracle states
its reference where it is defined: closed forms (the logistic switch time of a two-robot
pair, exact temporal differences dW_e/dt in rationals), and an independent scipy
``solve_ivp`` (DOP853) restart loop on the numpy flow of :mod:`reference`. The models are
small TOML or Python-built scenarios with known answers.
"""

from __future__ import annotations

import math
import os
import shutil
from fractions import Fraction as Q
from pathlib import Path

import numpy as np
import pytest
import reference  # the numpy oracle, tests/reference.py
from scipy.integrate import solve_ivp

import hybridform as hf
from hybridform.model import Dynamics, Formation, Model, Sensing, Team

ROOT = Path(__file__).resolve().parents[1]


# -- two single integrators on one pair: closed-form switch times ------------------------------
def _pair(*, s0=0.25, da=1.0, db=2.0, ga=0.1, gb=0.1, oa=24.0, ob=0.0, sa=1.0, sb=1.0, t_final=0.6,
          extra=""):
    """Two single integrators at (0, 0) and (√s0, 0); formations a and b on the one pair."""
    return hf.loads(f"""
name = "pair"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [{math.sqrt(s0)!r}, 0.0]]
[formations.a]
distances = [[1, 2, {da!r}]]
gain = {ga!r}
cost_scale = {sa!r}
cost_offset = {oa!r}
[formations.b]
distances = [[1, 2, {db!r}]]
gain = {gb!r}
cost_scale = {sb!r}
cost_offset = {ob!r}
[simulation]
t_final = {t_final!r}
{extra}
""")


def _s_at(t, s0, a, k):
    """Logistic solution s(t) of ṡ = −k s (s − a)."""
    return a * s0 / (s0 + (a - s0) * math.exp(-k * a * t))


def _t_at(s0, s1, a, k):
    """Time for ṡ = −k s (s − a) to go from s0 to s1 (the inverse of :func:`_s_at`)."""
    return -math.log((a * s0 / s1 - s0) / (a - s0)) / (k * a)


# -- a sliding surface (the argmin rule chatters) ----------------------------------------------
def _sliding_model(hyst=0.0, t_final=1.0, count=6, window=0.1, dwell=0.0):
    """Two single integrators at (±1, 0) pulled by a goal at the origin (drift ṡ ≈ −4ρ),
    formation a: Δ_a = 2, gain 0.001 (too weak to resist the drift), cost offset −12;
    formation b: Δ_b = √2, gain 1 (beats the drift). With s = ρ²:
    G_a = 2(s − 4)² − 12, G_b = 2(s − 2)²; they are equal at s* = 1.5, a is active for
    s > s* and drifts down onto s*, b is active for s < s* and pushes s up onto s*:
    a sliding surface, so the argmin rule chatters."""
    return hf.loads(f"""
name = "sliding"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[-1.0, 0.0], [1.0, 0.0]]
[formations.a]
distances = [[1, 2, 2.0]]
gain = 0.001
cost_offset = -12.0
[formations.b]
distances = [[1, 2, 1.4142135623730951]]
gain = 1.0
[goal]
position = [0.0, 0.0]
stop_radius = 0.05
[switching]
hysteresis = {hyst!r}
min_dwell = {dwell!r}
chatter_window = {window!r}
chatter_count = {count}
[simulation]
t_final = {t_final!r}
""")


# -- three robots, three formations (smooth switches) ------------------------------------------
def _three(init="[[-0.978, 0.803], [1.313, 0.115], [-1.473, -1.307]]"):
    return hf.loads(f"""
name = "three-robots-three-formations"
[team]
robots = 3
dynamics = "single_integrator"
radius = 0.05
initial = {init}
[formations.triangle]
shape = [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8660254037844386]]
gain = 0.05
[formations.line]
shape = "line"
spacing = 0.6
gain = 0.05
cost_offset = -0.506
[formations.wide]
shape = [[0.0, 0.0], [2.0, 0.0], [1.0, 0.5]]
gain = 0.02
cost_offset = 2.084
[goal]
position = [3.0, 3.0]
gain = 0.5
stop_radius = 0.3
[simulation]
t_final = 10.0
""")


# -- switch times by an independent scipy restart loop -----------------------------------------
def _scipy_switch_times(model, t_final, tol=1e-13):
    """Restart loop: integrate one mode with terminal events on its guards (direction −1),
    switch to the argmin at the event, repeat. Uses the numpy reference flow."""
    z = np.array(model.team.initial, dtype=float).ravel()
    mode = int(np.argmin(reference.costs(model, z)))
    held = reference.sample(model, z)  # no sonar, no range: constant
    t, out = 0.0, []
    M = len(model.formations)
    while t < t_final and len(out) < 50:
        def guard(k):
            g = lambda _t, y: reference.costs(model, y)[k] - reference.costs(model, y)[mode]  # noqa: B023,E731
            g.terminal, g.direction = True, -1
            return g
        evs = [guard(k) for k in range(M) if k != mode]
        sol = solve_ivp(lambda _t, y: reference.rhs(model, y, mode, held), (t, t_final), z, method="DOP853",  # noqa: B023
                        rtol=tol, atol=tol, events=evs)
        if sol.status != 1:
            break
        te = min(e[0] for e in sol.t_events if len(e))
        k = [e[0] if len(e) else math.inf for e in sol.t_events].index(te)
        z = sol.y[:, -1]
        g = reference.costs(model, z)
        target = int(np.argmin(g))
        if target == mode:
            target = [j for j in range(M) if j != mode][k]
        out.append((te, mode, target))
        t, mode = te, target
    return out


# -- band-level frameworks and dW_e/dt from the definitions (numpy) ----------------------------
S3 = math.sqrt(3.0) / 2.0
TRIANGLE = ([(0, 0), (1, 0), (0.5, S3)], [(0, 1), (0, 2), (1, 2)])
K4 = ([(0, 0), (1, 0), (1, 1), (0, 1)], [(0, 1), (1, 2), (2, 3), (0, 3), (0, 2), (1, 3)])


def _model(pos, pairs, factor, band=0.1):
    pos = np.asarray(pos, float)
    dist = [float(np.linalg.norm(pos[i] - pos[k])) for i, k in pairs]
    f = Formation(name="f", pairs=tuple(pairs), distances=tuple(dist), shape=None)
    team = Team(robots=len(pos), initial=tuple(map(tuple, pos.tolist())), dynamics=Dynamics.SINGLE_INTEGRATOR,
                speed=None)
    delta = factor * max(dist)
    return Model(name="t", team=team, formations=(f,), sensing=Sensing(range=delta, band=band * delta))


def _dwdt(x, pairs, dist, G, delta, e):
    """dW_e/dt (S,) and ‖g_e‖ at positions x (S, N, 2), gain matrix G[i, k] = γ_ik, τ = 1."""
    xdot = np.zeros_like(x)
    for (a, b), d0 in zip(pairs, dist):
        d = x[:, a] - x[:, b]
        rho2 = np.sum(d * d, axis=1)
        g = (8.0 * (rho2 - d0 * d0) * (rho2 <= delta * delta))[:, None] * d  # ∂W_ab/∂x_a
        xdot[:, a] -= G[a, b] * g
        xdot[:, b] -= G[b, a] * (-g)
    i, k = pairs[e]
    d = x[:, i] - x[:, k]
    ge = (8.0 * (np.sum(d * d, axis=1) - dist[e] ** 2))[:, None] * d
    return np.sum(ge * (xdot[:, i] - xdot[:, k]), axis=1), np.linalg.norm(ge, axis=1)


def _samples(pairs, n, delta, band, e, count, rng):
    """Edge e in [δ − band, δ], neighbours in their disks (half near the rim), the rest at the
    centroid of placed neighbours; draws with any pair out of range are dropped."""
    nbr = [set() for _ in range(n)]
    for a, b in pairs:
        nbr[a].add(b)
        nbr[b].add(a)
    i, j = pairs[e]
    x = np.zeros((count, n, 2))
    x[:, j, 0] = rng.uniform(delta - band, delta, count)
    placed = {i, j}
    for k in sorted((nbr[i] | nbr[j]) - {i, j}):
        c = i if k in nbr[i] else j
        r = delta * np.where(rng.uniform(size=count) < 0.5, np.sqrt(rng.uniform(size=count)),
                             rng.uniform(0.8, 1.0, count))
        ph = rng.uniform(0, 2 * np.pi, count)
        x[:, k] = x[:, c] + r[:, None] * np.c_[np.cos(ph), np.sin(ph)]
        placed.add(k)
    for k in [k for k in range(n) if k not in placed]:
        ns = sorted(nbr[k] & placed) or sorted(placed)
        x[:, k] = x[:, ns].mean(axis=1)
        placed.add(k)
    ok = np.ones(count, bool)
    for a, b in pairs:
        ok &= np.linalg.norm(x[:, a] - x[:, b], axis=1) <= delta
    return x[ok]


# -- a chain whose declared gains the certifier refuses (robot 2 weighs its neighbours unevenly) --
BAD_CHAIN = """
name = "chain-bad"
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.2, 0.1], [2.1, 0.6]]
[formations.chain]
distances = [[1, 2, 1.0], [2, 3, 1.0]]
pair_gains = [[1, 2, 0.05], [2, 1, 1.0], [2, 3, 0.05], [3, 2, 0.05]]
[sensing]
range = 1.5
band = 0.1
"""


# -- the chain's dW_12/dt in exact rationals ---------------------------------------------------
CHAIN = ROOT / "models" / "chain3_limited_range.toml"


def _exact_dw12(x, gains, delta=1.5):
    """Exact (dW_12/dt, ‖g_12‖²) for the chain 1-2-3 (Δ = 1, τ = 1) at float positions x."""
    X = [[Q(a), Q(b)] for a, b in x]
    pairs = [(0, 1), (1, 2)]
    gam = {(i, k): Q(v) for i, k, v in gains}

    def grad(i, k):  # ∂W_ik/∂x_i
        d = [X[i][0] - X[k][0], X[i][1] - X[k][1]]
        s = 8 * (d[0] ** 2 + d[1] ** 2 - 1)
        return [s * d[0], s * d[1]]

    def sensed(i, k):
        d = [X[i][0] - X[k][0], X[i][1] - X[k][1]]
        return d[0] ** 2 + d[1] ** 2 <= Q(delta) ** 2

    xdot = [[Q(0), Q(0)] for _ in X]
    for i, k in pairs:
        if not sensed(i, k):
            continue
        for a, b in ((i, k), (k, i)):
            ga = grad(a, b)
            xdot[a] = [xdot[a][0] - gam[(a, b)] * ga[0], xdot[a][1] - gam[(a, b)] * ga[1]]
    g = grad(0, 1)
    return g[0] * (xdot[0][0] - xdot[1][0]) + g[1] * (xdot[0][1] - xdot[1][1]), g[0] ** 2 + g[1] ** 2


# -- the headless Chromium the browser tests drive ---------------------------------------------
def _chromium() -> str | None:
    env = os.environ.get("HYBRIDFORM_CHROMIUM")
    if env:  # asked for explicitly: a wrong path is a configuration error, not a reason to skip
        if not os.access(env, os.X_OK):
            pytest.fail(f"HYBRIDFORM_CHROMIUM={env!r} is not an executable file")
        return env
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


def strip(n: int):
    """Triangulated strip of n robots: p_i = (i/2, (i mod 2)·√3/2), pairs (i, i+1), (i, i+2) (all Δ = 1)."""
    pos = [(0.5 * i, (i % 2) * S3) for i in range(n)]
    return pos, [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)]


def laman(n: int, seed: int = 0):
    """Random minimally rigid graph (Henneberg type-I on a random pair, jittered apex positions)."""
    rng = np.random.default_rng(seed)
    p, pairs = [np.zeros(2), np.array([1.0, 0.0])], [(0, 1)]
    for v in range(2, n):
        a, b = pairs[int(rng.integers(len(pairs)))]
        d = p[b] - p[a]
        p.append(0.5 * (p[a] + p[b]) + rng.choice([-1.0, 1.0]) * S3 * np.array([-d[1], d[0]])
                 + 0.1 * np.linalg.norm(d) * rng.normal(size=2))
        pairs += [(min(a, v), max(a, v)), (min(b, v), max(b, v))]
    return [tuple(x) for x in np.array(p).tolist()], pairs
