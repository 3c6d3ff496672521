"""Running a study: chunks of runs on this process, a process pool or a Dask cluster, written
as a Parquet dataset that a killed sweep resumes from.

Contract
--------
:func:`run_study` runs every run of a :class:`~hybridform.simulation._study.Study` that
``DIR`` does not hold yet and writes::

    DIR/part-NNNNNN.parquet  one file per chunk of consecutive run ids, written atomically
                             (a hidden temporary file in DIR, then ``os.replace``) as it
                             finishes, mode 0644 under the usual umask
    DIR/_manifest.json       what the directory is: the study (definition and digest), the
                             model's SHA-256, runs, chunk size, columns, library key, the
                             chunks written (rewritten atomically at most every 2 s and at
                             the end; the part files themselves are what --resume trusts)
    DIR/_study.toml          the study as a [sweep] table (``--study`` replays any run from it)

The metadata files start with ``_`` (the convention of Hive and Spark datasets), so DIR is a
Parquet dataset that every reader opens with no options: ``pandas.read_parquet(DIR)``,
``pyarrow.parquet.read_table(DIR)``, ``pyarrow.dataset.dataset(DIR)``,
``dask.dataframe.read_parquet(DIR)``, ``polars.read_parquet(DIR)``, DuckDB's
``read_parquet('DIR/*.parquet')``. A directory written by an earlier version
(``manifest.json``, ``study.toml``) is still read, and ``--resume`` moves its two files to
the new names first (saying so).

A chunk runs on the engine's batch entry point (:func:`run_rows`: its runs in one compiled
call, the outcome columns reduced in C over the rows :func:`hybridform.simulate` would store,
the same values as the per-run path, ``batch=False``).

A row never depends on who ran it: run ``i``'s model comes from (study seed, i) alone and
the simulation is deterministic, so every column but ``wall_seconds`` is identical for any
number of workers. Whatever stops a sweep — Ctrl-C, a killed client — loses at most the
chunks in flight; ``resume=True`` runs only the chunks without a file and refuses a
directory whose study or model differs. A run that raises becomes a row with termination
``error`` and the message. A process-pool worker that dies (killed, out of memory) loses
only its chunks: they are run again on a fresh pool, as Dask reruns a dead worker's tasks;
a chunk whose worker dies :data:`POOL_STRIKES` times stops the sweep with
:class:`WorkersLost` (resumable).

Resources are bounded: local workers at most the usable cores and what the available memory
holds (:func:`worker_cap`, at :data:`WORKER_MEMORY` each), at most ``2 × workers`` chunks in
flight on a pool and ``4 × threads`` (at least 16) on Dask, chunks of at most :data:`MAX_CHUNK` runs (studies are bounded when read:
:mod:`~hybridform.simulation._study`). Pool workers die with their client (Linux: the kernel
kills them when it goes, ``PR_SET_PDEATHSIG``; elsewhere a thread watches the parent) and
leave Ctrl-C to it.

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
import re
import signal
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hybridform import _files
from hybridform._version import __version__
from hybridform.errors import SimulationError
from hybridform.simulation import _batch
from hybridform.simulation import _engine as engine
from hybridform.simulation._ensemble import ERROR, OUTCOME_COLUMNS, failure, outcome
from hybridform.simulation._shipping import LibraryShipment, install, ship_to_dask
from hybridform.simulation._simulator import simulate
from hybridform.simulation._study import MAX_RUNS, Study
from hybridform.simulation._study_reader import study_toml

__all__ = ["run_study", "read_results", "read_manifest", "run_rows", "FORMAT", "Progress", "WorkersLost",
           "default_chunk_size", "model_sha256", "worker_cap", "MANIFEST", "STUDY_FILE"]

FORMAT = "hybridform-sweep/1"
MANIFEST = "_manifest.json"
STUDY_FILE = "_study.toml"
OLD_MANIFEST, OLD_STUDY_FILE = "manifest.json", "study.toml"  # the layout before the `_` names
MAX_CHUNK = 10_000  # runs per chunk: one chunk's rows are held in memory (≈ 1 kB per row)
WORKER_MEMORY = 128 * 2**20  # [bytes] budgeted per local worker (measured ≈ 36 MB private + shared pages, Fig. 5)
POOL_STRIKES = 3  # a chunk lost with its worker this often stops the sweep (a crash, not bad luck)
MANIFEST_EVERY = 2.0  # [s] between rewrites of the manifest while chunks arrive
_PART = re.compile(r"part-(\d{6,})\.parquet")


class WorkersLost(SimulationError):
    """Local workers kept dying on the same chunk: the sweep stopped; the chunks written are
    kept and ``resume=True`` continues (the CLI exits 130, as for Ctrl-C)."""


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
    """Run ``run_id``'s row: its identity and parameters, then the outcome columns of
    :func:`~hybridform.simulation._ensemble.outcome` (:func:`~hybridform.simulation._ensemble.failure`
    when its model cannot be built or its simulation raises: the rule of ``hf.sweep`` too)."""
    t0 = time.perf_counter()
    row = {"run_id": run_id, "seed": 0, "cell": 0, **{c: float("nan") for c in study.columns}}
    row.update(failure(""), library_key=key, hybridform_version=__version__, model_sha256=sha)
    try:
        spec = study.run(run_id)
        row.update(seed=spec.seed, cell=spec.cell, **spec.params)
        if spec.model is None:
            row.update(failure(spec.error))
        else:
            traj = simulate(spec.model, t_final=t_final)
            row.update(outcome(spec.model, traj), library_key=dict(traj.build).get("library_key", key))
    except Exception as exc:  # a failing run is a row, never the end of the sweep
        row.update(failure(exc))
    row["wall_seconds"] = time.perf_counter() - t0
    return row


def run_rows(study: Study, lo: int, hi: int, t_final: float | None = None, key: str = "",
             sha: str = "", batch: bool = True) -> list[dict]:
    """The rows of runs ``lo .. hi - 1`` (one chunk; runs in this process): on the engine's
    batch entry point (:func:`~hybridform.simulation._batch.batch_outcomes`: the chunk's runs
    in one compiled call, no rows stored, the outcome columns reduced in C — the values the
    per-run path computes), or one :func:`hybridform.simulate` per run (``batch=False``).
    A run the batch cannot summarise (its loop failed, too many switches or rows), or every
    run of a chunk whose batch call raised, takes the per-run path: a failure stays its own
    row. ``wall_seconds`` of a batch row is the chunk's time over its runs."""
    if not batch:
        return [_row(study, i, t_final, key, sha) for i in range(lo, hi)]
    t0 = time.perf_counter()
    rows: list[dict] = []
    todo: list[tuple[int, object]] = []
    for i in range(lo, hi):
        row = {"run_id": i, "seed": 0, "cell": 0, **{c: float("nan") for c in study.columns}}
        row.update(failure(""), library_key=key, hybridform_version=__version__, model_sha256=sha)
        try:
            spec = study.run(i)
            row.update(seed=spec.seed, cell=spec.cell, **spec.params)
            if spec.model is None:
                row.update(failure(spec.error))
            else:
                todo.append((len(rows), spec.model))
        except Exception as exc:  # a failing run is a row, never the end of the sweep
            row.update(failure(exc))
        row["wall_seconds"] = time.perf_counter() - t0
        rows.append(row)
    outs: list = [None] * len(todo)
    with contextlib.suppress(Exception):  # what fails here fails (with its message) per run below
        outs = _batch.batch_outcomes([m for _, m in todo], t_final=t_final)
    wall = (time.perf_counter() - t0) / max(1, len(rows))
    for (j, _), o in zip(todo, outs, strict=True):
        if o is None:
            rows[j] = _row(study, lo + j, t_final, key, sha)
            continue
        o = dict(o)
        lib = o.pop("library_key")
        o.pop("sources")
        o.pop("build")
        rows[j].update(o, library_key=lib, wall_seconds=wall)
    return rows


