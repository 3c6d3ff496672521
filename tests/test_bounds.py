"""Bounds on counts and magnitudes, messages without Python reprs, short listings.

Each bound is checked before anything is built from the value (the robot count before a
named shape's points, the beam count before its angles), so the refusal is immediate;
each message names the field, the limit and why.
"""

from __future__ import annotations

import pytest

import hybridform as hf
from hybridform.model._validate import LIMITS

TEAM = """
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0, 0], [2, 0], [0, 2]]
"""
FORM = """
[formations.tri]
shape = "triangle"
"""


def problems(text):
    with pytest.raises(hf.ModelError) as exc:
        hf.loads(text, source="m.toml")
    return exc.value.problems


def test_huge_robot_count_with_a_named_shape_is_refused_before_building_it():
    text = TEAM.replace("robots = 3", "robots = 99999999999999999999") + FORM
    ps = problems(text)
    (p,) = [p for p in ps if p.field == "team.robots"]
    assert "limit of 100,000" in p.message and "99,999,999,999,999,999,999" in p.message


def test_huge_sensor_count_is_refused():
    text = TEAM + FORM + "[avoidance]\nsensors = 10000000\n"
    (p,) = problems(text)
    assert p.field == "avoidance.sensors" and "limit of 360" in p.message and "ray cast" in p.message


@pytest.mark.parametrize("edit, field", [
    (lambda t: t.replace("[2, 0]", "[1e300, 0]"), "team.initial[2][1]"),
    (lambda t: t + "gain = 1e20\n", "formations.tri.gain"),
    (lambda t: t + "[goal]\nposition = [1e300, 0]\n", "goal.position[1]"),
])
def test_magnitudes_are_bounded(edit, field):
    ps = problems(edit(TEAM + FORM))
    hits = [p for p in ps if p.field == field]
    assert hits, [str(p) for p in ps]
    assert "beyond the limit" in hits[0].message


def test_too_many_formations_is_one_problem():
    text = TEAM + "".join(f'[formations.f{m}]\nshape = "triangle"\nspacing = {1 + m / 1000}\n' for m in range(300))
    (p,) = problems(text)
    assert p.field == "formations" and "limit of 100" in p.message and "guard" in p.message


def test_check_output_of_many_formations_and_obstacles_is_short():
    """90 formations (8,010 guards) and 5,000 obstacles: the listing shows 20 of each."""
    forms = "".join(f'[formations.f{m}]\nshape = "triangle"\nspacing = {1 + m / 100}\n' for m in range(90))
    obs = "".join(f"[[obstacles]]\ncenter = [{100 + 3 * m}, 50]\nradius = 1\n" for m in range(5000))
    text = TEAM + forms + obs
    s = hf.model.summarise(hf.loads(text, source="m.toml")).text()
    assert "8,010 more" not in s and "7,990 more" in s and "4,980 more" in s
    assert len(s) < 50_000  # the full listing was ≈ 1 MB


def test_boolean_is_shown_as_toml_spells_it():
    ps = problems(TEAM.replace("robots = 3", "robots = true") + FORM)
    p = [p for p in ps if p.field == "team.robots"][0]
    assert "got true" in p.message and "True" not in p.message


def test_table_declared_twice_is_named_as_a_table():
    (p,) = problems(TEAM + FORM + TEAM)
    assert "[team]" in p.message and "('team',)" not in p.message and p.line is not None


def test_date_is_shown_as_a_date():
    ps = problems(TEAM + FORM + "[switching]\nhysteresis = 1979-05-27\n")
    (p,) = [p for p in ps if p.field == "switching.hysteresis"]
    assert "1979-05-27" in p.message and "datetime" not in p.message


def test_unknown_dynamics_is_one_problem():
    text = TEAM.replace('"single_integrator"', '"singel_integrator"').replace("[0, 0], [2, 0], [0, 2]",
                                                                            "[0, 0, 0], [2, 0, 0], [0, 2, 0]") + FORM
    (p,) = problems(text)
    assert p.field == "team.dynamics" and "single_integrator" in p.fix


def test_limits_say_why():
    for name, lim in LIMITS.items():
        assert lim.value > 0 and len(lim.why) > 40, name


def test_semantic_problems_carry_the_line_of_their_field():
    text = TEAM + FORM + "gain = -1.0\n"
    (p,) = problems(text)
    assert p.field == "formations.tri.gain" and p.line == text.splitlines().index("gain = -1.0") + 1
    assert "m.toml:" in str(p)
