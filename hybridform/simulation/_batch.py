"""Many runs of one model structure in one call of the compiled loop, summaries only.

Contract
--------
:func:`simulate_batch` runs K models that share one structure
(:func:`hybridform.simulation._dynamics.structure`) and one size (equal run-time data
length: the same numbers of robots, formations, edges, obstacles, beams) — typically
perturbations of one model — in a single call of ``hf_batch`` (``csrc/batch.c``): each run
is the run :func:`hybridform.simulate` makes of that model with the same options (initial
mode, held block, options, the loop itself: same arithmetic, so the same switch times
bit for bit), but no output row is stored and Python is not entered between runs. What
comes back per run is a summary (:class:`BatchSummary`): termination, end time, the
number of switches and the first ``max_switches`` of them, step and evaluation counts.
An ensemble over starts alone needs no K models: ``simulate_batch([model],
initial_states=Y)`` runs the model from each of the K starts ``Y`` (K, N, state_dim); in a
list, models that differ from the previous one only in their starts reuse its run-time
data, and in C consecutive runs with the same run-time data share one context.
The checks :func:`hybridform.simulate` makes of the initial state (finite functions) are
not made: a run that fails shows it in its own termination.

:func:`batch_outcomes` is what sweeps use (``hf.sweep``, ``run_study``): the same call with a
geometry vector per run (:func:`geometry`), so that ``hf_batch_geo`` also reduces each run's
output rows as the loop writes them — smallest body-to-obstacle gap, smallest centre distance,
first row inside the goal's stop rule, last row time, initial mode — with the arithmetic of
the numpy reductions of :mod:`hybridform.simulation._runstats` over the rows
:func:`hybridform.simulate` stores (same rows: the loop is called in the same chunks of the
horizon), so the outcome columns are the per-run path's bit for bit; the chattering flags
come from the switch arrays. A run it cannot summarise is ``None`` (the caller runs it alone).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from hybridform.errors import SimulationError
from hybridform.model.geometry import goal_slots
from hybridform.model.spec import Dynamics, GoalTarget, Model, Scope
from hybridform.simulation import _dynamics, _engine, _simulator
from hybridform.simulation._abi import BatchColumn, FailKind, Method, Status, SwitchColumn
from hybridform.simulation._trajectory import Termination

__all__ = ["BatchSummary", "simulate_batch", "batch_outcomes", "geometry", "per_run_needed", "OUTCOME_SWITCHES"]

_TERM = {Status.FINAL: Termination.FINAL_TIME, Status.GOAL: Termination.GOAL_REACHED,
         Status.CHATTER: Termination.CHATTERING, Status.COLLISION: Termination.COLLISION,
         Status.FAIL: Termination.INTEGRATION_FAILURE, Status.LIMIT: Termination.STEP_LIMIT,
         Status.CONVERGED: Termination.CONVERGED}


@dataclass(frozen=True)
class BatchSummary:
    """Per-run summaries of :func:`simulate_batch`, run i in row i.

    Attributes
    ----------
    termination : tuple of Termination
    fail_kind : tuple of FailKind
    t_end : ndarray (K,)
        When each run ended [s].
    switches : ndarray (K,) of int
        Switches made (all of them; the arrays below hold the first ``max_switches``).
    switch_times : ndarray (K, S)
        Switch times [s], NaN beyond a run's last.
    sources, targets : ndarray (K, S) of int
        Formation indices before and after each switch (-1 beyond a run's last).
    steps, rejected_steps, rhs_evaluations : ndarray (K,) of int
    """

    termination: tuple[Termination, ...]
    fail_kind: tuple[FailKind, ...]
    t_end: np.ndarray
    switches: np.ndarray
    switch_times: np.ndarray
    sources: np.ndarray
    targets: np.ndarray
    steps: np.ndarray
    rejected_steps: np.ndarray
    rhs_evaluations: np.ndarray

    def __len__(self) -> int:
        return len(self.termination)


def _numbers(model: Model) -> tuple:
    """Everything of ``model`` but its initial state (the run-time data ``k`` and the
    structure depend on nothing else): equal for perturbations of the starts only."""
    team = tuple(getattr(model.team, f.name) for f in fields(model.team) if f.name != "initial")
    return team, tuple(getattr(model, f.name) for f in fields(model) if f.name != "team")


def _run_data(models: list[Model]) -> np.ndarray:
    """The run-time data of every model (K, nk), checked to share the first's structure and
    size; a model whose numbers equal the previous one's (starts perturbed only) reuses
    its data and checks."""
    first = models[0]
    st = _dynamics.structure(first)
    pars: list[np.ndarray] = []
    last = None
    for i, m in enumerate(models):
        if pars and m is models[i - 1]:
            pars.append(pars[-1])
            continue
        key = _numbers(m)
        if pars and key == last:
            pars.append(pars[-1])
            continue
        p = _dynamics.parameters(m).values
        if _dynamics.structure(m) != st or p.size != (pars[0].size if pars else p.size):
            raise SimulationError(f"simulate_batch: model {i} ({m.name}) differs from model 0 ({first.name}) in "
                                  "structure or size; batch only perturbations of one model (same dynamics, law, "
                                  "robots, formations, edges, obstacles and sonar), or split the batch")
        sn = m.sensing
        _simulator._check_scope(m, st.sampled_control, sn is not None and sn.continuous)
        pars.append(p)
        last = key
    return np.array(pars)


def _starts(models: list[Model], initial_states, d: int) -> tuple[list[Model], np.ndarray]:
    """The runs' models and initial states (K, N·d): each model's own start, or one model
    (or one per start) from each of ``initial_states`` (K, N, state_dim)."""
    if initial_states is None:
        return models, np.array([np.array(m.team.initial, dtype=float)[:, :d].ravel() for m in models])
    first = models[0]
    n, dim = first.team.robots, first.team.state_dim
    z = np.asarray(initial_states, dtype=float)
    if z.ndim != 3 or z.shape[1:] != (n, dim):
        raise SimulationError(f"simulate_batch: initial_states has shape {z.shape}; give (runs, {n}, {dim}) for "
                              f"{n} robots of state dimension {dim}")
    if len(models) not in (1, z.shape[0]):
        raise SimulationError(f"simulate_batch: {len(models)} models for {z.shape[0]} initial states; give one "
                              "model (run from every start) or one model per start")
    bad = np.argwhere(~np.isfinite(z))
    if bad.size:
        r, i, c = bad[0]
        raise SimulationError(f"simulate_batch: initial_states[{r}][{i}][{c}] = {z[r, i, c]} is not finite; give "
                              "finite initial states")
    runs = models * z.shape[0] if len(models) == 1 else models
    return runs, np.ascontiguousarray(z[:, :, :d].reshape(z.shape[0], -1))


def simulate_batch(models: Sequence[Model], *, initial_states=None, t_final: float | None = None,
                   rtol: float | None = None, atol: float | None = None, method: str = "dop853",
                   event_subdivisions: int = 4, tie_rtol: float = 1e-12, stop_at_rest: bool = True,
                   max_switches: int = 16) -> BatchSummary:
    """Simulate ``models`` (one structure, one size) in one compiled call; see the module
    docstring. The options are those of :func:`hybridform.simulate` (the first model's
    ``[simulation]`` limits and, when not given, horizon and tolerances, apply to all).

    Parameters
    ----------
    models : sequence of Model
        One run per model (from its own initial state).
    initial_states : array_like (K, N, state_dim), optional
        Starts of K runs instead of the models' own: ``models`` is then one model (K runs of
        it, one per start: an ensemble over initial states without building K models) or
        K models (run i from start i).

    Raises
    ------
    SimulationError
        No models, models of different structures or sizes (naming the first that differs
        and the fix), initial states of the wrong shape or not finite, invalid options.
    """
    models = list(models)
    if not models:
        raise SimulationError("simulate_batch: no models given; pass at least one")
    first = models[0]
    st = _dynamics.structure(first)
    lay = _dynamics.param_layout(first)
    pars = _run_data(models)
    models, z0 = _starts(models, initial_states, lay.d)
    if len(pars) != len(models):  # one model for every start
        pars = np.repeat(pars, len(models), axis=0)
    sim = first.simulation
    tf = float(sim.t_final if t_final is None else t_final)
    _simulator._check_options(tf, float(sim.rtol if rtol is None else rtol), float(sim.atol if atol is None else atol),
                              sim.max_steps, sim.max_events, event_subdivisions, 20.0, 1, tie_rtol)
    if method not in ("dop853", "dopri5"):
        raise SimulationError(f"method = {method!r}: use one of 'dop853', 'dopri5'")
    eng = _engine.compile_model(first)
    opts = _engine.run_options(first, t_final=tf, rtol=rtol, atol=atol, method=Method[method.upper()],
                               nsub=event_subdivisions, tie_rtol=tie_rtol, converge=stop_at_rest,
                               sampled_control=st.sampled_control)
    out, sw = eng.run_batch(opts, pars, z0, max_switches)
    col = lambda c: out[:, c]  # noqa: E731
    ints = lambda c: np.nan_to_num(out[:, c], nan=0.0).astype(int)  # noqa: E731 - a run that never started: 0
    src, tgt = (np.nan_to_num(sw[:, :, c], nan=-1.0).astype(int) for c in (SwitchColumn.SOURCE, SwitchColumn.TARGET))
    return BatchSummary(termination=tuple(_TERM.get(int(s), Termination.INTEGRATION_FAILURE)
                                          for s in col(BatchColumn.STATUS)),
                        fail_kind=tuple(FailKind(int(f)) for f in np.nan_to_num(col(BatchColumn.FAIL_KIND))),
                        t_end=col(BatchColumn.T_END).copy(), switches=ints(BatchColumn.SWITCHES),
                        switch_times=sw[:, :, SwitchColumn.T].copy(), sources=src, targets=tgt,
                        steps=ints(BatchColumn.STEPS), rejected_steps=ints(BatchColumn.REJECTED_STEPS),
                        rhs_evaluations=ints(BatchColumn.RHS_EVALUATIONS))


# ---------------------------------------------------------------------------------------
# a sweep's outcome columns from the batch (no rows stored)

_GOAL_CODE = {"each": 0, "centroid": 1, "slots": 2}
#: Switches kept per run in the batch; a run that made more is run again on the per-run path.
OUTCOME_SWITCHES = 64


def geometry(model: Model) -> np.ndarray:
    """The geometry vector ``hf_batch_geo`` reduces a run's rows with (``csrc/batch.c``:
    team sizes, output-point offset, body radius, obstacles, goal and its stop rule, slot
    offsets for ``target = "slots"``), from the model's own numbers."""
    t = model.team
    g = model.goal
    target = _GOAL_CODE[g.target.value] if g is not None else 0
    head = [t.robots, t.state_dim, float(t.dynamics is Dynamics.UNICYCLE),
            float(t.offset) if t.dynamics is Dynamics.UNICYCLE else 0.0, t.radius, len(model.obstacles),
            float(g is not None), target, *(g.position if g is not None else (0.0, 0.0)),
            g.stop_radius if g is not None else 0.0, len(model.formations),
            float(model.switching.scope is Scope.ROBOT)]
    obs = [v for o in model.obstacles for v in (*o.center, o.radius)]
    slots = np.stack(goal_slots(model)).ravel().tolist() if target == 2 else []
    return np.array(head + obs + slots, dtype=float)


