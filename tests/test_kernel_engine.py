"""The kernel engine: one library for every team size, neighbour lists that never hide a
contact, and per-robot events that match independent references on larger teams.

References: numpy brute force over every pair (clearances), the numpy oracle of
tests/reference.py (sonar of a dense team), and scipy's solve_ivp with one terminal event
per pair of bodies on that oracle's flow (collision time of a 12-robot team).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import reference
from compiled import Compiled
from scipy.integrate import solve_ivp

import hybridform as hf
from hybridform.model import Avoidance, Dynamics, Formation, Goal, Model, Obstacle, Sensing, Simulation, Team
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine


def _ring(n: int, radius: float, *, dynamics_=Dynamics.SINGLE_INTEGRATOR, obstacles=(), avoidance=None,
          t_final: float = 5.0, seed: int = 0, goal=None, sensing=None) -> Model:
    """n robots on a circle, bound to their two neighbours on it (a cycle graph)."""
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * np.arange(n) / n
    pts = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    pairs = tuple(sorted({(min(i, (i + 1) % n), max(i, (i + 1) % n)) for i in range(n)}))  # n = 2: one pair
    dist = tuple(float(np.linalg.norm(pts[i] - pts[k])) for i, k in pairs)
    init = pts + rng.normal(scale=0.05, size=pts.shape)
    if dynamics_ is Dynamics.UNICYCLE:
        init = np.concatenate([init, rng.uniform(-np.pi, np.pi, size=(n, 1))], axis=1)
    form = Formation("ring", pairs=pairs, distances=dist, weights=(1.0,) * len(pairs), gain=0.2)
    return Model(name=f"ring{n}", team=Team(robots=n, initial=tuple(map(tuple, init)), dynamics=dynamics_,
                                            radius=0.1),
                 formations=(form,), obstacles=tuple(obstacles), avoidance=avoidance, goal=goal, sensing=sensing,
                 simulation=Simulation(t_final=t_final))


def test_one_library_serves_every_team_size():
    """The library depends on the structure only: 2, 7 and 60 robots, with and without
    obstacles and a sensing range, run on one library (compiled at most once here)."""
    models = [_ring(2, 0.6), _ring(7, 1.5, obstacles=(Obstacle((5.0, 5.0), 0.5),)),
              _ring(60, 10.0, sensing=Sensing(range=2.0))]
    runs = engine.compiler_runs()
    keys = {dict(hf.simulate(m, t_final=0.5).build)["library_key"] for m in models}
    assert len(keys) == 1
    assert engine.compiler_runs() - runs <= 1
    assert len({dynamics.structure(m) for m in models}) == 1


def _brute_clear(model: Model, z: np.ndarray) -> np.ndarray:
    """Per robot, the smallest ‖p_i − c‖² − R² over every obstacle and every robot k > i
    (1.0 when there is none): the definition, by brute force."""
    t = model.team
    body = z.reshape(t.robots, t.state_dim)[:, :2]
    out = np.ones(t.robots)
    for i in range(t.robots):
        vals = [np.sum((body[i] - o.center) ** 2) - (o.radius + t.radius) ** 2 for o in model.obstacles]
        vals += [np.sum((body[i] - body[k]) ** 2) - (2 * t.radius) ** 2 for k in range(i + 1, t.robots)]
        if vals:
            out[i] = min(vals)
    return out


def test_clearances_through_neighbour_lists_keep_the_sign_of_brute_force():
    """A random walk of a 60-robot team with jumps far beyond the Verlet skin: at every
    state the compiled per-robot clearance must have the sign of the brute-force minimum,
    equal it whenever that minimum is a contact (a pair left out of the list is farther
    apart than two radii), and never be below it (a list can only leave pairs out).
    Equality to 1e-12 relative: the same squared difference in another order."""
    obst = tuple(Obstacle((float(x), float(y)), 0.3) for x, y in [(0.0, 0.0), (3.0, -2.0), (-4.0, 1.0)])
    m = _ring(60, 4.0, obstacles=obst)
    rng = np.random.default_rng(7)
    z = np.array(m.team.initial, dtype=float).ravel()
    contacts = 0
    with Compiled(m) as f:
        for step in range(300):
            jump = 0.02 if step % 10 else 1.5  # mostly small moves, sometimes far past the skin
            z = z + rng.normal(scale=jump, size=z.shape)
            z = np.clip(z, -6.0, 6.0)
            got, ref = f.clear(z), _brute_clear(m, z)
            assert np.array_equal(np.sign(got), np.sign(ref))
            assert np.all(got >= ref - 1e-12 * np.abs(ref))
            hit = ref <= 0
            np.testing.assert_allclose(got[hit], ref[hit], rtol=1e-12, atol=1e-15)
            contacts += int(np.sum(ref < 0))
    assert contacts > 20  # the walk really produced contacts


def test_sonar_of_a_dense_team_matches_the_oracle():
    """30 unicycles packed so that every ring sees several other bodies and obstacles.
    Reference: tests/reference.py's sonar (every circle against every beam, no culling,
    no neighbour list). Tolerance as in test_simulate_reference (1e-9 relative)."""
    obst = tuple(Obstacle((float(x), float(y)), 0.25) for x, y in [(0.3, 0.2), (-0.5, 0.6), (0.8, -0.7)])
    m = _ring(30, 1.2, dynamics_=Dynamics.UNICYCLE, obstacles=obst, avoidance=Avoidance(),
              goal=Goal(position=(5.0, 5.0)))
    rng = np.random.default_rng(2)
    seen = 0
    with Compiled(m) as f:
        for _ in range(15):
            z = np.array(m.team.initial, dtype=float)
            z[:, :2] += rng.normal(scale=0.3, size=(30, 2))
            z[:, 2] = rng.uniform(-np.pi, np.pi, size=30)
            z = z.ravel()
            got, ref = f.sample(z), reference.sample(m, z)
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
            seen += int(np.count_nonzero(ref[:60]))
    assert seen > 300  # most rings saw something


def _scipy_collision(model: Model, t_final: float) -> float:
    """First body contact of ``model`` (no switching: one formation), by solve_ivp
    (DOP853, rtol = atol = 1e-13) on the oracle's flow with one terminal event per pair."""
    t = model.team
    n = t.robots
    held = reference.sample(model, np.array(model.team.initial, dtype=float).ravel())
    R2 = (2 * t.radius) ** 2

    def ev(i, k):
        def g(_t, y):
            b = y.reshape(n, t.state_dim)
            return float(np.sum((b[i, :2] - b[k, :2]) ** 2) - R2)
        g.terminal, g.direction = True, -1
        return g

    events = [ev(i, k) for i in range(n) for k in range(i + 1, n)]
    sol = solve_ivp(lambda _t, y: reference.rhs(model, y, 0, held), (0, t_final),
                    np.array(model.team.initial, dtype=float).ravel(), method="DOP853", rtol=1e-13, atol=1e-13,
                    events=events)
    hits = [te[0] for te in sol.t_events if len(te)]
    return min(hits) if hits else math.inf


