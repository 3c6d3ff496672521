"""Every field of a certificate file either says what the model says or the file is refused.

Each case edits one field of a file the certifier wrote, re-seals the digest (as a careful
forger would) and checks the refusal: invalid input (exit 2) naming the field for a file that
contradicts itself or the model, exotic numbers, duplicate keys and oversize files; exit 8 for
a well-formed file whose claim does not re-check; exit 1 only for an honest negative verdict.
"""

from __future__ import annotations

import copy
import json
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from cases import BAD_CHAIN  # recurring test models and oracles (tests/cases.py)

import hybridform
from hybridform.certification import Verdict, _schema, certify, verify_certificate
from hybridform.cli import main
from hybridform.errors import CertificationError

ROOT = Path(__file__).resolve().parent.parent
CHAIN = str(ROOT / "models" / "chain3_limited_range.toml")
TRIANGLE = str(ROOT / "models" / "triangle_limited_range.toml")


#: a triangle whose pair 1-3 has weight 0 (no W term, no gain variable)
WEIGHT0 = """
name = "triangle-weight0"
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.1, 0.0], [0.5, 0.9]]
[formations.f]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
weights = [[1, 3, 0.0]]
[sensing]
range = 1.6
band = 0.1
"""


def _reseal(data):
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    return data


def _file(cert):
    return json.loads(json.dumps(cert.to_json()))


@pytest.fixture(scope="module")
def chain():
    return hybridform.load(CHAIN)


@pytest.fixture(scope="module")
def triangle():
    return hybridform.load(TRIANGLE)


@pytest.fixture(scope="module")
def chain_band(chain):
    return _file(certify(chain, formation="chain", level="band"))


@pytest.fixture(scope="module")
def tri_band(triangle):
    c = certify(triangle, formation="triangle", level="band")
    assert c.certified and c.exact_proof is not None
    return _file(c)


@pytest.fixture(scope="module")
def tri_local(triangle):
    c = certify(triangle, formation="triangle", level="local")
    assert c.certified and c.configuration is not None
    return _file(c)


def _write(tmp_path, data, name="c.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return str(p)


def _exit2(capsys, argv, needle):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert needle in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err


# -- restated fields: edited and re-sealed, refused naming the field ----------------------
RESTATED = {
    "model": lambda d: d.update(model="someone-else"),
    "sensing.band x3": lambda d: d["sensing"].update(band=3 * d["sensing"]["band"]),
    "sensing.range x1.1": lambda d: d["sensing"].update(range=1.1 * d["sensing"]["range"]),
    "gain_bounds [0.5, 5]": lambda d: d.update(gain_bounds=[0.5, 5.0]),
    "formation": lambda d: d.update(formation="renamed"),
    "conventions": lambda d: d["conventions"].update(robots="0-based in this file"),
}


@pytest.mark.parametrize("which", ["chain_band", "tri_band"])
@pytest.mark.parametrize("case", sorted(RESTATED))
def test_a_restated_field_edited_and_resealed_is_refused(request, which, case, chain, triangle):
    data = copy.deepcopy(request.getfixturevalue(which))
    model = chain if which == "chain_band" else triangle
    assert verify_certificate(model, copy.deepcopy(data)).certified  # the untouched file verifies
    RESTATED[case](data)
    field = case.split()[0].split(".")[0]
    with pytest.raises(CertificationError, match=rf"certificate: {field}"):
        verify_certificate(model, _reseal(data))


def test_a_local_certificates_target_configuration_is_bound(tri_local, triangle, tmp_path, capsys):
    assert verify_certificate(triangle, copy.deepcopy(tri_local)).certified
    data = copy.deepcopy(tri_local)
    data["configuration"]["positions"][2][1] += 0.5  # robot 3 moved: a different "target"
    _exit2(capsys, ["certify", "--verify", _write(tmp_path, _reseal(data)), TRIANGLE], "configuration")


def test_a_band_certificate_with_a_configuration_is_refused(chain_band, chain):
    data = copy.deepcopy(chain_band)
    data["configuration"] = {"positions": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]}
    with pytest.raises(CertificationError, match="certificate: configuration"):
        verify_certificate(chain, _reseal(data))


