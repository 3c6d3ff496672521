"""``hf.validate`` applies every rule a model file gets, with the same messages.

Each case builds the same bad model twice: in Python (``hf.Model``, ``hf.Team``, ...) and as
a TOML file in ``tmp_path``. Both must raise :class:`hybridform.ModelError` and list the same
problems — field, message (with the value) and fix — differing only in the source each
names: the file path, or ``<model>`` for a model built in Python.
"""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

import hybridform as hf

VALID = """
name = "t"
[team]
robots = 3
initial = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
[formations.triangle]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
"""

TEAM = hf.Team(robots=3, initial=((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)))
TRIANGLE = hf.Formation("triangle", ((0, 1), (0, 2), (1, 2)), (1.0, 1.0, 1.0))
MODEL = hf.Model("t", TEAM, (TRIANGLE,))


def _team(**kw):
    return dataclasses.replace(MODEL, team=dataclasses.replace(TEAM, **kw))


def _formation(**kw):
    return dataclasses.replace(MODEL, formations=(dataclasses.replace(TRIANGLE, **kw),))


def _with(**kw):
    return dataclasses.replace(MODEL, **kw)


def test_the_two_base_models_are_the_same_valid_model(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(VALID)
    assert dataclasses.replace(hf.load(path), source=None) == MODEL
    assert hf.validate(MODEL) is MODEL


# (id, edit of VALID (old, new), the same model built in Python, field, pattern in the message)
CASES = [
    ("negative-gain", ("[2, 3, 1.0]]", "[2, 3, 1.0]]\ngain = -0.1"), _formation(gain=-0.1),
     "formations.triangle.gain", "must be > 0, got -0.1"),
    ("negative-range", (None, "[sensing]\nrange = -2.0"), _with(sensing=hf.Sensing(range=-2.0)),
     "sensing.range", "must be > 0, got -2.0"),
    ("zero-range", (None, "[sensing]\nrange = 0.0"), _with(sensing=hf.Sensing(range=0.0)),
     "sensing.range", "must be > 0, got 0.0"),
    ("band-above-range", (None, "[sensing]\nrange = 1.0\nband = 1.5"), _with(sensing=hf.Sensing(range=1.0, band=1.5)),
     "sensing.band", "band 1.5 is not below the range 1.0"),
    ("robot-8-of-3", ("[2, 3, 1.0]]", "[2, 8, 1.0]]"), _formation(pairs=((0, 1), (0, 2), (1, 7))),
     "formations.triangle.distances[3][2]", "robot 8 is out of range"),
    ("robot-0", ("[2, 3, 1.0]]", "[0, 3, 1.0]]"), _formation(pairs=((0, 1), (0, 2), (-1, 2))),
     "formations.triangle.distances[3][1]", "robot 0 is out of range"),
    ("control-typo", ("robots = 3", "robots = 3\ncontrol = \"sampeld\""), _team(control="sampeld"),
     "team.control", "unknown value 'sampeld'"),
    ("nan-speed", ("robots = 3", "robots = 3\nspeed = nan"), _team(speed=math.nan),
     "team.speed", "nan is not a finite number"),
    ("inf-radius", ("robots = 3", "robots = 3\nradius = inf"), _team(radius=math.inf),
     "team.radius", "inf is not a finite number"),
    ("nan-distance", ("[2, 3, 1.0]]", "[2, 3, nan]]"), _formation(distances=(1.0, 1.0, math.nan)),
     "formations.triangle.distances[3][3]", "nan is not a finite number"),
    ("nan-initial", ("[1.0, 0.0, 0.0]", "[1.0, nan, 0.0]"),
     _team(initial=((0.0, 0.0, 0.0), (1.0, math.nan, 0.0), (0.0, 1.0, 0.0))),
     "team.initial[2][2]", "nan is not a finite number"),
    ("negative-radius", ("robots = 3", "robots = 3\nradius = -0.1"), _team(radius=-0.1), "team.radius", "must be ≥ 0"),
    ("negative-offset", ("robots = 3", "robots = 3\noffset = -0.1"), _team(offset=-0.1), "team.offset", "must be > 0"),
    ("negative-epsilon", ("robots = 3", "robots = 3\npaper_epsilon = -1.0"), _team(paper_epsilon=-1.0),
     "team.paper_epsilon", "must be ≥ 0"),
    ("four-rows", ("[0.0, 1.0, 0.0]]", "[0.0, 1.0, 0.0], [4.0, 4.0, 0.0]]"),
     _team(initial=TEAM.initial + ((4.0, 4.0, 0.0),)), "team.initial", "4 rows for 3 robots"),
    ("names-repeat", ("robots = 3", "robots = 3\nnames = [\"a\", \"a\", \"b\"]"), _team(names=("a", "a", "b")),
     "team.names", "names repeat"),
    ("zero-distance", ("[2, 3, 1.0]]", "[2, 3, 0.0]]"), _formation(distances=(1.0, 1.0, 0.0)),
     "formations.triangle.distances", "pair (2, 3) has distance 0.0"),
    ("self-pair", ("[2, 3, 1.0]]", "[2, 2, 1.0]]"), _formation(pairs=((0, 1), (0, 2), (1, 1))),
     "formations.triangle.distances[3]", "robot 2 paired with itself"),
    ("pair-twice", ("[2, 3, 1.0]]", "[2, 3, 1.0], [2, 1, 1.0]]"),
     _formation(pairs=((0, 1), (0, 2), (1, 2), (0, 1)), distances=(1.0,) * 4, weights=(1.0,) * 4),
     "formations.triangle.distances[4]", "pair (1, 2) given twice"),
    ("triangle-inequality", ("[2, 3, 1.0]]", "[2, 3, 3.0]]"), _formation(distances=(1.0, 1.0, 3.0)),
     "formations.triangle.distances", "cannot form a triangle"),
    ("negative-weight", ("[2, 3, 1.0]]", "[2, 3, 1.0]]\nweights = [[1, 2, -1.0]]"),
     _formation(weights=(-1.0, 1.0, 1.0)), "formations.triangle.weights", "pair (1, 2) has weight -1.0"),
    ("negative-pair-gain", ("[2, 3, 1.0]]", "[2, 3, 1.0]]\npair_gains = [[1, 2, -0.5]]"),
     _formation(pair_gains=((0, 1, -0.5),)), "formations.triangle.pair_gains[1]", "gain -0.5 is negative"),
    ("pair-gain-robot-8", ("[2, 3, 1.0]]", "[2, 3, 1.0]]\npair_gains = [[1, 8, 0.5]]"),
     _formation(pair_gains=((0, 7, 0.5),)), "formations.triangle.pair_gains[1][2]", "robot 8 is out of range"),
    ("pair-gain-unconstrained", ("[1, 3, 1.0], [2, 3, 1.0]]", "[2, 3, 1.0]]\npair_gains = [[1, 3, 0.5]]"),
     _formation(pairs=((0, 1), (1, 2)), distances=(1.0, 1.0), weights=(), pair_gains=((0, 2, 0.5),)),
     "formations.triangle.pair_gains[1]", "are not a constrained pair"),
    ("chatter-count", (None, "[switching]\nchatter_count = 1"), _with(switching=hf.Switching(chatter_count=1)),
     "switching.chatter_count", "must be ≥ 2, got 1"),
    ("negative-dwell", (None, "[switching]\nmin_dwell = -1.0"), _with(switching=hf.Switching(min_dwell=-1.0)),
     "switching.min_dwell", "must be ≥ 0"),
    ("rtol", (None, "[simulation]\nrtol = 1.0"), _with(simulation=hf.Simulation(rtol=1.0)),
     "simulation.rtol", "must lie in [1e-15, 0.1]"),
    ("t-final", (None, "[simulation]\nt_final = -3.0"), _with(simulation=hf.Simulation(t_final=-3.0)),
     "simulation.t_final", "must be > 0"),
    ("gain-bounds", (None, "[certify]\ngain_bounds = [1.0, 0.5]"),
     _with(certify=hf.CertifyOptions(gain_bounds=(1.0, 0.5))), "certify.gain_bounds", "0 ≤ low < high"),
    ("robot-gain-max", (None, "[certify]\nrobot_gain_max = [1.0, 0.01, 1.0]"),
     _with(certify=hf.CertifyOptions(robot_gain_max=(1.0, 0.01, 1.0))), "certify.robot_gain_max", "robot(s) [2]"),
    ("goal-position", (None, "[goal]\nposition = [1.0]"), _with(goal=hf.Goal(position=(1.0,))),
     "goal.position", "expected 2 numbers, got 1"),
    ("goal-stop-radius", (None, "[goal]\nposition = [5.0, 5.0]\nstop_radius = 0.0"),
     _with(goal=hf.Goal(position=(5.0, 5.0), stop_radius=0.0)), "goal.stop_radius", "must be > 0"),
    ("avoidance-rate", (None, "[avoidance]\nrate = -5.0"), _with(avoidance=hf.Avoidance(rate=-5.0)),
     "avoidance.rate", "must be > 0, got -5.0"),
    ("obstacle-radius", (None, "[[obstacles]]\ncenter = [5.0, 5.0]\nradius = -0.3"),
     _with(obstacles=(hf.Obstacle(center=(5.0, 5.0), radius=-0.3),)), "obstacles[1].radius", "must be > 0"),
    ("robot-overlap", ("[1.0, 0.0, 0.0]", "[0.1, 0.0, 0.0]"),
     _team(initial=((0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 1.0, 0.0))), "team.initial[2]", "robots 1 and 2 overlap"),
]


@pytest.mark.parametrize("edit, built, field, pattern", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_python_and_file_routes_give_the_same_problems(tmp_path, edit, built, field, pattern):
    old, new = edit
    if old is None:
        text = VALID + "\n" + new + "\n"
    else:
        assert old in VALID
        text = VALID.replace(old, new, 1)
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(hf.ModelError) as from_file:
        hf.load(path)
    with pytest.raises(hf.ModelError) as from_python:
        hf.validate(built)
    file_probs, py_probs = from_file.value.problems, from_python.value.problems
    hits = [p for p in py_probs if p.field == field]
    assert hits and pattern in hits[0].message, [str(p) for p in py_probs]
    assert hits[0].fix
    # Same field, value and fix, problem for problem; only the named source differs.
    assert [(p.field, p.message, p.fix) for p in file_probs] == [(p.field, p.message, p.fix) for p in py_probs]
    assert all(p.file == str(path) for p in file_probs) and all(p.file is None for p in py_probs)
    assert str(from_python.value).startswith(f"<model>: {field}: ") or f"\n<model>: {field}: " in str(from_python.value)
    # the file route adds the line of the field where the file shows it
    assert re.search(rf"{re.escape(str(path))}(:\d+)?: {re.escape(field)}: ", str(from_file.value))


def test_a_python_model_names_its_source_when_it_has_one():
    with pytest.raises(hf.ModelError) as info:
        hf.validate(dataclasses.replace(_team(radius=-1.0), source="fleet.py"))
    assert str(info.value) == "fleet.py: team.radius: must be ≥ 0, got -1.0; fix: give a non-negative value"


# Inconsistent lengths and indices that a file cannot express: a ModelError naming the field,
# never a KeyError, IndexError or TypeError.
INCONSISTENT = [
    ("fewer-distances", _formation(distances=(1.0, 1.0)), "formations.triangle.distances", "2 distances for 3 pairs"),
    ("more-distances", _formation(distances=(1.0,) * 4), "formations.triangle.distances", "4 distances for 3 pairs"),
    ("fewer-weights", _formation(weights=(1.0,)), "formations.triangle.weights", "1 weights for 3 pairs"),
    ("pair-of-three", _formation(pairs=((0, 1), (0, 2), (1, 2, 0))), "formations.triangle.distances[3]",
     "expected a pair (i, k)"),
    ("float-index", _formation(pairs=((0, 1), (0, 2.5), (1, 2))), "formations.triangle.distances[2][2]",
     "expected a robot index"),
    ("reversed-pair", _formation(pairs=((0, 1), (0, 2), (2, 1))), "formations.triangle.distances[3]",
     "not in increasing order"),
    ("no-pairs", _formation(pairs=(), distances=()), "formations.triangle.distances", "empty"),
    ("pair-gain-short", _formation(pair_gains=((0, 1),)), "formations.triangle.pair_gains[1]", "expected [i, k, γ_ik]"),
    ("shape-too-short", _formation(shape=((0.0, 0.0), (1.0, 0.0))), "formations.triangle.shape", "2 points for 3 robots"),
    ("shape-shared-point", _formation(shape=((0.0, 0.0), (0.0, 0.0), (0.0, 1.0))), "formations.triangle.shape",
     "share the point"),
    ("short-initial-row", _team(initial=((0.0, 0.0, 0.0), (1.0, 0.0), (0.0, 1.0, 0.0))), "team.initial[2]",
     "expected 3 numbers, got 2"),
    ("string-gain", _formation(gain="0.1"), "formations.triangle.gain", "expected a number"),
    ("law-typo", _team(law="papr"), "team.law", "unknown value 'papr'"),
    ("no-formations", _with(formations=()), "formations", "no formation declared"),
    ("zero-robots", _team(robots=0), "team.robots", "must be > 0"),
    ("unicycle-without-speed", _team(speed=None), "team.speed", "unicycles need a speed limit"),
    ("names-count", _team(names=("a", "b")), "team.names", "2 names for 3 robots"),
    ("formation-twice", _with(formations=(TRIANGLE, TRIANGLE)), "formations.triangle", "declared twice"),
    ("not-a-team", _with(team=None), "team", "expected a hybridform.Team"),
]


@pytest.mark.parametrize("model, field, pattern", [c[1:] for c in INCONSISTENT], ids=[c[0] for c in INCONSISTENT])
def test_inconsistent_python_models_raise_model_error(model, field, pattern):
    with pytest.raises(hf.ModelError) as info:
        hf.validate(model)
    hits = [p for p in info.value.problems if p.field == field]
    assert hits and pattern in hits[0].message and hits[0].fix, [str(p) for p in info.value.problems]


def test_not_a_model_at_all():
    with pytest.raises(hf.ModelError, match="expected a hybridform.Model"):
        hf.validate({"name": "t"})


def test_every_problem_at_once_in_python():
    model = dataclasses.replace(
        _formation(gain=-1.0, pairs=((0, 1), (0, 2), (1, 7))),
        team=dataclasses.replace(TEAM, radius=-0.1, control="sampeld"),
        sensing=hf.Sensing(range=1.0, band=1.5))
    with pytest.raises(hf.ModelError) as info:
        hf.validate(model)
    fields = [p.field for p in info.value.problems]
    assert fields == ["team.radius", "team.control", "formations.triangle.gain",
                      "formations.triangle.distances[3][2]", "sensing.band"]
