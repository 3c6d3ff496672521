"""A certified file never carries a margin at or below the level's floor.

The forgery these tests build is the one a careful adversary builds with the toolkit's own
pieces: for the equilateral triangle at range δ = 1.2Δ with every gain 1 (which the band
level rightly refuses), an exact Putinar identity *at a negative margin* t exists (it proves
only ``dW_e/dt / (a_e‖g_e‖) <= |t|``, i.e. nothing about shrinking). The forger puts that
identity into the refused certificate, flips ``certified``, lets ``verify_certificate``
recompute the rest and seals the recomputed certificate with its own digest. The claim in
such a file is false, and the tests show it from first principles: at a configuration with
edge 1–2 inside the band, the exact temporal difference dW₁₂/dt (closed form, below) is
positive.
"""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import hybridform
from hybridform.certification import _schema, certify, levels, verify_certificate
from hybridform.certification._certificate import Level
from hybridform.certification._certifier import _above_floor, _context
from hybridform.certification.levels import _band
from hybridform.cli import main
from hybridform.errors import CertificationError

ROOT = Path(__file__).resolve().parent.parent
BAND_DIR = ROOT / "reports" / "certify" / "band_certificates"
STRIP7_JSON, STRIP7_TOML = BAND_DIR / "strip7_1.5.json", BAND_DIR / "strip7_1.5.toml"

TRIANGLE_12 = """
name = "triangle-1.2"
[team]
robots = 3
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8660254037844386]]
[formations.f]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
pair_gains = [[1, 2, 1.0], [2, 1, 1.0], [1, 3, 1.0], [3, 1, 1.0], [2, 3, 1.0], [3, 2, 1.0]]
[sensing]
range = 1.2
band = 0.12
"""

#: The forger's margin: the largest of these at which an exact identity exists for the
#: triangle above (found by the toolkit's own SOS search; -2.483 is the value reported).
FORGED_MARGINS = (-2.483, -3.0, -4.0)


def _reseal(data):
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    return data


def _dw12_dt(x: np.ndarray) -> float:
    """Exact dW_12/dt for the unit triangle with every τ = 1 and every γ = 1.

    With W_ik = 2(‖x_i − x_k‖² − 1)² (one term per pair) and ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i,
    ∂W_ik/∂x_i = 8(‖x_i − x_k‖² − 1)(x_i − x_k), and dW_12/dt = ⟨∂W_12/∂x_1, ẋ_1⟩ +
    ⟨∂W_12/∂x_2, ẋ_2⟩ — the chain rule, written out here without the certifier.
    """
    def g(i, k):
        d = x[i] - x[k]
        return 8.0 * (d @ d - 1.0) * d

    xdot = [-(g(0, 1) + g(0, 2)), -(g(1, 0) + g(1, 2)), -(g(2, 0) + g(2, 1))]
    return float(g(0, 1) @ xdot[0] + g(1, 0) @ xdot[1])


@pytest.fixture(scope="module")
def triangle(tmp_path_factory):
    p = tmp_path_factory.mktemp("floor") / "triangle_12.toml"
    p.write_text(TRIANGLE_12)
    return p, hybridform.load(p)


@pytest.fixture(scope="module")
def forged(triangle):
    """The sealed forgery, built as described in the module docstring (or None when the
    exact route is bypassed by the schema reader, which these tests also check)."""
    _, model = triangle
    honest = certify(model, formation="f", level="band")
    assert not honest.certified  # the starting point: the band level refuses these gains
    ctx, _ = _context(model, "f", Level.BAND, list(honest.gains), 0)
    gvec, _ = ctx.graph.gain_vector(honest.gains)
    for t in FORGED_MARGINS:
        chk, data = _band._exact_edges(ctx, gvec, t, True)
        if chk is not None and chk.passed:
            break
    else:
        pytest.fail("no exact identity at any of the forged margins: the forgery cannot be built")
    draft = json.loads(json.dumps(replace(honest, certified=True, margin=t, exact_proof=data).to_json()))
    # the forger's second step: let the re-check fill in every other field (checks, proof,
    # reason) and keep its output if it comes back certified; then seal it
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_schema, "read", lambda d: d)
        rec = verify_certificate(model, copy.deepcopy(draft)).recomputed
    file = json.loads(json.dumps(rec.to_json())) if rec is not None and rec.certified else draft
    return model, ctx, gvec, t, data, _reseal(file)