@pytest.mark.slow
def test_collision_in_a_twelve_robot_team_matches_scipy():
    """Two robots of a 12-robot ring are driven into each other by a goal on the far side
    (single integrators, so the oracle's flow is smooth). Reference: scipy with one
    terminal event per pair (66 events); tolerance 1e-9 s, the project's event target."""
    base = _ring(12, 1.5, t_final=20.0, seed=3)
    m = replace(base, goal=Goal(position=(0.0, 0.0), gain=0.6, stop_radius=0.01, smoothing=0.2),
                team=replace(base.team, radius=0.34, speed=None))  # 0.35 made robots 4 and 5 start overlapping
    ref = _scipy_collision(m, 20.0)
    assert math.isfinite(ref)
    tr = hf.simulate(m)
    assert tr.termination.key == "collision"
    assert abs(tr.t[-1] - ref) <= 1e-9
    assert "robot" in tr.detail


def test_cost_rates_equal_finite_differences_along_the_flow():
    """m_gdot (the guard rates of every event row and of the extremum checks) against a
    central difference of the compiled costs along the compiled flow, on Fig. 5 (unicycles,
    held sonar) at random states, in each mode. Reference: (G(z + εf) − G(z − εf)) / 2ε with
    ε = 1e-6 / ‖f‖; its truncation error is O(ε²)·G''' ≈ 1e-12 and its rounding ≈ 1e-16·G/ε,
    so 1e-6 relative to the larger of |dG/dt| and 1 is loose for both and tight for a wrong
    chain rule (a missing point-velocity term is an O(1) error)."""
    m = hf.load("models/fig5_line_triangle.toml")
    rng = np.random.default_rng(4)
    with Compiled(m) as f:
        for _ in range(10):
            z = np.array(m.team.initial, dtype=float)
            z[:, :2] += rng.normal(scale=0.5, size=(3, 2)) + rng.uniform(0, 5, size=2)
            z[:, 2] = rng.uniform(-np.pi, np.pi, size=3)
            z = z.ravel()
            held = f.sample(z)
            for j in range(len(m.formations)):
                flow = f.rhs(z, j, held)
                eps = 1e-6 / np.linalg.norm(flow)
                fd = (f.costs(z + eps * flow) - f.costs(z - eps * flow)) / (2 * eps)
                got = f.gdot(z, j, held)
                np.testing.assert_allclose(got, fd, rtol=0, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_a_warm_run_looks_up_no_casadi_version(monkeypatch):
    """The CasADi version enters the library key and the provenance; it is read when the
    engine is loaded, not on every run (the lookup was a find_spec and a stat per run).
    Reference: the version the engine was loaded with (casadi_version() before the patch)."""
    m = hf.load("models/fig1_triangle.toml")
    hf.simulate(m, t_final=0.1)  # loads (or builds) the engine
    want = engine.casadi_version()

    def refuse(*_a, **_k):
        raise AssertionError("casadi_version looked up on a warm run")

    monkeypatch.setattr(engine, "casadi_version", refuse)
    tr = hf.simulate(m, t_final=0.1)
    assert dict(tr.build)["casadi_codegen"] == want


def test_stats_are_typed_and_still_read_as_a_mapping():
    """Trajectory.stats is a SimulationStats: typed attributes equal to its mapping entries
    (what to_dict writes), and a saved run read back keeps them (JSON round trip)."""
    from hybridform.simulation._trajectory import SimulationStats, Trajectory

    tr = hf.simulate(hf.load("models/fig1_triangle.toml"), t_final=1.0)
    st = tr.stats
    assert isinstance(st, SimulationStats)
    assert st.steps == st["steps"] > 0 and st.rhs_evaluations == st["rhs_evaluations"] >= st.steps
    assert st.method == "dop853" and st.rtol == 1e-12 and isinstance(st.library_cached, bool)
    assert list(st)[:3] == ["steps", "rejected_steps", "rhs_evaluations"]
    back = Trajectory.from_json(tr.to_json())
    assert isinstance(back.stats, SimulationStats) and back.stats.steps == st.steps and back.stats.law == st.law
    mixed = SimulationStats.from_mapping({"steps": 3, "law": "x", "unknown": 1})
    assert (mixed.steps, mixed["law"], mixed["unknown"]) == (3, "x", 1) and len(mixed) == 3


@pytest.mark.parametrize("path, n", [("models/fig5_line_triangle.toml", 6), ("models/fig5_decentralised.toml", 3),
                                     ("models/fig1_triangle.toml", 3)])
def test_a_batch_is_the_runs_of_simulate(path, n):
    """simulate_batch runs K perturbations of one model in one C call; each run is the run
    hf.simulate makes of that model (same initial mode, held block, options and loop), so
    its termination, end time, switch sequence and times and step counts equal
    hf.simulate's bitwise (reference: hf.simulate of each model). Premise: the Fig. 5
    runs switch (at least once per run on average)."""
    from hybridform.simulation._batch import simulate_batch
    from hybridform.simulation._ensemble import Perturbation, perturb

    base = hf.load(path)
    models = [perturb(base, seed, Perturbation(position_jitter=0.05, gain_spread=0.1)) for seed in range(n)]
    got = simulate_batch(models)
    assert len(got) == n
    for i, m in enumerate(models):
        tr = hf.simulate(m)
        assert got.termination[i] is tr.termination
        assert got.t_end[i] == tr.t[-1]
        assert got.steps[i] == tr.stats.steps and got.rhs_evaluations[i] == tr.stats.rhs_evaluations
        sw = [e for e in tr.events]
        assert got.switches[i] == len(sw)
        k = min(len(sw), got.switch_times.shape[1])
        np.testing.assert_array_equal(got.switch_times[i, :k], [e.t for e in sw[:k]])
        assert list(got.sources[i, :k]) == [e.source_index for e in sw[:k]]
        assert list(got.targets[i, :k]) == [e.target_index for e in sw[:k]]
        assert np.all(np.isnan(got.switch_times[i, k:])) and np.all(got.sources[i, k:] == -1)
    if "fig5" in path:
        assert got.switches.sum() >= n, got.switches  # the times are really compared


def test_a_batch_refuses_models_of_another_size():
    """Bad input: a model with another team size is named, with the fix."""
    from hybridform.simulation._batch import simulate_batch

    three = hf.load("models/fig1_triangle.toml")
    with pytest.raises(hf.SimulationError, match=r"model 1 \(ring4\) differs from model 0 .*split the batch"):
        simulate_batch([three, _ring(4, 1.0)])