# ---------------------------------------------------------------------------------------
# the dataset


def _schema(study: Study):
    import pyarrow as pa

    types = {"string": pa.string(), "int32": pa.int32(), "double": pa.float64(), "bool": pa.bool_(),
             "list<string>": pa.list_(pa.string()), "list<double>": pa.list_(pa.float64())}
    fields = [("run_id", pa.int64()), ("seed", pa.int64()), ("cell", pa.int32())]
    fields += [(c, pa.float64()) for c in study.columns]
    fields += [(n, types[t]) for n, t in OUTCOME_COLUMNS]
    fields += [("wall_seconds", pa.float64()), ("library_key", pa.string()), ("hybridform_version", pa.string()),
               ("model_sha256", pa.string())]
    return pa.schema(fields)


def _part(out: Path, chunk: int) -> Path:
    return out / f"part-{chunk:06d}.parquet"


def _write_atomic(path: Path, write: Callable[[str], None]) -> None:
    """Write ``path`` through a hidden temporary file beside it (readers skip ``.`` names), with
    the mode a new file gets under the umask (``mkstemp`` alone would leave 0600)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}-", suffix=".tmp")
    try:
        os.fchmod(fd, _files.new_file_mode())  # 0o666 under the umask, read without setting it
        os.close(fd)
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def _writing(out: Path, what: str = "cannot write there", kept: bool = False):
    """An OSError writing DIR (read-only, full, gone) is the user's environment, not a bug: one
    line naming DIR and the fix."""
    try:
        yield
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise SimulationError(f"--out {out}: {what} ({reason}); " + (
            "free space (or fix the directory) and run again with --resume: the chunks written are kept"
            if kept else "choose a writable directory")) from None


def _write_chunk(out: Path, chunk: int, rows: list[dict], schema) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows, schema=schema)
    with _writing(out, kept=True):
        _write_atomic(_part(out, chunk), lambda tmp: pq.write_table(table, tmp))


def _write_text(path: Path, text: str) -> None:
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    with _writing(path.parent):
        _write_atomic(path, write)


def _write_json(path: Path, obj: dict) -> None:
    _write_text(path, json.dumps(obj, indent=1, sort_keys=True))


def _manifest_path(out: Path) -> Path | None:
    for name in (MANIFEST, OLD_MANIFEST):
        if (out / name).is_file():
            return out / name
    return None


def read_manifest(out: str | os.PathLike) -> dict:
    """``DIR/_manifest.json`` of a sweep (or ``manifest.json`` of one written before the `_`
    names); raises :class:`SimulationError` if DIR is not a sweep."""
    p = _manifest_path(Path(out))
    if p is None:
        raise SimulationError(f"{out}: not a sweep directory (no {MANIFEST}); run `hybridform sweep MODEL "
                              f"--out {out}` first")
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SimulationError(f"{p}: unreadable manifest ({exc}); delete the directory and run the sweep again") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise SimulationError(f"{p}: not a manifest of this sweep format ({FORMAT})")
    return m


def _done_chunks(out: Path, n_chunks: int) -> set[int]:
    done = set()
    with os.scandir(out) as it:
        for e in it:
            m = _PART.fullmatch(e.name)
            if m and int(m.group(1)) < n_chunks:
                done.add(int(m.group(1)))
    return done


def read_results(out: str | os.PathLike, *, columns: Sequence[str] | None = None):
    """Every row written so far, as a ``pyarrow.Table`` sorted by ``run_id``; ``columns``: only
    these (in this order; ``run_id`` is read for the order either way, kept only if asked for).

    Each chunk file is read by ``pyarrow.parquet.ParquetFile`` on this thread (≈ 1.5 ms a file,
    against ≈ 4 ms through ``pyarrow.parquet.read_table``'s dataset layer, which a directory of
    small files pays once per file)."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    out = Path(out)
    read_manifest(out)
    files = sorted(out.glob("part-*.parquet"))
    if not files:
        raise SimulationError(f"{out}: the sweep has written no rows yet; run it (or --resume it) first")
    want = None if columns is None else list(dict.fromkeys([*columns, "run_id"]))
    parts = []
    for f in files:
        with pq.ParquetFile(f) as pf:
            if want is not None and (missing := [c for c in want if c not in pf.schema_arrow.names]):
                raise SimulationError(f"{f}: no column {missing[0]!r} (the columns are "
                                      f"{', '.join(pf.schema_arrow.names)})")
            parts.append(pf.read(columns=want, use_threads=False))
    t = pa.concat_tables(parts)
    t = t.take(pc.sort_indices(t, sort_keys=[("run_id", "ascending")]))
    return t if columns is None else t.select(list(columns))


