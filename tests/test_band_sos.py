"""The joint SOS gain search of the band level, on graphs with cycles.

Reference: ``dW_e/dt`` written here from first principles in numpy, independent of the
package's numpy, CasADi and SOS code: positions → ``g_ab = ∂W_ab/∂x_a = 8τ(ρ² − Δ²)(x_a − x_b)``
→ ``ẋ_r = −Σ_k γ_rk ∂W_rk/∂x_r`` over the sensed pairs (ρ ≤ δ) → ``dW_e/dt = ⟨g_e, ẋ_i − ẋ_k⟩``.
A certified gain set must give ``dW_e/dt < 0`` at every sampled configuration with e in the
band and every formation pair in range. Sampling is a sanity check of soundness, not a proof;
the tolerance is none (a sign is a sign; the certified margins are far above float noise,
see the ``margin`` asserts).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from cases import K4, S3, TRIANGLE, _dwdt, _model, _samples  # recurring test models and oracles (tests/cases.py)

from hybridform.certification import certify, verify_certificate
from hybridform.certification._gainsets import Graph
from hybridform.certification._witness import _neighbours
from hybridform.certification.solvers import _conic
from hybridform.certification.solvers._interval import prove_edge
from hybridform.certification.solvers._sos import band_sos
from hybridform.certification.solvers._sos_search import SOSSearch, search_band_sos

STRIP6 = ([(0.5 * i, 0.0 if i % 2 == 0 else S3) for i in range(6)],
          sorted([(i, i + 1) for i in range(5)] + [(i, i + 2) for i in range(4)]))


def _assert_sampled_negative(m, gains, count=6000, seed=0):
    f = m.formation("f")
    n, delta, band = m.team.robots, m.sensing.range, m.sensing.band
    G = np.zeros((n, n))
    for i, k, v in gains:
        G[i, k] = v
    rng = np.random.default_rng(seed)
    used = 0
    for e in range(len(f.pairs)):
        x = _samples(list(f.pairs), n, delta, band, e, count, rng)
        dw, gn = _dwdt(x, list(f.pairs), list(f.distances), G, delta, e)
        used += len(x)
        assert np.all(dw < 0), f"edge {f.pairs[e]}: dW/dt/|g| = {float((dw / gn).max()):.3g} >= 0 at a sample"
    assert used > 1000 * len(f.pairs) // 2


def _search(m):
    g = Graph.of(m.formation("f"), m.team.robots)
    a = g.band_coefficients(m.sensing.range, m.sensing.band)[0]
    res = search_band_sos(g, m.sensing.range, m.sensing.band, a, np.full(g.V, 0.05), np.full(g.V, 1.0))
    return g, a, res


@pytest.mark.parametrize(("shape", "factor"), [(TRIANGLE, 1.5), (TRIANGLE, 2.0), (K4, 1.5), (STRIP6, 2.0)],
                         ids=["triangle-1.5", "triangle-2", "K4-1.5", "strip6-2"])
def test_sos_search_gains_pass_the_rechecks_and_sampling(shape, factor):
    # The program's gains are only a candidate: interval branch-and-bound and the float-
    # checked fixed-gain SOS bound must prove every edge, and sampling must agree.
    m = _model(*shape, factor)
    g, a, res = _search(m)
    assert res.status == _conic.OPTIMAL and res.margin > 0.1
    assert np.all(res.gains >= 0.05) and np.all(res.gains <= 1.0)
    for e in range(g.E):
        S, nbs, _ = _neighbours(type("C", (), {"graph": g})(), res.gains, e)
        p = prove_edge(S, float(g.tau[e]), float(g.dist[e]), nbs, m.sensing.range, m.sensing.band)
        s = band_sos(S, float(g.tau[e]), float(g.dist[e]), nbs, m.sensing.range, m.sensing.band)
        assert p.proved and s.proved
        # both are upper bounds of max dW_e/dt/|g_e| on the band; the program claims ≤ −m a_e,
        # which the float-checked bound reproduces up to the solver's accuracy (1e-6 relative)
        assert s.upper_safe <= -res.margin * a[e] * (1 - 1e-6)
    _assert_sampled_negative(m, g.gain_list(res.gains))


def test_search_beats_the_lp_where_the_closed_form_fails():
    # K4 at δ = 1.19·√2: the closed-form LP's best margin is negative (-0.01); the SOS
    # program's gains are proved on every edge (measured: margin 6.9e-4 from the interval
    # bounds), survive sampling, and the written certificate verifies.
    m = _model(*K4, 1.19)
    lp = certify(m, formation="f", level="band", sos=False, sos_search=False)
    assert not lp.certified and lp.margin < 0
    c = certify(m, formation="f", level="band", sos=True, sos_search=True)
    assert c.certified and c.margin > 1e-4
    assert c.check("sos_search").passed and c.check("interval_bnb").passed and c.check("sos_putinar").passed
    assert c.solver.status == _conic.OPTIMAL
    _assert_sampled_negative(m, c.gains)
    # the file re-checks without any solver (interval bounds at the stored gains): same verdict and margin
    v = verify_certificate(m, json.loads(json.dumps(c.to_json())))
    assert v.agrees and v.certified, v.differences


def test_triangle_at_1_2_has_a_real_violation():
    # Equilateral triangle, δ = 1.2: neither route certifies, and rightly so: at the LP's
    # (uniform) gains a sampled configuration has the band edge growing.
    m = _model(*TRIANGLE, 1.2)
    c = certify(m, formation="f", level="band", sos=True, sos_search=True)
    assert not c.certified
    with pytest.raises(AssertionError, match=">= 0 at a sample"):
        _assert_sampled_negative(m, c.gains)


@pytest.mark.parametrize("status", [_conic.INACCURATE, _conic.OPTIMAL])
def test_sdp_status_alone_never_certifies(monkeypatch, status):
    # A program result with an inaccurate status is not used at all; an "optimal" one whose
    # gains do not satisfy the claim (triangle at δ = 1.2: no gains do) is refused by the
    # re-checks.
    from hybridform.certification.levels import _band

    def fake(graph, *args, **kwargs):
        return SOSSearch(status, np.full(graph.V, 1.0), 0.5, 0.0, 0)

    monkeypatch.setattr(_band, "search_band_sos", fake)
    c = certify(_model(*TRIANGLE, 1.2), formation="f", level="band", sos=True, sos_search=True)
    assert not c.certified
    assert c.check("sos_search").passed is (status == _conic.OPTIMAL)