def _flags_chatter(model: Model, times, robots=None) -> bool:
    """Whether any switch is rapid, a reversal or in a burst (runstats._flags, on the arrays):
    against the team's previous switches, or, given each switch's robot (robot scope), against
    the same robot's previous switches only."""
    win, count = model.switching.chatter_window, model.switching.chatter_count
    if robots is None:
        chains = [list(times)]
    else:
        by: dict[int, list[float]] = {}
        for t, r in zip(times, robots, strict=True):
            by.setdefault(int(r), []).append(t)
        chains = list(by.values())
    for ts in chains:
        n = len(ts)
        if count >= 2 and n >= count and any(ts[k + count - 1] - ts[k] <= win for k in range(n - count + 1)):
            return True
        if any(ts[k] - ts[k - 1] < win for k in range(1, n)):
            return True
    return False


def per_run_needed(model: Model) -> str:
    """Why the outcome columns of ``model``'s runs cannot come from the batch ("" if they can):
    robot scope with ``goal.target = "slots"`` (the stop rule needs the team's majority mode
    at every row, which the batch does not track)."""
    if model.goal is not None and model.goal.target is GoalTarget.SLOTS and model.switching.scope is Scope.ROBOT:
        return "robot scope with goal.target = 'slots'"
    return ""


def batch_outcomes(models: Sequence[Model], *, t_final: float | None = None) -> list[dict | None]:
    """The outcome columns (:data:`hybridform.simulation._ensemble.OUTCOME_COLUMNS`, plus
    ``library_key``) of the run :func:`hybridform.simulate` makes of each model, from one
    ``hf_batch_geo`` call per group of models that share structure, size and
    ``[simulation]`` settings: the reductions over the output rows are made in C with
    numpy's arithmetic, so the values are those :func:`~hybridform.simulation._ensemble.outcome`
    computes from the stored rows. ``None`` where a run must take the per-run path instead
    (its loop failed — :func:`hybridform.simulate` may refuse its initial state with a
    message —, it switched more than :data:`OUTCOME_SWITCHES` times, wrote more rows than
    :func:`hybridform.simulate` keeps, or :func:`per_run_needed`)."""
    models = list(models)
    out: list[dict | None] = [None] * len(models)
    groups: dict = {}
    for i, m in enumerate(models):
        if per_run_needed(m):
            continue
        st = _dynamics.structure(m)
        opts = _engine.option_vector(_options(m, st, t_final))
        k = _dynamics.parameters(m).values
        geo = geometry(m)
        key = (st, k.size, opts.tobytes(), geo.size)
        groups.setdefault(key, ([], opts, []))[0].append(i)
        groups[key][2].append((k, geo))
    for idx, opts, data in groups.values():
        rows = _group_outcomes([models[i] for i in idx], opts, data)
        for i, row in zip(idx, rows, strict=True):
            out[i] = row
    return out


