"""Running a study: chunks of runs on this process, a process pool or a Dask cluster, written
as a Parquet dataset that a killed sweep resumes from.

Contract
--------
:func:`run_study` runs every run of a :class:`~hybridform.simulation._study.Study` that
``DIR`` does not hold yet and writes::

    DIR/manifest.json      what the directory is: the study (definition and digest), the
                           model's SHA-256, runs, chunk size, columns, library key, the
                           chunks written so far; rewritten atomically after each chunk
    DIR/study.toml         the study as a [sweep] table (``--study`` replays any run from it)
    DIR/part-NNNNNN.parquet  one file per chunk of consecutive run ids, written atomically
                           (a temporary file in DIR, then ``os.replace``) as it finishes

A row never depends on who ran it: run ``i``'s model comes from (study seed, i) alone and
the simulation is deterministic, so every column but ``wall_seconds`` is identical for any
number of workers. Whatever stops a sweep — Ctrl-C, a killed client or worker — loses at
most the chunks in flight; ``resume=True`` runs only the chunks without a file and refuses a
directory whose study or model differs. A run that raises becomes a row with termination
``error`` and the message.

The client compiles the model's library once (:func:`~hybridform.simulation._engine.compile_model`)
and ships its bytes to every worker (a Dask ``WorkerPlugin``, or the initializer of a
process pool), which loads it once (:func:`~hybridform.simulation._engine.adopt_library`):
workers need no compiler and no shared cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hybridform._version import __version__
from hybridform.errors import SimulationError
from hybridform.simulation import _engine as engine
from hybridform.simulation._runstats import run_stats
from hybridform.simulation._shipping import LibraryShipment, install, ship_to_dask
from hybridform.simulation._simulator import simulate
from hybridform.simulation._study import Study, study_toml

__all__ = ["run_study", "read_results", "read_manifest", "run_rows", "FORMAT", "Progress",
           "default_chunk_size", "model_sha256"]

FORMAT = "hybridform-sweep/1"
MANIFEST = "manifest.json"
STUDY_FILE = "study.toml"
ERROR = "error"  # the termination of a run that raised


def model_sha256(path) -> str:
    """SHA-256 of the model file's bytes ("" for a model built in code)."""
    if not path:
        return ""
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def default_chunk_size(total: int, workers: int) -> int:
    """Runs per chunk: 50 (a Dask task costs ≈ 5 ms against ≈ 10 ms per run, so 50 runs keep
    scheduling under 5 %), fewer for small studies so every worker gets ≥ 4 chunks."""
    return max(1, min(50, math.ceil(total / (4 * max(1, workers)))))


# ---------------------------------------------------------------------------------------
# one run, one chunk (what a worker executes)


def _row(study: Study, run_id: int, t_final: float | None, key: str, sha: str) -> dict:
    t0 = time.perf_counter()
    row = {c: float("nan") for c in study.columns}
    row.update(run_id=run_id, seed=0, cell=0, termination=ERROR, error="", n_switches=0, initial_mode="",
               mode_sequence=[], switch_times=[], first_switch_time=float("nan"), time_to_goal=float("nan"),
               t_end=float("nan"), min_clearance=float("nan"), min_separation=float("nan"), chattering=False,
               library_key=key, hybridform_version=__version__, model_sha256=sha)
    try:
        spec = study.run(run_id)
        row.update(seed=spec.seed, cell=spec.cell, **spec.params)
        if spec.model is None:
            row["error"] = spec.error
        else:
            m = spec.model
            traj = simulate(m, t_final=t_final)
            st = run_stats(m, traj)
            times = [float(e.t) for e in traj.events]
            init = traj.mode_names[int(traj.modes[0])] if len(traj.modes) else ""
            row.update(
                termination=traj.termination.key, n_switches=len(times), initial_mode=init,
                mode_sequence=[init, *(e.target for e in traj.events)], switch_times=times,
                first_switch_time=times[0] if times else float("nan"),
                time_to_goal=st.time_to_goal if st.time_to_goal is not None else float("nan"),
                t_end=st.t_end,
                min_clearance=st.clearance.value if st.clearance is not None else float("nan"),
                min_separation=st.body_gap if st.body_gap is not None else float("nan"),
                chattering=bool(st.chattering), library_key=dict(traj.build).get("library_key", key))
    except Exception as exc:  # a failing run is a row, never the end of the sweep
        row["termination"] = ERROR
        row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:2000]
    row["wall_seconds"] = time.perf_counter() - t0
    return row


