"""What the stepper does at a sampling instant of a held block, and the typed run scope.

At a sampling instant (here Fig. 5's sonar, sampled at 20 Hz) the held block changes, so
the flow is discontinuous there:

* the step size is kept across the sample (the controller is not restarted at the first
  step size ``h0``), and an interval shorter than a few controller steps is crossed in
  equal steps (not in full steps and a sliver: the step after the sample then started at
  the controller's full size and was rejected whenever the new held block made the flow
  rougher);
* the first stage of the step after the sample is evaluated again (first-same-as-last
  would reuse the old held block's derivative, which is not the flow any more);
* a step accepted just after a rejected one does not let the controller grow the step
  (Hairer's codes, scipy).

The white-box tests drive the compiled loop one step at a time (``hf_run`` returns at its
first pass at or beyond ``t_stop``) and read its counters. The states are checked against
an independent implementation: scipy's DOP853 on the numpy flow of tests/reference.py,
restarted at every sampling instant with the numpy sonar.
"""

from __future__ import annotations

import ctypes
import json

import numpy as np
import pytest
import reference  # tests/reference.py: the plain-numpy restatement of the model
from scipy.integrate import solve_ivp

import hybridform as hf
from hybridform.model.spec import Scope
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine
from hybridform.simulation._abi import Counter, Status
from hybridform.simulation._simulator import _initial_mode
from hybridform.simulation._trajectory import Trajectory, _from_dict

FIG5 = "models/fig5_line_triangle.toml"
P = ctypes.POINTER(ctypes.c_double)
PI = ctypes.POINTER(ctypes.c_int)


class _Loop:
    """A context of ``model`` started as :func:`hybridform.simulate` starts it, stepped by hand."""

    ROWS = 4096

    def __init__(self, model):
        self.eng = engine.compile_model(model)
        self.lib = self.eng.lib
        lay = dynamics.param_layout(model)
        opts = engine.run_options(model, sampled_control=self.eng.structure.sampled_control)
        self.dt = opts[engine.Option.SAMPLE_DT]
        self.h0 = opts[engine.Option.H0]
        self.ctx = self.eng.new(opts, dynamics.parameters(model).values)
        z0 = np.ascontiguousarray(np.array(model.team.initial, dtype=float)[:, :lay.d].ravel())
        held0 = np.ascontiguousarray(np.concatenate([self.eng.eval(self.ctx, "sample", z0)[0], np.zeros(2 * lay.n)]))
        mode0 = _initial_mode(self.eng.eval(self.ctx, "costs", z0)[0], 1e-12)
        self.lib.hf_init(self.ctx, 0.0, z0.ctypes.data_as(P), mode0, held0.ctypes.data_as(P))
        self.ot, self.oz = np.empty(self.ROWS), np.empty((self.ROWS, lay.nz))
        self.om, self.ev = np.empty(self.ROWS, dtype=np.intc), np.empty((64, 16))
        self.on, self.evn = ctypes.c_int(0), ctypes.c_int(0)

    def get(self, what: Counter) -> float:
        return float(self.lib.hf_get(self.ctx, what))

    def run_to(self, t_stop: float) -> int:
        return int(self.lib.hf_run(self.ctx, t_stop, self.ot.ctypes.data_as(P), self.oz.ctypes.data_as(P),
                                   self.om.ctypes.data_as(PI), self.ROWS, ctypes.byref(self.on),
                                   self.ev.ctypes.data_as(P), self.ev.shape[0], ctypes.byref(self.evn)))

    def step(self) -> dict:
        """Run to the end of the next accepted step (rejected ones on the way are counted)."""
        before = {c: self.get(c) for c in (Counter.T, Counter.STEPS, Counter.REJECTED_STEPS,
                                            Counter.RHS_EVALUATIONS, Counter.SAMPLES, Counter.H)}
        t = before[Counter.T]
        status = self.run_to(np.nextafter(t, np.inf))
        after = {c: self.get(c) for c in before}
        assert status == Status.RUNNING and after[Counter.STEPS] == before[Counter.STEPS] + 1
        return {"t0": t, "t1": after[Counter.T], "h_before": before[Counter.H], "h_after": after[Counter.H],
                "rejected": int(after[Counter.REJECTED_STEPS] - before[Counter.REJECTED_STEPS]),
                "rhs": int(after[Counter.RHS_EVALUATIONS] - before[Counter.RHS_EVALUATIONS])}

    def close(self) -> None:
        self.eng.free(self.ctx)


