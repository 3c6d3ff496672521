"""Verdicts of the certificate levels, counterexamples, JSON round trips, solver statuses."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

import hybridform
from hybridform.certification._certifier import Level, certify, confirm_counterexample, verify_certificate
from hybridform.certification.solvers import _conic, _programs

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHAIN = ROOT / "models" / "chain3_limited_range.toml"
TRIANGLE = ROOT / "models" / "triangle_limited_range.toml"


def chain_condition(g12, g21, g23, g32):
    """dW12/dt + dW23/dt = −[a;b]ᵀ(M ⊗ I₂)[a;b] with M = [[γ12+γ21, −(γ21+γ23)/2],
    [−(γ21+γ23)/2, γ23+γ32]] (a = g_12, b = g_23) is negative for all states with non-zero
    gradients iff M ≻ 0, i.e. (Sylvester) γ12+γ21 > 0 and det M > 0."""
    return g12 + g21 > 0 and 4 * (g12 + g21) * (g23 + g32) > (g21 + g23) ** 2


def _chain_gains(g12, g21, g23, g32):
    return [(0, 1, g12), (1, 0, g21), (1, 2, g23), (2, 1, g32)]


@pytest.fixture(scope="module")
def chain():
    return hybridform.load(CHAIN)


@pytest.mark.parametrize("gains", [(1.0, 0.1, 0.1, 1.0), (0.3, 0.9, 0.9, 0.3), (0.05, 1.0, 1.0, 0.05)])
def test_chain_closed_form_accepted(chain, gains):
    assert chain_condition(*gains)
    c = certify(chain, formation="chain", level="global", gains=_chain_gains(*gains))
    assert c.certified and c.margin > 0
    # reference: the closed form's matrix M against the normalisation BᵀB = [[2, −1], [−1, 2]]
    g12, g21, g23, g32 = gains
    M = np.array([[g12 + g21, -(g21 + g23) / 2], [-(g21 + g23) / 2, g23 + g32]])
    import scipy.linalg as sla

    mu = sla.eigh(M, np.array([[2.0, -1.0], [-1.0, 2.0]]), eigvals_only=True)[0]
    # the certified margin is the float eigenvalue lowered by a relative 1e-10 and then proven
    # exactly (sym Q − m BᵀB ⪰ 0 over the rationals): below mu, within 1e-10 + round-off of it
    assert mu * (1 - 2e-10) <= c.margin <= mu
    assert c.check("margin_exact").passed


@pytest.mark.parametrize("gains", [(0.05, 1.0, 0.05, 0.05), (0.0, 1.0, 0.3, 0.0)])
def test_chain_closed_form_refused_with_counterexample(chain, gains):
    assert not chain_condition(*gains)
    c = certify(chain, formation="chain", level="global", gains=_chain_gains(*gains))
    assert not c.certified
    assert c.counterexample is not None
    x = np.array(c.counterexample)
    # the counterexample: every edge in range, W_tot grows (direct CasADi evaluation)
    from hybridform.symbolic._formation import build_formation

    fns = build_formation(chain.formation("chain"), 3)
    G = np.zeros((3, 3))
    for i, k, v in _chain_gains(*gains):
        G[i, k] = v
    assert np.all(np.linalg.norm(x[[0, 1]] - x[[1, 2]], axis=1) <= chain.sensing.range)
    assert float(np.sum(np.array(fns.dWdt(x, G, chain.sensing.range)))) > 0
    assert confirm_counterexample(chain, c, x)[0]


def test_declared_gains_are_verified_not_replaced(chain):
    c = certify(chain, formation="chain", level="band")
    assert c.gains_source == "declared"
    assert sorted(c.gains) == sorted(_chain_gains(1.0, 0.1, 0.1, 1.0))
    assert c.certified
    assert c.check("interval_bnb").passed and c.check("sos_putinar").passed


def test_band_refused_with_a_counterexample_that_grows(chain):
    # middle robot pulls hard towards 1: edge 2–3 can grow when it is near δ
    bad = _chain_gains(0.05, 1.0, 0.05, 0.05)
    c = certify(chain, formation="chain", level="band", gains=bad)
    assert not c.certified and c.margin < 0
    x = np.array(c.counterexample)
    d = np.linalg.norm(x[[0, 1]] - x[[1, 2]], axis=1)
    assert np.all(d <= chain.sensing.range)
    assert d[1] >= chain.sensing.range - chain.sensing.band  # the growing edge is in the band
    assert confirm_counterexample(chain, c, x)[0]


def test_pointwise_search_and_counterexample(chain):
    c = certify(chain, formation="chain", level="pointwise", gains=None)
    assert c.gains_source == "declared"  # the model declares pair_gains
    assert c.certified
    x = np.array([[0.0, 0.0], [1.3, 0.0], [2.7, 0.0]])  # both edges stretched
    bad = _chain_gains(0.05, 1.0, 1.0, 0.05)
    c2 = certify(chain, formation="chain", level="pointwise", gains=bad, at=x)
    assert not c2.certified
    assert c2.counterexample is not None and confirm_counterexample(chain, c2, c2.counterexample)[0]


def test_search_on_the_triangle_every_level():
    m = hybridform.load(TRIANGLE)
    for lev in Level:
        c = certify(m, formation="triangle", level=lev)
        assert c.gains_source == "search"
        assert c.certified, (lev, c.reason)
    loc = certify(m, formation="triangle", level="local")
    assert loc.check("linearisation_max_real_part").passed


def test_local_lmi_and_eigenvalues_differ():
    # W_tot failing as a local Lyapunov function (the LMI sym(Ĝᵀ(Q(γ)⊗I₂)Ĝ) ⪰ μI) does not
    # imply instability (the eigenvalues of the linearisation): two different tests.
    # These directed gains (found by a seeded log-uniform search; 16 of 60 draws behaved
    # like this) fail the LMI but the linearisation is exponentially stable.
    m = hybridform.load(TRIANGLE)
    gam = [0.0814, 0.0064, 0.0013, 0.0011, 0.2753, 0.5474]
    gains = [(0, 1, gam[0]), (1, 0, gam[1]), (0, 2, gam[2]), (2, 0, gam[3]), (1, 2, gam[4]), (2, 1, gam[5])]
    c = certify(m, formation="triangle", level="local", gains=gains)
    assert not c.certified and c.margin < 0
    eig = c.check("linearisation_max_real_part")
    assert eig.passed and eig.value < 0
    assert "exponentially stable" in c.reason
    # the counterexample lies near the target and W_tot grows there
    assert c.counterexample is not None and confirm_counterexample(m, c, c.counterexample)[0]


def test_mocked_optimal_inaccurate_is_never_certified(monkeypatch):
    m = hybridform.load(TRIANGLE)
    real = _programs.solve  # the one place a solver is called (every LP, LMI and SOS program)

    def inaccurate(*a, **k):
        r = real(*a, **k)
        return _conic.ConicResult(_conic.INACCURATE, r.time_s, r.solver, r.options)

    monkeypatch.setattr(_programs, "solve", inaccurate)
    for lev in ("pointwise", "band"):
        c = certify(m, formation="triangle", level=lev)
        assert c.solver.status == "optimal_inaccurate"
        assert not c.certified
        assert "not 'optimal'" in c.reason
    # the LMI path too (per-robot bounds make the search solve an LMI)
    c = certify(m, formation="triangle", level="local", robot_gain_max=[0.5, 0.8, 1.0])
    assert c.solver.status == "optimal_inaccurate" and not c.certified


def test_lmi_search_with_per_robot_bounds_is_rechecked():
    m = hybridform.load(TRIANGLE)
    c = certify(m, formation="triangle", level="local", robot_gain_max=[0.5, 0.8, 1.0])
    assert c.solver.status == "optimal" and c.certified
    for i, _, gam in c.gains:
        assert gam <= [0.5, 0.8, 1.0][i] + 1e-9


@pytest.mark.parametrize("level", ["pointwise", "global", "band", "local"])
def test_json_round_trip_and_verify(tmp_path, level):
    m = hybridform.load(TRIANGLE)
    c = certify(m, formation="triangle", level=level)
    p = tmp_path / "c.json"
    c.write_json(p)
    data = json.loads(p.read_text())
    for key in ("formation", "level", "certified", "margin", "gains", "counterexample", "solver", "checks", "conventions"):
        assert key in data
    assert {"name", "status", "time_s"} <= set(data["solver"])
    assert data["gains"][0].keys() == {"robot", "neighbor", "gamma"}
    assert min(gg["robot"] for gg in data["gains"]) == 1  # 1-based
    v = verify_certificate(m, data)
    assert v.agrees, v.differences
    # tampering with the margin is caught
    data["margin"] = (data["margin"] or 0) + 0.5
    assert not verify_certificate(m, data).agrees


def test_verify_confirms_a_stored_counterexample(tmp_path, chain):
    from dataclasses import replace

    from hybridform.certification import _schema

    # gains given in Python: the model must not declare others (verify compares them)
    free = replace(chain, formations=(replace(chain.formations[0], pair_gains=()),))
    c = certify(free, formation="chain", level="global", gains=_chain_gains(0.05, 1.0, 0.05, 0.05))
    data = c.to_json()
    v = verify_certificate(free, data)
    assert v.agrees and not v.recomputed.certified
    data["counterexample"]["positions"] = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]  # at rest: nothing grows
    data["digest"] = _schema.sha256({k: x for k, x in data.items() if k != "digest"})  # a careful forger
    v = verify_certificate(free, data)
    assert not v.agrees and any("counterexample not confirmed" in d for d in v.differences)


def test_connectivity_check_uses_one_term_per_pair(chain):
    c = certify(chain, formation="chain", level="global")
    conn = c.check("connectivity_sublevel")
    x0 = np.array([r[:2] for r in chain.team.initial])
    d = np.linalg.norm(x0[[0, 1]] - x0[[1, 2]], axis=1)
    w = 2 * (d ** 2 - 1.0) ** 2  # W_e = 2 τ (ρ² − Δ²)², τ = 1
    assert conn.value == pytest.approx(w.sum(), rel=1e-12)
    assert conn.passed == (w.sum() < 2 * (1.5 ** 2 - 1.0) ** 2)


def test_band_certificate_survives_random_sampling():
    # A sanity check, not a proof: configurations with one edge in the band and every edge
    # in range (3000 seeded draws) must all have dW_e/dt < 0 — and no larger than the
    # interval bound times |g_e| (the certificate's own upper bound, soundness).
    from hybridform.certification._gainsets import Graph
    from hybridform.symbolic._formation import build_formation

    m = hybridform.load(TRIANGLE)
    f = m.formation("triangle")
    g = Graph.of(f, 3)
    c = certify(m, formation="triangle", level="band", sos=False)
    assert c.certified
    G = g.gain_matrix(g.gain_vector(c.gains)[0])
    fns = build_formation(f, 3)
    d, eps = m.sensing.range, m.sensing.band
    bound = c.check("interval_bnb").value
    rng = np.random.default_rng(0)
    worst, used = -np.inf, 0
    for _ in range(3000):
        e = int(rng.integers(3))
        i, k = g.edges[e]
        x = np.zeros((3, 2))
        x[k] = [rng.uniform(d - eps, d), 0.0]
        r, ph = d * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        x[3 - i - k] = r * np.array([np.cos(ph), np.sin(ph)]) + (x[k] if rng.uniform() < 0.5 else 0.0)
        if np.any(g.lengths(x) > d):
            continue
        used += 1
        dw = np.array(fns.dWdt(x, G, d)).ravel()[e]
        worst = max(worst, dw / np.linalg.norm(np.array(fns.dW(x))[e]))
    assert used > 1000
    assert worst < 0 and worst <= bound


def test_progress_reports_stages_in_order():
    # the callback sees each stage once on entry, in the order they run; the branch-and-bound
    # also reports edge counts (first and last edge at least)
    model = hybridform.load(CHAIN)
    seen = []
    cert = certify(model, formation="chain", level="band", sos=True,
                   progress=lambda stage, done, total: seen.append((str(stage), done, total)))
    assert cert.certified
    names = [s for s, _, _ in seen]
    assert names[0] == "building the formation functions"
    assert names.index("interval branch-and-bound") < names.index("SOS re-check")  # declared gains: no LP
    assert ("interval branch-and-bound", 1, 2) in seen and ("interval branch-and-bound", 2, 2) in seen
    seen.clear()
    certify(model, formation="chain", level="global", progress=lambda *a: seen.append(str(a[0])))
    assert seen == ["building the formation functions", "exact re-check"]  # a tree: no solver, exact LDLᵀ margin


def test_progress_must_be_callable():
    with pytest.raises(hybridform.CertificationError, match="progress: expected a callable"):
        certify(hybridform.load(CHAIN), formation="chain", level="global", progress="yes")