def run_rows(study: Study, lo: int, hi: int, t_final: float | None = None, key: str = "",
             sha: str = "") -> list[dict]:
    """The rows of runs ``lo .. hi - 1`` (one chunk; runs in this process)."""
    return [_row(study, i, t_final, key, sha) for i in range(lo, hi)]


# ---------------------------------------------------------------------------------------
# the dataset


def _schema(study: Study):
    import pyarrow as pa

    fields = [("run_id", pa.int64()), ("seed", pa.int64()), ("cell", pa.int32())]
    fields += [(c, pa.float64()) for c in study.columns]
    fields += [("termination", pa.string()), ("error", pa.string()), ("n_switches", pa.int32()),
               ("initial_mode", pa.string()), ("mode_sequence", pa.list_(pa.string())),
               ("switch_times", pa.list_(pa.float64())), ("first_switch_time", pa.float64()),
               ("time_to_goal", pa.float64()), ("t_end", pa.float64()), ("min_clearance", pa.float64()),
               ("min_separation", pa.float64()), ("chattering", pa.bool_()), ("wall_seconds", pa.float64()),
               ("library_key", pa.string()), ("hybridform_version", pa.string()), ("model_sha256", pa.string())]
    return pa.schema(fields)


def _part(out: Path, chunk: int) -> Path:
    return out / f"part-{chunk:06d}.parquet"


def _write_atomic(path: Path, write: Callable[[str], None]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _write_chunk(out: Path, chunk: int, rows: list[dict], schema) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows, schema=schema)
    _write_atomic(_part(out, chunk), lambda tmp: pq.write_table(table, tmp))


def _write_json(path: Path, obj: dict) -> None:
    text = json.dumps(obj, indent=1, sort_keys=True)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    _write_atomic(path, write)


def read_manifest(out: str | os.PathLike) -> dict:
    """``DIR/manifest.json`` of a sweep (raises :class:`SimulationError` if DIR is not one)."""
    p = Path(out) / MANIFEST
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SimulationError(f"{out}: not a sweep directory (no {MANIFEST}); run `hybridform sweep MODEL "
                              f"--out {out}` first") from None
    except (OSError, ValueError) as exc:
        raise SimulationError(f"{p}: unreadable manifest ({exc}); delete the directory and run the sweep again") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise SimulationError(f"{p}: not a manifest of this sweep format ({FORMAT})")
    return m


def _done_chunks(out: Path, n_chunks: int) -> set[int]:
    return {c for c in range(n_chunks) if _part(out, c).exists()}