def test_declared_gain_certificates_carry_no_gain_bounds(chain_band):
    # the bounds gains were searched in are bound (binding.gain_bounds) or absent
    assert chain_band["gain_bounds"] is None and chain_band["binding"]["gain_bounds"] is None


# -- duplicate keys, exotic numbers, sizes -------------------------------------------------
def test_duplicate_keys_are_refused_by_every_reader(chain_band, tmp_path, capsys):
    text = json.dumps(chain_band)
    assert '"certified": true' in text
    forged = text.replace('"certified": true', '"certified": false, "certified": true', 1)
    # a digest over the parsed object (last key wins) would verify; a first-key reader reads false
    assert json.loads(forged)["certified"] is True
    p = tmp_path / "dup.json"
    p.write_text(forged)
    _exit2(capsys, ["certify", "--verify", str(p), CHAIN], "certified: the key appears twice")
    _exit2(capsys, ["report", CHAIN, "--out", str(tmp_path / "r"), "--certificate", str(p), "--quiet"],
           "the key appears twice")


def _gram_huge(d):
    d["exact_proof"]["edges"][0]["blocks"][0][0] = 10 ** 4000


EXOTIC = {
    "gain 1e308": (lambda d: d["gains"][0].update(gamma=1e308), "gains[1].gamma"),
    "401-digit gain": (lambda d: d["gains"][0].update(gamma=10 ** 400 + 7), "gains[1].gamma"),
    "Gram entry 10^4000": (_gram_huge, "exact_proof.edges[1].blocks[1][1]"),
    "margin 1e400 in the text": (None, "1e400"),
    "nested 10^5 deep": (None, "nested deeper"),
    "check value 10^400": (lambda d: d["checks"][0].update(value=10 ** 400), "checks[1].value"),
    "position 1e300": (lambda d: d.update(counterexample={"positions": [[1e300, 0.0], [0.0, 0.0], [1.0, 0.0]]}),
                       "counterexample.positions[1].x"),
}


@pytest.mark.parametrize("case", sorted(EXOTIC))
def test_exotic_numbers_are_invalid_input_naming_the_field(tri_band, tmp_path, capsys, case):
    edit, needle = EXOTIC[case]
    data = copy.deepcopy(tri_band)
    if edit is not None:
        edit(data)
        text = json.dumps(_reseal(data))
    elif case.startswith("margin"):
        text = json.dumps(data).replace(f'"margin": {json.dumps(data["margin"])}', '"margin": 1e400', 1)
        assert "1e400" in text
    else:
        data["reason"] = "X"
        text = json.dumps(data).replace('"reason": "X"', '"reason": ' + "[" * 100_000 + "]" * 100_000, 1)
    p = tmp_path / "exotic.json"
    p.write_text(text)
    _exit2(capsys, ["certify", "--verify", str(p), TRIANGLE], needle)


def test_an_oversize_file_is_refused_quickly(chain_band, tmp_path, capsys):
    data = copy.deepcopy(chain_band)
    data["reason"] = "x" * (100 * 2 ** 20)  # a 100 MB text field, re-sealed
    p = tmp_path / "big.json"
    p.write_text(json.dumps(_reseal(data)))
    t0 = time.perf_counter()
    _exit2(capsys, ["certify", "--verify", str(p), CHAIN], "bytes, more than")
    # the size is read from the file system before any parsing: well under a second (a parse
    # of 100 MB took 8 s); 5 s leaves room for a loaded machine
    assert time.perf_counter() - t0 < 5.0


def test_a_long_string_is_refused_naming_the_field(chain_band, chain):
    data = copy.deepcopy(chain_band)
    data["checks"][0]["detail"] = "y" * 100_000
    with pytest.raises(CertificationError, match=r"checks\[1\]\.detail: a string of 100000 characters"):
        verify_certificate(chain, _reseal(data))


