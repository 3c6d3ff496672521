"""Exact refutation of the band claim for every gain vector in the bounds (certification._refute).

References: the chain 1-2-3 (all Δ = τ = 1, δ = 1.5, gains in [lo, hi] = [0.05, 1]) has a
closed form. For edge 1-2, dW/dt = −(γ12 + γ21)‖g_e‖² + γ23⟨g_e, g_23⟩, at most
−(γ12 + γ21)‖g_e‖² + γ23‖g_e‖M with M = 8(δ² − 1)δ = 15 (robot 3 stretched to δ beyond
robot 2) and ‖g_e‖ smallest, g_min = 8(ρ² − 1)ρ, at ρ = δ − band; the same for edge 2-3 with
γ21 and γ23 swapped. Some gains satisfy both claims iff (hi + lo)·g_min > lo·M (take
γ12 = γ32 = hi, γ21 = γ23 = lo; conversely with γ21 ≤ γ23 the first claim needs
g_min > γ23 M/(hi + γ21) ≥ lo M/(hi + lo)). Threshold g_min = 0.75/1.05 ≈ 0.714, ρ ≈ 1.0425:
band 15/32 (ρ = 1.03125, g_min ≈ 0.524) is refuted, band 7/16 (ρ = 1.0625, g_min ≈ 1.096)
is not. The dyadic bands make the domain's ends exact floats. The coefficients are compared
with the independent rational flow evaluation of certification._rational.exact_edges.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from cases import strip  # recurring test models (tests/cases.py)

from hybridform.certification import refute_band  # the public name the README shows
from hybridform.certification._gainsets import Graph
from hybridform.certification._rational import exact_edges, q
from hybridform.certification._refute import Cut, coefficients, extend_strip, in_domain

CHAIN = Graph(n=3, edges=((0, 1), (1, 2)), dist=np.ones(2), tau=np.ones(2), dropped=())
LO, HI, DELTA = 0.05, 1.0, 1.5


def _gmin(band):
    r = DELTA - band
    return 8 * (r * r - 1) * r


def test_chain_refuted_where_the_closed_form_says_no_gains_work():
    band = 15 / 32
    assert (HI + LO) * _gmin(band) <= LO * 8 * (DELTA ** 2 - 1) * DELTA  # the closed form: no gains work
    r = refute_band(CHAIN, delta=DELTA, band=band, lo=LO, hi=HI)
    ok, how = r.check()
    assert ok and r.refuted, r.reason
    assert r.lp_margin <= 0
    assert "exact Farkas certificate" in how and "refuted for every gain vector" in r.reason


def test_chain_not_refuted_where_gains_exist():
    band = 7 / 16
    assert (HI + LO) * _gmin(band) > LO * 8 * (DELTA ** 2 - 1) * DELTA  # gains (hi, lo, lo, hi) satisfy the claim
    r = refute_band(CHAIN, delta=DELTA, band=band, lo=LO, hi=HI)
    assert not r.refuted and r.multipliers == ()
    assert r.lp_margin > 0 and "not refuted" in r.reason


def test_certified_strip_is_not_refuted():
    # the 7-robot strip at 1.5 D, band 10 % has an exact band certificate
    # (reports/certify/band_certificates/), so no refutation can exist; the loop must end with LP optimum > 0
    pos, pairs = strip(7)
    p = np.asarray(pos)
    d = [float(np.linalg.norm(p[i] - p[k])) for i, k in pairs]
    g = Graph(n=7, edges=tuple(pairs), dist=np.array(d), tau=np.ones(len(pairs)), dropped=())
    delta = 1.5 * max(d)
    r = refute_band(g, delta=delta, band=0.1 * delta, lo=LO, hi=HI)
    assert not r.refuted and r.lp_margin > 0, r.reason
    assert "optimum is" in r.reason and "> 0" in r.reason


@pytest.fixture(scope="module")
def refuted():
    r = refute_band(CHAIN, delta=DELTA, band=15 / 32, lo=LO, hi=HI)
    assert r.check()[0]
    return r


def test_tampered_multiplier_fails(refuted):
    lam = list(refuted.multipliers)
    used = [k for k, m in enumerate(lam) if not m.startswith("0/")]
    for bad in ("-1/1", "0/1"):
        t = list(lam)
        t[used[0]] = bad
        if bad == "0/1" and len(used) > 1:
            continue  # zeroing one of several may still refute; the all-zero case is below
        assert not replace(refuted, multipliers=tuple(t)).check()[0]
    assert not replace(refuted, multipliers=tuple("0/1" for _ in lam)).check()[0]
    assert not replace(refuted, multipliers=tuple(lam[:-1])).check()[0]


def test_tampered_configuration_fails(refuted):
    k = next(k for k, m in enumerate(refuted.multipliers) if not m.startswith("0/"))
    c = refuted.cuts[k]
    far = list(c.positions)
    far[0] = (far[0][0] + 10.0, far[0][1])  # a robot moved out of range
    cuts = list(refuted.cuts)
    cuts[k] = replace(c, positions=tuple(far))
    ok, how = replace(refuted, cuts=tuple(cuts)).check()
    assert not ok and ("out of range" in how or "band" in how), how


def test_domain_is_decided_exactly():
    band = 15 / 32
    lo_end = DELTA - band  # 1.03125, an exact float
    at = lambda r: Cut(0, (0, 1, 2), ((0.0, 0.0), (r, 0.0), (r + 1.0, 0.0)))  # noqa: E731
    assert in_domain(CHAIN, at(lo_end), DELTA, band) is None  # the band's closed lower end
    assert "band" in in_domain(CHAIN, at(np.nextafter(lo_end, 0.0)), DELTA, band)
    assert "band" in in_domain(CHAIN, at(DELTA), DELTA, band)  # the open upper end
    out = Cut(0, (0, 1, 2), ((0.0, 0.0), (1.2, 0.0), (1.2 + DELTA, 1e-9)))
    assert "out of range" in in_domain(CHAIN, out, DELTA, band)
    assert "neighbourhood" in in_domain(CHAIN, Cut(0, (0, 1), ((0.0, 0.0), (1.2, 0.0))), DELTA, band)


def test_coefficients_match_the_rational_flow():
    # reference: exact_edges (the pointwise level's rational evaluation of dW_e/dt at full configurations)
    pos, pairs = strip(9)
    p = np.asarray(pos)
    d = [float(np.linalg.norm(p[i] - p[k])) for i, k in pairs]
    g = Graph(n=9, edges=tuple(pairs), dist=np.array(d), tau=np.ones(len(pairs)), dropped=())
    rng = np.random.default_rng(3)
    x = p + 0.1 * rng.normal(size=p.shape)
    gam = rng.uniform(0.05, 1.0, size=g.V)
    _, _, dwdt, _ = exact_edges(g, x, 100.0, gam)  # every pair sensed
    for e in range(g.E):
        i, j = g.edges[e]
        nb = sorted({k for a, b in g.edges for k in (a, b) if {a, b} & {i, j}})
        c = coefficients(g, Cut(e, tuple(nb), tuple(map(tuple, x[nb].tolist()))))
        assert sum(cv * q(gam[v]) for v, cv in c.items()) == dwdt[e]  # exact rationals: equal, no tolerance


def test_strip_cut_extends_to_the_whole_strip():
    pos, pairs = strip(30)
    p = np.asarray(pos)
    g = Graph(n=30, edges=tuple(pairs), dist=np.ones(len(pairs)), tau=np.ones(len(pairs)), dropped=())
    e = g.edges.index((14, 15))
    nb = tuple(range(12, 18))
    x = p[list(nb)] * 1.4  # stretched, pairs at 1.4 <= delta = 1.5
    full = extend_strip(g, Cut(e, nb, tuple(map(tuple, x.tolist()))), 1.5)
    assert full is not None
    assert np.all(g.lengths(full) <= 1.5)  # every pair in range (extend_strip also decides it exactly)


def test_model_input_uses_its_range_band_and_gain_bounds():
    from cases import _model

    m = _model([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], [(0, 1), (1, 2)], 1.5, band=0.3125)  # band 15/32 (refuted above)
    assert m.certify.gain_bounds == (LO, HI) and m.sensing.band == 15 / 32
    r = refute_band(m)
    assert r.refuted and r.delta == DELTA and r.band == 15 / 32, r.reason
    m2 = _model([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], [(0, 1), (1, 2)], 1.5, band=7 / 24)  # band 7/16: gains exist
    assert not refute_band(m2).refuted


def _some_cut_grows(g, r, gam, full):
    """Independent reference: exact_edges at each cut's full configuration; True if some cut's edge has dW_e/dt >= 0."""
    for c, x in zip(r.cuts, full):
        _, _, dwdt, _ = exact_edges(g, x, r.delta, gam)
        if dwdt[c.edge] >= 0:
            return True
    return False


def test_strip_window_refutation_holds_at_sampled_gains():
    # a middle window of 24 robots of a 40-robot strip at 1.5 D, band 5 % (analysis/band_refute.py: windows of
    # 21 robots and more are refuted): for gains at the box's corners and at random, some cut's edge does not
    # shrink, evaluated from first principles on the full strip configuration (extend_strip)
    pos, pairs = strip(40)
    g = Graph(n=40, edges=tuple(pairs), dist=np.ones(len(pairs)), tau=np.ones(len(pairs)), dropped=())
    E = [e for e, (a, b) in enumerate(g.edges) if 8 <= a and b < 32]
    r = refute_band(g, delta=1.5, band=0.075, lo=LO, hi=HI, edges=E)
    assert r.refuted, r.reason
    full = [extend_strip(g, c, r.delta) for c in r.cuts]
    assert all(x is not None for x in full)
    rng = np.random.default_rng(0)
    samples = [np.full(g.V, LO), np.full(g.V, HI)] + [rng.uniform(LO, HI, size=g.V) for _ in range(8)]
    samples += [np.where(rng.random(g.V) < 0.5, LO, HI) for _ in range(8)]
    for gam in samples:
        assert _some_cut_grows(g, r, gam, full)


def test_chain_refutation_holds_at_sampled_gains(refuted):
    rng = np.random.default_rng(1)
    full = [np.asarray(c.positions) for c in refuted.cuts]  # the chain's neighbourhood is the whole chain
    for gam in [np.full(4, LO), np.full(4, HI)] + [rng.uniform(LO, HI, size=4) for _ in range(50)]:
        assert _some_cut_grows(CHAIN, refuted, gam, full)


def test_json_round_trip_rechecks_and_tampering_fails(refuted):
    import json

    from hybridform.certification._refute import from_json

    data = json.loads(json.dumps(refuted.to_json()))
    back = from_json(CHAIN, data, lo=LO, hi=HI)
    assert back.check()[0]
    k = next(k for k, m in enumerate(data["multipliers"]) if not m.startswith("0/"))
    data["multipliers"][k] = "-" + data["multipliers"][k]
    assert not from_json(CHAIN, data, lo=LO, hi=HI).check()[0]
    data = json.loads(json.dumps(refuted.to_json()))
    data["band"] = 0.4  # a narrower band than the cuts were found in: their edge leaves the band
    ok, how = from_json(CHAIN, data, lo=LO, hi=HI).check()
    assert not ok and "band" in how, how
