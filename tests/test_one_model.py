"""One model, one behaviour: a model built in Python is the model its file describes.

The Python twin of every bundled model passes the spec types only what the file states
(its keys, converted as the reader documents: 1-based robots to 0-based, degrees to
radians) and leaves everything the file omits to the dataclasses' own defaults. If the
Python defaults are the file defaults — ``Team.speed`` (1.0 for unicycles, no saturation
for single integrators), the 16 default beam angles, every other default — the twin equals
the loaded model field by field (floats compared exactly) and simulates to the same events,
bit for bit.

Also: coercion of enum spellings in every spec type, validation at the door of
``hybridform.simulate``/``sweep``/``certify`` (once per model object) and
:meth:`Model.replace`, which validates.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

import hybridform as hf
from hybridform.model import _door

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted((ROOT / "models").glob("*.toml"))
BIG = {"passage200_unicycles.toml", "rally1000_spacings.toml"}  # simulated in the slow run only


def _given(obj, table: dict, keys) -> dict:
    return {k: getattr(obj, k) for k in keys if k in table}


def python_twin(path: Path) -> hf.Model:
    """The model of ``path`` built from Python, with only what the file states."""
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    m = hf.load(path)
    t = raw["team"]
    team = hf.Team(robots=m.team.robots, initial=m.team.initial,
                   **_given(m.team, t, ("dynamics", "law", "offset", "speed", "heading_gain", "radius",
                                        "paper_epsilon", "control", "names")))
    forms = []
    for f in m.formations:
        ft = raw["formations"][f.name]
        forms.append(hf.Formation(f.name, pairs=f.pairs, distances=f.distances, shape=f.shape, edges=f.edges,
                                  **_given(f, ft, ("weights", "gain", "cost_scale", "cost_offset", "pair_gains"))))
    parts = {}
    if "goal" in raw:
        parts["goal"] = hf.Goal(position=m.goal.position,
                                **_given(m.goal, raw["goal"], ("gain", "stop_radius", "smoothing", "target")))
    if "avoidance" in raw:
        a = raw["avoidance"]
        kw = _given(m.avoidance, a, ("gain", "safety_distance", "rate"))
        if "angles_deg" in a or a.get("sensors", 16) != 16:  # 16 beams is the Python default
            kw["angles"] = m.avoidance.angles
        parts["avoidance"] = hf.Avoidance(**kw)
    if "sensing" in raw:
        parts["sensing"] = hf.Sensing(range=m.sensing.range, **_given(m.sensing, raw["sensing"], ("band", "rate")))
    for section, cls, keys in (("switching", hf.Switching, ("hysteresis", "min_dwell", "chatter_window",
                                                           "chatter_count", "sliding", "scope", "local_cost")),
                               ("simulation", hf.Simulation, ("t_final", "rtol", "atol", "max_steps", "max_events")),
                               ("certify", hf.CertifyOptions, ("gain_bounds", "robot_gain_max"))):
        if section in raw:
            parts[section] = cls(**_given(getattr(m, section), raw[section], keys))
    return hf.Model(name=m.name, team=team, formations=tuple(forms),
                    obstacles=tuple(hf.Obstacle(o.center, o.radius) for o in m.obstacles), **parts)


@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.stem)
def test_python_twin_equals_the_file(path):
    twin = python_twin(path)
    loaded = dataclasses.replace(hf.load(path), source=None)
    for f in dataclasses.fields(loaded):  # field by field first, for a message naming the field
        assert getattr(twin, f.name) == getattr(loaded, f.name), f.name
    assert twin == loaded


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.name in BIG else p for p in MODELS],
                         ids=lambda p: p.stem)
def test_python_twin_simulates_to_the_same_events_bit_for_bit(path):
    a = hf.simulate(hf.load(path))
    b = hf.simulate(python_twin(path))
    assert a.termination == b.termination
    assert [(e.t, e.source, e.target, e.robot, e.positions) for e in a.events] == \
        [(e.t, e.source, e.target, e.robot, e.positions) for e in b.events]
    assert (a.t == b.t).all() and (a.states == b.states).all()


def test_defaults_are_the_file_defaults():
    """The cases that differed: a single-integrator team is unsaturated, a unicycle team
    saturates at 1 m/s; the default ring is the file's `sensors = 16`, bit for bit."""
    pair = '[formations.a]\ndistances = [[1, 2, 1.0]]\n'
    si = hf.loads('[team]\nrobots = 2\ndynamics = "single_integrator"\ninitial = [[0, 0], [1, 0]]\n' + pair
                  + '[avoidance]\n')
    uni = hf.loads('[team]\nrobots = 2\ninitial = [[0, 0, 0], [1, 0, 0]]\n' + pair)
    assert hf.Team(robots=2, initial=[[0, 0], [1, 0]], dynamics="single_integrator").speed is None
    assert si.team.speed is None
    assert hf.Team(robots=2, initial=[[0, 0, 0], [1, 0, 0]]).speed == 1.0 == uni.team.speed
    assert hf.Avoidance().angles == si.avoidance.angles  # exact tuple equality of the 16 floats


