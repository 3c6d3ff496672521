"""Parameter sweeps and Monte Carlo over perturbed models, without recompiling.

Contract
--------
Models that differ only in numbers (gains, distances, obstacles, initial states, …) have
the same :func:`hybridform.simulation._dynamics.structure` and run on one compiled library: the
numbers are run-time inputs of the generated code (:mod:`hybridform.simulation._engine`). This module
adds the pieces a sweep needs on top of :func:`hybridform.simulate`:

* :class:`Perturbation` — a frozen, seeded recipe ``(model, seed) → model``: initial
  positions jittered by ``N(0, position_jitter²)`` per coordinate, every behaviour gain
  (formation γ and directed pair gains, C_AT, C_OA, heading gain C) multiplied by its own
  ``U(1 − gain_spread, 1 + gain_spread)``. The structure is never changed.
* :func:`run_sample` — the pure function ``(model, seed) → Summary`` a worker runs
  (a ``concurrent.futures`` pool or a ``dask.distributed`` worker).
  Its arguments and result are plain frozen data (picklable).
* :func:`sweep` — maps :func:`run_sample` over seeds, in this process or on a given
  executor. It compiles (or loads) the library once in the calling process first, so
  workers find it in the on-disk cache and each only loads it (a worker whose cache
  directory differs compiles at most once: the cache write is atomic and locked per key).

Seeds make samples reproducible independently of which worker runs them.

One row schema, one failure rule: :func:`outcome` computes the outcome columns of a run
(:data:`OUTCOME_COLUMNS`) for :func:`run_sample` (as :attr:`Summary.row`) and for every row
of a study's dataset (:func:`hybridform.simulation.run_study`), with the same names and
meanings; a sample whose perturbed model breaks a model rule, or whose simulation raises,
is a :class:`Summary` with termination ``"error"`` and the message — never the end of the
sweep — exactly as it is a row with termination ``error`` in a study.
:func:`summaries_table` gives a sweep's summaries as a table of those columns.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from hybridform.errors import ModelError
from hybridform.model import validate
from hybridform.model.spec import Dynamics, Model
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine
from hybridform.simulation import _runstats as runstats
from hybridform.simulation._shipping import LibraryShipment, ship_to_dask
from hybridform.simulation._simulator import simulate

__all__ = ["Perturbation", "Summary", "perturb", "summarize", "run_sample", "sweep", "structures", "outcome",
           "failure", "summaries_table", "OUTCOME_COLUMNS", "ERROR"]

ERROR = "error"  # the termination of a run that could not be built or raised
#: The outcome columns of a run, in the dataset's order (name, Arrow type name).
OUTCOME_COLUMNS = (("termination", "string"), ("error", "string"), ("n_switches", "int32"),
                   ("initial_mode", "string"), ("mode_sequence", "list<string>"),
                   ("switch_times", "list<double>"), ("first_switch_time", "double"),
                   ("time_to_goal", "double"), ("t_end", "double"), ("min_clearance", "double"),
                   ("min_separation", "double"), ("chattering", "bool"))


def outcome(model: Model, traj) -> dict:
    """The outcome columns of one run (:data:`OUTCOME_COLUMNS`): termination, switches,
    ``min_clearance`` [m] bodies to obstacles and ``min_separation`` [m] the body gap between
    robots (NaN where there is none), chattering flag."""
    st = runstats.run_stats(model, traj)
    times = [float(e.t) for e in traj.events]
    init = traj.mode_names[int(traj.modes[0])] if len(traj.modes) else ""
    nan = float("nan")
    return dict(termination=traj.termination.key, error="", n_switches=len(times), initial_mode=init,
                mode_sequence=[init, *(e.target for e in traj.events)], switch_times=times,
                first_switch_time=times[0] if times else nan,
                time_to_goal=st.time_to_goal if st.time_to_goal is not None else nan, t_end=st.t_end,
                min_clearance=st.clearance.value if st.clearance is not None else nan,
                min_separation=st.body_gap if st.body_gap is not None else nan, chattering=bool(st.chattering))


def failure(message: str | BaseException) -> dict:
    """The outcome columns of a run that could not be built or raised: termination ``error``,
    ``error`` the message (an exception as ``Type: message``, on one line), nothing else."""
    if isinstance(message, BaseException):
        message = f"{type(message).__name__}: {' '.join(str(message).split())}"
    nan = float("nan")
    return dict(termination=ERROR, error=str(message)[:2000], n_switches=0, initial_mode="", mode_sequence=[],
                switch_times=[], first_switch_time=nan, time_to_goal=nan, t_end=nan, min_clearance=nan,
                min_separation=nan, chattering=False)


@dataclass(frozen=True)
class Perturbation:
    """Seeded perturbation of a model (module docstring).

    Parameters
    ----------
    gain_spread : float
        Each behaviour gain is multiplied by ``U(1 − gain_spread, 1 + gain_spread)``
        (0.2: the ±20 % of the robustness study).
    position_jitter : float
        Standard deviation [m] added to each initial x and y.
    heading_jitter : float
        Standard deviation [rad] added to each initial heading (unicycles).
    """

    gain_spread: float = 0.2
    position_jitter: float = 0.05
    heading_jitter: float = 0.0


def perturb(model: Model, seed: int, perturbation: Perturbation = Perturbation()) -> Model:
    """``model`` with the perturbation of ``seed`` applied (same structure, other numbers)."""
    rng = np.random.default_rng(seed)
    s = perturbation.gain_spread

    def scale(v: float) -> float:
        return float(v * rng.uniform(1.0 - s, 1.0 + s))

    t = model.team
    init = []
    for row in t.initial:
        r = list(map(float, row))
        r[0] += float(rng.normal(0.0, perturbation.position_jitter)) if perturbation.position_jitter else 0.0
        r[1] += float(rng.normal(0.0, perturbation.position_jitter)) if perturbation.position_jitter else 0.0
        if len(r) > 2 and perturbation.heading_jitter:
            r[2] += float(rng.normal(0.0, perturbation.heading_jitter))
        init.append(tuple(r))
    team = replace(t, initial=tuple(init))
    if t.dynamics is Dynamics.UNICYCLE:
        team = replace(team, heading_gain=scale(t.heading_gain))
    forms = tuple(replace(f, gain=scale(f.gain), pair_gains=tuple((i, k, scale(g)) for i, k, g in f.pair_gains))
                  for f in model.formations)
    goal = None if model.goal is None else replace(model.goal, gain=scale(model.goal.gain))
    av = None if model.avoidance is None else replace(model.avoidance, gain=scale(model.avoidance.gain))
    return replace(model, team=team, formations=forms, goal=goal, avoidance=av)


@dataclass(frozen=True)
class Summary:
    """What one sample of a sweep returns (plain data, picklable).

    ``initial_mode`` the formation active at t = 0; ``switch_times`` [s] and ``switches``
    ``(source, target)`` formation names in order;
    ``min_clearance`` [m] over the output rows (bodies to obstacles and to each other, the
    smaller; ``inf`` without obstacles and with one robot — :attr:`row` has the two apart, as
    the dataset's ``min_clearance`` and ``min_separation``); ``error`` why a sample failed
    (termination ``"error"``: its perturbed model breaks a rule, or its simulation raised); ``structure_key`` the compiled library
    used (equal for every sample of a sweep); ``compile_seconds`` spent on code generation
    and compilation *in this call* (≈0 once the library is cached or memoised); ``build``
    how that library was built (compiler, flags, key: ``Trajectory.build``).
    """

    seed: int | None
    initial_mode: str
    termination: str
    t_end: float
    switch_times: tuple[float, ...]
    switches: tuple[tuple[str, str], ...]
    min_clearance: float
    wall_seconds: float
    compile_seconds: float
    structure_key: str
    build: tuple[tuple[str, str], ...] = ()
    error: str = ""
    row: dict = field(default_factory=dict, repr=False, compare=False)
    """The run's outcome columns (:func:`outcome`), as a study's dataset has them."""

    @property
    def mode_sequence(self) -> tuple[str, ...]:
        """Formations visited in order: the initial one, then each switch's target."""
        return (self.initial_mode, *(b for _, b in self.switches))


def _min_clearance(model: Model, traj) -> float:
    """Smallest body gap [m]: to obstacles and to each other (``inf`` if neither exists)."""
    obs = runstats.obstacle_clearance(model, traj)
    sep = runstats.centre_separation(traj)
    gaps = [obs.value] if obs else []
    if sep:
        gaps.append(sep.value - 2 * model.team.radius)
    return min(gaps, default=float("inf"))


def summarize(model: Model, traj, *, seed: int | None = None, wall_seconds: float = float("nan"),
              structure_key: str = "") -> Summary:
    """Reduce a :class:`~hybridform.Trajectory` of ``model`` to a :class:`Summary`."""
    return Summary(
        seed=seed, initial_mode=traj.mode_names[int(traj.modes[0])] if len(traj.modes) else "",
        termination=traj.termination.key, t_end=float(traj.t[-1]) if len(traj.t) else 0.0,
        switch_times=tuple(float(e.t) for e in traj.events),
        switches=tuple((e.source, e.target) for e in traj.events),
        min_clearance=_min_clearance(model, traj), wall_seconds=wall_seconds, compile_seconds=0.0,
        structure_key=structure_key, build=traj.build, row=outcome(model, traj))


def _failed(seed, exc, t0: float, key: str) -> Summary:
    row = failure(exc)
    return Summary(seed=seed, initial_mode="", termination=ERROR, t_end=float("nan"), switch_times=(), switches=(),
                   min_clearance=float("nan"), wall_seconds=time.perf_counter() - t0, compile_seconds=0.0,
                   structure_key=key, error=row["error"], row=row)


def run_sample(model: Model, seed: int | None, perturbation: Perturbation | None = Perturbation(), *,
               t_final: float | None = None) -> Summary:
    """Perturb ``model`` with ``seed`` (unless ``perturbation`` or ``seed`` is None) and
    simulate it; the pure ``(model, seed) → Summary`` function of a sweep worker. A perturbed
    model that breaks a model rule, or a simulation that raises, is a Summary with
    termination ``"error"`` (module docstring), as in a study."""
    t0 = time.perf_counter()
    m = model if (perturbation is None or seed is None) else perturb(model, seed, perturbation)
    if m is not model:
        try:
            validate(m)
        except ModelError as exc:
            return _failed(seed, "; ".join(str(p) for p in exc.problems), t0, "")
    compiled_before = engine.compiler_runs()
    eng = engine.compile_model(m)
    comp = time.perf_counter() - t0 if engine.compiler_runs() > compiled_before else 0.0
    try:
        traj = simulate(m, t_final=t_final)
        s = summarize(m, traj, seed=seed, wall_seconds=time.perf_counter() - t0, structure_key=eng.key)
    except Exception as exc:  # a failing sample is a summary, never the end of the sweep
        return _failed(seed, exc, t0, eng.key)
    return replace(s, compile_seconds=comp)


def summaries_table(summaries: Sequence[Summary]):
    """A sweep's summaries as a ``pyarrow.Table``: ``seed``, the outcome columns (the
    dataset's names and types), ``wall_seconds``, ``library_key``."""
    import pyarrow as pa

    types = {"string": pa.string(), "int32": pa.int32(), "double": pa.float64(), "bool": pa.bool_(),
             "list<string>": pa.list_(pa.string()), "list<double>": pa.list_(pa.float64())}
    schema = pa.schema([("seed", pa.int64()), *((n, types[t]) for n, t in OUTCOME_COLUMNS),
                        ("wall_seconds", pa.float64()), ("library_key", pa.string())])
    rows = [{"seed": s.seed, **s.row, "wall_seconds": s.wall_seconds, "library_key": s.structure_key}
            for s in summaries]
    return pa.Table.from_pylist(rows, schema=schema)


def sweep(model: Model, seeds: Iterable[int], perturbation: Perturbation | None = Perturbation(), *,
          t_final: float | None = None, executor=None,
          run: Callable[..., Summary] = run_sample,
          progress: Callable[[int, int], None] | None = None) -> list[Summary]:
    """Run :func:`run_sample` for every seed; in order of ``seeds``.

    Parameters
    ----------
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Where to run the samples (e.g. a ``ProcessPoolExecutor``); ``None`` = this process,
        one after another. The library is compiled (or loaded) here first either way; a
        Dask client also gets its bytes for every worker (workers need no compiler).
    run : callable
        The per-sample function (default :func:`run_sample`; must be picklable for a
        process pool).
    progress : callable, optional
        ``progress(done, total)`` after each sample (in order of ``seeds``), as
        :func:`hybridform.simulate` reports ``progress(t, t_final)``; it may raise (e.g.
        ``KeyboardInterrupt``) to stop the sweep.

    Raises
    ------
    SimulationError
        From compiling the library (before any sample runs).
    """
    seeds = list(seeds)
    eng = engine.compile_model(model)  # one compile, in the parent: workers load from the cache
    fn = partial(run, model, perturbation=perturbation, t_final=t_final)
    if executor is None:
        results = map(fn, seeds)
    elif callable(getattr(executor, "gather", None)) and callable(getattr(executor, "register_plugin", None)):
        # a dask.distributed.Client: ship the library, map, gather (as they finish, for progress)
        ship_to_dask(executor, LibraryShipment.of(eng))
        from distributed import as_completed

        futures = executor.map(fn, seeds, pure=False)
        order = {f.key: i for i, f in enumerate(futures)}
        done: dict[int, object] = {}
        for fut in as_completed(futures):
            done[order[fut.key]] = fut.result()
            if progress is not None:
                progress(len(done), len(seeds))
        return [done[i] for i in range(len(seeds))]
    else:
        results = executor.map(fn, seeds)
    if progress is None:
        return list(results)
    out = []
    for r in results:
        out.append(r)
        progress(len(out), len(seeds))
    return out


def structures(models: Sequence[Model]) -> int:
    """How many distinct compiled libraries ``models`` need (distinct structures)."""
    return len({dynamics.structure(m) for m in models})
