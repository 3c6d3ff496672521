"""Random-model exactness: switch sequences and times against an independent reference.

On 150 random single-integrator problems (fixed seeds 0..149: 2–4 robots, 2–3 formations
given as shapes, random gains, and offsets that bring the initial costs within 0.2 of each
other so that the formations' different rates of decrease produce switches), the compiled
simulator at its defaults (DOP853, rtol = atol = 1e-12) must produce the switch sequence
of the independent reference — scipy's DOP853 at rtol = atol = 2.3e-14 (its floor, 100
machine epsilons) in a restart loop on the numpy flow of tests/reference.py
(``_scipy_switch_times`` of tests/test_simulate_reference.py) — with every switch time
within 1e-10 s (the accuracy the defaults are held to; measured on this family: 45
switches, median 1.6e-15 s, max 3.1e-13 s — at the reference's own resolution: tightening
it from 1e-13 to 2.3e-14 moves the worst switch times by up to 3.7e-13 s).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from cases import _scipy_switch_times  # recurring test models and oracles (tests/cases.py)

import hybridform as hf

T_FINAL = 10.0
REF_TOL = 2.3e-14  # scipy's DOP853 accepts rtol down to 100 eps
BOUND = 1e-10  # [s] every switch time at the defaults


def _problem(seed: int):
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(2, 5)), int(rng.integers(2, 4))

    def points():  # one per cell of a 2-wide grid of 0.9 m cells, jittered ≤ 0.6: ≥ 0.3 m apart
        return [[0.9 * (i % 2) + float(rng.uniform(0, 0.6)), 0.9 * (i // 2) + float(rng.uniform(0, 0.6))]
                for i in range(n)]

    x0, shapes = points(), [points() for _ in range(m)]
    v0 = [sum(2.0 * (sum((a - b) ** 2 for a, b in zip(x0[i], x0[k], strict=True))
                     - sum((a - b) ** 2 for a, b in zip(sh[i], sh[k], strict=True))) ** 2
              for i, k in itertools.combinations(range(n), 2)) for sh in shapes]
    forms = "".join(f"""
[formations.f{j}]
shape = {shapes[j]}
gain = {float(rng.uniform(0.05, 0.5))!r}
cost_offset = {float(-v0[j] + rng.uniform(0.0, 0.2))!r}
""" for j in range(m))
    return hf.loads(f"""
name = "random-{seed}"
[team]
robots = {n}
dynamics = "single_integrator"
radius = 0.05
initial = {x0}
{forms}
[simulation]
t_final = {T_FINAL!r}
""")


@pytest.mark.slow
def test_random_problems_switch_where_the_independent_reference_does():
    """Reference and tolerance: see the module docstring. Premise: the problems switch
    (≥ 30 switches over the 150, so the times are really compared)."""
    n_switches, worst = 0, 0.0
    for seed in range(150):
        model = _problem(seed)
        ref = _scipy_switch_times(model, T_FINAL, tol=REF_TOL)
        tr = hf.simulate(model)
        got = [(e.t, e.source_index, e.target_index) for e in tr.events]
        assert [g[1:] for g in got] == [r[1:] for r in ref], seed
        for (tg, *_), (tr_, *_) in zip(got, ref, strict=True):
            worst = max(worst, abs(tg - tr_))
            assert abs(tg - tr_) <= BOUND, (seed, tg, tr_)
        n_switches += len(got)
    assert n_switches >= 30, n_switches
    print(f"{n_switches} switches, worst |Δt| = {worst:.2e} s")
