"""Model files: every validation error class, all-at-once reporting, and the CLI.

Each bad file is a minimal change of a valid one, so a message that appears can only
come from that change.
"""

from __future__ import annotations

import glob
import os
import re
import subprocess
import sys

import pytest

import hybridform as hf
from hybridform.cli._program import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = sorted(glob.glob(os.path.join(ROOT, "models", "*.toml")))

VALID = """
name = "t"
[team]
robots = 3
initial = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
[formations.triangle]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
"""


def _problems(text, source="m.toml"):
    with pytest.raises(hf.ModelError) as info:
        hf.loads(text, source=source)
    return info.value.problems


def test_valid_minimal_model_and_defaults():
    m = hf.loads(VALID, source="m.toml")
    assert m.team.robots == 3 and m.formations[0].pairs == ((0, 1), (0, 2), (1, 2))
    assert m.formations[0].weights == (1.0, 1.0, 1.0)
    assert m.team.law is hf.InputLaw.OFFSET and m.team.dynamics is hf.Dynamics.UNICYCLE


@pytest.mark.parametrize("path", MODELS, ids=os.path.basename)
def test_bundled_models_load_and_check(path, capsys):
    assert main(["check", path]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith("valid")


def test_syntax_error_names_line():
    (p,) = _problems(VALID + "\n[goal\nposition = [1, 2]\n")
    assert p.line is not None and p.line >= 9
    assert "TOML syntax error" in str(p) and "m.toml:" in str(p)


@pytest.mark.parametrize(
    "edit, field, pattern",
    [
        (("robots = 3", "robots = 3\nrobts = 2"), "team.robts", "did you mean 'robots'"),
        (("robots = 3", "robots = \"three\""), "team.robots", "expected an integer"),
        (("robots = 3", "robots = 3\nradius = -0.1"), "team.radius", "must be ≥ 0"),
        (("robots = 3", "robots = 3\noffset = -0.1"), "team.offset", "must be > 0"),
        (("robots = 3", "robots = 3\nspeed = nan"), "team.speed", "not a finite number"),
        (("robots = 3", "robots = 3\nspeed = inf"), "team.speed", "not a finite number"),
        (("robots = 3", "robots = 3\nlaw = \"papr\""), "team.law", "did you mean 'paper'"),
        (("[1.0, 0.0, 0.0]", "[1.0, 0.0, 0.0, 4.0]"), "team.initial[2]", "expected 2 or 3 numbers"),
        (("[0.0, 1.0, 0.0]]", "[0.0, 1.0, 0.0], [4.0, 4.0]]"), "team.initial", "4 rows for 3 robots"),
        (("[2, 3, 1.0]]", "[2, 4, 1.0]]"), "formations.triangle.distances[3][2]", "robot 4 is out of range"),
        (("[2, 3, 1.0]]", "[2, 3, 1.0], [2, 1, 1.0]]"), "formations.triangle.distances[4]", "given twice"),
        (("[2, 3, 1.0]]", "[2, 3, 0.0]]"), "formations.triangle.distances", "distance 0.0"),
        (("[2, 3, 1.0]]", "[2, 2, 1.0]]"), "formations.triangle.distances[3]", "paired with itself"),
        (("[2, 3, 1.0]]", "[2, 3, 3.0]]"), "formations.triangle.distances", "cannot form a triangle"),
        (("distances", "distance"), "formations.triangle.distance", "did you mean 'distances'"),
        (("distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]", "shape = \"trinagle\""),
         "formations.triangle.shape", "did you mean 'triangle'"),
        (("distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]", "shape = [[0, 0], [1, 0]]"),
         "formations.triangle.shape", "2 points for 3 robots"),
        (("[2, 3, 1.0]]", "[2, 3, 1.0]]\nweights = [[1, 2, -1.0]]"), "formations.triangle.weights", "τ must be ≥ 0"),
        (("[2, 3, 1.0]]", "[2, 3, 1.0]]\ngain = 0"), "formations.triangle.gain", "must be > 0"),
        (("[2, 3, 1.0]]", "[2, 3, 1.0]]\npair_gains = [[1, 2, -0.5]]"), "formations.triangle.pair_gains[1]",
         "negative"),
    ],
)
def test_each_error_names_file_field_value_and_fix(edit, field, pattern):
    old, new = edit
    assert old in VALID
    probs = _problems(VALID.replace(old, new, 1))
    hits = [p for p in probs if p.field == field]
    assert hits, f"no problem for {field}; got {[str(p) for p in probs]}"
    text = str(hits[0])
    assert pattern in text
    # the file, then the line of the field when the file shows it
    assert re.match(r"m\.toml(:\d+)?: ", text) and "; fix: " in text


def test_missing_tables_and_empty_formations():
    probs = _problems('name = "x"\n')
    fields = {p.field for p in probs}
    assert {"team", "formations"} <= fields
    probs = _problems(VALID.split("[formations")[0] + "[formations]\n")
    assert any("no formation declared" in str(p) for p in probs)


def test_all_problems_reported_at_once():
    bad = (VALID.replace("robots = 3", "robots = 3\nradius = -1\ncolour = 1")
           .replace("[2, 3, 1.0]]", "[2, 5, 1.0]]") + "\n[goal]\nposition = [1.0]\n")
    probs = _problems(bad)
    fields = [p.field for p in probs]
    assert "team.radius" in fields and "team.colour" in fields
    assert "formations.triangle.distances[3][2]" in fields and "goal.position" in fields


def test_non_planar_distance_set_is_rejected():
    text = """
[team]
robots = 4
initial = [[0, 0], [2, 0], [0, 2], [2, 2]]
[formations.tetra]
distances = [[1, 2, 1.0], [1, 3, 1.0], [1, 4, 1.0], [2, 3, 1.0], [2, 4, 1.0], [3, 4, 1.0]]
"""
    (p,) = _problems(text)
    # every position is forced by the distances (complete graph), so the failed
    # trilateration is a proof, said as such
    assert "cannot be realised in the plane" in p.message and "force every position" in p.message


def test_overlaps_with_obstacles_and_robots():
    text = VALID.replace("[1.0, 0.0, 0.0]", "[0.1, 0.0, 0.0]") + """
[[obstacles]]
center = [0.0, 1.1]
radius = 0.3
"""
    probs = _problems(text)
    msgs = " | ".join(str(p) for p in probs)
    assert "robots 1 and 2 overlap" in msgs
    assert "robot 3 at (0.0, 1.0) overlaps obstacle 1" in msgs


def test_sensing_band_must_fit_in_range():
    probs = _problems(VALID + "\n[sensing]\nrange = 1.0\nband = 1.5\n")
    assert any(p.field == "sensing.band" for p in probs)


def test_sonar_presets_and_angles():
    m = hf.loads(VALID + '\n[avoidance]\nsensors = "pioneer8"\n')
    assert len(m.avoidance.angles) == 8
    m = hf.loads(VALID + "\n[avoidance]\nangles_deg = [0, 90, 180]\nrate = \"continuous\"\n")
    assert m.avoidance.rate is None and len(m.avoidance.angles) == 3
    probs = _problems(VALID + '\n[avoidance]\nsensors = "ring9"\n')
    assert probs[0].field == "avoidance.sensors"


def test_missing_file_and_directory():
    with pytest.raises(hf.ModelError, match="no such file"):
        hf.load("/nonexistent/model.toml")
    with pytest.raises(hf.ModelError, match="is a directory"):
        hf.load(ROOT)


def test_models_built_in_python_are_validated_by_the_same_rules():
    team = hf.Team(robots=3, initial=((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)))
    f = hf.Formation("t", ((0, 1), (0, 2), (1, 2)), (1.0, 1.0, 3.0))
    with pytest.raises(hf.ModelError, match="cannot form a triangle"):
        hf.validate(hf.Model("py", team, (f,)))


def test_cli_exit_codes_and_one_line_messages(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(VALID.replace("robots = 3", "robots = 3\nradius = -1"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "team.radius" in err[0] and str(bad) in err[0] and "Traceback" not in err[0]
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
    with pytest.raises(SystemExit) as info:
        main(["frobnicate"])
    assert info.value.code == 2


def test_python_dash_m_entry_point(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[team\n")
    proc = subprocess.run([sys.executable, "-m", "hybridform", "check", str(bad)],
                          capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": ROOT})
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "TOML syntax error" in proc.stderr
