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

    monkeypatch.setattr(hybridform, "simulate", simulate, raising=False)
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


def test_report_verb_with_certificate_file(fake_simulate, tmp_path, capsys):
    cert = tmp_path / "cert.json"
    cert.write_text(json.dumps({"certified": True, "method": "SOS (Putinar), Clarabel", "margin": 1e-3}))
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "r"), "--certificate", str(cert), "--quiet", "--no-png"])
    captured = capsys.readouterr()
    assert rc == 0 and captured.err == ""
    assert 'id="cert-verdict-1">certified' in (tmp_path / "r" / "index.html").read_text()
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"formation": "line", "level": "band", "certified": False}))
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "r"), "--certificate", str(cert), "--certificate",
               str(other), "--quiet", "--no-png"])
    assert rc == 0
    saved = json.loads((tmp_path / "r" / "certificate.json").read_text())
    assert [c["certified"] for c in saved] == [True, False]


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
