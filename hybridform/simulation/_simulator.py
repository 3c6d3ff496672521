"""Event-exact simulation of the formation-switching hybrid automaton.

Contract
--------
``simulate(model, ...) -> Trajectory``. The automaton (Sec. 4 of the paper):

* **Modes** are the formations in declaration order. The initial mode is
  ``argmin_j G_j(V_j(x0))``; ties go to the earlier declaration.
* **Ties.** Costs within ``tie_rtol`` (1e-12) of their magnitude are a tie, not a
  crossing: a guard fires only when it goes below that band, ties go to the earlier
  declaration, so identical formations listed in another order never switch.
* **Guards.** In mode j the guard to k is ``h_jk = G_k − G_j + hysteresis``, derived from
  the declared costs (:mod:`hybridform.symbolic`). A switch happens at the first time any
  guard of the active mode goes below its tie band; the target is the argmin of the costs
  at that instant. Guards crossing within 1e-12 s of each other are one simultaneous
  crossing, resolved in one switch (the least cost; among tied costs the formation that
  stays least under its own flow, then declaration order), never through a zero-length
  mode. With ``hysteresis = 0`` this is the paper's argmin rule.
* **Detection inside a step.** Besides a sign check at ``event_subdivisions`` points of
  every step, every guard's interior minimum between two of them (its compiled rate
  dh/dt changes sign) is located and tested, so a dip below the band is found however
  short (1 µs on steps of ≈0.1 s and more, ``tests/test_event_semantics.py``); clearances
  and the goal get the same check from a difference quotient of the interpolant. The
  precise guarantee is the event contract at the top of ``csrc/events.c``.
* **Exactness.** The crossing is bracketed on the step's interpolant (Illinois iteration),
  polished by Newton iterations on exact Runge–Kutta steps from the step start (to a few
  ulp of t), checked to be the earliest on exact steps, and the state lands on the far
  side of the surface, so the new mode's reverse guard starts strictly positive (no
  re-trigger right after a switch). With the default tolerances (DOP853, rtol = atol =
  1e-12) switch times agree with closed forms and with scipy to ≈1e-12 s on smooth
  problems (``tests/test_simulate.py``, ``tests/test_simulate_reference.py``); on the 150
  random problems of ``tests/test_random_exactness.py`` (45 switches) against scipy's DOP853
  at its tightest tolerance (2.3e-14): median 1.6e-15 s, max 3.1e-13 s, and the test holds
  every switch to 1e-10 s. A switch time's error is the state's error over the guard's
  rate, so a guard crossed slowly is located less precisely in time.
* **min_dwell** [s]: guards are disarmed for that long after a switch (under robot scope,
  robot i's guards for that long after robot i's own last switch); the end of the dwell is a
  step stop, and if a guard is beyond its tie band when they re-arm, the switch happens at
  that instant.
* **Sliding surfaces.** When both flows push the state onto a guard, the argmin rule
  switches at ever shorter intervals. ``[switching] sliding = "stop"`` (default):
  ``chatter_count`` switches within ``chatter_window`` stop the run with
  :attr:`Termination.CHATTERING`, whose detail names the two formations and the fixes
  (the run never hangs). ``sliding = "filippov"``: the run continues along the surface with
  Filippov's convex combination ``(1 − α) f_j + α f_k`` (α keeps the guard rate zero),
  records a :class:`~hybridform.simulation._trajectory.SlidingInterval` (``Trajectory.slides``)
  and leaves the surface when α leaves [0, 1] (the rows show mode j meanwhile).
* **Other terminations.** Goal reached (the stop rule of ``goal.target``: every output
  point, the team's centroid, or every robot relative to its slot within ``stop_radius``;
  located as an event), collision (a body clearance turns negative, located as an event), final
  time, at rest (:attr:`Termination.CONVERGED`: the flow below 10 error tolerances per
  second and no event reachable before t_final at the current rates; ``stop_at_rest``),
  integration failure (step-size underflow or a non-finite right-hand side, with time and
  step), step or event limit (``simulation.max_steps`` / ``max_events``).
* **Robot scope** (``[switching] scope = "robot"``, Sec. 5–6): one automaton per robot.
  Robot i's initial mode is the argmin of its local costs G_j(V_j^i) (ties as above); its
  guards ``h_i,jk = G_k(V_k^i) − G_{j_i}(V_{j_i}^i) + hysteresis`` are located exactly as
  team guards; robots whose guards cross within 1e-12 s switch at one instant, in robot
  order (one event each, with ``Event.robot``); under sampled control only the switching
  robot's held inputs are recomputed. Chattering counts one robot's switches. With every
  pair sensed and ``local_cost = "sensed"`` the run is the team-scope run (every team
  switch becomes N robot switches at the same time; ``tests/test_robot_scope.py``).
  Hysteresis, ``min_dwell`` and chattering act per robot; Filippov sliding is team-scope
  only (robot scope refuses it).
* **Range events** (``[sensing] rate = "continuous"``): a pair entering or leaving range is
  located where ‖x_i − x_k‖ = range (the held relation changes exactly there,
  ``Trajectory.range_events``); otherwise the relation is sampled and held.
* **Sampling.** Sonar (and, under ``[sensing]``, the in-range mask; under sampled
  control, the inputs) is sampled at ``avoidance.rate`` Hz (20 Hz without sonar) and held
  between samples — see :mod:`hybridform.simulation._dynamics` for this
  and the treatment of every other discontinuity of the flow. The trajectory has a row at
  every sampling instant (or every ``1/output_rate`` s when nothing is sampled, from the
  dense output: the step is not capped at the output interval), twice at every switch
  (mode before, mode after), and at the end. At most ``max_rows`` (10⁶) rows are kept,
  and at most 1 GiB of them for large teams (2,000 rows of a 10,000-robot team of
  unicycles): beyond that every second stored row is dropped (never an event's two rows,
  the first or the last), so older rows get sparser instead of the run failing.

The whole hybrid loop runs in compiled code (:mod:`hybridform.simulation._engine`). The model's numbers
are run-time inputs of that code, so models that differ only in numbers (a parameter
sweep; see :mod:`hybridform.sweep`) share one compiled library.
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from hybridform.errors import SimulationError
from hybridform.model.spec import Dynamics, Model, Scope
from hybridform.simulation import _dynamics, _engine
from hybridform.simulation._abi import Counter, EventColumn, EventKind, FailKind, Method, Status
from hybridform.simulation._trajectory import (
    Disagreement,
    Event,
    RangeEvent,
    SimulationStats,
    SlidingInterval,
    Termination,
    Trajectory,
)

__all__ = ["simulate"]

_TERM = {Status.FINAL: Termination.FINAL_TIME, Status.GOAL: Termination.GOAL_REACHED,
         Status.CHATTER: Termination.CHATTERING, Status.COLLISION: Termination.COLLISION,
         Status.FAIL: Termination.INTEGRATION_FAILURE, Status.LIMIT: Termination.STEP_LIMIT,
         Status.CONVERGED: Termination.CONVERGED}
_METHODS = {"dopri5": Method.DOPRI5, "dop853": Method.DOP853}
# the run's counters, as named in Trajectory.stats
_STATS = {"steps": Counter.STEPS, "rejected_steps": Counter.REJECTED_STEPS,
          "rhs_evaluations": Counter.RHS_EVALUATIONS, "switches": Counter.SWITCHES, "samples": Counter.SAMPLES,
          "root_iterations": Counter.ROOT_ITERATIONS, "event_evaluations": Counter.EVENT_EVALUATIONS,
          "rate_evaluations": Counter.RATE_EVALUATIONS, "neighbour_rebuilds": Counter.NEIGHBOUR_REBUILDS}
_BUF_ROWS = 4096  # output rows per call of the compiled loop, for small teams
_BUF_BYTES = 1 << 25  # ... and at most 32 MiB of rows for large ones
_BUF_ROWS_MIN = 64  # above the loop's own need per pass (2·nsub + 8 rows)
_ROW_BYTES = 1 << 30  # stored rows of one run are thinned beyond 1 GiB, whatever max_rows says
_BUF_EVENTS = 512
_NEAREST_ALL = 200  # teams up to this size search every robot for the nearest pair of an event
_RANGE_EVENTS_MAX_ROBOTS = 64  # continuous sensing locates every pair: N(N-1)/2 event functions
# The run-time data of the model simulated last (models are frozen: the same object always
# packs to the same data; packing it cost ≈ 0.5 ms of every repeated run): (model, data, gains)
_LAST_DATA: list = [None]


def simulate(
    model: Model,
    *,
    t_final: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int | None = None,
    max_events: int | None = None,
    method: str = "dop853",
    event_subdivisions: int = 4,
    output_rate: float = 20.0,
    tie_rtol: float = 1e-12,
    stop_at_rest: bool = True,
    max_rows: int = 1_000_000,
    chunks: int = 20,
    progress: Callable[[float, float], None] | None = None,
) -> Trajectory:
    """Simulate ``model`` from its initial state.

    Parameters
    ----------
    model : Model
        A validated model (:func:`hybridform.load`).
    t_final : float, optional
        Horizon [s]; default ``model.simulation.t_final``.
    rtol, atol : float, optional
        Step tolerances; default ``model.simulation.rtol`` / ``atol`` (1e-12).
    max_steps, max_events : int, optional
        Limits (default from ``model.simulation``): the run stops with
        :attr:`Termination.STEP_LIMIT` and says which limit.
    method : {"dop853", "dopri5"}
        The embedded Runge–Kutta pair: Hairer's DOP853 (order 8; the cubic Hermite
        interpolant brackets events and gives output rows between steps), or
        Dormand–Prince 5(4) with its 4th-order dense output. Event times are polished
        with exact steps of either method. DOP853 is the default: on Fig. 5 it is ≈1.4×
        faster than DOPRI5 at equal tolerance and 10–100× more accurate (measured,
        ``analysis/bench_simulate.py``).
    event_subdivisions : int
        Sign checks per step (4). A dip of an event function between two of them is still
        found when it has one minimum there (the extremum check); raise it for functions
        that oscillate faster than that.
    output_rate : float
        Rows per second when nothing is sampled (no sonar, no sensing range) [Hz], written
        from the dense output (the step is not capped at 1/output_rate).
    tie_rtol : float
        Costs within this fraction of their magnitude are a tie (1e-12: ≈4500 ulp, far
        above the rounding of costs, which is what made identical formations switch on
        noise; far below any cost difference a model means). 0 makes every rounding
        difference a crossing.
    stop_at_rest : bool
        End a run that is at rest (the flow below 10 error tolerances per second, no event
        reachable before t_final) with :attr:`Termination.CONVERGED` at that time, instead
        of integrating a standstill to t_final (True).
    max_rows : int
        Most rows kept (10⁶, ≈50 MB for 6 states; never more than :data:`_ROW_BYTES` of
        them, whatever the team): beyond it older rows are thinned (every second one
        dropped, never an event's rows), instead of failing.
    chunks : int
        The compiled loop returns to Python this many times over the horizon, to call
        ``progress(t, t_final)``; it costs microseconds per chunk.
    progress : callable, optional
        Called with the simulated time after each chunk.

    Returns
    -------
    Trajectory

    Raises
    ------
    SimulationError
        Invalid options, no C compiler, or a derived function non-finite at the initial
        state (checked before integrating).
    """
    sim = model.simulation
    tf = float(sim.t_final if t_final is None else t_final)
    rtol = float(sim.rtol if rtol is None else rtol)
    atol = float(sim.atol if atol is None else atol)
    max_steps = int(sim.max_steps if max_steps is None else max_steps)
    max_events = int(sim.max_events if max_events is None else max_events)
    _check_options(tf, rtol, atol, max_steps, max_events, event_subdivisions, output_rate, chunks, tie_rtol,
                   max_rows)
    if method not in _METHODS:
        raise SimulationError(f"method = {method!r}: use one of {', '.join(map(repr, _METHODS))}")
    wall0 = time.perf_counter()
    eng = _engine.compile_model(model)
    lay = _dynamics.param_layout(model)
    z0 = np.ascontiguousarray(np.array(model.team.initial, dtype=float)[:, :lay.d].ravel())

    sampled_control = eng.structure.sampled_control
    sn = model.sensing
    _check_scope(model, sampled_control, sn is not None and sn.continuous)
    opts = _engine.run_options(model, t_final=tf, rtol=rtol, atol=atol, max_steps=max_steps, max_events=max_events,
                               method=_METHODS[method], nsub=event_subdivisions, output_rate=output_rate,
                               tie_rtol=tie_rtol, converge=stop_at_rest, sampled_control=sampled_control)
    lib = eng.lib
    par, gains = _run_data(model)
    ctx = eng.new(opts, par.values)
    try:
        held0 = np.ascontiguousarray(np.concatenate([eng.eval(ctx, "sample", z0)[0], np.zeros(2 * lay.n)]))
        g0 = eng.eval(ctx, "costs", z0)[0]
        mode0 = 0 if lay.robot else _initial_mode(g0, tie_rtol)  # robot scope: the stepper picks each robot's
        P = ctypes.POINTER(ctypes.c_double)
        lib.hf_init(ctx, 0.0, z0.ctypes.data_as(P), mode0, held0.ctypes.data_as(P))
        _check_point(model, eng, ctx, z0, held0, g0, mode0)
        run0 = time.perf_counter()
        rows_cap = max(_BUF_ROWS_MIN, min(max_rows, _ROW_BYTES // (8 * max(lay.nz, 1))))
        status_code, ts, zs, ms, evs, rc = _run(lib, ctx, lay, tf, chunks, progress, rows_cap)
        run_s = time.perf_counter() - run0
        stats = {k: int(lib.hf_get(ctx, c)) for k, c in _STATS.items()}
        fail_kind = FailKind(int(lib.hf_get(ctx, Counter.FAIL_KIND)))
        fail_t, fail_h = lib.hf_get(ctx, Counter.FAIL_T), lib.hf_get(ctx, Counter.FAIL_H)
        t_end = lib.hf_get(ctx, Counter.T)
        term = _TERM.get(status_code, Termination.INTEGRATION_FAILURE)
        run = _assemble(model, eng, ctx, ts, zs, ms, evs, term, status_code, fail_kind, fail_t, fail_h, t_end,
                        max_steps, max_events, rc)
    finally:
        eng.free(ctx)
    stats = SimulationStats(
        **stats, wall_seconds=time.perf_counter() - wall0, integrate_seconds=run_s,
        engine_build_seconds=eng.build_seconds, compile_seconds=eng.compile_seconds,
        library_cached=eng.cached, law=_law(model), rtol=rtol, atol=atol,
        control="sampled (zero-order hold at the sampling instants and after switches)" if sampled_control
        else "continuous",
        sonar="none" if model.avoidance is None else
        ("continuous" if model.avoidance.rate is None else f"sampled at {model.avoidance.rate:g} Hz"),
        paper_epsilon=model.team.paper_epsilon, method=method,
        integrator=f"{method} (compiled C), event location on the interpolant polished with exact steps",
    )
    return Trajectory(t=run.t, states=run.states, points=run.points, modes=run.modes, mode_names=model.formation_names,
                      costs=run.costs, events=run.events, termination=term, detail=run.detail, stats=stats,
                      build=eng.provenance, gains=gains, slides=run.slides,
                      scope=model.switching.scope, robot_modes=run.robot_modes, robot_costs=run.robot_costs,
                      range_events=run.range_events, disagreements=run.disagreements,
                      disconnected=_disconnected(model, run.t, run.points, run.range_events))


def _run_data(model: Model) -> tuple[_dynamics.Parameters, tuple[tuple[str, str], ...]]:
    """``_dynamics.parameters(model)`` and the gains it runs, packed once per model object
    (the last one is remembered; its array is made read-only, the context copies it)."""
    last = _LAST_DATA[0]  # one read: another thread may replace the entry meanwhile
    if last is not None and last[0] is model:
        return last[1], last[2]
    par = _dynamics.parameters(model)
    par.values.flags.writeable = False
    gains = _dynamics.gains_run(model, par)
    _LAST_DATA[0] = (model, par, gains)
    return par, gains


def _law(model: Model) -> str:
    t = model.team
    return "single_integrator" if t.dynamics is Dynamics.SINGLE_INTEGRATOR else t.law.value


def _initial_mode(g0: np.ndarray, tie_rtol: float) -> int:
    """The first formation (declaration order) whose cost ties with the least one: within
    ``tie_rtol`` of their magnitude, as the stepper's ties (``csrc/events.c``)."""
    gmin = float(np.min(g0))
    return int(np.flatnonzero(g0 <= gmin + tie_rtol * np.maximum(np.abs(g0), abs(gmin)))[0])


def _check_options(tf, rtol, atol, max_steps, max_events, nsub, output_rate, chunks, tie_rtol=0.0,
                   max_rows=2) -> None:
    bad = []
    if not (math.isfinite(tf) and tf > 0):
        bad.append(f"t_final = {tf!r} must be a positive finite time [s]")
    if not (1e-15 <= rtol <= 0.1):
        bad.append(f"rtol = {rtol!r} must lie in [1e-15, 0.1]")
    if not (math.isfinite(atol) and atol > 0):
        bad.append(f"atol = {atol!r} must be positive")
    if max_steps < 1 or max_events < 1:
        bad.append("max_steps and max_events must be ≥ 1")
    if not 1 <= nsub <= 64:
        bad.append(f"event_subdivisions = {nsub!r} must lie in 1..64")
    if not (math.isfinite(output_rate) and output_rate > 0):
        bad.append(f"output_rate = {output_rate!r} must be a positive rate [Hz]")
    if chunks < 1:
        bad.append(f"chunks = {chunks!r} must be ≥ 1")
    if not (0.0 <= tie_rtol < 1e-3):
        bad.append(f"tie_rtol = {tie_rtol!r} must lie in [0, 1e-3) (a fraction of the costs' magnitude)")
    if max_rows < 2:
        bad.append(f"max_rows = {max_rows!r} must be ≥ 2")
    if bad:
        raise SimulationError("; ".join(bad))


def _check_scope(model: Model, sampled_control: bool, continuous_range: bool) -> None:
    """What robot scope and located range events cannot run with (one line each)."""
    src = model.source or "<model>"
    if continuous_range and sampled_control:
        raise SimulationError(f'{src}: sensing.rate = "continuous" with sampled control (team.control, or the '
                              'paper law\'s default): located range events need continuous control; set team.control '
                              '= "continuous" (with the offset law) or give sensing.rate in Hz')
    if continuous_range and model.team.robots > _RANGE_EVENTS_MAX_ROBOTS:
        raise SimulationError(f'{src}: sensing.rate = "continuous" with {model.team.robots} robots: every pair is '
                              f'an event function, supported up to {_RANGE_EVENTS_MAX_ROBOTS} robots; give '
                              'sensing.rate in Hz')


def _check_point(model, eng, ctx, z0, held0, g0, mode0) -> None:
    """Evaluate every derived function at the initial state before integrating (in C, with
    the initial mode and the first sensor sample)."""
    checks = {"costs G_j": g0, "held sensors": held0, "flow": eng.eval(ctx, "rhs", z0)[0],
              "clearances": eng.eval(ctx, "clear", z0)[0]}
    for what, v in checks.items():
        if not np.all(np.isfinite(v)):
            src = model.source or "<model>"
            raise SimulationError(f"{src}: {what} is not finite at the initial state ({v.tolist()}); "
                                  "check team.initial (robots on the goal or on top of each other?)")


def _thin(t: np.ndarray, z: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every second stored row, keeping the first and last rows and both rows of every
    event (two rows at one time): bounded memory on long horizons, older rows sparser."""
    keep = np.zeros(len(t), dtype=bool)
    keep[::2] = True
    keep[0] = keep[-1] = True
    same = np.flatnonzero(np.diff(t) == 0)
    keep[same] = keep[same + 1] = True
    return t[keep], z[keep], m[keep]


def _run(lib, ctx, lay, tf, chunks, progress, max_rows=1_000_000):
    P = ctypes.POINTER(ctypes.c_double)
    PI = ctypes.POINTER(ctypes.c_int)
    # robot scope: a switch instant writes two rows and an event row per robot, a range
    # event one row per pair (csrc/hybrid.c, extra_rows / extra_events)
    nr = lay.n * (lay.n - 1) // 2 if lay.heldx else 0
    extra = 2 * lay.n + 1 if lay.robot else 1
    rows = max(_BUF_ROWS_MIN + 2 * extra, min(_BUF_ROWS, _BUF_BYTES // (8 * max(lay.nz, 1))))
    n_ev = max(_BUF_EVENTS, 4 * ((lay.n if lay.robot else 0) + nr + 2))
    ot = np.empty(rows)
    # robot scope: each row's costs G_j(V_j^i) (they depend on the held sensing of that
    # time, so they are written by the stepper with the row) ride along with the state
    ow = lay.nz + (lay.ng if lay.robot else 0)
    zbuf = np.empty((rows, lay.nz))
    oc = np.empty((rows, lay.ng)) if lay.robot else None
    if oc is not None:
        lib.hf_set_rowbuf(ctx, oc.ctypes.data_as(P))
    om = np.empty(rows, dtype=np.intc)
    ev = np.empty((n_ev, len(EventColumn)))
    on, evn = ctypes.c_int(0), ctypes.c_int(0)
    T, Z, Mo, E = [], [], [], []
    stored = 0
    status = Status.RUNNING
    # the buffers never move: their pointers once, not on each of the chunks' calls
    args = (ot.ctypes.data_as(P), zbuf.ctypes.data_as(P), om.ctypes.data_as(PI), rows, ctypes.byref(on),
            ev.ctypes.data_as(P), n_ev, ctypes.byref(evn))
    for c in range(1, chunks + 1):
        t_stop = tf if c == chunks else tf * c / chunks
        while True:
            status = lib.hf_run(ctx, t_stop, *args)
            k, ke = on.value, evn.value
            if k:
                T.append(ot[:k].copy())
                Z.append(zbuf[:k].copy() if oc is None else np.hstack([zbuf[:k], oc[:k]]))
                Mo.append(om[:k].copy())
                stored += k
                while stored > max_rows:  # thin what is stored (rarely: it halves the rows)
                    t1, z1, m1 = _thin(np.concatenate(T), np.concatenate(Z), np.concatenate(Mo))
                    T, Z, Mo, stored = [t1], [z1], [m1], len(t1)
                    if stored > max_rows and len(t1) == len(_thin(t1, z1, m1)[0]):
                        break  # only event rows are left: they are never dropped
            if ke:
                E.append(ev[:ke].copy())
            if status != Status.BUFFER:
                break
        if progress is not None:
            progress(lib.hf_get(ctx, Counter.T), tf)
        if status != Status.RUNNING:
            break
    if oc is not None:
        lib.hf_set_rowbuf(ctx, None)
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.empty(shape)  # noqa: E731
    zc = cat(Z, (0, ow))
    return (int(status), cat(T, (0,)), np.ascontiguousarray(zc[:, :lay.nz]), cat(Mo, (0,)).astype(int),
            cat(E, (0, len(EventColumn))), zc[:, lay.nz:] if oc is not None else None)


def _stall_hint(model: Model) -> str:
    """Why an adaptive stepper may have crept, for the step-limit message: only causes the
    model actually has (ray-cast sonar evaluated continuously; the raw goal law's kink at the
    goal point), else a generic hint."""
    av, goal = model.avoidance, model.goal
    if av is not None and av.rate is None:
        return (" (stalling? continuous sonar can make an adaptive stepper stall at beam-grazing surfaces; "
                "use a sampled avoidance.rate)")
    if goal is not None and not goal.smoothing:
        return (" (stalling? the approach-target vector is discontinuous at the goal point; set goal.smoothing "
                "or a larger goal.stop_radius)")
    return " (a discontinuous or very stiff right-hand side makes the step collapse; raise simulation.max_steps "\
           "if the run is merely long)"


def _bodies(model: Model, z: np.ndarray) -> np.ndarray:
    t = model.team
    return np.asarray(z, dtype=float).reshape(t.robots, t.state_dim)[:, :2]


def _contact(model: Model, z: np.ndarray, i: int) -> tuple[str, float]:
    """The body nearest to robot i at state z and the clearance [m] between them."""
    t = model.team
    body = _bodies(model, z)
    best = ("", math.inf)
    for m, o in enumerate(model.obstacles):
        gap = float(np.hypot(*(body[i] - o.center))) - o.radius - t.radius
        if gap < best[1]:
            best = (f"robot {t.robot_name(i)} / obstacle {m + 1}", gap)
    if t.robots > 1:
        dist = np.hypot(*(body - body[i]).T)
        dist[i] = math.inf
        k = int(np.argmin(dist))
        gap = float(dist[k]) - 2 * t.radius
        if gap < best[1]:
            a, b = sorted((i, k))
            best = (f"robot {t.robot_name(a)} / robot {t.robot_name(b)}", gap)
    return best


def _nearest(model: Model, clear_q: np.ndarray, z: np.ndarray) -> tuple[str, float]:
    """The closest pair of bodies at state z and their clearance [m]: every robot's nearest
    body, or for teams above :data:`_NEAREST_ALL` robots those of the robots with the
    smallest squared gaps ``clear_q`` of the compiled model (squared gaps order pairs of
    equal radii exactly; with obstacles of different radii the 16 smallest are searched)."""
    order = np.argsort(clear_q)
    cand = order if len(order) <= _NEAREST_ALL else order[:16]
    if not len(cand):
        return ("", math.inf)
    # what _contact finds for each candidate, for all of them at once (the same gaps, the
    # same first minimum): obstacles in declaration order, then the nearest other robot
    t = model.team
    body = _bodies(model, z)
    bc = body[cand]
    best_o = np.full(len(cand), math.inf)
    which = np.full(len(cand), -1)
    if model.obstacles:
        oc = np.array([o.center for o in model.obstacles], dtype=float)
        orad = np.array([o.radius for o in model.obstacles], dtype=float)
        og = np.hypot(bc[:, None, 0] - oc[None, :, 0], bc[:, None, 1] - oc[None, :, 1]) - orad - t.radius
        which = np.argmin(og, axis=1)
        best_o = og[np.arange(len(cand)), which]
    rk = np.full(len(cand), -1)
    best_r = np.full(len(cand), math.inf)
    if t.robots > 1:
        dist = np.hypot(*(body[None, :, :] - bc[:, None, :]).transpose(2, 0, 1))
        dist[np.arange(len(cand)), cand] = math.inf
        rk = np.argmin(dist, axis=1)
        best_r = dist[np.arange(len(cand)), rk] - 2 * t.radius
    robot = best_r < best_o
    gap = np.where(robot, best_r, best_o)
    j = int(np.argmin(gap))
    if not math.isfinite(gap[j]) and not robot[j] and which[j] < 0:
        return ("", math.inf)
    i = int(cand[j])
    if robot[j]:
        a, b = sorted((i, int(rk[j])))
        return (f"robot {t.robot_name(a)} / robot {t.robot_name(b)}", float(gap[j]))
    return (f"robot {t.robot_name(i)} / obstacle {int(which[j]) + 1}", float(gap[j]))


class _Assembled(NamedTuple):
    """The rows and events of a run, read back from the stepper's buffers (:func:`_assemble`):
    what :class:`Trajectory` holds besides the run's settings."""

    t: np.ndarray
    states: np.ndarray
    points: np.ndarray
    modes: np.ndarray
    costs: np.ndarray
    events: tuple[Event, ...]
    detail: str
    slides: tuple[SlidingInterval, ...]
    robot_modes: np.ndarray | None
    robot_costs: np.ndarray | None
    range_events: tuple[RangeEvent, ...]
    disagreements: tuple[Disagreement, ...]


def _assemble(model, eng, ctx, t, zs, modes, evs, term, status, fail_kind, fail_t, fail_h, t_end, max_steps,
              max_events, rc=None) -> _Assembled:
    lay = _dynamics.param_layout(model)
    n, d = lay.n, lay.d
    states = zs.reshape(len(t), n, d)
    if model.team.dynamics is Dynamics.UNICYCLE:
        l = model.team.offset  # noqa: E741
        points = states[:, :, :2] + l * np.stack([np.cos(states[:, :, 2]), np.sin(states[:, :, 2])], axis=-1)
    else:
        points = states.copy()
    names = model.formation_names
    robot_scope = lay.robot
    if robot_scope:
        costs = _team_costs(model, eng, zs, lay)
        rcosts = np.asarray(rc).reshape(len(t), n, lay.m)
        rmodes, m0 = _robot_modes(ctx, eng, evs, modes, lay)
    else:
        costs = eng.eval(ctx, "costs", zs) if len(t) else np.empty((0, lay.m))
        rcosts = rmodes = None
    events = []
    range_events = []
    slides, open_slide = [], None
    detail = ""
    n_switch = 0
    for row in evs:
        te, src = float(row[EventColumn.T]), int(row[EventColumn.SOURCE])
        kind = EventKind(int(row[EventColumn.KIND]))
        if kind is EventKind.RANGE:
            range_events.append(RangeEvent(t=te, i=int(row[EventColumn.PAIR_I]), k=int(row[EventColumn.PAIR_K]),
                                           entered=bool(row[EventColumn.TARGET] == 1)))
            continue
        if kind is not EventKind.SWITCH:
            tgt, alpha = int(row[EventColumn.TARGET]), float(row[EventColumn.ALPHA])
            if kind is EventKind.SLIDE_START:
                open_slide = dict(start=te, source=names[src], target=names[tgt], source_index=src,
                                  target_index=tgt, t_alpha=[te], alpha=[alpha])
            elif open_slide is not None:
                open_slide["t_alpha"].append(te)
                open_slide["alpha"].append(alpha)
                if kind is EventKind.SLIDE_END:
                    slides.append(SlidingInterval(
                        end=te, exit=names[tgt] if tgt >= 0 else "",
                        **{k: (tuple(v) if isinstance(v, list) else v) for k, v in open_slide.items()}))
                    open_slide = None
            continue
        tgt, rate = int(row[EventColumn.TARGET]), float(row[EventColumn.GUARD_RATE])
        robot = int(row[EventColumn.ROBOT])
        # the state at the event: the first output row at that time (robot scope: the row
        # before this switch, whose mode column counts the switches before it)
        idx = int(np.searchsorted(t, te))
        if robot_scope and src >= 0:
            while idx < len(t) - 1 and t[idx] == te and modes[idx] != n_switch:
                idx += 1
            n_switch += 1
        idx = min(idx, len(t) - 1)
        z = zs[idx]
        if src < 0:  # collision or goal
            if term is Termination.COLLISION:
                detail = f"{_contact(model, z, tgt)[0]} at t = {te:.6g} s"
            else:
                detail = f"at t = {te:.6g} s: {model.goal.stop_rule()}"
            continue
        label, gap = _nearest(model, eng.eval(ctx, "clear", z)[0], z) if (model.obstacles or n > 1) else ("", 0.0)
        cause = f"nearest: {label} (clearance {gap:.3g} m)" if label else ""
        ev_costs = rcosts[idx, robot] if robot_scope else costs[idx]
        events.append(Event(
            t=te, source=names[src], target=names[tgt], source_index=src, target_index=tgt,
            costs=tuple(float(v) for v in ev_costs), guard_rate=rate,
            positions=tuple((float(a), float(b)) for a, b in points[idx]), cause=cause,
            robot=robot if robot_scope else None))
    if term is Termination.CHATTERING:
        sw = model.switching
        pair = sorted({events[-1].source, events[-1].target}, key=names.index) if events else list(names[:2])
        who = (f"robot {model.team.robot_name(events[-1].robot)}: " if robot_scope and events else "")
        detail = (f"{who}{sw.chatter_count} switches within {sw.chatter_window:g} s, last at t = {t_end:.6g} s: "
                  f"a sliding surface between {pair[0]} and {pair[-1]}; raise switching.hysteresis or "
                  'switching.min_dwell, or set switching.sliding = "filippov" to slide along it')
    elif term is Termination.INTEGRATION_FAILURE:
        why = {FailKind.STEP_UNDERFLOW: "step size underflow",
               FailKind.NON_FINITE: "non-finite right-hand side"}.get(fail_kind, f"status {status}")
        detail = f"{why} at t = {fail_t:.9g} s (step {fail_h:.3g} s)"
    elif term is Termination.STEP_LIMIT:
        if fail_kind is FailKind.STEP_LIMIT:
            detail = f"max_steps = {max_steps} reached at t = {fail_t:.6g} s" + _stall_hint(model)
        else:
            detail = f"max_events = {max_events} switches reached at t = {fail_t:.6g} s"
    elif term is Termination.FINAL_TIME:
        detail = f"t = {t_end:.6g} s"
    elif term is Termination.CONVERGED:
        detail = (f"at rest at t = {t_end:.6g} s: the flow is below 10 error tolerances per second and no "
                  "event can occur before t_final at the current rates (simulate(stop_at_rest=False) runs on)")
    disagreements = ()
    team_modes = modes
    if robot_scope:
        team_modes = _majority(rmodes, lay.m)
        disagreements = _disagreements(m0, events, names, float(t[-1]) if len(t) else 0.0)
    return _Assembled(t=t, states=states, points=points, modes=team_modes, costs=costs, events=tuple(events),
                      detail=detail, slides=tuple(slides), robot_modes=rmodes, robot_costs=rcosts,
                      range_events=tuple(range_events), disagreements=disagreements)


_GRAPH_MAX_ROBOTS = 500  # connectivity of the sensing graph is judged per row in O(N²)


def _connected_rows(points: np.ndarray, d2: float) -> np.ndarray:
    """Whether the sensing graph (pairs within ``sqrt(d2)``) of every row of ``points``
    (T, N, 2) is connected: one breadth-first search over all rows at once, in chunks of
    rows that keep the (rows, N, N) adjacency near 16 M entries."""
    n = points.shape[1]
    out = np.empty(len(points), dtype=bool)
    rows = max(1, (1 << 24) // (n * n))
    for a in range(0, len(points), rows):
        x, y = points[a:a + rows, :, 0], points[a:a + rows, :, 1]
        dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
        out[a:a + rows] = _connected(dx * dx + dy * dy <= d2)
    return out


def _connected(adj: np.ndarray) -> np.ndarray:
    """Whether each graph of the stack of adjacency matrices ``adj`` (R, N, N) is connected
    (breadth-first from robot 0, all graphs at once: one batched product with the 0/1
    adjacency per level, 4x faster than boolean reductions on small teams)."""
    a = adj.astype(np.float64)
    seen = np.zeros(adj.shape[:2])
    seen[:, 0] = 1.0
    for _ in range(max(adj.shape[1] - 1, 0)):  # every node is within N - 1 levels of robot 0
        grown = np.minimum(seen + (seen[:, None, :] @ a)[:, 0, :], 1.0)
        if np.array_equal(grown, seen):
            break
        seen = grown
    return seen.all(axis=1)


def _disconnected(model, t, points, range_events) -> tuple[tuple[float, float], ...]:
    """Intervals with the sensing graph disconnected (see ``Trajectory.disconnected``)."""
    sn, n = model.sensing, model.team.robots
    if sn is None or n < 2 or n > _GRAPH_MAX_ROBOTS or not len(t):
        return ()
    d2 = sn.range * sn.range

    def adj_at(p):
        dv = p[:, None, :] - p[None, :, :]
        return (dv ** 2).sum(axis=-1) <= d2

    marks = []  # (time, connected)
    if sn.continuous:
        adj = adj_at(points[0])
        marks.append((float(t[0]), bool(_connected(adj[None])[0])))
        k = 0
        while k < len(range_events):
            te = range_events[k].t
            while k < len(range_events) and range_events[k].t == te:
                r = range_events[k]
                adj[r.i, r.k] = adj[r.k, r.i] = r.entered
                k += 1
            marks.append((te, bool(_connected(adj[None])[0])))
    else:  # judged at the rows: only the rows where the answer changes matter
        ok = _connected_rows(points, d2)
        at = np.flatnonzero(np.concatenate(([True], ok[1:] != ok[:-1])))
        marks = list(zip(t[at].tolist(), ok[at].tolist(), strict=True))
    out, start = [], None
    for ti, ok in marks:
        if not ok and start is None:
            start = ti
        elif ok and start is not None:
            out.append((start, ti))
            start = None
    if start is not None:
        out.append((start, float(t[-1])))
    return tuple(out)


def _team_costs(model, eng, zs, lay) -> np.ndarray:
    """The team's G_j(V_j) at the rows of a robot-scope run (a team-scope context of the
    same library: the costs over every pair do not depend on modes or sensing)."""
    if not len(zs):
        return np.empty((0, lay.m))
    team = replace(model, switching=replace(model.switching, scope=Scope.TEAM),
                   sensing=None if model.sensing is None else replace(model.sensing, rate=None))
    ctx = eng.new(_engine.run_options(), _dynamics.parameters(team).values)
    try:
        return eng.eval(ctx, "costs", zs)
    finally:
        eng.free(ctx)


def _robot_modes(ctx, eng, evs, counts, lay) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's mode at every row of a robot-scope run, and the initial modes: the
    stepper's rows carry the number of switches made before them (``out_row``), so a row's
    modes are the initial ones with the first that-many switch events applied."""
    sw = evs[(evs[:, EventColumn.KIND] == EventKind.SWITCH) & (evs[:, EventColumn.SOURCE] >= 0)] if len(evs) \
        else np.empty((0, len(EventColumn)))
    m_end = np.empty(lay.np)
    z_end = np.empty(lay.nz)
    eng.lib.hf_state(ctx, z_end.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                     m_end.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
    cur = np.rint(m_end[:lay.n]).astype(int)
    for row in sw[::-1]:  # undo the switches from the final modes
        cur[int(row[EventColumn.ROBOT])] = int(row[EventColumn.SOURCE])
    m0 = cur.copy()
    table = np.empty((len(sw) + 1, lay.n), dtype=int)
    table[0] = m0
    for q, row in enumerate(sw):
        nxt = table[q].copy()
        nxt[int(row[EventColumn.ROBOT])] = int(row[EventColumn.TARGET])
        table[q + 1] = nxt
    counts = np.clip(np.asarray(counts, dtype=int), 0, len(sw))
    return table[counts], m0


def _majority(rmodes: np.ndarray, m: int) -> np.ndarray:
    """The formation most robots hold at each row (ties: the earlier declared)."""
    if not len(rmodes):
        return np.empty(0, dtype=int)
    hist = np.stack([(rmodes == j).sum(axis=1) for j in range(m)], axis=1)
    return np.argmax(hist, axis=1)


def _disagreements(m0, events, names, t_end) -> tuple[Disagreement, ...]:
    """Maximal intervals with the robots in different formations, from the exact switch
    times: the product state changes only at events (simultaneous switches are applied
    together before the state is judged)."""
    cur = list(int(v) for v in m0)
    out = []
    start, robots, seq = None, set(), []

    def judge(t):
        nonlocal start, robots, seq
        agree = len(set(cur)) <= 1
        if not agree:
            counts = np.bincount(cur, minlength=len(names))
            maj = int(np.argmax(counts))
            if start is None:
                start, robots, seq = t, set(), []
            robots |= {i for i, j in enumerate(cur) if j != maj}
            seq.append(tuple(names[j] for j in cur))
        elif start is not None:
            out.append(Disagreement(start=start, end=t, robots=tuple(sorted(robots)), modes=tuple(seq)))
            start = None

    judge(0.0)
    k = 0
    while k < len(events):
        t = events[k].t
        while k < len(events) and events[k].t == t:
            cur[events[k].robot] = events[k].target_index
            k += 1
        judge(t)
    if start is not None:
        out.append(Disagreement(start=start, end=t_end, robots=tuple(sorted(robots)), modes=tuple(seq), open=True))
    return tuple(out)
