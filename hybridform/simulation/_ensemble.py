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
* :func:`run_chunk` — the same for a list of seeds at once, on the engine's batch entry
  point (:func:`hybridform.simulation._batch.batch_outcomes`: the runs in one compiled call,
  no rows stored, the outcome columns reduced in C), with the summaries :func:`run_sample`
  gives, equal in every field but ``wall_seconds`` (the chunk's time shared out) and
  ``compile_seconds``; a run the batch cannot summarise takes :func:`run_sample`.
* :func:`sweep` — maps :func:`run_chunk` over chunks of seeds (or :func:`run_sample`
  over seeds, ``batch=False``), in this process or on a given executor, one chunk per task. It compiles (or loads) the library once in the calling process first, so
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

import contextlib
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from hybridform.errors import ModelError, SimulationError
from hybridform.model import validate
from hybridform.model.spec import Dynamics, Model
from hybridform.simulation import _batch
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine
from hybridform.simulation import _runstats as runstats
from hybridform.simulation._shipping import LibraryShipment, ship_to_dask
from hybridform.simulation._simulator import simulate

__all__ = ["Perturbation", "Summary", "perturb", "summarize", "run_sample", "run_chunk", "sweep", "structures",
           "outcome", "failure", "summaries_table", "OUTCOME_COLUMNS", "ERROR", "CHUNK"]

ERROR = "error"  # the termination of a run that could not be built or raised
CHUNK = 50  # samples per batch call (and per executor task) unless sweep(chunk_size=...) says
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


def _from_row(model: Model, seed, row: dict, wall: float) -> Summary:
    """The Summary of a run whose outcome columns came from the batch (as :func:`summarize`)."""
    row = dict(row)
    key, sources, build = row.pop("library_key"), row.pop("sources"), row.pop("build")
    gaps = [v for v in (row["min_clearance"], row["min_separation"]) if v == v]  # NaN: none of that kind
    return Summary(seed=seed, initial_mode=row["initial_mode"], termination=row["termination"], t_end=row["t_end"],
                   switch_times=tuple(row["switch_times"]),
                   switches=tuple(zip(sources, row["mode_sequence"][1:], strict=True)),
                   min_clearance=min(gaps, default=float("inf")), wall_seconds=wall, compile_seconds=0.0,
                   structure_key=key, build=build, row=row)


def run_chunk(model: Model, seeds: Sequence[int | None], perturbation: Perturbation | None = Perturbation(), *,
              t_final: float | None = None) -> list[Summary]:
    """:func:`run_sample` for each of ``seeds``, on the batch entry point (module docstring):
    the same summaries (``wall_seconds``: the batch's time over its runs). A perturbed model
    that breaks a model rule is its own error summary; a run the batch cannot summarise (its
    loop failed, too many switches or rows) runs alone through :func:`run_sample`, so a
    failure stays its own summary and never ends the chunk."""
    t0 = time.perf_counter()
    out: list[Summary | None] = [None] * len(seeds)
    todo: list[tuple[int, Model]] = []
    for j, seed in enumerate(seeds):
        m = model if (perturbation is None or seed is None) else perturb(model, seed, perturbation)
        if m is not model:
            try:
                validate(m)
            except ModelError as exc:
                out[j] = _failed(seed, "; ".join(str(p) for p in exc.problems), t0, "")
                continue
        todo.append((j, m))
    rows: list = [None] * len(todo)
    if todo:
        compiled_before = engine.compiler_runs()
        with contextlib.suppress(Exception):  # what fails here fails (with its message) per run below
            rows = _batch.batch_outcomes([m for _, m in todo], t_final=t_final)
        comp = time.perf_counter() - t0 if engine.compiler_runs() > compiled_before else 0.0
        wall = (time.perf_counter() - t0) / len(todo)
        for q, ((j, m), row) in enumerate(zip(todo, rows, strict=True)):
            if row is None:
                out[j] = run_sample(m, seeds[j], None, t_final=t_final)
                out[j] = replace(out[j], seed=seeds[j])
            else:
                out[j] = _from_row(m, seeds[j], row, wall)
                if q == 0 and comp:
                    out[j] = replace(out[j], compile_seconds=comp)
    return out  # type: ignore[return-value]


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
          progress: Callable[[int, int], None] | None = None, batch: bool = True,
          chunk_size: int | None = None) -> list[Summary]:
    """Run every seed; in order of ``seeds``.

    Parameters
    ----------
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Where to run the samples (e.g. a ``ProcessPoolExecutor``); ``None`` = this process,
        one chunk after another. The library is compiled (or loaded) here first either way;
        a Dask client also gets its bytes for every worker (workers need no compiler).
    run : callable
        The per-sample function (default :func:`run_sample`; must be picklable for a
        process pool). Another function runs one sample per call (``batch`` does not apply).
    progress : callable, optional
        ``progress(done, total)`` after each sample (in order of ``seeds``; on the batch path
        for each sample of a chunk once the chunk is done), as :func:`hybridform.simulate`
        reports ``progress(t, t_final)``; it may raise (e.g. ``KeyboardInterrupt``) to stop
        the sweep.
    batch : bool
        True (default): chunks of seeds through :func:`run_chunk` (the engine's batch entry
        point, one chunk per executor task); False: :func:`run_sample` per seed, one per
        task (the per-run path: the same summaries, slower).
    chunk_size : int, optional
        Seeds per chunk (default :data:`CHUNK`, fewer so that every executor worker gets at
        least 4 chunks).

    Raises
    ------
    SimulationError
        From compiling the library (before any sample runs).
    """
    seeds = list(seeds)
    eng = engine.compile_model(model)  # one compile, in the parent: workers load from the cache
    is_dask = executor is not None and callable(getattr(executor, "gather", None)) and callable(
        getattr(executor, "register_plugin", None))
    if batch and run is run_sample:
        if chunk_size is not None and chunk_size < 1:
            raise SimulationError(f"chunk_size = {chunk_size!r}: must be ≥ 1 (seeds per chunk)")
        cs = chunk_size or _chunk_size(len(seeds), executor, is_dask)
        fn = partial(run_chunk, model, perturbation=perturbation, t_final=t_final)
        items = [seeds[a:a + cs] for a in range(0, len(seeds), cs)]
    else:
        fn = partial(run, model, perturbation=perturbation, t_final=t_final)
        items = seeds
    chunked = items is not seeds
    out: list = []

    def arrived(r) -> None:
        for s in (r if chunked else [r]):
            out.append(s)
            if progress is not None:
                progress(len(out), len(seeds))

    if executor is None:
        for item in items:
            arrived(fn(item))
        return out
    if is_dask:
        # a dask.distributed.Client: ship the library, map, gather (as they finish, for progress)
        ship_to_dask(executor, LibraryShipment.of(eng))
        from distributed import as_completed

        futures = executor.map(fn, items, pure=False)
        order = {f.key: i for i, f in enumerate(futures)}
        done: dict[int, object] = {}
        count = 0
        for fut in as_completed(futures):
            r = done[order[fut.key]] = fut.result()
            for _ in (r if chunked else [r]):  # one call per finished sample
                count += 1
                if progress is not None:
                    progress(count, len(seeds))
        return [s for i in range(len(items)) for s in (done[i] if chunked else [done[i]])]
    for r in executor.map(fn, items):
        arrived(r)
    return out


def _chunk_size(total: int, executor, is_dask: bool) -> int:
    """Seeds per chunk: :data:`CHUNK`, fewer so that every worker of ``executor`` gets ≥ 4."""
    if executor is None:
        return max(1, min(CHUNK, total))
    workers = getattr(executor, "_max_workers", None)
    if is_dask:
        with contextlib.suppress(Exception):
            workers = sum(int(w.get("nthreads", 1)) for w in executor.scheduler_info().get("workers", {}).values())
    workers = max(1, int(workers or os.cpu_count() or 1))
    return max(1, min(CHUNK, -(-total // (4 * workers))))


def structures(models: Sequence[Model]) -> int:
    """How many distinct compiled libraries ``models`` need (distinct structures)."""
    return len({dynamics.structure(m) for m in models})