def read_results(out: str | os.PathLike):
    """Every row written so far, as a ``pyarrow.Table`` sorted by ``run_id``."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    out = Path(out)
    read_manifest(out)
    files = sorted(out.glob("part-*.parquet"))
    if not files:
        raise SimulationError(f"{out}: the sweep has written no rows yet; run it (or --resume it) first")
    t = pa.concat_tables([pq.read_table(f) for f in files])
    return t.take(pc.sort_indices(t, sort_keys=[("run_id", "ascending")]))


def _identity(study: Study, sha: str, model_path: str, chunk_size: int, key: str) -> dict:
    return {"format": FORMAT, "study_digest": study.digest(), "study": study.definition(),
            "model_sha256": sha, "model": str(model_path), "model_name": study.base.name,
            "runs": study.total, "cells": study.cells, "grid": [v.path for v in study.grid],
            "chunk_size": chunk_size, "columns": list(study.columns), "library_key": key,
            "hybridform": __version__}


def _prepare(out: Path, study: Study, sha: str, model_path: str, chunk_size: int | None, workers: int,
             resume: bool) -> tuple[dict, set[int]]:
    """Check (or create) DIR; the manifest and the chunks already written."""
    if out.exists() and not out.is_dir():
        raise SimulationError(f"--out {out}: is a file; give a directory")
    if (out / MANIFEST).exists():
        old = read_manifest(out)
        if not resume:
            raise SimulationError(f"--out {out}: holds a sweep already; pass --resume to finish it, or choose "
                                  "another directory")
        for k, what in (("model_sha256", "the model file"), ("study_digest", "the study"), ("runs", "the runs")):
            if old.get(k) != (sha if k == "model_sha256" else study.digest() if k == "study_digest" else study.total):
                raise SimulationError(f"--resume {out}: {what} differs from the sweep in this directory "
                                      f"({k} {old.get(k)!r}); resume with the same model and study, or choose "
                                      "another directory")
        if chunk_size is not None and chunk_size != old["chunk_size"]:
            raise SimulationError(f"--resume {out}: the sweep there runs chunks of {old['chunk_size']} runs, not "
                                  f"{chunk_size}; drop --chunk-size (a resumed sweep keeps its chunks)")
        n_chunks = math.ceil(study.total / old["chunk_size"])
        return old, _done_chunks(out, n_chunks)
    if resume:
        raise SimulationError(f"--resume {out}: no sweep to resume there (no {MANIFEST}); drop --resume")
    if out.exists() and any(out.iterdir()):
        raise SimulationError(f"--out {out}: not empty and not a sweep; choose a new or empty directory")
    out.mkdir(parents=True, exist_ok=True)
    cs = chunk_size or default_chunk_size(study.total, workers)
    if cs < 1:
        raise SimulationError(f"chunk size {cs}: must be at least 1")
    man = _identity(study, sha, model_path, cs, "")
    return man, set()


@dataclass(frozen=True)
class Progress:
    """What the progress callback receives after each chunk (and once at the start)."""

    done: int          # runs in DIR (this session's and earlier ones')
    total: int
    failed: int        # error rows written in this session
    session_runs: int  # runs finished in this session
    elapsed: float     # [s] since the session's first run started


def run_study(study: Study, out: str | os.PathLike, *, model_path: str | None = None, workers: int = 0,
              pool: str = "process", client=None, resume: bool = False, chunk_size: int | None = None,
              t_final: float | None = None, progress: Callable[[Progress], None] | None = None,
              on_cluster: Callable[[object], None] | None = None) -> dict:
    """Run the runs of ``study`` that ``out`` does not hold (module docstring).

    Parameters
    ----------
    workers : int
        0: in this process, chunk by chunk. K ≥ 1: K local worker processes — a
        ``ProcessPoolExecutor`` (``pool="process"``) or a Dask ``LocalCluster``
        (``pool="dask"``) — ignored when ``client`` is given.
    client : dask.distributed.Client, optional
        Run on this cluster (e.g. ``Client("tcp://host:8786")``).
    on_cluster : callable, optional
        Called with the Dask client once it is connected (the CLI prints its dashboard).

    Returns
    -------
    dict
        The manifest as written at the end.

    Raises
    ------
    SimulationError
        A directory that is not this sweep's, a library that does not compile, a cluster
        that fails; chunks written before stay (``resume=True`` continues).
    """
    out = Path(out)
    model_path = model_path if model_path is not None else study.base.source
    sha = model_sha256(model_path)
    n_workers = workers if client is None else max(1, len(client.scheduler_info().get("workers", {})))
    man, done = _prepare(out, study, sha, model_path or "", chunk_size, n_workers, resume)
    eng = engine.compile_model(study.base)  # once, here: the workers get these bytes
    man["library_key"] = eng.key
    cs = man["chunk_size"]
    n_chunks = math.ceil(study.total / cs)
    man["chunks"] = sorted(done)
    man["complete"] = len(done) == n_chunks
    _write_json(out / MANIFEST, man)
    study_text = study_toml(study, f"study of the sweep in this directory (model {model_path}); replay run ID with\n"
                                   f"hybridform simulate {model_path} --study {out / STUDY_FILE} --run ID")
    _write_atomic(out / STUDY_FILE, lambda tmp: Path(tmp).write_text(study_text, encoding="utf-8"))
    todo = [c for c in range(n_chunks) if c not in done]
    schema = _schema(study)
    runs_done = sum(min(cs, study.total - c * cs) for c in done)
    state = {"failed": 0, "session": 0, "t0": time.perf_counter()}

    def report():
        if progress is not None:
            progress(Progress(done=runs_done, total=study.total, failed=state["failed"],
                              session_runs=state["session"], elapsed=time.perf_counter() - state["t0"]))

    def finished(chunk: int, rows: list[dict]) -> None:
        nonlocal runs_done
        _write_chunk(out, chunk, rows, schema)
        done.add(chunk)
        runs_done += len(rows)
        state["session"] += len(rows)
        state["failed"] += sum(r["termination"] == ERROR for r in rows)
        man["chunks"] = sorted(done)
        man["complete"] = len(done) == n_chunks
        _write_json(out / MANIFEST, man)
        report()

    bounds = {c: (c * cs, min(study.total, (c + 1) * cs)) for c in todo}
    report()
    args = (t_final, eng.key, sha)
    if not todo:
        return man
    if client is None and workers == 0:
        for c in todo:
            finished(c, run_rows(study, *bounds[c], *args))
        return man
    shipment = LibraryShipment.of(eng)
    if client is None and pool == "process":
        _run_pool(study, bounds, args, shipment, workers, finished)
    elif client is None and pool == "dask":
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=":0", silence_logs=50) as cluster, Client(cluster) as cl:
            if on_cluster is not None:
                on_cluster(cl)
            _run_dask(cl, study, bounds, args, shipment, finished)
    elif client is not None:
        if on_cluster is not None:
            on_cluster(client)
        _run_dask(client, study, bounds, args, shipment, finished)
    else:
        raise SimulationError(f"pool {pool!r}: use 'process' or 'dask'")
    return man


def _run_pool(study, bounds, args, shipment, workers, finished) -> None:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ex = ProcessPoolExecutor(workers, initializer=install, initargs=(shipment,))
    try:
        futs = {ex.submit(run_rows, study, lo, hi, *args): c for c, (lo, hi) in bounds.items()}
        pending = set(futs)
        while pending:
            ready, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in ready:
                try:
                    rows = f.result()
                except BrokenProcessPool:
                    raise SimulationError("a worker process died (killed?); the chunks written so far are kept: "
                                          "run again with --resume") from None
                finished(futs[f], rows)
    except BaseException:
        for f in futs:
            f.cancel()
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _run_dask(client, study, bounds, args, shipment, finished) -> None:
    from distributed import as_completed

    ship_to_dask(client, shipment)
    token = uuid.uuid4().hex[:12]  # keys unique per session: a resumed sweep never meets an old result
    futs = {}
    for c, (lo, hi) in bounds.items():
        futs[client.submit(run_rows, study, lo, hi, *args, key=f"hybridform-chunk-{c:06d}-{token}",
                           pure=False)] = c
    try:
        for f in as_completed(list(futs)):
            try:
                rows = f.result()
            except Exception as exc:  # KilledWorker after repeated deaths, a lost cluster
                raise SimulationError(f"the cluster failed on chunk {futs[f]} ({type(exc).__name__}: {exc}); the "
                                      "chunks written so far are kept: run again with --resume") from None
            finished(futs[f], rows)
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futs))
        raise