def _identity(study: Study, sha: str, model_path: str, chunk_size: int, key: str) -> dict:
    return {"format": FORMAT, "study_digest": study.digest(), "study": study.definition(),
            "model_sha256": sha, "model": str(model_path), "model_name": study.base.name,
            "runs": study.total, "cells": study.cells, "grid": [v.path for v in study.grid],
            "chunk_size": chunk_size, "columns": list(study.columns), "library_key": key,
            "hybridform": __version__}


def _migrate(out: Path, notice: Callable[[str], None]) -> None:
    """Move an earlier layout's ``manifest.json`` and ``study.toml`` to the `_` names (the
    manifest last: a directory is the new layout only once both are moved)."""
    if (out / MANIFEST).exists() or not (out / OLD_MANIFEST).exists():
        return
    read_manifest(out)  # a sweep's manifest, not someone else's file
    with _writing(out, "cannot move the old manifest.json and study.toml"):
        if (out / OLD_STUDY_FILE).exists():
            os.replace(out / OLD_STUDY_FILE, out / STUDY_FILE)
        os.replace(out / OLD_MANIFEST, out / MANIFEST)
    notice(f"{out}: moved manifest.json and study.toml to {MANIFEST} and {STUDY_FILE} (so that every Parquet "
           "reader opens the directory as a dataset)")