def _steps(model, t_end: float) -> tuple[list[dict], float, float]:
    loop = _Loop(model)
    try:
        out = []
        while loop.get(Counter.T) < t_end:
            out.append(loop.step())
        return out, loop.dt, loop.h0
    finally:
        loop.close()


def _at_sample(t: float, dt: float) -> bool:
    return abs(t / dt - round(t / dt)) < 1e-9


@pytest.fixture(scope="module")
def fig5_steps():
    # up to 3 s: the free approach (one step per interval) and the first obstacle contacts
    # (from 1.75 s: two or three steps per interval, rejected steps)
    return _steps(hf.load(FIG5), 3.0)


def test_the_step_size_is_kept_across_a_sample_and_intervals_are_crossed_in_equal_steps(fig5_steps):
    steps, dt, h0 = fig5_steps
    after_sample = [s for s in steps if _at_sample(s["t0"], dt) and s["t0"] > 0]
    assert len(after_sample) >= 50
    # The first step after a sample starts from the controller's size as it stood (h_before), or the
    # interval split in equal parts when it is shorter than a few of them — never the first step h0
    # a restarted controller would take (10 ms; the controller's steps here are 12-50 ms).
    for s in after_sample:
        if s["rejected"]:
            continue
        h = s["t1"] - s["t0"]
        n = np.ceil(dt / s["h_before"] - 1e-12)
        expected = dt if s["h_before"] * 1.01 >= dt else dt / n
        assert h == pytest.approx(expected, rel=1e-12), s  # rel 1e-12: t1 - t0 rounds in the last bits of t
        assert abs(h - h0) > 1e-3, s
    # Every accepted step that followed no rejection: towards the next sample at distance d, the
    # controller's size h (h_before) when d >= 4 h, the remaining distance when h reaches it (to 1 %),
    # else d split in equal parts, d / ceil(d / h) — never a full step and a sliver (the old policy
    # took h, then d - h: e.g. 40.7 ms then 9.3 ms).
    n_split = 0
    for s in steps:
        if s["rejected"]:
            continue
        d = (np.floor(s["t0"] / dt + 1e-9) + 1) * dt - s["t0"]
        hb = min(s["h_before"], dt)
        if hb * 1.01 >= d:
            expected = d
        elif d < 4 * hb:
            expected, n_split = d / np.ceil(d / hb), n_split + 1
        else:
            expected = hb
        assert s["t1"] - s["t0"] == pytest.approx(expected, rel=1e-9, abs=1e-13), s  # abs: rounding of t
    assert n_split >= 20  # the contact phase crosses many intervals in two or more steps


def test_the_first_stage_is_evaluated_again_after_a_sample(fig5_steps):
    # DOP853 here: 12 stages (the first one reused, first-same-as-last, inside an interval)
    # plus 3 for the dense output: 15 evaluations per step; 16 when the first stage is
    # evaluated anew, which it must be after a sample (the held block changed the flow).
    steps, dt, _ = fig5_steps
    clean = [s for s in steps if not s["rejected"] and s["t0"] > 0]
    inside = [s["rhs"] for s in clean if not _at_sample(s["t0"], dt)]
    after = [s["rhs"] for s in clean if _at_sample(s["t0"], dt)]
    assert len(inside) >= 10 and len(after) >= 50
    assert set(inside) == {15} and set(after) == {16}


def test_no_growth_on_the_step_accepted_after_a_rejection(fig5_steps):
    steps, dt, _ = fig5_steps
    recovered = [s for s in steps if s["rejected"]]
    assert len(recovered) >= 3  # the contact phase rejects steps
    for s in recovered:
        # the controller's next size is at most the step just accepted (or the size it kept
        # when that step was cut short to land on an instant)
        assert s["h_after"] <= max(s["t1"] - s["t0"], s["h_before"]) * (1 + 1e-12), s