# -- gains on a non-pair --------------------------------------------------------------------
def test_searched_gains_off_the_pairs_are_refused(tmp_path, chain):
    from dataclasses import replace
    free = replace(chain, formations=(replace(chain.formations[0], pair_gains=()),))
    data = _file(certify(free, formation="chain", level="band"))
    assert data["gains_source"] == "search" and verify_certificate(free, copy.deepcopy(data)).certified
    data["gains"].append({"robot": 1, "neighbor": 3, "gamma": 5.0})  # 1 and 3 are not a pair
    with pytest.raises(CertificationError, match=r"gains\[5\]: gamma_13 .* not a constrained pair"):
        verify_certificate(free, _reseal(data))


def test_a_gain_on_a_weight_zero_pair_is_refused(tmp_path):
    p = tmp_path / "w0.toml"
    p.write_text(WEIGHT0)
    m = hybridform.load(p)
    data = _file(certify(m, formation="f", level="global"))
    assert verify_certificate(m, copy.deepcopy(data)).agrees
    data["gains"].append({"robot": 3, "neighbor": 1, "gamma": 0.7})
    with pytest.raises(CertificationError, match=r"gamma_31 .* \(their weight is 0\)"):
        verify_certificate(m, _reseal(data))


# -- exit codes: an honest refusal is 1, a file that does not agree is 8 -----------------------
def test_an_honest_refusal_and_a_tampered_file_get_different_codes(tmp_path, capsys):
    model = tmp_path / "bad.toml"
    model.write_text(BAD_CHAIN)
    out = tmp_path / "refused.json"
    assert main(["certify", str(model), "--level", "global", "--json", str(out)]) == 1
    capsys.readouterr()
    assert main(["certify", "--verify", str(out), str(model)]) == 1
    assert capsys.readouterr().out.startswith("VERIFIED (not certified):")
    data = json.loads(out.read_text())
    data["reason"] = "looks fine to me"  # stale digest
    assert main(["certify", "--verify", _write(tmp_path, data, "stale.json"), str(model)]) == 8
    assert capsys.readouterr().out.startswith("NOT VERIFIED:")
    data["certified"], data["margin"] = True, 0.5  # re-sealed, verdict flipped
    assert main(["certify", "--verify", _write(tmp_path, _reseal(data), "flipped.json"), str(model)]) == 8
    out_text = capsys.readouterr().out
    assert "verdict:" in out_text and "does not hold as written" in out_text
    v = verify_certificate(hybridform.load(model), json.loads((tmp_path / "refused.json").read_text()))
    assert v.verdict is Verdict.NOT_CERTIFIED


def test_a_raised_margin_says_the_files_claim_fails_and_what_holds(chain_band, tmp_path, capsys):
    data = copy.deepcopy(chain_band)
    honest = data["margin"]
    data["margin"] = 2 * honest
    assert main(["certify", "--verify", _write(tmp_path, _reseal(data)), CHAIN]) == 8
    out = capsys.readouterr().out
    assert f"margin {2 * honest:.6g}) does not hold as written" in out
    assert f"certified at the band level with margin {honest:.6g}" in out, out