def _prepare(out: Path, study: Study, sha: str, model_path: str, chunk_size: int | None, workers: int,
             resume: bool, notice: Callable[[str], None]) -> tuple[dict, set[int]]:
    """Check (or create) DIR; the manifest and the chunks already written."""
    if chunk_size is not None and not 1 <= chunk_size <= MAX_CHUNK:
        raise SimulationError(f"--chunk-size {chunk_size}: must be 1..{MAX_CHUNK} (a chunk's rows are held in "
                              f"memory); drop it for the default")
    if study.total > MAX_RUNS:
        raise SimulationError(f"{study.source}: {study.total} runs; at most {MAX_RUNS} in one study: split it")
    if out.exists() and not out.is_dir():
        raise SimulationError(f"--out {out}: is a file; give a directory")
    if _manifest_path(out) is not None:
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
        _migrate(out, notice)
        n_chunks = math.ceil(study.total / old["chunk_size"])
        return old, _done_chunks(out, n_chunks)
    if resume:
        raise SimulationError(f"--resume {out}: no sweep to resume there (no {MANIFEST}); drop --resume")
    if out.exists() and any(out.iterdir()):
        raise SimulationError(f"--out {out}: not empty and not a sweep; choose a new or empty directory")
    with _writing(out, "cannot create the directory"):
        out.mkdir(parents=True, exist_ok=True)
    cs = chunk_size or default_chunk_size(study.total, workers)
    man = _identity(study, sha, model_path, cs, "")
    return man, set()


