"""``hybridform report`` on the command line, with the simulator replaced by the synthetic run.

These pin the verb's wiring (arguments, exit codes, progress on stderr, the path on
stdout); the real simulator's end-to-end run is in test_report_e2e.py.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import synthetic

import hybridform
from hybridform.cli._program import main

MODEL = Path(__file__).resolve().parent.parent / "models" / "fig5_line_triangle.toml"


@pytest.fixture
def fake_simulate(monkeypatch):
    calls = []

    def simulate(model, *, t_final=None, progress=None):
        calls.append(t_final)
        return synthetic.run(model, t_final=t_final or 4.0)[1]

    synthetic.stand_in_simulator(monkeypatch, simulate)
    return calls


def test_report_verb_writes_a_report(fake_simulate, tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["report", str(MODEL), "--out", str(out), "--t-final", "3", "--no-png"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert captured.out.strip().splitlines()[-1] == str(out / "index.html")
    assert "[100%] done" in captured.err and "%] index.html" in captured.err
    assert fake_simulate == [3.0]
    data = json.loads((out / "events.json").read_text())
    assert data["model"] == "fig5-line-triangle"
    assert data["model_sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest()
    assert not list((out / "figures").glob("*.png"))


TRIANGLE = MODEL.parent / "triangle_limited_range.toml"
CHAIN = MODEL.parent / "chain3_limited_range.toml"


def _certificate_file(tmp_path, model_file, level, name):
    out = tmp_path / name
    assert main(["certify", str(model_file), "--level", level, "--json", str(out)]) in (0, 1)
    return out


def test_report_verb_with_certificate_file(tmp_path, capsys):  # the real simulator: the model has no goal
    band = _certificate_file(tmp_path, TRIANGLE, "band", "band.json")
    glob = _certificate_file(tmp_path, TRIANGLE, "global", "global.json")
    capsys.readouterr()
    rc = main(["report", str(TRIANGLE), "--out", str(tmp_path / "r"), "--certificate", str(band), "--quiet",
               "--no-png", "--t-final", "1"])
    captured = capsys.readouterr()
    assert rc == 0 and captured.err == ""
    stored = json.loads(band.read_text())
    verdict = "certified" if stored["certified"] else "not certified"
    assert f'id="cert-verdict-1">{verdict}<' in (tmp_path / "r" / "index.html").read_text()
    rc = main(["report", str(TRIANGLE), "--out", str(tmp_path / "r"), "--certificate", str(band), "--certificate",
               str(glob), "--quiet", "--no-png", "--t-final", "1"])
    assert rc == 0
    saved = json.loads((tmp_path / "r" / "certificate.json").read_text())
    assert [c["level"] for c in saved] == ["band", "global"]


def test_report_refuses_a_certificate_it_cannot_recheck(tmp_path, capsys):
    """Another model's certificate, or a hand-edited one, is never shown (exit 2, named)."""
    chain = _certificate_file(tmp_path, CHAIN, "band", "chain.json")
    band = _certificate_file(tmp_path, TRIANGLE, "band", "band.json")
    capsys.readouterr()
    rc = main(["report", str(TRIANGLE), "--out", str(tmp_path / "r1"), "--certificate", str(chain), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "not embedded: not this model's certificate" in err
    data = json.loads(band.read_text())
    data["margin"] = 0.5 if data["margin"] is None else data["margin"] * 2
    band.write_text(json.dumps(data))
    rc = main(["report", str(TRIANGLE), "--out", str(tmp_path / "r2"), "--certificate", str(band), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "not embedded: digest" in err
    bogus = tmp_path / "bogus.json"
    bogus.write_text(json.dumps({"certified": True, "method": "SOS (Putinar), Clarabel", "margin": 1e-3}))
    rc = main(["report", str(TRIANGLE), "--out", str(tmp_path / "r3"), "--certificate", str(bogus), "--quiet"])
    assert rc == 2 and "hybridform_certificate" in capsys.readouterr().err
    assert not any((tmp_path / d).exists() for d in ("r1", "r2", "r3"))


@pytest.mark.parametrize("args, message", [
    (["--certificate", "missing.json"], "no such certificate file"),
    (["--t-final", "-1"], "--t-final: must be a finite number of seconds > 0"),
    (["--t-final", "inf"], "--t-final: must be a finite number of seconds > 0"),
])
def test_report_verb_input_errors(fake_simulate, tmp_path, capsys, args, message):
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "r"), *args])
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


def test_report_verb_refuses_foreign_directory(fake_simulate, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("keep me")
    rc = main(["report", str(MODEL), "--out", str(tmp_path), "--quiet"])
    assert rc == 2
    assert "not a hybridform report" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "keep me"


def test_report_verb_checks_out_before_simulating(fake_simulate, tmp_path, capsys):
    target = tmp_path / "file.txt"
    target.write_text("keep me")
    rc = main(["report", str(MODEL), "--out", str(target), "--quiet"])
    assert rc == 2 and "exists and is not a directory" in capsys.readouterr().err
    assert fake_simulate == []  # nothing was simulated for an --out that cannot be written
    assert target.read_text() == "keep me"


def test_report_verb_certify(fake_simulate, monkeypatch, tmp_path, capsys):
    asked = []

    def certify(model, *, formation, level):
        asked.append((formation, level))
        return {"formation": formation, "level": level, "certified": level == "band"}

    monkeypatch.setattr(hybridform, "certify", certify, raising=False)
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "r"), "--no-png", "--quiet", "--certify", "band,global"])
    assert rc == 0, capsys.readouterr().err
    assert asked == [("triangle", "band"), ("triangle", "global"), ("line", "band"), ("line", "global")]
    saved = json.loads((tmp_path / "r" / "certificate.json").read_text())
    assert [c["certified"] for c in saved] == [True, False, True, False]
