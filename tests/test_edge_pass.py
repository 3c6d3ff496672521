"""The fused edge pass of the compiled model against the per-edge kernel path.

The library runs each formation's edges as one pass with the generated pair kernel inlined
(``csrc/model.c``, ``edge_pair``); compiled with ``-DHF_PER_EDGE_CALLS`` the same source
calls the kernel once per edge through the context's argument tables, as before the fused
pass. Both evaluate CasADi's operations in the same order and sum the edges in the same
order, so the flow, the costs and the cost rates must agree bit for bit (reference: the
per-edge build; tolerance: none, ``array_equal``). The two builds share their loops, so
under team scope the flow and the costs are also compared with the independent numpy
restatement of tests/reference.py (closed-form gradient), to rounding. Checked on the bundled small teams
(single integrators, unicycles with sonar and a goal, robot scope, sensing with declared
pair gains) and on a random 200-robot team with three formations, random distances,
weights and directed gains, and a sensing range that leaves some pairs out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import reference  # tests/reference.py: the independent numpy flow

import hybridform as hf
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["fig1_triangle.toml", "fig5_line_triangle.toml", "fig5_line_triangle_each.toml", "chain3_limited_range.toml"]


def _random_team(n: int = 200, seed: int = 7):
    """n single integrators at random, three formations of random pairs (each robot paired
    with three random others) with random distances, weights, directed gains and costs,
    and a sensing range of a third of the arena. The formations are built directly (the
    kernels do not need realisable distances, the model loader does)."""
    from dataclasses import replace

    from hybridform.model.spec import Formation

    rng = np.random.default_rng(seed)
    side = 2.0 * np.sqrt(n)
    init = rng.uniform(0.0, side, size=(n, 2))
    base = hf.model.loads("\n".join([
        'name = "random-200"', "[team]", f"robots = {n}", 'dynamics = "single_integrator"', "radius = 0.05",
        "initial = [" + ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in init) + "]",
        "[formations.f0]", "distances = [[1, 2, 1.0]]", "[sensing]", f"range = {float(side) / 3!r}",
        "[simulation]", "t_final = 1.0", ""]), source="<random team>")
    forms = []
    for f in range(3):
        pairs = sorted({(min(i, k), max(i, k)) for i in range(n) for k in rng.choice(n, size=3, replace=False) if k != i})
        gains = tuple((a, b, float(rng.uniform(0.01, 0.5))) for i, k in pairs[::2] for a, b in ((i, k), (k, i)))
        forms.append(Formation(name=f"f{f}", pairs=tuple(pairs), distances=tuple(rng.uniform(0.5, 3.0, len(pairs))),
                               weights=tuple(rng.uniform(0.2, 2.0, len(pairs))), gain=0.05 * (f + 1),
                               cost_scale=1.0 + f, cost_offset=0.5 * f, pair_gains=gains))
    return replace(base, formations=tuple(forms))


@pytest.fixture(scope="module")
def engines(tmp_path_factory):
    """(fused, per-edge) engine factories, libraries in a private cache."""
    root = tmp_path_factory.mktemp("edge-pass-cache")
    fused, per_edge = engine.EngineCache(), engine.EngineCache()
    mp = pytest.MonkeyPatch()

    def both(model):
        a = fused.compile(model, cache=root)
        mp.setenv("HF_EXTRA_CFLAGS", "-DHF_PER_EDGE_CALLS")
        try:
            b = per_edge.compile(model, cache=root)
        finally:
            mp.delenv("HF_EXTRA_CFLAGS", raising=False)
        assert a.path != b.path  # two builds, not one library twice
        return a, b

    yield both
    mp.undo()


def _evaluate(eng, model, Z, modes, rng):
    """rhs, costs and cost rates at the rows Z in every mode (team scope) or for random
    modes per robot (robot scope), held block sampled at the first row; and the held block."""
    lay = dynamics.param_layout(model)
    ctx = eng.new(engine.run_options(model, hold=True), dynamics.parameters(model).values)
    try:
        sample = eng.eval(ctx, "sample", Z[:1])[0]
        held = np.concatenate([sample, rng.uniform(-1.0, 1.0, 2 * lay.n)])  # + held inputs
        out = []
        for mode in modes:
            eng.set_held(ctx, int(mode[0]), held)
            if lay.robot:
                eng.set_modes(ctx, mode)
            out += [eng.eval(ctx, w, Z) for w in ("rhs", "costs", "gdot")]
        return out, held
    finally:
        eng.free(ctx)


def _compare(engines, model, seed=0):
    rng = np.random.default_rng(seed)
    lay = dynamics.param_layout(model)
    z0 = np.array(model.team.initial, dtype=float)[:, :lay.d].ravel()
    Z = z0 + rng.normal(0.0, 0.05, size=(4, z0.size))
    Z[0] = z0
    if lay.robot:
        modes = [rng.integers(0, lay.m, size=lay.n) for _ in range(3)]
    else:
        modes = [[j] for j in range(lay.m)]
    fused, per_edge = engines(model)
    a, held = _evaluate(fused, model, Z, modes, np.random.default_rng(seed + 1))
    b, _ = _evaluate(per_edge, model, Z, modes, np.random.default_rng(seed + 1))
    for x, y in zip(a, b, strict=True):
        assert np.all(np.isfinite(x))
        np.testing.assert_array_equal(x, y)  # bit for bit: same operations, same order
    if not lay.robot:  # and both against the independent numpy flow and costs of tests/reference.py
        for j in range(lay.m):
            rhs, G = a[3 * j], a[3 * j + 1]
            for r, z in enumerate(Z):
                want = reference.rhs(model, z, j, held)
                # closed-form gradient summed in another order: rounding only, ~1e-15 of the
                # largest term; 1e-12 of the largest |value| leaves a margin of 1000
                np.testing.assert_allclose(rhs[r], want, rtol=0, atol=1e-12 * max(np.max(np.abs(want)), 1.0))
                wc = reference.costs(model, z)
                np.testing.assert_allclose(G[r], wc, rtol=0, atol=1e-12 * max(np.max(np.abs(wc)), 1.0))
    return a

@pytest.mark.parametrize("name", SMALL)
def test_small_team_fused_equals_per_edge(engines, name):
    model = hf.load(ROOT / "models" / name)
    out = _compare(engines, model)
    assert any(np.any(r != 0.0) for r in out[0::3])  # a flow that moves (not all zeros)


def test_random_200_fused_equals_per_edge(engines):
    model = _random_team()
    lay = dynamics.param_layout(model)
    sample = None
    eng, _ = engines(model)
    ctx = eng.new(engine.run_options(model, hold=True), dynamics.parameters(model).values)
    try:
        z0 = np.array(model.team.initial, dtype=float).ravel()
        sample = eng.eval(ctx, "sample", z0[None])[0]
    finally:
        eng.free(ctx)
    mask = sample[2 * lay.n:2 * lay.n + lay.e]
    assert 0 < np.count_nonzero(mask) < lay.e  # the range leaves some pairs out, keeps some
    _compare(engines, model, seed=3)
