"""Certificate files a reviewer can trust: every edit is refused, with the field named.

Each case starts from a file the certifier wrote for the bundled chain model (declared
gains, band and global levels certified) and changes one thing. A change to the file's
structure is invalid input (``CertificationError``, exit 2, naming the field); any other edit
breaks the digest and, where it matters, the re-check (exit 1, the difference named).
Against a changed model, a change in a certificate-relevant field is "not this model's
certificate"; a change elsewhere (initial state) leaves the certificate valid.
"""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import pytest

import hybridform
from hybridform.certification import _schema, certify, verify_certificate
from hybridform.cli import main
from hybridform.errors import CertificationError

ROOT = Path(__file__).resolve().parent.parent
CHAIN = str(ROOT / "models" / "chain3_limited_range.toml")


@pytest.fixture(scope="module")
def chain():
    return hybridform.load(CHAIN)


@pytest.fixture(scope="module", params=["band", "global"])
def written(request, chain):
    c = certify(chain, formation="chain", level=request.param)
    assert c.certified
    return json.loads(json.dumps(c.to_json()))


def _reseal(data):
    """What a careful forger would do: recompute the self-digest after the edit."""
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    return data


def test_an_untouched_file_verifies(chain, written):
    v = verify_certificate(chain, copy.deepcopy(written))
    assert v.agrees and v.certified, v.differences


# -- structure: refused as invalid input, naming the field ---------------------------------
def _set(path, value):
    def edit(d):
        obj = d
        for key in path[:-1]:
            obj = obj[key]
        obj[path[-1]] = value
    return edit


def _delete(key):
    return lambda d: d.pop(key)


def _append_gain(robot, neighbor, gamma):
    return lambda d: d["gains"].append({"robot": robot, "neighbor": neighbor, "gamma": gamma})


STRUCTURE = {
    "margin null": (_set(["margin"], None), "margin"),
    "margin NaN": (_set(["margin"], float("nan")), "margin"),
    "margin infinity": (_set(["margin"], float("inf")), "margin"),
    "margin deleted": (_delete("margin"), "margin"),
    "certified as a string": (_set(["certified"], "yes"), "certified"),
    "model field deleted": (_delete("model"), "model"),
    "schema field deleted": (_delete("hybridform_certificate"), "hybridform_certificate"),
    "old schema": (_set(["hybridform_certificate"], 1), "hybridform_certificate"),
    "unknown field": (_set(["signed_by"], "me"), "signed_by"),
    "self gain": (_append_gain(1, 1, 0.5), "gains[5]"),
    "fractional robot": (_set(["gains", 0, "robot"], 1.5), "gains[1].robot"),
    "duplicate gain": (lambda d: d["gains"].append(dict(d["gains"][0], gamma=0.9)), "gains[5]"),
    "negative gain": (_set(["gains", 0, "gamma"], -0.1), "gains[1].gamma"),
    "check passed as string": (_set(["checks", 0, "passed"], "FAIL"), "checks[1].passed"),
}


@pytest.mark.parametrize("case", sorted(STRUCTURE))
def test_malformed_files_are_refused_naming_the_field(chain, written, case):
    edit, field = STRUCTURE[case]
    data = copy.deepcopy(written)
    edit(data)
    with pytest.raises(CertificationError, match=rf"certificate: {__import__('re').escape(field)}:"):
        verify_certificate(chain, data)  # the structure is read before any digest


# -- content: refused by the digest, and by the re-check even when resealed ----------------
def _scale_gains(f):
    def edit(d):
        for g in d["gains"]:
            g["gamma"] *= f
    return edit


def _switch_formation(d):
    d["formation"] = "other"
    d["binding"]["formation"]["name"] = "other"  # consistently (else the file contradicts itself: exit 2)


CONTENT = {
    "all checks marked FAIL": (lambda d: [c.update(passed=False) for c in d["checks"]], "checks:"),
    "claim text changed": (_set(["claim"], "W_tot decreases, trust me"), "claim"),
    # consistent forgeries: the binding and the fields restating it edited together (an edit of
    # one without the other is a self-contradictory file, refused as invalid input: test_restated_*)
    "band changed inside": (lambda d: (d["binding"]["sensing"].update(band=0.5), d["sensing"].update(band=0.5)),
                            "not this model's certificate"),
    "model name changed": (lambda d: (d["binding"].update(model="other"), d.update(model="other")),
                           "not this model's certificate"),
    "formation switched": (_switch_formation, "not this model's certificate"),
    "gains x1.5": (_scale_gains(1.5), "gains: the model declares"),
    "gains +0.1 %": (_scale_gains(1.001), "gains: the model declares"),
    "margin doubled": (lambda d: d.update(margin=2 * d["margin"]), "margin:"),
    "verdict flipped": (lambda d: d.update(certified=False), "verdict:"),
}