def _usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _available_memory() -> int | None:
    """[bytes] ``MemAvailable`` of /proc/meminfo (None where there is none)."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    return None


def worker_cap(requested: int) -> tuple[int, str]:
    """Local workers to start for ``--workers requested``: at most the usable cores (workers
    beyond them only share them) and what the available memory holds at
    :data:`WORKER_MEMORY` each. Returns the number and, when capped, the reason (else "")."""
    cores = _usable_cores()
    mem = _available_memory()
    by_mem = max(1, mem // WORKER_MEMORY) if mem is not None else None
    cap = min(cores, by_mem) if by_mem is not None else cores
    if requested <= cap:
        return requested, ""
    why = f"{cores} usable core{'s' if cores != 1 else ''}"
    if by_mem is not None and by_mem < cores:
        why = f"{mem / 2**30:.1f} GiB available memory at {WORKER_MEMORY // 2**20} MiB per worker"
    return cap, f"--workers {requested}: starting {cap} ({why}); more would only share them"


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
              on_cluster: Callable[[object], None] | None = None,
              notice: Callable[[str], None] | None = None, batch: bool = True) -> dict:
    """Run the runs of ``study`` that ``out`` does not hold (module docstring).

    Parameters
    ----------
    workers : int
        0: in this process, chunk by chunk. K ≥ 1: K local worker processes — a
        ``ProcessPoolExecutor`` (``pool="process"``) or a Dask ``LocalCluster``
        (``pool="dask"``), capped by :func:`worker_cap` — ignored when ``client`` is given.
    client : dask.distributed.Client, optional
        Run on this cluster (e.g. ``Client("tcp://host:8786")``).
    on_cluster : callable, optional
        Called with the Dask client once it is connected (the CLI prints its dashboard).
    notice : callable, optional
        Called with one line for what the user should know but that is no error: workers
        capped, a dead pool worker's chunks rerun, an old directory layout moved.
    batch : bool
        True (default): each chunk on the engine's batch entry point (:func:`run_rows`);
        False: one :func:`hybridform.simulate` per run (the same rows, slower).

    Returns
    -------
    dict
        The manifest as written at the end.

    Raises
    ------
    SimulationError
        A directory that is not this sweep's or cannot be written, a library that does not
        compile, a cluster that fails; chunks written before stay (``resume=True``
        continues). :class:`WorkersLost` when local workers keep dying on one chunk.
    """
    out = Path(out)
    notice = notice if notice is not None else (lambda line: None)
    model_path = model_path if model_path is not None else study.base.source
    sha = model_sha256(model_path)
    if client is None and workers > 0:
        workers, why = worker_cap(workers)
        if why:
            notice(why)
    n_workers = workers if client is None else max(1, len(client.scheduler_info().get("workers", {})))
    man, done = _prepare(out, study, sha, model_path or "", chunk_size, n_workers, resume, notice)
    eng = engine.compile_model(study.base)  # once, here: the workers get these bytes
    man["library_key"] = eng.key
    cs = man["chunk_size"]
    n_chunks = math.ceil(study.total / cs)
    man["chunks"] = sorted(done)
    man["complete"] = len(done) == n_chunks
    _write_json(out / MANIFEST, man)
    study_text = study_toml(study, f"study of the sweep in this directory (model {model_path}); replay run ID with\n"
                                   f"hybridform simulate {model_path} --study {out / STUDY_FILE} --run ID")
    _write_text(out / STUDY_FILE, study_text)
    todo = [c for c in range(n_chunks) if c not in done]
    schema = _schema(study)
    runs_done = sum(min(cs, study.total - c * cs) for c in done)
    state = {"failed": 0, "session": 0, "t0": time.perf_counter(), "saved": time.monotonic(), "dirty": False}

    def report():
        if progress is not None:
            progress(Progress(done=runs_done, total=study.total, failed=state["failed"],
                              session_runs=state["session"], elapsed=time.perf_counter() - state["t0"]))

    def save_manifest():
        man["chunks"] = sorted(done)
        man["complete"] = len(done) == n_chunks
        _write_json(out / MANIFEST, man)
        state["saved"], state["dirty"] = time.monotonic(), False

    def finished(chunk: int, rows: list[dict]) -> None:
        nonlocal runs_done
        _write_chunk(out, chunk, rows, schema)
        done.add(chunk)
        runs_done += len(rows)
        state["session"] += len(rows)
        state["failed"] += sum(r["termination"] == ERROR for r in rows)
        state["dirty"] = True
        if len(done) == n_chunks or time.monotonic() - state["saved"] >= MANIFEST_EVERY:
            save_manifest()
        report()

    bounds = {c: (c * cs, min(study.total, (c + 1) * cs)) for c in todo}
    report()
    args = (t_final, eng.key, sha, batch)
    if not todo:
        return man
    try:
        if client is None and workers == 0:
            for c in todo:
                finished(c, run_rows(study, *bounds[c], *args))
            return man
        shipment = LibraryShipment.of(eng)
        if client is None and pool == "process":
            _run_pool(study, bounds, args, shipment, workers, finished, notice)
        elif client is None and pool == "dask":
            with _local_cluster(workers) as cl:
                if on_cluster is not None:
                    on_cluster(cl)
                _run_dask(cl, study, bounds, args, shipment, finished)
        elif client is not None:
            if on_cluster is not None:
                on_cluster(client)
            _run_dask(client, study, bounds, args, shipment, finished)
        else:
            raise SimulationError(f"pool {pool!r}: use 'process' or 'dask'")
    finally:
        if state["dirty"] or len(done) < n_chunks:
            # interrupted or failed: the manifest lists what is there, also a chunk whose file
            # landed just before the signal
            with contextlib.suppress(SimulationError, OSError):
                done.update(_done_chunks(out, n_chunks))
                save_manifest()
    return man


# ---------------------------------------------------------------------------------------
# local workers


def _die_with(parent: int) -> None:
    """End this worker when its client ``parent`` ends, however it ends (SIGKILL, OOM killer)."""
    armed = False
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the client died before the kernel was asked
        os._exit(1)
    if not armed:
        def watch():
            while os.getppid() == parent:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, name="hybridform-parent-watch", daemon=True).start()


def _pool_worker(shipment: LibraryShipment, parent: int) -> None:
    """A pool worker's initializer: die with the client, leave Ctrl-C to it (the client stops
    the pool; a worker's KeyboardInterrupt would only print a traceback), load the library."""
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    install(shipment)


