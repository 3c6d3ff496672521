"""Reports never vouch for what they did not check.

``report --certificate`` re-checks every certificate against this model (another model's
certificate, or one whose stored numbers disagree with the re-check even when re-sealed, is
refused with exit 2 naming the mismatch); ``certify --verify`` prints its verdict first;
a diagnostic is labelled ``[info]``, ``[FAIL]`` only for a failed condition of a negative
verdict.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from hybridform.certification import _schema
from hybridform.cli import _certify_verb
from hybridform.cli._program import main

ROOT = Path(__file__).resolve().parents[1]
CHAIN = str(ROOT / "models" / "chain3_limited_range.toml")
FIG5 = str(ROOT / "models" / "fig5_line_triangle.toml")


@pytest.fixture(scope="module")
def cert_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cert") / "chain.json"
    assert main(["certify", CHAIN, "--level", "band", "--no-sos", "--json", str(path)]) == 0
    return path


def test_another_models_certificate_is_not_embedded(cert_file, tmp_path, capsys):
    code = main(["report", FIG5, "--out", str(tmp_path / "r"), "--certificate", str(cert_file), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "not embedded: not this model's certificate" in err and "'chain'" in err
    assert not (tmp_path / "r").exists()


def test_a_resealed_edited_margin_is_not_embedded(cert_file, tmp_path, capsys):
    data = json.loads(cert_file.read_text(encoding="utf-8"))
    data["margin"] = 5.0
    data.pop("digest")
    data["digest"] = _schema.sha256(data)  # sealed again: only the re-check can tell
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data), encoding="utf-8")
    code = main(["report", CHAIN, "--out", str(tmp_path / "r"), "--certificate", str(edited), "--quiet"])
    err = capsys.readouterr().err
    # the band margin carries an exact proof: a raised margin fails that proof, so the
    # re-check's verdict (or, for a float-only proof, its margin) is what disagrees
    assert code == 2 and "not embedded" in err
    assert "margin: the file says 5.0, the re-check gives" in err or "verdict: the file says certified=True, the re-check gives False" in err
    code = main(["certify", CHAIN, "--verify", str(edited)])
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    # 8: the file does not agree (an honest negative verdict would be 1)
    assert code == 8 and out.startswith("NOT VERIFIED: ") and ("margin" in first or "verdict" in first or "proof" in first), out
    assert "does not hold as written" in out and "certified at the band level with margin 0.96" in out, out


def _check(name, passed):
    return SimpleNamespace(name=name, passed=passed, value=None, detail="d")


def _cert(certified, checks):
    return SimpleNamespace(certified=certified, margin=0.5 if certified else None, formation="f",
                           level=SimpleNamespace(value="band", claim="c"), reason="r",
                           solver=SimpleNamespace(name="none", status="ok", time_s=0.0), gains_source="declared",
                           gains=(), checks=checks, counterexample=None, proof="")


def test_diagnostics_are_info_and_fail_only_in_a_negative_verdict(capsys):
    _certify_verb._print(_cert(True, [_check("interval_bnb", True), _check("lens_bounds", None),
                                      _check("connectivity_sublevel", False)]))
    out = capsys.readouterr().out
    assert "[ok] interval_bnb" in out and "[info] lens_bounds" in out and "[info] connectivity_sublevel" in out
    assert "[FAIL]" not in out and "[--]" not in out
    _certify_verb._print(_cert(False, [_check("interval_bnb", False), _check("lens_bounds", None)]))
    out = capsys.readouterr().out
    assert "[FAIL] interval_bnb" in out and "[info] lens_bounds" in out