def test_the_forged_claim_is_false_from_first_principles():
    # edge 1-2 at length 1.14, inside the band [1.08, 1.2]; every edge within range 1.2
    x = np.array([[0.0, 0.0], [1.14, 0.0], [0.5707031, 0.0011719]])
    lengths = [np.linalg.norm(x[i] - x[k]) for i, k in ((0, 1), (0, 2), (1, 2))]
    assert 1.08 <= lengths[0] <= 1.2 and max(lengths) <= 1.2
    # +1.89 by the closed form above; a claim "every edge shrinks in the band" is false here
    assert _dw12_dt(x) > 1.0


def test_the_stored_route_refuses_a_negative_margin(forged):
    model, ctx, gvec, t, data, _ = forged
    assert t < 0
    # the arguments verify_certificate passes on a small formation (no SOS re-check, SOS search on)
    cert = levels.band(ctx, sos=False, sos_search=True, exact=levels.Stored(t, data))
    assert not cert.certified, cert.reason


def test_verify_refuses_the_forged_file_even_when_resealed(forged, triangle):
    model, *_, draft = forged
    with pytest.raises(CertificationError, match=r"margin: a certified claim needs a margin above the floor"):
        verify_certificate(model, _reseal(copy.deepcopy(draft)))


def test_verify_refuses_the_forged_file_past_the_reader(forged, monkeypatch):
    """With the reader's check taken away, the re-check itself refuses: no certified
    recomputation, so the file's ``certified: true`` is a named difference."""
    model, *_, draft = forged
    monkeypatch.setattr(_schema, "read", lambda d: d)
    v = verify_certificate(model, _reseal(copy.deepcopy(draft)))
    assert not v.agrees and not v.certified
    assert any(d.startswith("verdict:") for d in v.differences), v.differences


def test_the_last_guard_demotes_any_certified_margin_at_or_below_the_floor():
    chain = hybridform.load(ROOT / "models" / "chain3_limited_range.toml")
    honest = certify(chain, formation="chain", level="band")
    assert honest.certified
    chain_ctx, _ = _context(chain, "chain", Level.BAND, list(honest.gains), 0)
    floor = chain_ctx.floor(chain_ctx.graph.gain_vector(honest.gains)[0])
    for m in (-1.0, 0.0, floor, float("nan")):
        out = _above_floor(chain_ctx, replace(honest, margin=m))
        assert not out.certified and any(c.name == "margin_floor" for c in out.checks), m
    assert _above_floor(chain_ctx, honest).certified  # an honest margin passes untouched


def test_cli_verify_of_the_forged_file_is_invalid_input(forged, triangle, tmp_path, capsys):
    path, _ = triangle
    *_, draft = forged
    f = tmp_path / "forged.json"
    f.write_text(json.dumps(_reseal(copy.deepcopy(draft))))
    assert main(["certify", "--verify", str(f), str(path)]) == 2
    err = capsys.readouterr().err
    assert "margin" in err and "floor" in err and "Traceback" not in err


def test_the_shipped_strip_certificate_with_its_margin_negated_is_refused(tmp_path, capsys):
    data = json.loads(STRIP7_JSON.read_text())
    assert data["certified"] and data["margin"] > 0
    v = verify_certificate(hybridform.load(STRIP7_TOML), copy.deepcopy(data))
    assert v.agrees and v.certified, v.differences  # the shipped file itself still verifies
    data["margin"] = -data["margin"]
    f = tmp_path / "strip7_negated.json"
    f.write_text(json.dumps(_reseal(data)))
    assert main(["certify", "--verify", str(f), str(STRIP7_TOML)]) == 2
    assert "margin" in capsys.readouterr().err
