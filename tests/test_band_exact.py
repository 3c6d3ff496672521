"""Exact rational proofs of the band level (rounded Gram matrices decided over ℚ).

References: the claim ``dW_e/dt ≤ −m·a_e·‖g_e‖`` is sampled with ``dW_e/dt`` written from
first principles in numpy (``tests/test_band_sos._dwdt``, independent of the package), with
``a_e = 8τ(ρ_lo² − Δ²)ρ_lo`` in closed form; the refusals perturb a stored Gram matrix in a
direction that keeps the polynomial identity exact (two entries feeding the same monomial),
so that only the exact PSD test can catch it.
"""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest
from cases import K4, TRIANGLE, _dwdt, _model, _samples  # recurring test models and oracles (tests/cases.py)

from hybridform.certification import _exact_sos, _schema, certify, verify_certificate
from hybridform.certification._gainsets import Graph
from hybridform.certification._witness import _neighbours
from hybridform.certification.levels._band import _mutual


def _tri(n, a, c):
    """Index of entry (a, c), a ≤ c, in the row-major upper triangle of an n×n matrix."""
    return sum(n - r for r in range(a)) + (c - a)


def _problem(m, gains, margin, e, mutual):
    g = Graph.of(m.formation("f"), m.team.robots)
    gv, _ = g.gain_vector(gains)
    S, nbs, ks = _neighbours(type("C", (), {"graph": g})(), gv, e)
    return _exact_sos.edge_problem((float(gv[2 * e]), float(gv[2 * e + 1])), float(g.tau[e]), float(g.dist[e]), nbs, m.sensing.range, m.sensing.band,
                                   margin, _mutual(g, ks) if mutual else ())


@pytest.fixture(scope="module")
def triangle():
    m = _model(*TRIANGLE, 1.5)
    c = certify(m, formation="f", level="band")
    return m, c, json.loads(json.dumps(c.to_json()))


def test_a_correct_proof_passes_and_the_claim_holds_at_samples(triangle):
    m, c, data = triangle
    assert c.certified and c.check("band_exact").passed
    assert data["proof"].startswith("exact:") and data["exact_proof"]["method"] == "putinar-sos-rational"
    for e, ent in enumerate(data["exact_proof"]["edges"]):
        ok, how = _exact_sos.check(_problem(m, c.gains, c.margin, e, ent["mutual"]), ent["blocks"], data["exact_proof"]["bits"])
        assert ok, how
    # the proven inequality at configurations: every edge in the band, the others in range
    f = m.formation("f")
    n, delta, band = m.team.robots, m.sensing.range, m.sensing.band
    G = np.zeros((n, n))
    for i, k, v in c.gains:
        G[i, k] = v
    rng = np.random.default_rng(3)
    for e in range(len(f.pairs)):
        x = _samples(list(f.pairs), n, delta, band, e, 5000, rng)
        dw, gn = _dwdt(x, list(f.pairs), list(f.distances), G, delta, e)
        rlo = delta - band
        a_e = 8.0 * (rlo ** 2 - f.distances[e] ** 2) * rlo  # τ = 1
        assert len(x) > 1000
        # float evaluation of a polynomial of size ~10: relative error ~1e-13, far below the gap
        assert np.all(dw <= -c.margin * a_e * gn * (1 - 1e-9)), float((dw / gn).max())
    v = verify_certificate(m, data)
    assert v.agrees and v.certified, v.differences


def test_a_gram_matrix_perturbed_into_indefiniteness_is_refused(triangle):
    m, c, data = triangle
    ent = data["exact_proof"]["edges"][0]
    p = _problem(m, c.gains, c.margin, 0, ent["mutual"])
    b = 0  # the block over (1, r, r²) with h = 1: entries (1, 1) and (0, 2) both feed r²
    assert p.blocks[b].kind == "1" and p.blocks[b].basis[1][0] == 1 and p.blocks[b].basis[2][0] == 2
    ints = copy.deepcopy(ent["blocks"])
    n = 3
    d11 = ints[b][_tri(n, 1, 1)]
    shift = d11 // 2 + 2 ** 20  # X_11 − 2·shift < 0: the 2x2 minor on (1, 1) is negative
    ints[b][_tri(n, 1, 1)] -= 2 * shift
    ints[b][_tri(n, 0, 2)] += shift  # X_02 + X_20 feed r² as well: the identity is unchanged
    ok, how = _exact_sos.check(p, ints, data["exact_proof"]["bits"])
    assert not ok and "Gram block 1" in how and "not PSD" in how
    # the same forgery in the file (re-sealed, so only the re-check can catch it)
    forged = copy.deepcopy(data)
    forged["exact_proof"]["edges"][0]["blocks"] = ints
    forged["digest"] = _schema.sha256({k: v for k, v in forged.items() if k != "digest"})
    v = verify_certificate(m, forged)
    assert not v.agrees and not v.certified
    assert any("band_exact" in d or "verdict" in d for d in v.differences), v.differences