def test_enum_spellings_are_coerced_in_every_spec_type():
    assert hf.Goal((1.0, 2.0), target="centroid").target is hf.GoalTarget.CENTROID
    sw = hf.Switching(scope="robot", local_cost="sensed", sliding="filippov")
    assert (sw.scope, sw.local_cost, sw.sliding) == (hf.model.Scope.ROBOT, hf.model.LocalCost.SENSED,
                                                     hf.model.Sliding.FILIPPOV)
    t = hf.Team(robots=1, initial=[[0, 0, 0]], dynamics="unicycle", law="paper")
    assert (t.dynamics, t.law) == (hf.Dynamics.UNICYCLE, hf.InputLaw.PAPER)


def _bad_gain(model):
    f = model.formations[0]
    return dataclasses.replace(model, formations=(dataclasses.replace(f, gain=-0.3),) + model.formations[1:])


def test_simulate_sweep_and_certify_validate_at_the_door():
    model = hf.load(ROOT / "models" / "fig5_line_triangle.toml")
    bad = _bad_gain(model)
    for call in (lambda: hf.simulate(bad, t_final=0.1), lambda: hf.sweep(bad, seeds=[0], t_final=0.1),
                 lambda: hf.certify(bad, formation=bad.formations[0].name, level="pointwise")):
        with pytest.raises(hf.ModelError) as err:
            call()
        assert "formations.triangle.gain: must be > 0, got -0.3" in str(err.value)


def test_validation_happens_once_per_model_object(monkeypatch):
    model = hf.load(ROOT / "models" / "fig1_triangle.toml").replace(simulation__t_final=0.2)
    calls = []
    real = _door.validate
    monkeypatch.setattr(_door, "validate", lambda m: calls.append(1) or real(m))
    fresh = dataclasses.replace(model, name="fresh")  # a new object: not validated yet
    for _ in range(3):
        hf.simulate(fresh)
    assert calls == [1]


def test_model_replace_validates_and_changes_nested_fields():
    model = hf.load(ROOT / "models" / "fig5_line_triangle.toml")
    with pytest.raises(hf.ModelError, match="gain: must be > 0, got -0.3"):
        model.replace(formation__triangle__gain=-0.3)
    changed = model.replace(team__speed=0.5, formation__line__gain=0.2, switching__hysteresis=0.05)
    assert changed.team.speed == 0.5 and changed.formation("line").gain == 0.2
    assert changed.switching.hysteresis == 0.05 and changed.formation("triangle") == model.formation("triangle")
    with pytest.raises(KeyError, match="unknown field 'tema'"):
        model.replace(tema=None)
    with pytest.raises(KeyError, match="no formation 'wedge'"):
        model.replace(formation__wedge__gain=0.2)


def test_the_checked_entry_points_pickle_by_reference():
    """hf.simulate etc. go to process pools and dask workers: pickling them must work and
    give back the same (validating) function."""
    import pickle

    for f in (hf.simulate, hf.sweep, hf.certify):
        assert pickle.loads(pickle.dumps(f)) is f
