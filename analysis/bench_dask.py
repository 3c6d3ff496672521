"""Benchmark: a study on a real Dask cluster of separate processes, next to the process pool and
the in-process sweep, in one run on one machine.

Starts ``dask scheduler`` and ``--dask-workers`` N ``dask worker --nthreads T`` processes on
loopback (as a user's cluster would be started, each a process of its own), connects a client,
and runs the same Fig. 5 study (the default perturbation, ``--runs`` runs, chunks of
``--chunk-size``) three ways:

* **in-process** (``--workers 0``), on the first ``--serial-runs`` runs (the baseline);
* **process pool** with N × T workers (capped by the usable cores, as ``--workers`` is);
* **Dask**: :func:`run_study` with ``client=`` the cluster above (the ``--scheduler`` path).

Each configuration runs ``--rounds`` times, the order rotating from round to round (the
cluster is started once, its start timed), into a fresh directory each time; medians are
reported, with the load average before and after (the first and last round). For each: throughput (runs / wall time from submission to the last row), CPU per run (every
process involved: this one, pool children, scheduler, nannies and workers), time from
submission to the first row, per-task overhead — the slot time not spent inside runs,
``(slots × wall − Σ run wall_seconds) / tasks``, where slots are the worker threads or
processes — and the load average before and after. Rows are checked identical (every column
but ``wall_seconds``) between the three (on the in-process runs' prefix).

Usage::

    .venv/bin/python analysis/bench_dask.py [--runs 3000] [--dask-workers 1] [--nthreads 2]
        [--out reports/sweep/bench_dask.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "fig5_line_triangle.toml"


def _cpu(pids) -> float:
    """[s] user + system CPU of the processes ``pids`` and their descendants (now)."""
    import psutil

    total = 0.0
    for pid in pids:
        try:
            p = psutil.Process(pid)
            procs = [p, *p.children(recursive=True)]
        except psutil.Error:
            continue
        for q in procs:
            try:
                t = q.cpu_times()
                total += t.user + t.system
            except psutil.Error:
                pass
    return total


def _self_cpu() -> float:
    import resource

    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _measure(label, run, study, out, slots, cluster_pids=()):
    """Run ``run(progress)`` once; the figures of one configuration."""
    from hybridform.simulation import read_results

    first = []

    def progress(p):
        if p.session_runs and not first:
            first.append(time.perf_counter())

    load0 = os.getloadavg()
    cpu0 = _self_cpu() + _cpu(cluster_pids)
    t0 = time.perf_counter()
    run(progress)
    wall = time.perf_counter() - t0
    cpu = _self_cpu() + _cpu(cluster_pids) - cpu0
    load1 = os.getloadavg()
    table = read_results(out)
    runs = table.num_rows
    inside = float(sum(table.column("wall_seconds").to_pylist()))
    import pyarrow.compute as pc

    man = json.loads((Path(out) / "_manifest.json").read_text())
    tasks = math.ceil(runs / man["chunk_size"])
    return {"config": label, "runs": runs, "slots": slots, "wall_s": wall, "runs_per_s": runs / wall,
            "cpu_ms_per_run": 1e3 * cpu / runs, "first_row_s": (first[0] - t0) if first else float("nan"),
            "overhead_ms_per_task": 1e3 * (slots * wall - inside) / tasks, "tasks": tasks,
            "errors": int(pc.sum(pc.equal(table.column("termination"), "error")).as_py() or 0),
            "load_before": load0[0], "load_after": load1[0]}, table


def _norm(table, n=None):
    t = table.drop_columns(["wall_seconds"])
    rows = t.to_pylist()[:n]
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


def _start_cluster(tmp: Path, n: int, nthreads: int):
    """``dask scheduler`` and n ``dask worker`` processes on loopback; (procs, scheduler file)."""
    bin_dir = Path(sys.executable).parent
    dask = str(bin_dir / "dask") if (bin_dir / "dask").exists() else shutil.which("dask")
    sf = tmp / "scheduler.json"
    log = open(tmp / "cluster.log", "w")  # noqa: SIM115 - closed with the cluster
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sf)], stdout=log, stderr=log, start_new_session=True)]
    deadline = time.monotonic() + 60
    while not sf.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    for _ in range(n):
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sf), "--nthreads", str(nthreads),
                                       "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                      stdout=log, stderr=log, start_new_session=True))
    return procs, sf, log


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3000)
    ap.add_argument("--serial-runs", type=int, default=300, help="runs of the in-process baseline (a prefix)")
    ap.add_argument("--dask-workers", type=int, default=1, help="`dask worker` processes")
    ap.add_argument("--nthreads", type=int, default=2, help="threads per dask worker")
    ap.add_argument("--chunk-size", type=int, default=None, help="runs per task (default: run_study's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=1, help="repetitions of each configuration (medians reported)")
    ap.add_argument("--out", default=None, help="write the figures as JSON here (and a .txt beside it)")
    args = ap.parse_args(argv)

    from distributed import Client

    from hybridform.simulation import run_study
    from hybridform.simulation._campaign import worker_cap
    from hybridform.simulation._study_reader import load_study

    study = load_study(MODEL, None, runs=args.runs, seed=args.seed)
    serial = load_study(MODEL, None, runs=min(args.serial_runs, args.runs), seed=args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="bench-dask-"))
    rounds: dict = {}
    tables: dict = {}
    procs, log = [], None
    try:
        cs = {"chunk_size": args.chunk_size} if args.chunk_size else {}
        run_study(serial, tmp / "warm", workers=0, **cs)  # the compiled library in the cache, first-call costs paid
        k, _ = worker_cap(args.dask_workers * args.nthreads)
        t_start = time.perf_counter()
        procs, sf, log = _start_cluster(tmp, args.dask_workers, args.nthreads)
        client = Client(scheduler_file=str(sf), timeout=60)
        client.wait_for_workers(args.dask_workers, timeout=120)
        start_s = time.perf_counter() - t_start
        dask_label = f"dask: scheduler + {args.dask_workers} worker(s) × {args.nthreads} threads"
        configs = [
            ("in-process", "in-process (--workers 0)", serial, 1, (), lambda st, out, pr: run_study(
                st, out, workers=0, progress=pr, **cs)),
            ("pool", f"process pool, {k} workers", study, k, (), lambda st, out, pr: run_study(
                st, out, workers=k, pool="process", progress=pr, **cs)),
            ("dask", dask_label, study, args.dask_workers * args.nthreads, [p.pid for p in procs],
             lambda st, out, pr: run_study(st, out, client=client, progress=pr, **cs)),
        ]
        try:
            for rnd in range(args.rounds):
                for j in range(len(configs)):
                    key, label, st, slots, pids, fn = configs[(j + rnd) % len(configs)]
                    out = tmp / f"{key}-{rnd}"
                    r, tables[key] = _measure(label, lambda pr, st=st, out=out, fn=fn: fn(st, out, pr), st, out,
                                              slots, cluster_pids=pids)
                    rounds.setdefault(key, []).append(r)
                    shutil.rmtree(out, ignore_errors=True)
        finally:
            client.close()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        if log is not None:
            log.close()
        shutil.rmtree(tmp, ignore_errors=True)
    import statistics

    results = []
    for key in ("in-process", "pool", "dask"):
        rs = rounds[key]
        med = {f: statistics.median(r[f] for r in rs) for f in ("wall_s", "runs_per_s", "cpu_ms_per_run",
                                                               "first_row_s", "overhead_ms_per_task")}
        results.append(dict(rs[0], **med, load_before=rs[0]["load_before"], load_after=rs[-1]["load_after"],
                            rounds=[{f: r[f] for f in ("runs_per_s", "cpu_ms_per_run", "first_row_s",
                                                       "load_before")} for r in rs]))
    results[-1]["cluster_start_s"] = start_s
    n = tables["in-process"].num_rows
    identical = (_norm(tables["pool"]) == _norm(tables["dask"])
                 and _norm(tables["pool"], n) == _norm(tables["in-process"]))
    lines = [f"Fig. 5 default perturbation, {args.runs} runs (in-process: the first {n}), medians of {args.rounds} "
             f"round(s) in rotating order; python "
             f"{platform.python_version()}, {os.cpu_count()} cores, load average at start "
             f"{results[0]['load_before']:.2f}",
             f"{'configuration':<44} {'runs':>5} {'runs/s':>7} {'CPU ms/run':>10} {'1st row s':>9} "
             f"{'overhead ms/task':>16} {'tasks':>5} {'load':>11}"]
    for r in results:
        lines.append(f"{r['config']:<44} {r['runs']:>5} {r['runs_per_s']:>7.1f} {r['cpu_ms_per_run']:>10.1f} "
                     f"{r['first_row_s']:>9.2f} {r['overhead_ms_per_task']:>16.1f} {r['tasks']:>5} "
                     f"{r['load_before']:>5.2f}→{r['load_after']:<5.2f}")
    d = results[-1]
    lines.append(f"dask cluster start (scheduler + workers, until all joined): {d['cluster_start_s']:.1f} s")
    lines.append(f"rows identical across the three (all columns but wall_seconds): {identical}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"results": results, "identical": identical, "argv": sys.argv[1:]}, indent=1))
        out.with_suffix(".txt").write_text(text + "\n")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