def test_a_margin_beyond_the_proof_is_refused(triangle):
    m, c, data = triangle
    ent = data["exact_proof"]["edges"][0]
    # the stored proof at a raised margin: the projection moves the deficit into the constant
    # entries, which turn negative far beyond what the solver's slack covers
    ok, how = _exact_sos.check(_problem(m, c.gains, 3.0 * c.margin, 0, ent["mutual"]), ent["blocks"], data["exact_proof"]["bits"])
    assert not ok and "not PSD" in how
    forged = copy.deepcopy(data)
    forged["margin"] = 3.0 * c.margin
    forged["digest"] = _schema.sha256({k: v for k, v in forged.items() if k != "digest"})
    v = verify_certificate(m, forged)
    assert not v.agrees


def test_a_truncated_proof_is_named(triangle):
    m, _, data = triangle
    forged = copy.deepcopy(data)
    forged["exact_proof"]["edges"].pop()
    forged["digest"] = _schema.sha256({k: v for k, v in forged.items() if k != "digest"})
    v = verify_certificate(m, forged)
    assert not v.agrees and any("malformed" in d or "band_exact" in d for d in v.differences), v.differences


def test_a_deleted_proof_is_refused(triangle):
    m, _, data = triangle
    forged = copy.deepcopy(data)
    forged["exact_proof"] = None
    forged["digest"] = _schema.sha256({k: v for k, v in forged.items() if k != "digest"})
    v = verify_certificate(m, forged)
    assert not v.agrees and any("band_exact" in d or "proof" in d for d in v.differences), v.differences