def _kill_pool(ex) -> None:
    """Stop a pool now (Ctrl-C, an error): its chunks in flight are lost anyway."""
    for p in list((getattr(ex, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            p.kill()
    ex.shutdown(wait=False, cancel_futures=True)


def _run_pool(study, bounds, args, shipment, workers, finished, notice) -> None:
    """Chunks on a process pool, at most ``2 × workers`` in flight; when a worker dies the
    pool breaks, and its lost chunks run again on a fresh one."""
    from concurrent.futures import ALL_COMPLETED, FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    todo = sorted(bounds, reverse=True)  # a stack: the lowest chunk first
    strikes: Counter = Counter()
    while todo:
        ex = ProcessPoolExecutor(workers, initializer=_pool_worker, initargs=(shipment, os.getpid()))
        inflight: dict = {}
        lost: list[int] = []
        try:
            while (todo or inflight) and not lost:
                while todo and len(inflight) < 2 * workers:
                    c = todo.pop()
                    try:
                        inflight[ex.submit(run_rows, study, *bounds[c], *args)] = c
                    except BrokenProcessPool:
                        lost.append(c)
                        break
                if lost:
                    break
                ready, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for f in sorted(ready, key=inflight.get):
                    c = inflight.pop(f)
                    try:
                        rows = f.result()
                    except BrokenProcessPool:
                        lost.append(c)
                        continue
                    finished(c, rows)
            if lost:  # the pool is broken: what is still in flight finished just before, or is lost
                wait(inflight, return_when=ALL_COMPLETED)
                for f, c in sorted(inflight.items(), key=lambda fc: fc[1]):
                    if f.exception() is None:
                        finished(c, f.result())
                    else:
                        lost.append(c)
        except BaseException:
            _kill_pool(ex)
            raise
        ex.shutdown(wait=True)
        if not lost:
            continue
        for c in lost:
            strikes[c] += 1
        worst = max(lost, key=lambda c: strikes[c])
        if strikes[worst] >= POOL_STRIKES:
            lo, hi = bounds[worst]
            raise WorkersLost(f"a worker process died {strikes[worst]} times running chunk {worst} (runs {lo}.."
                              f"{hi - 1}): a crash in the simulator, or too little memory; the chunks written "
                              "are kept: run again with --resume (or with --workers 0 to see the error)")
        notice(f"a worker process died (killed, or out of memory): running its {len(lost)} unfinished chunk(s) "
               "again on a fresh pool")
        todo.extend(sorted(lost, reverse=True))


@contextlib.contextmanager
def _local_cluster(workers: int):
    """A Dask ``LocalCluster`` on loopback whose worker processes ignore SIGINT (inherited from
    here while they start): Ctrl-C reaches the client alone, which shuts the cluster down,
    instead of every nanny and worker printing its own traceback."""
    import logging

    from distributed import Client, LocalCluster

    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=":0", silence_logs=logging.CRITICAL)
    finally:
        if main:
            signal.signal(signal.SIGINT, old)
    try:
        with cluster, Client(cluster) as cl:
            yield cl
    except KeyboardInterrupt:
        # the cluster's own loggers would report each worker it stops as a failure: the user asked
        for name in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        raise


def _run_dask(client, study, bounds, args, shipment, finished) -> None:
    """Chunks as Dask tasks, at most 4 per worker thread in flight (at least 16): the
    scheduler never holds a study's whole task list, and workers that join later get work."""
    from distributed import as_completed

    ship_to_dask(client, shipment)
    token = uuid.uuid4().hex[:12]  # keys unique per session: a resumed sweep never meets an old result
    todo = sorted(bounds, reverse=True)  # a stack: the lowest chunk first
    threads = 0
    with contextlib.suppress(Exception):  # the window only sizes the queue
        threads = sum(int(w.get("nthreads", 1)) for w in client.scheduler_info().get("workers", {}).values())
    window = max(16, 4 * (threads or 1))
    futs: dict = {}

    def submit():
        c = todo.pop()
        lo, hi = bounds[c]
        f = client.submit(run_rows, study, lo, hi, *args, key=f"hybridform-chunk-{c:06d}-{token}", pure=False)
        futs[f] = c
        return f

    queue = as_completed([submit() for _ in range(min(window, len(todo)))])
    try:
        for f in queue:
            c = futs.pop(f)
            try:
                rows = f.result()
            except Exception as exc:  # KilledWorker after repeated deaths, a lost cluster
                raise SimulationError(f"the cluster failed on chunk {c} ({type(exc).__name__}: {exc}); the "
                                      "chunks written so far are kept: run again with --resume") from None
            f.release()
            finished(c, rows)
            if todo:
                queue.add(submit())
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futs))
        raise