@pytest.mark.parametrize("case", sorted(CONTENT))
def test_edited_files_are_refused(chain, written, case):
    edit, needle = CONTENT[case]
    data = copy.deepcopy(written)
    edit(data)
    if "binding" in case or "inside" in case or "model name" in case or "formation" in case:
        data["model_digest"] = _schema.sha256(data["binding"])
    plain = verify_certificate(chain, copy.deepcopy(data))
    assert not plain.agrees and plain.differences[0].startswith("digest:")
    v = verify_certificate(chain, _reseal(data))  # even with the digest recomputed
    assert not v.agrees and not v.certified
    assert any(needle in d for d in v.differences), v.differences


def test_model_digest_must_match_the_binding(chain, written):
    data = copy.deepcopy(written)
    data["binding"]["sensing"]["range"] = 9.0
    data["sensing"]["range"] = 9.0  # the restated range too (else: a self-contradictory file, exit 2)
    v = verify_certificate(chain, _reseal(data))
    assert any(d.startswith("model_digest:") for d in v.differences)


# -- against a changed model ----------------------------------------------------------------
def _with_formation(model, **kw):
    return replace(model, formations=(replace(model.formations[0], **kw),))


RELEVANT = {
    "distances": lambda m: _with_formation(m, distances=(1.1, 1.0)),
    "weights": lambda m: _with_formation(m, weights=(2.0, 1.0)),
    "sensing range": lambda m: replace(m, sensing=replace(m.sensing, range=m.sensing.range * 1.01)),
    "sensing band": lambda m: replace(m, sensing=replace(m.sensing, band=m.sensing.band / 2)),
    "model name": lambda m: replace(m, name="renamed"),
    "robots": lambda m: replace(m, team=replace(m.team, robots=4, initial=m.team.initial + ((3.0, 0.0),))),
    "declared gains": lambda m: _with_formation(m, pair_gains=tuple((i, k, 0.05) for i, k, _ in m.formations[0].pair_gains)),
}


@pytest.mark.parametrize("field", sorted(RELEVANT))
def test_a_certificate_is_refused_by_a_model_changed_in_a_relevant_field(chain, written, field):
    changed = RELEVANT[field](chain)
    v = verify_certificate(changed, copy.deepcopy(written))
    assert not v.agrees and not v.certified
    first = v.differences[0]
    assert first.startswith("not this model's certificate") or first.startswith("gains: the model declares"), first


def test_gain_bounds_bind_searched_certificates_only(chain):
    free = _with_formation(chain, pair_gains=())
    searched = json.loads(json.dumps(certify(free, formation="chain", level="band").to_json()))
    assert verify_certificate(free, copy.deepcopy(searched)).agrees
    rebound = replace(free, certify=replace(free.certify, gain_bounds=(0.1, 2.0)))
    v = verify_certificate(rebound, copy.deepcopy(searched))
    assert not v.agrees and "gain_bounds" in v.differences[0]


def test_an_irrelevant_change_keeps_the_certificate_valid(chain, written):
    moved = replace(chain, team=replace(chain.team, initial=((0.1, 0.0), (1.1, 0.2), (2.0, 0.5))))
    v = verify_certificate(moved, copy.deepcopy(written))
    # the initial state is not bound (the connectivity check, which reads it, is re-reported
    # for the model at hand, not compared)
    assert v.agrees and v.certified, v.differences


# -- the command line ------------------------------------------------------------------------
def test_cli_verdict_first_and_exit_codes(tmp_path, capsys, chain):
    out = tmp_path / "c.json"
    assert main(["certify", CHAIN, "--level", "band", "--json", str(out)]) == 0
    capsys.readouterr()
    assert main(["certify", "--verify", str(out), CHAIN]) == 0
    assert capsys.readouterr().out.startswith("VERIFIED:")
    data = json.loads(out.read_text())
    data["margin"] = data["margin"] * 1.5
    out.write_text(json.dumps(data))
    assert main(["certify", "--verify", str(out), CHAIN]) == 8  # the file does not agree (not 1: a verdict)
    text = capsys.readouterr().out
    assert text.startswith("NOT VERIFIED:") and "digest" in text.splitlines()[0]
    data["certified"] = "yes"
    out.write_text(json.dumps(data))
    assert main(["certify", "--verify", str(out), CHAIN]) == 2
    assert "certificate: certified:" in capsys.readouterr().err