LADDER6 = ([(float(i // 2), float(i % 2)) for i in range(6)],
           sorted([(i, i + 1) for i in range(5)] + [(i, i + 2) for i in range(4)]))


@pytest.mark.slow  # ≈ 40 s: two joint SOS searches and the exact proofs of 9 edges
def test_the_neighbours_mutual_range_certifies_what_the_relaxations_cannot():
    # 6-robot ladder (unit squares with one diagonal each; minimally rigid) at δ = 1.2·√2:
    # the closed-form LP fails (best margin −0.069) and the interval bounds cannot prove the
    # edges (both drop the range constraint between two neighbours that are a pair); the
    # exact identity uses it and proves every edge. Sampling at configurations with every
    # formation pair in range confirms the claim with the independent formula.
    m = _model(*LADDER6, 1.2)
    lp = certify(m, formation="f", level="band", sos=False, sos_search=False, exact=False)
    assert not lp.certified and lp.margin < 0
    c = certify(m, formation="f", level="band")
    assert c.certified and c.margin > 0.1 and c.proof.startswith("exact:")
    assert c.check("interval_bnb").passed is None and c.check("band_exact").passed
    assert any(ent["mutual"] for ent in c.exact_proof["edges"])
    f = m.formation("f")
    n, delta, band = m.team.robots, m.sensing.range, m.sensing.band
    G = np.zeros((n, n))
    for i, k, v in c.gains:
        G[i, k] = v
    rng = np.random.default_rng(5)
    for e in range(len(f.pairs)):
        x = _samples(list(f.pairs), n, delta, band, e, 60000, rng)
        dw, gn = _dwdt(x, list(f.pairs), list(f.distances), G, delta, e)
        rlo = delta - band
        a_e = 8.0 * (rlo ** 2 - f.distances[e] ** 2) * rlo
        assert len(x) > 2000  # feasible draws (every pair in range) of the 60000
        assert np.all(dw <= -c.margin * a_e * gn * (1 - 1e-9)), (f.pairs[e], float((dw / gn).max()))
    v = verify_certificate(m, json.loads(json.dumps(c.to_json())))
    assert v.agrees and v.certified, v.differences


@pytest.mark.parametrize(("edit", "field"), [
    (lambda ep: ep.update(bits=1.5), "exact_proof.bits"),
    (lambda ep: ep["edges"][1].update(mutual="yes"), "exact_proof.edges[2].mutual"),
    (lambda ep: ep["edges"][0]["blocks"][2].__setitem__(0, 0.5), "exact_proof.edges[1].blocks[3]"),
    (lambda ep: ep.update(extra=1), "exact_proof"),
])
def test_a_malformed_proof_is_invalid_input_naming_the_field(triangle, edit, field):
    from hybridform.errors import CertificationError

    m, _, data = triangle
    bad = copy.deepcopy(data)
    edit(bad["exact_proof"])
    with pytest.raises(CertificationError, match=f"certificate: {re.escape(field)}:"):
        verify_certificate(m, bad)


def test_a_tight_float_margin_is_proven_exactly_one_step_below():
    # On a chain (a tree) the closed-form LP bound is exact, so at the LP's margin itself no
    # strictly feasible Gram matrices exist; the certificate's margin is the first of
    # m(1 - r), r in EXACT_STEPS, that is proven over the rationals, and the file verifies.
    import pathlib

    import hybridform
    from hybridform.certification.levels._band import EXACT_STEPS

    m = hybridform.load(pathlib.Path(__file__).resolve().parents[1] / "models" / "chain3_limited_range.toml")
    f = certify(m, formation="chain", level="band", exact=False)
    c = certify(m, formation="chain", level="band")
    assert f.certified and c.certified and c.proof.startswith("exact:")
    assert any(c.margin == f.margin * (1.0 - r) for r in EXACT_STEPS[1:]), (c.margin, f.margin)
    v = verify_certificate(m, json.loads(json.dumps(c.to_json())))
    assert v.agrees and v.certified, v.differences


def test_the_identity_is_about_the_band_expression():
    # The exact target −f̃ (margin None: t = 0) at z = (ρ/δ, x_k/δ) against the independent
    # first-principles dW_e/dt / ‖g_e‖ of test_band_sos, divided by −δ³, at random positions
    # (edge e from robot i at the origin to robot j at (ρ, 0), every neighbour in range of its
    # end), K4 with random asymmetric gains. Float evaluation of a cubic with O(10) terms:
    # relative error ~1e-14, so 1e-9 is far above rounding and far below any formula error.
    m = _model(*K4, 1.5)
    f = m.formation("f")
    g = Graph.of(f, m.team.robots)
    rng = np.random.default_rng(11)
    gv = rng.uniform(0.05, 1.0, g.V)
    n, delta, band = m.team.robots, m.sensing.range, m.sensing.band
    G = g.gain_matrix(gv)
    nbr = g.neighbours()
    for e, (i, j) in enumerate(g.edges):
        _, nbs, ks = _neighbours(type("C", (), {"graph": g})(), gv, e)
        p = _exact_sos.edge_problem((float(gv[2 * e]), float(gv[2 * e + 1])), float(g.tau[e]), float(g.dist[e]), nbs,
                                    delta, band, None, _mutual(g, ks))
        coef = [(np.array(mono), _exact_sos.to_float(v)) for mono, v in p.target.items()]
        x = np.zeros((3000, n, 2))
        x[:, j, 0] = rng.uniform(delta - band, delta, 3000)
        for k in ks:
            c = x[:, i] if k in nbr[i] else x[:, j]
            r = 0.95 * delta * np.sqrt(rng.uniform(size=3000))
            ph = rng.uniform(0, 2 * np.pi, 3000)
            x[:, k] = c + r[:, None] * np.c_[np.cos(ph), np.sin(ph)]
        ok = np.ones(3000, bool)
        for k in ks:
            if k in nbr[i]:
                ok &= np.linalg.norm(x[:, k] - x[:, i], axis=1) <= delta
            if k in nbr[j]:
                ok &= np.linalg.norm(x[:, k] - x[:, j], axis=1) <= delta
        x = x[ok]
        dw, gn = _dwdt(x, list(f.pairs), list(f.distances), G, delta, e)
        z = np.concatenate([x[:, j, :1], *[x[:, k] for k in ks]], axis=1) / delta  # (r, y_k1, y_k2, ...)
        poly = sum(v * np.prod(z ** mono, axis=1) for mono, v in coef)
        assert len(x) > 50
        np.testing.assert_allclose(poly, -(dw / gn) / delta ** 3, rtol=1e-9, atol=1e-12)
