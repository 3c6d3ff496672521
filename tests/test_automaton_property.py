"""The automaton invariant as a property: with the paper's rule (no hysteresis, no dwell)
the active mode is always the argmin of the costs.

On random small single-integrator teams (2–4 robots, 2–3 formations given as shapes, so
their distance sets are realisable by construction; random gains, offsets and starts),
every stored row must carry a mode whose cost is the smallest of the costs stored with it.
Tolerance: ties within 1e-12 · max(1, |G_min|) count as satisfied — at a switch the row in
the old mode is stored after landing a few ulp beyond the surface, where the two costs
differ by rounding only (≈1e-15 relative); any mis-assigned row between switches differs by
|ḣ| times the time since the crossing, far above that.

Reference for the costs themselves: the closed form ``G_j = Σ_pairs 2(‖x_i − x_k‖² − Δ²)² + o_j``
(the paper's V with unit weights, cost_scale 1), evaluated here in numpy at the initial row.
Models of one (robots, formations) structure share one compiled library, so the run
compiles at most six libraries (cached across runs in HYBRIDFORM_CACHE).
"""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, given, settings, target
from hypothesis import strategies as st

import hybridform as hf


def _points(draw, n, spread):
    """n points, one per cell of a 2-wide grid of 0.9 m cells, jittered by up to `spread`
    (< 0.6) in each coordinate: any two are at least 0.9 − 0.6 = 0.3 m apart, no rejection."""
    return [(0.9 * (i % 2) + draw(st.floats(0.0, spread)), 0.9 * (i // 2) + draw(st.floats(0.0, spread)))
            for i in range(n)]


def _closed_form_costs(x0, shapes, offsets):
    out = []
    for shape, o in zip(shapes, offsets, strict=True):
        v = 0.0
        for i, k in itertools.combinations(range(len(x0)), 2):
            d2 = (shape[i][0] - shape[k][0]) ** 2 + (shape[i][1] - shape[k][1]) ** 2
            s = (x0[i][0] - x0[k][0]) ** 2 + (x0[i][1] - x0[k][1]) ** 2
            v += 2.0 * (s - d2) ** 2
        out.append(v + o)
    return np.array(out)


@st.composite
def _models(draw):
    n = draw(st.integers(2, 4))
    m = draw(st.integers(2, 3))
    x0 = _points(draw, n, 0.6)
    shapes = [_points(draw, n, 0.6) for _ in range(m)]
    gains = [draw(st.floats(0.05, 0.5)) for _ in range(m)]
    # offsets that make the initial costs close (within 0..1 of each other), so that the
    # formations' different rates of decrease produce switches
    v0 = _closed_form_costs(x0, shapes, [0.0] * m)
    offsets = [float(-v0[j] + draw(st.floats(0.0, 1.0))) for j in range(m)]
    forms = "".join(f"""
[formations.f{j}]
shape = {[list(p) for p in shapes[j]]}
gain = {gains[j]!r}
cost_offset = {offsets[j]!r}
""" for j in range(m))
    src = f"""
name = "random-team"
[team]
robots = {n}
dynamics = "single_integrator"
radius = 0.05
initial = {[list(p) for p in x0]}
{forms}
[switching]
hysteresis = 0.0
min_dwell = 0.0
[simulation]
t_final = 4.0
"""
    return hf.loads(src), x0, shapes, offsets


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=_models())
def test_every_row_is_in_the_argmin_mode(case):
    model, x0, shapes, offsets = case
    tr = hf.simulate(model)
    target(float(len(tr.events)), label="switches")  # steer the search towards runs that switch
    # the stored costs are the closed form (rounding: 1e-12 relative, V summed in another order)
    np.testing.assert_allclose(tr.costs[0], _closed_form_costs(x0, shapes, offsets), rtol=1e-12, atol=1e-12)
    g = tr.costs
    gmin = g.min(axis=1)
    mine = g[np.arange(len(g)), tr.modes]
    tol = 1e-12 * np.maximum(1.0, np.abs(gmin))
    bad = np.flatnonzero(mine - gmin > tol)
    assert bad.size == 0, [(float(tr.t[i]), int(tr.modes[i]), g[i].tolist()) for i in bad[:5]]
    # each switch targets the argmin and appears as two rows (mode before, mode after)
    for e in tr.events:
        k = np.flatnonzero(tr.t == e.t)
        assert len(k) == 2 and tr.modes[k[0]] == e.source_index and tr.modes[k[1]] == e.target_index