def _scipy_held_loop(model, t_end: float, dt: float, tol: float = 1e-13) -> np.ndarray:
    """Independent: solve_ivp DOP853 on the numpy flow, restarted at every sampling instant
    with the numpy sonar sampled there (no switch before t_end)."""
    z = np.array(model.team.initial, dtype=float).ravel()
    mode = int(np.argmin(reference.costs(model, z)))
    k = 0
    while k * dt < t_end - 1e-12:
        held = reference.sample(model, z)
        t1 = min((k + 1) * dt, t_end)
        sol = solve_ivp(lambda _t, y, hb=held: reference.rhs(model, y, mode, hb), (k * dt, t1), z,
                        method="DOP853", rtol=tol, atol=tol)
        assert sol.status == 0
        z = sol.y[:, -1]
        k += 1
    return z


def test_states_across_samples_match_an_independent_restart_loop():
    model = hf.load(FIG5)
    t_end = 2.5  # 50 samples, the first obstacle contacts (rejected steps), before the first switch
    tr = hf.simulate(model, t_final=t_end)
    assert not tr.events and tr.t[-1] == t_end
    ref = _scipy_held_loop(model, t_end, 1.0 / model.avoidance.rate)
    # tolerance 1e-9 m: both integrate at ~1e-13 per step over ~100 steps of a flow whose
    # sonar terms reach ~1e2 (the two evaluate the same formulas in a different order, so they
    # differ by rounding ~1e-14 relative per evaluation); measured difference ~1e-11 m
    assert np.max(np.abs(np.asarray(tr.states[-1]).ravel() - ref)) < 1e-9


def test_scope_is_a_typed_string_enum():
    tr = hf.simulate(hf.load("models/fig1_triangle.toml"), t_final=0.5)
    assert tr.scope is Scope.TEAM and isinstance(tr.scope, Scope)
    assert tr.scope == "team" and f"{tr.scope}" == "team" and json.dumps({"s": tr.scope}) == '{"s": "team"}'
    # a string given to a Trajectory becomes the member; an unknown one is refused
    kw = dict(t=tr.t, states=tr.states, points=tr.points, modes=tr.modes, mode_names=tr.mode_names,
              costs=tr.costs, events=tr.events, termination=tr.termination)
    assert Trajectory(**kw, scope="robot").scope is Scope.ROBOT
    with pytest.raises(ValueError, match="scope = 'crowd'"):
        Trajectory(**kw, scope="crowd")
    # a JSON round trip keeps it typed (robot scope: the one written out)
    robot = Trajectory(**kw, scope="robot")
    data = json.loads(robot.to_json())
    assert data["scope"] == "robot" and _from_dict(Trajectory, data).scope is Scope.ROBOT


def test_sensing_graph_connectivity_matches_a_plain_search():
    """_connected (batched, 0/1 products) against a breadth-first search written out per
    graph with a Python set, on random graphs of 1-9 nodes, sparse and dense."""
    from hybridform.simulation._simulator import _connected

    rng = np.random.default_rng(3)
    for n in range(1, 10):
        for density in (0.15, 0.4, 0.8):
            up = np.triu(rng.random((200, n, n)) < density, 1)
            adj = up | np.swapaxes(up, 1, 2)
            got = _connected(adj)
            for g, ok in zip(adj, got, strict=True):
                seen, todo = {0}, [0]
                while todo:
                    i = todo.pop()
                    for k in np.flatnonzero(g[i]):
                        if int(k) not in seen:
                            seen.add(int(k))
                            todo.append(int(k))
                assert bool(ok) == (len(seen) == n)


def test_nearest_pair_at_an_event_is_the_per_robot_search():
    """_nearest (all candidates at once) against _contact robot by robot (the plain loops over
    obstacles and robots it replaced), on random states of Fig. 5 (3 robots, 5 obstacles) and
    of a team without obstacles: the same label and the same gap, bitwise."""
    import math

    from hybridform.simulation._simulator import _contact, _nearest

    rng = np.random.default_rng(7)
    for path in (FIG5, "models/fig1_triangle.toml"):
        model = hf.load(path)
        n, d = model.team.robots, model.team.state_dim
        for _ in range(200):
            z = rng.uniform(-1.0, 8.0, size=n * d)
            q = rng.random(n)
            ref = min((_contact(model, z, int(i)) for i in np.argsort(q)), key=lambda g: g[1])
            got = _nearest(model, q, z)
            assert got[0] == ref[0] and (got[1] == ref[1] or (math.isinf(got[1]) and math.isinf(ref[1])))
