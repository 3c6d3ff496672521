"""``hybridform simulate``: JSON schema (the fields README's "simulate --json" lists), exit codes, atomic output."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

import hybridform as hf
from hybridform.cli._program import main

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

TWO = """
name = "two"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [0.5, 0.0]]
[formations.a]
distances = [[1, 2, 1.0]]
cost_offset = 24.0
[formations.b]
distances = [[1, 2, 2.0]]
[simulation]
t_final = 1.0
"""


def _check_schema(doc: dict, model: hf.Model):
    """The documented fields (termination, events with t/from/to, samples) plus the ones reports rely on."""
    assert isinstance(doc["termination"], str) and doc["termination"] in {t.key for t in hf.Termination}
    assert isinstance(doc["events"], list)
    for e in doc["events"]:
        assert isinstance(e["t"], float) and math.isfinite(e["t"])
        assert e["from"] in model.formation_names and e["to"] in model.formation_names and e["from"] != e["to"]
        assert len(e["costs"]) == len(model.formations)
        assert len(e["positions"]) == model.team.robots
        assert e["guard_rate"] is None or isinstance(e["guard_rate"], float)
    s = doc["samples"]
    T = len(s["t"])
    assert len(s["mode"]) == len(s["states"]) == len(s["points"]) == len(s["costs"]) == T
    assert all(len(row) == model.team.robots for row in s["states"])


def test_cli_simulate_writes_schema_json(tmp_path, capsys):
    path = tmp_path / "two.toml"
    path.write_text(TWO)
    out = tmp_path / "out.json"
    assert main(["simulate", str(path), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    model = hf.load(path)
    _check_schema(doc, model)
    # the closed-form switch of tests/test_simulate.py: t* = ln 3 / 3.2
    assert [(e["from"], e["to"]) for e in doc["events"]] == [("a", "b")]
    assert abs(doc["events"][0]["t"] - math.log(3) / 3.2) < 1e-9
    assert doc["termination"] == "final_time"
    assert "a -> b" in capsys.readouterr().out
    assert not list(tmp_path.glob(".hybridform-*"))  # no temporary left behind


def test_cli_t_final_and_no_samples(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(TWO)
    out = tmp_path / "o.json"
    assert main(["simulate", str(path), "--t-final", "0.2", "--json", str(out), "--no-samples"]) == 0
    doc = json.loads(out.read_text())
    assert doc["events"] == [] and doc["t_end"] == pytest.approx(0.2) and "samples" not in doc


@pytest.mark.parametrize("args, needle", [
    (["simulate", "missing.toml"], "no such file"),
    (["simulate", "{model}", "--t-final", "-3"], "--t-final"),
    (["simulate", "{model}", "--t-final", "nan"], "--t-final"),
    (["simulate", "{model}", "--json", "/nonexistent-dir/x.json"], "does not exist"),
    (["simulate", "{bad}"], "team.robots"),
])
def test_cli_invalid_input_exits_2_with_one_message(tmp_path, capsys, args, needle):
    good = tmp_path / "two.toml"
    good.write_text(TWO)
    bad = tmp_path / "bad.toml"
    bad.write_text(TWO.replace("robots = 2", "robots = 0"))
    argv = [a.format(model=good, bad=bad) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


@pytest.mark.slow  # a subprocess: pays the model build (and, on a fresh machine, gcc) again
def test_console_entry_point_fig5(tmp_path):
    """The bundled Fig. 5 model end to end through ``python -m hybridform``."""
    out = tmp_path / "fig5.json"
    proc = subprocess.run([sys.executable, "-m", "hybridform", "simulate", str(FIG5), "--json", str(out)],
                          capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    _check_schema(doc, hf.load(FIG5))
    assert len(doc["events"]) >= 2  # the Fig. 5 story: triangle → line → triangle
    assert doc["events"][0]["from"] == "triangle" and doc["events"][0]["to"] == "line"
    assert doc["events"][1]["to"] == "triangle"


def test_progress_line_on_long_runs(capsys):
    from hybridform.cli._common import SimulationProgress

    p = SimulationProgress(after=0.0, every=0.0)  # "long" from the start, every call shown
    p(0.0, 3.0)
    p(1.5, 3.0)
    p.done()
    err = capsys.readouterr().err
    assert "t =    1.50 / 3 s" in err and "50.0 %" in err
    q = SimulationProgress(after=60.0)  # a short run prints nothing
    q(1.5, 3.0)
    q.done()
    assert capsys.readouterr().err == ""


def test_cli_checks_the_json_path_before_simulating(tmp_path, capsys, monkeypatch):
    """A bad --json path fails at once: the simulator is never called."""
    called = []
    monkeypatch.setattr(sys.modules["hybridform.cli._simulate_verb"], "simulate", lambda *a, **k: called.append(1))
    model = ROOT / "models" / "fig1_triangle.toml"
    for bad in (tmp_path / "missing" / "x.json", tmp_path):
        assert main(["simulate", str(model), "--json", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "is a directory" in err
    assert called == []


def test_cli_simulate_with_report(tmp_path, capsys):
    """`simulate MODEL --report DIR` writes the same report as the report verb, from the
    run it just printed (one event-table row per printed switch)."""
    out = tmp_path / "rep"
    assert main(["simulate", str(ROOT / "models" / "fig5_line_triangle.toml"), "--report", str(out)]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if " -> " in line]
    events = json.loads((out / "events.json").read_text())["events"]
    assert len(events) == len(printed) == 2
    assert (out / "index.html").is_file() and (out / "report.md").is_file()