def _options(model: Model, st, t_final: float | None) -> dict:
    """The options :func:`hybridform.simulate` (its defaults) runs ``model`` with."""
    sim = model.simulation
    tf = float(sim.t_final if t_final is None else t_final)
    _simulator._check_options(tf, float(sim.rtol), float(sim.atol), sim.max_steps, sim.max_events, 4, 20.0, 1,
                              1e-12)
    sn = model.sensing
    _simulator._check_scope(model, st.sampled_control, sn is not None and sn.continuous)
    return _engine.run_options(model, t_final=tf, rtol=float(sim.rtol), atol=float(sim.atol),
                               max_steps=int(sim.max_steps), max_events=int(sim.max_events), method=Method.DOP853,
                               nsub=4, output_rate=20.0, tie_rtol=1e-12, converge=True,
                               sampled_control=st.sampled_control)


def _group_outcomes(models: list[Model], arr: np.ndarray, data: list) -> list[dict | None]:
    first = models[0]
    eng = _engine.compile_model(first)
    lay = _dynamics.param_layout(first)
    K = np.ascontiguousarray([k for k, _ in data], dtype=float)
    Z0 = np.ascontiguousarray([np.array(m.team.initial, dtype=float)[:, :lay.d].ravel() for m in models])
    G = np.ascontiguousarray([g for _, g in data], dtype=float)
    ns = OUTCOME_SWITCHES
    res = np.empty((len(models), len(BatchColumn)))
    sw = np.empty((len(models), ns, len(SwitchColumn)))
    P = ctypes.POINTER(ctypes.c_double)
    arr = np.ascontiguousarray(arr, dtype=float)
    eng.lib.hf_batch_geo(arr.ctypes.data_as(P), K.ctypes.data_as(P), K.shape[1], K.shape[0], Z0.ctypes.data_as(P),
                         Z0.shape[1], G.ctypes.data_as(P), G.shape[1], res.ctypes.data_as(P), ns, sw.ctypes.data_as(P))
    names = first.formation_names
    nan = float("nan")
    rows: list[dict | None] = []
    for m, r, s in zip(models, res, sw, strict=True):
        status, n_sw, n_rows = int(r[BatchColumn.STATUS]), int(r[BatchColumn.SWITCHES]), r[BatchColumn.ROWS]
        if status == Status.FAIL or n_sw > ns or not n_rows >= 1 or n_rows > _simulator_max_rows(lay):
            rows.append(None)
            continue
        term = _TERM.get(status, Termination.INTEGRATION_FAILURE)
        times = s[:n_sw, 0].tolist()
        src, tgt = s[:n_sw, 1].astype(int), s[:n_sw, 2].astype(int)
        robots = s[:n_sw, SwitchColumn.ROBOT].astype(int) if m.switching.scope is Scope.ROBOT else None
        flagged = _flags_chatter(m, times, robots)  # robot scope: each robot against its own switches
        init = names[int(r[BatchColumn.MODE0])]
        dist = r[BatchColumn.MIN_DISTANCE]
        rows.append(dict(termination=term.key, error="", n_switches=n_sw, initial_mode=init,
                         mode_sequence=[init, *(names[j] for j in tgt)], switch_times=times,
                         first_switch_time=times[0] if times else nan,
                         time_to_goal=float(r[BatchColumn.TIME_TO_GOAL]) if m.goal is not None else nan,
                         t_end=float(r[BatchColumn.T_LAST]), min_clearance=float(r[BatchColumn.MIN_CLEARANCE]),
                         min_separation=float(dist - 2.0 * m.team.radius) if np.isfinite(dist) else nan,
                         chattering=bool(term is Termination.CHATTERING or flagged),
                         library_key=eng.key, sources=tuple(names[j] for j in src), build=eng.provenance))
    return rows


def _simulator_max_rows(lay) -> int:
    """Rows :func:`hybridform.simulate` keeps before it thins them (its default ``max_rows``)."""
    return max(_simulator._BUF_ROWS_MIN, min(1_000_000, _simulator._ROW_BYTES // (8 * max(lay.nz, 1))))