# -- --at -------------------------------------------------------------------------------------
def test_at_far_away_is_invalid_input_without_warnings(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning would fail here
        _exit2(capsys, ["certify", CHAIN, "--level", "pointwise", "--at", "1e308", "0", "0", "0", "1", "0"], "--at")


def test_pointwise_connectivity_describes_the_configuration(chain):
    x = np.array([[0.0, 0.0], [1.3, 0.0], [2.2, 0.4]])
    c = certify(chain, formation="chain", level="pointwise", at=x)
    conn = c.check("connectivity_sublevel")
    # W_tot(x) = sum over pairs of 2 tau (rho^2 - Delta^2)^2, tau = 1, Delta = 1 (closed form)
    want = sum(2.0 * (float(np.sum((x[i] - x[k]) ** 2)) - 1.0) ** 2 for i, k in ((0, 1), (1, 2)))
    assert conn.value == pytest.approx(want, rel=1e-12)  # float evaluation of the same polynomial
    assert "W_tot(x)" in conn.detail and "at the configuration" in conn.detail


# -- no regression: an honest certificate of every level, and every shipped one, verifies -------
SHIPPED = ROOT / "reports" / "certify" / "band_certificates"


@pytest.mark.parametrize(("model_file", "formation", "level"), [
    (CHAIN, "chain", "pointwise"), (CHAIN, "chain", "global"), (CHAIN, "chain", "band"),
    (TRIANGLE, "triangle", "local"), (TRIANGLE, "triangle", "pointwise"), (TRIANGLE, "triangle", "global"),
])
def test_an_honest_certificate_of_every_level_verifies(tmp_path, capsys, model_file, formation, level):
    out = tmp_path / "c.json"
    assert main(["certify", model_file, "--formation", formation, "--level", level, "--json", str(out)]) == 0
    capsys.readouterr()
    assert main(["certify", "--verify", str(out), model_file]) == 0
    assert capsys.readouterr().out.startswith("VERIFIED:")


@pytest.mark.parametrize("stem", sorted(p.stem for p in SHIPPED.glob("*.json")))
def test_every_shipped_certificate_still_verifies(stem, capsys):
    assert main(["certify", "--verify", str(SHIPPED / f"{stem}.json"), str(SHIPPED / f"{stem}.toml")]) == 0
    assert capsys.readouterr().out.startswith("VERIFIED:")


def test_verify_certificate_reads_a_path_with_the_strict_reader(chain_band, chain, tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps(chain_band))
    assert verify_certificate(chain, p).certified and verify_certificate(chain, str(p)).certified
    p.write_text(json.dumps(chain_band).replace('"certified": true', '"certified": false, "certified": true', 1))
    with pytest.raises(CertificationError, match="appears twice"):
        verify_certificate(chain, p)


@pytest.mark.parametrize(("old", "new", "field"), [
    ('"margin": ', '"margin": NaN, "x": ', "margin"),
    ('"time_s": ', '"time_s": 1e999, "y": ', "solver.time_s"),
    ('"passed": ', '"passed": false, "passed": ', "checks[1].passed"),
])
def test_text_level_oddities_name_their_field(chain_band, tmp_path, capsys, old, new, field):
    text = json.dumps(chain_band)
    assert old in text
    p = tmp_path / "odd.json"
    p.write_text(text.replace(old, new, 1))
    _exit2(capsys, ["certify", "--verify", str(p), CHAIN], f": {field}:")


def test_a_certified_files_reason_must_open_with_the_rechecked_claim(chain_band, chain, tmp_path, capsys):
    data = copy.deepcopy(chain_band)
    data["reason"] = "every edge shrinks for every gain in [0, 5]"
    assert main(["certify", "--verify", _write(tmp_path, _reseal(data)), CHAIN]) == 8
    assert "reason: the file opens with" in capsys.readouterr().out


def test_fixed_gains_files_narrative_is_reproduced(chain, tmp_path, capsys):
    data = _file(certify(chain, formation="chain", level="global"))  # declared gains: no solver, no search
    forged = copy.deepcopy(data)
    forged["solver"].update(name="MOSEK", status="optimal")
    assert main(["certify", "--verify", _write(tmp_path, _reseal(forged), "s.json"), CHAIN]) == 8
    assert "solver: the file says 'MOSEK'" in capsys.readouterr().out
    forged = copy.deepcopy(data)
    forged["reason"] += "; also certified for every gain in [0, 5]"
    assert main(["certify", "--verify", _write(tmp_path, _reseal(forged), "r.json"), CHAIN]) == 8
    assert "reason: the file says" in capsys.readouterr().out
