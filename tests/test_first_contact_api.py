"""The Python API works as the README shows.

Symbolic ports take array-likes and return numpy/float (references: the closed-form pair
sum for ``V``, central differences for ``grad``); constructors coerce lists and spellings,
so a model built in Python simulates; a saved run reads back (``Trajectory.from_json``)
and exports a tidy table; ``hf.sweep`` reports progress; the report's parameter table is
written with 1-based robots; the package ships ``py.typed``.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import hybridform as hf
from hybridform import symbolic
from hybridform.reporting._provenance import parameters

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"
X = [[0, 0], [1, 0], [0, 1]]


@pytest.fixture(scope="module")
def fig5():
    return hf.load(FIG5)


def _closed_form_v(f, x) -> float:
    x = np.asarray(x, float)
    return sum(2.0 * tau * (float(np.sum((x[i] - x[k]) ** 2)) - d * d) ** 2
               for (i, k), d, tau in zip(f.pairs, f.distances, f.weights))


def test_ports_take_lists_and_return_numpy(fig5):
    sm = symbolic.build(fig5)
    v = sm["triangle"].V(X)
    assert isinstance(v, float)
    # reference: W_e = 2 τ (‖x_i − x_k‖² − Δ²)² summed by hand; equal up to rounding
    assert v == pytest.approx(_closed_form_v(fig5.formation("triangle"), X), rel=1e-12)
    g = sm["triangle"].grad(((0, 0), (1, 0), (0, 1)))
    assert isinstance(g, np.ndarray) and g.shape == (3, 2)
    h = 1e-6  # central differences: error O(h²) · |V'''| ≈ 1e-11 for these quartics, well under 1e-6
    x0 = np.asarray(X, float)
    for i in range(3):
        for c in range(2):
            e = np.zeros((3, 2))
            e[i, c] = h
            fd = (_closed_form_v(fig5.formation("triangle"), x0 + e) - _closed_form_v(fig5.formation("triangle"),
                                                                                       x0 - e)) / (2 * h)
            assert g[i, c] == pytest.approx(fd, abs=1e-6)
    costs, guards = sm.costs(np.asarray(X)), sm.guards(X)
    assert costs.shape == (2,) and guards.shape == (2, 2)
    assert guards[0, 1] == pytest.approx(costs[1] - costs[0], rel=1e-12)
    assert isinstance(sm.guard(0, 1)(X), float)
    assert sm["triangle"].V_local(X, 2.0).shape == (3,)


def test_ports_stay_symbolic_for_symbols_and_name_bad_shapes(fig5):
    sm = symbolic.build(fig5)
    assert isinstance(sm["triangle"].V(ca.SX.sym("x", 3, 2)), ca.SX)
    assert sm["triangle"].V.name_in() == ["x"] and isinstance(sm["triangle"].V.function, ca.Function)
    with pytest.raises(ValueError, match=r"input 'x' must have shape \(3, 2\), got \(2,\)"):
        sm["triangle"].V([0, 1])
    with pytest.raises(TypeError, match="must be numbers"):
        sm["triangle"].V([["a", "b"]] * 3)


def test_a_model_built_from_lists_and_strings_simulates():
    team = hf.Team(robots=2, initial=[[0.0, 0.0], [1.0, 0.0]], dynamics="single_integrator", names=["a", "b"])
    assert team.dynamics is hf.Dynamics.SINGLE_INTEGRATOR and team.initial == ((0.0, 0.0), (1.0, 0.0))
    f = hf.Formation("pair", [[0, 1]], np.array([1.5]))
    model = hf.Model("py", team, [f], obstacles=[hf.Obstacle([3.0, 3.0], 0.2)],
                     switching=hf.Switching(sliding="stop"))
    assert isinstance(model.formations, tuple) and model.formations[0].pairs == ((0, 1),)
    assert model.formations[0].distances == (1.5,) and type(model.formations[0].distances[0]) is float
    hash(model)  # frozen all the way down: hashable (the simulator keys caches on it)
    hf.validate(model)
    traj = hf.simulate(model, t_final=0.5)
    assert traj.termination.key == "final_time"


def test_an_unknown_spelling_is_a_model_error():
    team = hf.Team(robots=2, initial=[[0.0, 0.0], [1.0, 0.0]], dynamics="bicycle")
    model = hf.Model("py", team, [hf.Formation("pair", [[0, 1]], [1.5])])
    with pytest.raises(hf.ModelError, match="team.dynamics"):
        hf.validate(model)


def test_trajectory_round_trips_through_json(fig5, tmp_path):
    traj = hf.simulate(fig5, t_final=6.0)
    assert traj.events  # the first switch is at ≈ 4.04 s
    back = hf.Trajectory.from_json(traj.to_json())
    for name in ("t", "states", "points", "modes", "costs"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))  # JSON floats round-trip exactly
    assert back.termination is traj.termination and back.mode_names == traj.mode_names
    assert [(e.t, e.source_index, e.target_index, e.costs, e.positions, e.cause) for e in back.events] == \
        [(e.t, e.source_index, e.target_index, e.costs, e.positions, e.cause) for e in traj.events]
    assert back.to_json() == traj.to_json()
    with pytest.raises(ValueError, match="without its samples"):
        hf.Trajectory.from_json(traj.to_json(samples=False))
    with pytest.raises(ValueError, match="not a saved trajectory"):
        hf.Trajectory.from_json(json.dumps({"x": 1}))
    # a saved run is re-reported without simulating
    report = hf.write_report(fig5, back, tmp_path / "rep", figure_formats=("svg",))
    events = json.loads((tmp_path / "rep" / "events.json").read_text(encoding="utf-8"))
    assert report.is_file() and [e["t"] for e in events["events"]] == [e.t for e in traj.events]



def test_a_robot_scope_run_round_trips_through_json():
    """Robot scope adds per-robot modes and costs, the switching robot of every event,
    disagreement intervals and (continuous sensing) range events: all of them read back.
    Reference: the run itself (JSON floats round-trip exactly), and its own JSON text."""
    model = hf.load(ROOT / "models" / "fig5_decentralised.toml")
    traj = hf.simulate(model, t_final=8.0)
    assert traj.scope == "robot" and traj.disagreements and any(e.robot is not None for e in traj.events)
    back = hf.Trajectory.from_json(traj.to_json())
    np.testing.assert_array_equal(back.robot_modes, traj.robot_modes)
    np.testing.assert_array_equal(back.robot_costs, traj.robot_costs)
    assert [e.robot for e in back.events] == [e.robot for e in traj.events]
    assert back.disagreements == traj.disagreements and back.range_events == traj.range_events
    assert back.disconnected == traj.disconnected
    assert back.to_json() == traj.to_json()

def test_to_records_is_a_tidy_table(fig5):
    traj = hf.simulate(fig5, t_final=1.0)
    rows = traj.to_records()
    T, N = traj.states.shape[:2]
    assert len(rows) == T * N
    k, i = T // 2, 2
    r = rows[k * N + i]
    assert r["sample"] == k and r["robot"] == i and r["mode"] == traj.mode_names[traj.modes[k]]
    assert (r["x"], r["y"], r["theta"]) == tuple(traj.states[k, i])
    assert (r["point_x"], r["point_y"]) == tuple(traj.points[k, i])
    pd = pytest.importorskip("pandas", reason="pandas is the optional extra hybridform[dataframe]")
    df = traj.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == T * N
    assert df.loc[k * N + i, "x"] == traj.states[k, i, 0]


def test_sweep_and_certify_take_progress(fig5):
    seen = []
    res = hf.sweep(fig5, [0, 1], t_final=0.2, progress=lambda done, total: seen.append((done, total)))
    assert len(res) == 2 and seen == [(1, 2), (2, 2)]
    assert "progress" in inspect.signature(hf.certify).parameters
    stages = []
    chain = hf.load(ROOT / "models" / "chain3_limited_range.toml")
    hf.certify(chain, formation="chain", level="pointwise", progress=lambda *a: stages.append(a))
    assert stages


def test_report_parameters_use_file_numbering(fig5):
    params = dict(parameters(fig5))
    tri = fig5.formation("triangle")
    assert json.loads(params["formations.triangle.pairs"]) == [[i + 1, k + 1] for i, k in tri.pairs]
    assert min(min(p) for p in json.loads(params["formations.triangle.pairs"])) == 1


def test_package_ships_py_typed():
    assert (ROOT / "hybridform" / "py.typed").is_file()
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "py.typed" in data["tool"]["setuptools"]["package-data"]["hybridform"]


def test_readme_states_zero_based_robots_in_python():
    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    assert "Robots are numbered **from 0** in Python" in text
    assert 'sm["triangle"].V([[0, 0], [1, 0], [0, 1]])' in text


def test_certify_defaults_to_the_only_formation_like_the_cli(tmp_path):
    import hybridform as hf

    chain = hf.load(ROOT / "models" / "chain3_limited_range.toml")
    cert = hf.certify(chain, level="pointwise")
    assert cert.formation == chain.formations[0].name == "chain"
    two = hf.load(ROOT / "models" / "fig5_line_triangle.toml")
    with pytest.raises(hf.CertificationError, match=r"2 formations; choose one with formation= \('triangle', 'line'\)"):
        hf.certify(two, level="pointwise")
    # the signature says so too (help(), IDEs), for the facade and the stage alike
    import inspect

    from hybridform.certification import certify as stage_certify
    for f in (hf.certify, stage_certify):
        assert inspect.signature(f).parameters["formation"].default is None
    assert stage_certify(chain, level="pointwise").formation == "chain"


def test_trajectory_from_json_takes_a_path_and_reprs_are_short(tmp_path):
    import hybridform as hf

    model = hf.load(ROOT / "models" / "fig5_line_triangle.toml")
    traj = hf.simulate(model)
    path = tmp_path / "run.json"
    path.write_text(traj.to_json(), encoding="utf-8")
    for source in (path, str(path), path.read_text(encoding="utf-8")):
        back = hf.Trajectory.from_json(source)
        assert [e.t for e in back.events] == [e.t for e in traj.events]
    r = repr(traj)
    assert r == (f"Trajectory(goal_reached, t 0 → {traj.t[-1]:g} s, {len(traj.t)} samples, 3 robots, "
                 f"{len(traj.events)} switches)")
    cert = hf.certify(hf.load(ROOT / "models" / "chain3_limited_range.toml"), level="pointwise")
    assert len(repr(cert)) < 200 and repr(cert).startswith("Certificate('chain3-limited-range', formation='chain'")
    with pytest.raises(ValueError, match="or the path of that file"):
        hf.Trajectory.from_json(str(tmp_path / "missing.json"))
