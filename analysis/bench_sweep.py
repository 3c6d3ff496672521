"""Benchmark: robustness sweeps over perturbed Fig. 5 models — what a sweep run costs against a
bare run (``--mode cost``, the default), throughput of `hybridform sweep` (``--mode
throughput``) and the per-sample cost before/after the compiled library became
structure-only (``--mode compile``).

Cost of a sweep run (``--mode cost``; ``--quick``: 60 + 72 runs, 3 rounds, under 2 minutes on
an idle 2-core machine), every figure printed by one run of the script:

* **in-process, against a bare run of the same models** (goal ≤ 1.15×): ``hf.simulate`` on
  the default perturbation's models (built beforehand) against ``hf.sweep(model, seeds)``
  on the same seeds; ``hf.simulate`` on the models of a study file (``--study``, by default
  the committed Fig. 5 gain study) against the CLI ``hybridform sweep MODEL --study FILE
  --workers 0 --out DIR``, called in this process (``hybridform.cli.main``: study check,
  draws, batch chunks, Parquet, manifest, summary);
* **1 against 2 workers** (goal ≥ 1.8× on an idle machine): ``hf.sweep`` on a
  ``ProcessPoolExecutor`` of 1 and 2 workers started beforehand, and ``hybridform sweep
  --workers 1 / 2`` end to end (its pool start included), plus the fixed cost of a 2-run
  sweep on each, and the speedup beyond it;
* per figure: median wall and CPU time per run (CPU of every process involved: this one, the
  CLI's reaped pool children, the live workers of the pre-started pools), the cores it got
  (CPU / wall) and the load average before and after; ``--rounds`` rotating rounds; the CPU
  per run shows whether 2 workers do the same work as 1 when a shared machine hides the
  speedup;
* where an in-process sweep run's time goes: the CPU per run of each stage timed alone;
* rows checked identical in-process / 1 / 2 workers (every column but wall time).

Throughput (one run of this script measures every configuration, same study, same machine):

* **bare loop**: ``hf.run_sample(model, seed_i)`` in a Python loop — the baseline, no chunks,
  no rows, no files;
* **in-process**: :func:`run_study` with ``workers=0`` (the ``--workers 0`` path: study draws,
  run statistics, Parquet chunks, manifest);
* **process pool** with 1 and 2 workers, timed end to end (pool start-up included, as
  ``--workers K`` does it), and **Dask LocalCluster** with 1 and 2 worker processes, on a
  cluster started once (its start-up timed separately);
* each configuration ``--rounds`` times, in rotating order, medians reported; besides wall
  time, the CPU time of every process involved (this one, pool children, Dask workers), so the
  per-run overhead of each path against the bare loop — (CPU − bare CPU) / runs — does not
  depend on what else the shared machine is doing;
* optionally (``--big N``) N runs on the fastest 2-worker configuration (the issue's 10,000).

The study is the default perturbation (``--runs N`` without a study: hf.Perturbation(), seeded
per run). Rows are checked identical (all columns but wall time) across configurations.

Batch path against the per-run path (``--mode batch``), the engine's two sweep targets:

* (a) a sweep run in-process against a bare ``hf.simulate`` of the same (perturbed) model,
  models built beforehand: ``hf.sweep`` and ``run_study`` (``--workers 0``: draws, Parquet
  chunks, manifest) — goal ≤ 1.15×;
* (b) two local workers against one (``run_study`` on a process pool, pool start-up
  included; ``hf.sweep`` on a ``ProcessPoolExecutor`` started beforehand) — goal ≥ 1.8× on an
  idle machine;
* each **before** (the per-run path: one ``hf.simulate`` and numpy reductions per run,
  ``batch=False``; one run per executor task) and **after** (the batch entry point, chunks);
  ``--rounds`` rotating rounds, medians, the load average printed beside every figure (2
  cores shared with other jobs make (b) a lower bound). Rows are checked identical.

Compile comparison (``--mode compile``):

Each sample is the bundled Fig. 5 model (or ``--model``) perturbed by
:class:`hybridform.Perturbation` (initial positions jittered, every behaviour gain
× U(0.8, 1.2)), seeded by its index, simulated to the end.

* **before** (emulated): what a sweep cost when every number was compiled into the C
  source — each distinct parameter set needed its own library. Emulated by running each of
  ``--baseline-samples`` samples against a fresh, empty cache directory with the in-process
  memo cleared, so it pays code generation + gcc + the run (the generated code is now the
  same for every sample, so this is the old per-sample cost up to the size of the source).
* **first compile**: the cold cost of the one library a sweep now needs (structure build
  + code generation + gcc), from the first *before* sample.
* **after**: ``--samples`` samples through :func:`hybridform.sweep` with the library in
  the cache: one compiled library serves them all. ``--workers N`` also runs them on a
  ``ProcessPoolExecutor`` (wall time per sample; workers load the library from the cache).

Prints medians per sample and the ratio. Timings are wall clock on a shared machine:
compare medians within one run.

Usage::

    .venv/bin/python analysis/bench_sweep.py [--quick] [--runs 400] [--study-runs 10] [--rounds 5]
        [--study reports/sweep/fig5_gains.toml] [--out reports/sweep/bench_sweep.json]
    .venv/bin/python analysis/bench_sweep.py --mode throughput [--runs 1000] [--big 10000] [--out reports/sweep/bench_throughput.json]
    .venv/bin/python analysis/bench_sweep.py --mode batch [--runs 200] [--rounds 3] [--out reports/sweep/bench_batch.json]
    .venv/bin/python analysis/bench_sweep.py --mode compile [--samples 40] [--baseline-samples 3] [--workers 2]
        [--model models/fig5_line_triangle.toml] [--out reports/sweep/bench_compile.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cpu_now(pools: dict) -> float:
    """CPU [s] of this process, its reaped children (the pools of the command line and of
    run_study) and the live workers of the pre-started ``pools`` (from /proc: they are
    reaped only at the end)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = time.process_time() + r.ru_utime + r.ru_stime
    for ex in pools.values():
        for pid in list(getattr(ex, "_processes", {}) or {}):
            with contextlib.suppress(OSError, ValueError, IndexError):
                f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                total += (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _rows_equal(a, b) -> bool:
    import math

    def norm(t):
        t = t.drop_columns(["wall_seconds"])
        return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in t.to_pylist()]

    return norm(a) == norm(b)


def _cost(args) -> int:
    """``--mode cost`` (the default): what a sweep run costs against a bare run, and 1 vs 2
    workers — every figure of the module docstring's first list, in one run."""
    import io
    import math
    from concurrent.futures import ProcessPoolExecutor

    import hybridform as hf
    from hybridform.cli import main as cli_main
    from hybridform.simulation import read_results
    from hybridform.simulation._study_reader import load_study

    if args.quick:
        runs, study_runs, rounds = 60, 2, 3
    else:
        runs, study_runs, rounds = args.runs, args.study_runs, args.rounds
    model = hf.load(args.model)
    default = load_study(args.model, None, runs=runs, seed=args.seed)
    dmodels = [default.run(i).model for i in range(runs)]
    seeds = [default.run(i).seed for i in range(runs)]
    study = load_study(args.model, args.study, runs=study_runs)
    specs = [study.run(i) for i in range(study.total)]
    smodels = [s.model for s in specs if s.model is not None]
    pert = hf.Perturbation()
    hf.simulate(dmodels[0])  # library compiled or loaded, first-call costs paid
    hf.sweep(model, seeds[:2], pert)
    import pyarrow.parquet  # noqa: F401  (a one-off import, not a per-run cost)

    lines: list[str] = []

    def say(line):
        print(line, flush=True)
        lines.append(line)

    load = lambda: os.getloadavg()[0]  # noqa: E731
    rel = lambda p: os.path.relpath(p, ROOT) if os.path.isabs(p) else p  # noqa: E731
    say(f"model {model.name} ({rel(args.model)}): hf.sweep on {runs} runs of the default perturbation "
        f"(seed {args.seed}); hybridform sweep on the study {rel(args.study)} ({study.total} runs, "
        f"{len(smodels)} buildable); {rounds} rotating rounds, medians; {os.cpu_count()} cores; load average "
        f"{load():.2f} at start{' (--quick)' if args.quick else ''}")
    pools: dict[int, ProcessPoolExecutor] = {}
    got: dict[str, list] = {}

    def cpu_now() -> float:
        return _cpu_now(pools)

    def bare(ms):
        def go():
            for m in ms:
                hf.simulate(m)
        return go

    def sweep_on(key, workers=0):
        def go():
            got[key] = [s.row for s in hf.sweep(model, seeds, pert, executor=pools.get(workers))]
        return go

    def cli_on(key, workers, tiny=False):
        what = ["--runs", "2"] if tiny else ["--study", args.study, "--runs", str(study_runs)]

        def go():
            with tempfile.TemporaryDirectory(prefix="hf-bench-cost-") as d, \
                    contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
                code = cli_main(["sweep", args.model, *what, "--workers", str(workers), "--out",
                                 str(Path(d) / "out"), "--quiet"])
                if code != 0:
                    raise SystemExit(f"hybridform sweep exited {int(code)}: {err.getvalue().strip()}")
                got[key] = read_results(Path(d) / "out").drop_columns(["wall_seconds"]).to_pylist()
        return go

    configs = {
        "bare_default": ("bare hf.simulate, default-perturbation models", runs, bare(dmodels)),
        "sweep": ("hf.sweep in-process", runs, sweep_on("sweep")),
        "bare_study": ("bare hf.simulate, the study's models", len(smodels), bare(smodels)),
        "cli": ("hybridform sweep --workers 0", study.total, cli_on("cli", 0)),
        "sweep_pool1": ("hf.sweep, ProcessPoolExecutor(1)", runs, sweep_on("sweep_pool1", 1)),
        "sweep_pool2": ("hf.sweep, ProcessPoolExecutor(2)", runs, sweep_on("sweep_pool2", 2)),
        "cli_pool1": ("hybridform sweep --workers 1 (e2e)", study.total, cli_on("cli_pool1", 1)),
        "cli_pool2": ("hybridform sweep --workers 2 (e2e)", study.total, cli_on("cli_pool2", 2)),
        "fixed_1": ("hybridform sweep --runs 2 --workers 1 (e2e)", 1, cli_on("fixed_1", 1, tiny=True)),
        "fixed_2": ("hybridform sweep --runs 2 --workers 2 (e2e)", 1, cli_on("fixed_2", 2, tiny=True)),
    }
    walls = {k: [] for k in configs}
    cpus = {k: [] for k in configs}
    loads = {k: [] for k in configs}
    try:
        for w in (1, 2):
            pools[w] = ProcessPoolExecutor(w)
            list(pools[w].map(int, range(w)))  # started before timing
            hf.sweep(model, seeds[:4 * w], pert, executor=pools[w])  # library loaded in every worker
        order = list(configs)
        for r in range(rounds):
            for key in order[r % len(order):] + order[:r % len(order)]:  # rotate: no config always first
                l0, c0, t0 = load(), cpu_now(), time.perf_counter()
                configs[key][2]()
                walls[key].append(time.perf_counter() - t0)
                cpus[key].append(cpu_now() - c0)
                loads[key].append((l0, load()))
    finally:
        for ex in pools.values():
            ex.shutdown()
    n = {k: c[1] for k, c in configs.items()}
    per = {k: 1e3 * statistics.median(v) / n[k] for k, v in walls.items()}
    cpu = {k: 1e3 * statistics.median(v) / n[k] for k, v in cpus.items()}
    lo = {k: (min(a for a, _ in v), max(b for _, b in v)) for k, v in loads.items()}

    def fig(k):
        return (f"{per[k]:6.2f} ms/run wall, {cpu[k]:5.2f} ms/run CPU = {cpu[k] / per[k]:.2f} cores (load "
                f"{lo[k][0]:.2f} -> {lo[k][1]:.2f}; walls {', '.join(f'{w:.2f}' for w in walls[k])} s)")

    ratios = {}
    say("-- a sweep run against a bare run of the same model (goal <= 1.15x) --")
    for k, base in (("sweep", "bare_default"), ("cli", "bare_study")):
        say(f"{configs[base][0]:<48} {fig(base)}")
        ratios[f"{k} / {base}"] = {"wall": per[k] / per[base], "cpu": cpu[k] / cpu[base]}
        say(f"{configs[k][0]:<48} {fig(k)}")
        say(f"{'':<4}ratio {per[k] / per[base]:.2f}x wall, {cpu[k] / cpu[base]:.2f}x CPU")
    say("-- two workers against one, process pool (goal >= 1.8x on an idle machine) --")
    for a, b in (("sweep_pool1", "sweep_pool2"), ("cli_pool1", "cli_pool2")):
        say(f"{configs[a][0]:<48} {fig(a)}")
        say(f"{configs[b][0]:<48} {fig(b)}")
        ratios[f"{b} vs {a}"] = {"speedup": per[a] / per[b], "cpu": cpu[b] / cpu[a]}
        say(f"{'':<4}speedup {per[a] / per[b]:.2f}x; CPU per run 2 / 1 worker(s) {cpu[b] / cpu[a]:.2f}x "
            f"(equal work: on 2 idle cores the speedup is bounded by {2 * cpu[a] / cpu[b]:.2f}x)")
    fixed = {k: 1e-3 * per[f"fixed_{k}"] for k in (1, 2)}  # [s] a 2-run sweep: pool start, files, summary
    for k in (1, 2):
        say(f"{configs[f'fixed_{k}'][0]:<48} {1e3 * fixed[k]:6.1f} ms wall, {cpu[f'fixed_{k}']:5.1f} ms CPU "
            f"(load {lo[f'fixed_{k}'][0]:.2f} -> {lo[f'fixed_{k}'][1]:.2f}): the fixed cost of a sweep")
    w1, w2 = (statistics.median(walls[f"cli_pool{k}"]) - fixed[k] for k in (1, 2))
    ratios["cli_pool2 vs cli_pool1, beyond the fixed cost"] = {"speedup": w1 / w2}
    say(f"{'':<4}hybridform sweep, 2 vs 1 workers beyond that fixed cost: {w1 / w2:.2f}x")

    breakdown = _breakdown(model, default, study, runs)
    say("-- where a sweep run's time goes in this process (CPU per run, measured stage by stage) --")
    for k, v in breakdown.items():
        say(f"{k:<78} {v:6.3f} ms")

    def norm(rows):
        return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]

    same_sweep = all(norm(got[k]) == norm(got["sweep"]) for k in ("sweep_pool1", "sweep_pool2"))
    same_cli = all(norm(got[k]) == norm(got["cli"]) for k in ("cli_pool1", "cli_pool2"))
    say(f"rows identical in-process / 1 / 2 workers (all columns but wall time): hf.sweep {same_sweep}, "
        f"hybridform sweep {same_cli}")
    say(f"load average at end {load():.2f} ({os.cpu_count()} cores shared with other jobs: the wall-clock "
        f"figures are what the machine gave; CPU per run is the load-independent one)")
    if args.out:
        import platform

        res = {"model": rel(args.model), "study": rel(args.study), "quick": args.quick, "runs": runs,
               "study_runs": study.total, "rounds": rounds, "seed": args.seed, "cores": os.cpu_count(),
               "python": platform.python_version(), "hybridform": hf.__version__, "wall_s": walls, "cpu_s": cpus,
               "load_average_before_after": loads, "median_ms_per_run": per, "median_cpu_ms_per_run": cpu,
               "ratios": ratios, "breakdown_cpu_ms_per_run": breakdown, "rows_identical": {"sweep": same_sweep, "cli": same_cli}}
        _write_atomic(Path(args.out), json.dumps(res, indent=1))
        _write_atomic(Path(args.out).with_suffix(".txt"), "\n".join(lines) + "\n")
    return 0


def _breakdown(model, default, study, runs: int) -> dict:
    """CPU [ms] per run of each stage of an in-process sweep run, each timed alone over the
    runs of ``default`` (hf.sweep's stages) and of ``study`` (hybridform sweep's), repeated 3
    times, the fastest kept (the stage's own cost, least disturbed by other jobs)."""
    import hybridform as hf
    from hybridform.model import validate
    from hybridform.simulation import _batch, read_results
    from hybridform.simulation._campaign import FORMAT, MANIFEST, _schema, _write_chunk, _write_json, run_rows

    seeds = [default.run(i).seed for i in range(runs)]
    pert = hf.Perturbation()
    dmodels = [hf.perturb(model, s, pert) for s in seeds]
    specs = [study.run(i) for i in range(study.total)]
    smodels = [s.model for s in specs if s.model is not None]
    rows = run_rows(study, 0, study.total)
    schema = _schema(study)

    def cpu(fn, n) -> float:
        best = float("inf")
        for _ in range(3):
            c0 = time.process_time()
            fn()
            best = min(best, time.process_time() - c0)
        return 1e3 * best / n

    def write():  # one file per chunk of 50 rows, as the sweep writes them
        with tempfile.TemporaryDirectory(prefix="hf-bench-parquet-") as d:
            for c, a in enumerate(range(0, len(rows), 50)):
                _write_chunk(Path(d), c, rows[a:a + 50], schema)

    keep = tempfile.TemporaryDirectory(prefix="hf-bench-read-")
    written = Path(keep.name)
    for c, a in enumerate(range(0, len(rows), 50)):
        _write_chunk(written, c, rows[a:a + 50], schema)
    _write_json(written / MANIFEST, {"format": FORMAT})
    out = {
        "hf.sweep: perturb (hf.perturb)": cpu(lambda: [hf.perturb(model, s, pert) for s in seeds], runs),
        "hf.sweep: the model rules on the perturbed model (hf.validate)": cpu(lambda: [validate(m) for m in dmodels],
                                                                             runs),
        "hf.sweep: batch_outcomes (one C call per chunk of 50, Python around it)": cpu(
            lambda: [_batch.batch_outcomes(dmodels[a:a + 50]) for a in range(0, runs, 50)], runs),
        "hybridform sweep: the run's model from the study (study.run: draw, read, rules)": cpu(
            lambda: [study.run(i) for i in range(study.total)], study.total),
        "hybridform sweep: batch_outcomes (per chunk of 50)": cpu(
            lambda: [_batch.batch_outcomes(smodels[a:a + 50]) for a in range(0, len(smodels), 50)], len(smodels)),
        "hybridform sweep: run_rows, everything of a chunk (the two above + rows)": cpu(
            lambda: [run_rows(study, a, min(study.total, a + 50)) for a in range(0, study.total, 50)], study.total),
        "hybridform sweep: Parquet writing of the rows (a file per 50 rows)": cpu(write, study.total),
        "hybridform sweep: reading them back (read_results)": cpu(lambda: read_results(written), study.total),
        "bare hf.simulate of the study's models": cpu(lambda: [hf.simulate(m) for m in smodels], len(smodels)),
    }
    keep.cleanup()
    return out


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _throughput(args) -> int:
    import platform
    import statistics

    import hybridform as hf
    from hybridform.simulation import read_results, run_study
    from hybridform.simulation._study import run_seed
    from hybridform.simulation._study_reader import load_study

    model = hf.load(args.model)
    n = args.runs
    study = load_study(args.model, None, runs=n, seed=args.seed)
    hf.run_sample(model, 0)  # library compiled / loaded, first-call costs paid
    import pyarrow.parquet  # noqa: F401  (a one-off import, ≈0.5 s, not a per-run cost)

    res: dict = {"model": os.path.relpath(args.model, ROOT), "runs": n, "rounds": args.rounds, "seed": args.seed,
                 "load_average_before": os.getloadavg(), "cores": os.cpu_count(), "python": platform.python_version(),
                 "hybridform": hf.__version__}

    def say(line):
        print(line, flush=True)
        lines.append(line)

    lines: list[str] = []
    say(f"model {model.name}: {n} runs of the default perturbation (seed {args.seed}) per measurement, "
        f"{args.rounds} alternating rounds; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")

    def children_cpu():
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    tables = {}
    clusters = {}

    def bare():
        for i in range(n):
            hf.run_sample(model, run_seed(args.seed, i))

    def study_on(key, **kw):
        def go():
            with tempfile.TemporaryDirectory(prefix="hf-bench-sweep-") as d:
                run_study(study, Path(d) / "out", model_path=args.model, **kw)
                tables[key] = read_results(Path(d) / "out")
        return go

    configs = {"bare": ("bare loop of run_sample", bare),
               "in_process": ("in-process (--workers 0)", study_on("in_process", workers=0)),
               "pool_1": ("process pool, 1 worker (e2e)", study_on("pool_1", workers=1, pool="process")),
               "pool_2": ("process pool, 2 workers (e2e)", study_on("pool_2", workers=2, pool="process"))}
    if not args.skip_dask:
        from distributed import Client, LocalCluster

        for k in (1, 2):
            t0 = time.perf_counter()
            cl = LocalCluster(n_workers=k, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=":0", silence_logs=50)
            client = Client(cl)
            res[f"dask_{k}_startup_s"] = time.perf_counter() - t0
            clusters[k] = (cl, client)
            configs[f"dask_{k}"] = (f"dask LocalCluster, {k} worker(s)", study_on(f"dask_{k}", client=client))
    walls = {k: [] for k in configs}
    cpus = {k: [] for k in configs}
    try:
        order = list(configs)
        for r in range(args.rounds):
            for key in order[r % len(order):] + order[:r % len(order)]:  # rotate: no config always first
                label, fn = configs[key]
                dask_k = int(key[-1]) if key.startswith("dask") else 0
                wcpu0 = sum(clusters[dask_k][1].run(time.process_time).values()) if dask_k else 0.0
                c0, ch0, t0 = time.process_time(), children_cpu(), time.perf_counter()
                fn()
                wall = time.perf_counter() - t0
                cpu = time.process_time() - c0 + children_cpu() - ch0
                if dask_k:
                    cpu += sum(clusters[dask_k][1].run(time.process_time).values()) - wcpu0
                walls[key].append(wall)
                cpus[key].append(cpu)
    finally:
        for cl, client in clusters.values():
            client.close()
            cl.close()
    med_w = {k: statistics.median(v) for k, v in walls.items()}
    med_c = {k: statistics.median(v) for k, v in cpus.items()}
    res["wall_s"], res["cpu_s"], res["median_wall_s"], res["median_cpu_s"] = walls, cpus, med_w, med_c
    for key, (label, _) in configs.items():
        over = (med_c[key] - med_c["bare"]) / n
        say(f"{label:<34} {n / med_w[key]:6.1f} runs/s (median wall {med_w[key]:6.2f} s, "
            f"{', '.join(f'{w:.1f}' for w in walls[key])}); CPU {1e3 * med_c[key] / n:6.2f} ms/run, "
            f"overhead vs bare {1e3 * over:+6.2f} ms CPU/run")
    for k in (1, 2):
        if f"dask_{k}_startup_s" in res:
            say(f"dask LocalCluster start-up, {k} worker(s): {res[f'dask_{k}_startup_s']:.2f} s")
    same = {k: _rows_equal(tables["in_process"], t) for k, t in tables.items()}
    res["rows_identical"] = same
    say(f"rows identical to in-process (all columns but wall time): {all(same.values())}")
    two = [k for k in ("pool_2", "dask_2") if k in med_w]
    best = min(two, key=med_w.get)
    ratio = med_w["in_process"] / med_w[best]
    res["fastest_two_worker"], res["two_workers_vs_in_process"] = best, ratio
    say(f"fastest 2-worker path: {best}, {ratio:.2f}x in-process serial (goal >= 1.7x); "
        f"{n / med_w[best]:.1f} runs/s (goal >= 85 runs/s)")
    if args.big:
        big = load_study(args.model, None, runs=args.big, seed=args.seed)
        with tempfile.TemporaryDirectory(prefix="hf-bench-big-") as d:
            t0 = time.perf_counter()
            run_study(big, Path(d) / "out", model_path=args.model, workers=2,
                      pool="process" if best.startswith("pool") else "dask")
            wall = time.perf_counter() - t0
        res["big"] = {"runs": args.big, "config": best, "wall_s": wall}
        say(f"{args.big} runs on {best} (e2e): {wall:.1f} s wall = {args.big / wall:.1f} runs/s "
            f"(goal: <= 120 s, >= 85 runs/s)")
    res["load_average_after"] = os.getloadavg()
    say(f"load average at end {os.getloadavg()[0]:.2f} (other jobs share these cores: compare CPU per run)")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
        Path(args.out).with_suffix(".txt").write_text("\n".join(lines) + "\n")
    return 0


def _batch_vs_per_run(args) -> int:
    """``--mode batch``: the figures (a) and (b) of the module docstring, before and after."""
    import math
    from concurrent.futures import ProcessPoolExecutor

    import hybridform as hf
    from hybridform.simulation import read_results, run_study
    from hybridform.simulation._study_reader import load_study

    model = hf.load(args.model)
    n = args.runs
    study = load_study(args.model, None, runs=n, seed=args.seed)
    models = [study.run(i).model for i in range(n)]
    seeds = [study.run(i).seed for i in range(n)]
    pert = hf.Perturbation()
    hf.simulate(models[0])
    hf.sweep(model, seeds[:2])
    import pyarrow.parquet  # noqa: F401  (a one-off import, not a per-run cost)

    lines: list[str] = []

    def say(line):
        print(line, flush=True)
        lines.append(line)

    load = lambda: os.getloadavg()[0]  # noqa: E731
    say(f"model {model.name}: {n} runs (default perturbation, seed {args.seed}) per measurement, {args.rounds} "
        f"rotating rounds, medians; {os.cpu_count()} cores; load average {load():.2f} at start")
    tables, sweeps = {}, {}
    pools = {}

    def bare():
        for m in models:
            hf.simulate(m)

    def sweep_on(key, batch, workers=0):
        def go():
            ex = pools.get(workers) if workers else None
            sweeps[key] = hf.sweep(model, seeds, pert, executor=ex, batch=batch)
        return go

    def study_on(key, batch, workers=0):
        def go():
            with tempfile.TemporaryDirectory(prefix="hf-bench-batch-") as d:
                run_study(study, Path(d) / "out", model_path=args.model, workers=workers, batch=batch)
                tables[key] = read_results(Path(d) / "out")
        return go

    configs = {"bare": bare}
    for when, b in (("before", False), ("after", True)):
        configs[f"sweep_{when}"] = sweep_on(f"sweep_{when}", b)
        configs[f"study_{when}"] = study_on(f"study_{when}", b)
        for w in (1, 2):
            configs[f"sweep_pool{w}_{when}"] = sweep_on(f"sweep_pool{w}_{when}", b, w)
            configs[f"study_pool{w}_{when}"] = study_on(f"study_pool{w}_{when}", b, w)
    walls = {k: [] for k in configs}
    loads = {k: [] for k in configs}
    cpus = {k: [] for k in configs}

    def cpu_now() -> float:
        return _cpu_now(pools)

    try:
        for w in (1, 2):
            pools[w] = ProcessPoolExecutor(w)
            list(pools[w].map(int, range(w)))  # started before timing
            hf.sweep(model, seeds[:2 * w], pert, executor=pools[w])  # library loaded in every worker
        order = list(configs)
        for r in range(args.rounds):
            for key in order[r % len(order):] + order[:r % len(order)]:
                c0, t0 = cpu_now(), time.perf_counter()
                configs[key]()
                walls[key].append(time.perf_counter() - t0)
                cpus[key].append(cpu_now() - c0)
                loads[key].append(load())
    finally:
        for ex in pools.values():
            ex.shutdown()
    med = {k: statistics.median(v) for k, v in walls.items()}
    lmed = {k: statistics.median(v) for k, v in loads.items()}
    per = {k: 1e3 * v / n for k, v in med.items()}
    cpu = {k: 1e3 * statistics.median(v) / n for k, v in cpus.items()}
    say(f"bare hf.simulate of the same models: {per['bare']:.2f} ms/run wall, {cpu['bare']:.2f} ms/run CPU "
        f"(load {lmed['bare']:.2f})")
    res = {"model": os.path.relpath(args.model, ROOT), "runs": n, "rounds": args.rounds, "seed": args.seed,
           "wall_s": walls, "cpu_s": cpus, "load_average": loads, "median_ms_per_run": per,
           "median_cpu_ms_per_run": cpu, "ratios": {}}
    for when in ("before", "after"):
        for what, label in (("sweep", "hf.sweep"), ("study", "run_study (--workers 0)")):
            k = f"{what}_{when}"
            ratio = med[k] / med["bare"]
            res["ratios"][f"(a) {k} / bare"] = ratio
            say(f"(a) {when:<6} {label:<24} in-process {per[k]:6.2f} ms/run = {ratio:5.2f}x bare "
                f"(goal <= 1.15x; load {lmed[k]:.2f}); CPU {cpu[k]:.2f} ms/run = {cpu[k] / cpu['bare']:.2f}x bare")
    for when in ("before", "after"):
        for what, label in (("sweep", "hf.sweep on ProcessPoolExecutor"), ("study", "run_study --workers K (e2e)")):
            k1, k2 = f"{what}_pool1_{when}", f"{what}_pool2_{when}"
            ratio = med[k1] / med[k2]
            res["ratios"][f"(b) {what}_{when} 2 vs 1"] = ratio
            say(f"(b) {when:<6} {label:<32} 1 worker {per[k1]:6.2f} ms/run (load {lmed[k1]:.2f}), 2 workers "
                f"{per[k2]:6.2f} ms/run (load {lmed[k2]:.2f}): {ratio:4.2f}x (goal >= 1.8x idle); CPU/run "
                f"{cpu[k1]:.2f} / {cpu[k2]:.2f} ms: 2 idle cores would give <= {2 * cpu[k1] / cpu[k2]:.2f}x")

    def norm_rows(rows):
        return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()
                 if k != "wall_seconds"} for r in rows]

    ref = norm_rows(tables["study_before"].to_pylist())
    same_study = all(norm_rows(t.to_pylist()) == ref for t in tables.values())
    ref_s = norm_rows([s.row for s in sweeps["sweep_before"]])
    same_sweep = all(norm_rows([s.row for s in v]) == ref_s for v in sweeps.values())
    res["rows_identical"] = {"study": same_study, "sweep": same_sweep}
    say(f"rows identical before/after, in-process/pool: run_study {same_study}, hf.sweep {same_sweep}")
    say(f"load average at end {load():.2f} (2 cores shared with other jobs: the 2-worker ratio is a lower bound)")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
        Path(args.out).with_suffix(".txt").write_text("\n".join(lines) + "\n")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("cost", "throughput", "compile", "batch"), default="cost")
    ap.add_argument("--quick", action="store_true",
                    help="cost: 60 runs, 2 per study cell, 3 rounds (under 2 minutes)")
    ap.add_argument("--runs", type=int, default=None,
                    help="runs per configuration (cost: 400, throughput: 1000, batch: 200)")
    ap.add_argument("--study-runs", type=int, default=10, help="cost: runs per cell of --study")
    ap.add_argument("--study", default=str(ROOT / "reports" / "sweep" / "fig5_gains.toml"),
                    help="cost: the study file hybridform sweep runs")
    ap.add_argument("--rounds", type=int, default=None, help="rotating rounds per configuration (default 3, cost 5)")
    ap.add_argument("--big", type=int, default=0, help="throughput: also N runs on the fastest 2-worker path")
    ap.add_argument("--skip-dask", action="store_true", help="throughput: process pools only")
    ap.add_argument("--model", default=str(ROOT / "models" / "fig5_line_triangle.toml"))
    ap.add_argument("--samples", type=int, default=40, help="samples of the sweep with the cached library")
    ap.add_argument("--baseline-samples", type=int, default=3,
                    help="samples run with a cold cache each (the old one-compile-per-sample cost)")
    ap.add_argument("--workers", type=int, default=0, help="also run the sweep on a process pool of this size")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first sample (sample i uses seed + i)")
    ap.add_argument("--out", default=None, help="write the figures as JSON")
    args = ap.parse_args(argv)
    if args.runs is None:
        args.runs = {"cost": 400, "throughput": 1000, "batch": 200}.get(args.mode, 0)
    if args.rounds is None:
        args.rounds = 5 if args.mode == "cost" else 3
    if args.mode == "cost":
        return _cost(args)
    if args.mode == "throughput":
        return _throughput(args)
    if args.mode == "batch":
        return _batch_vs_per_run(args)

    import hybridform as hf
    from hybridform.simulation import _engine as engine

    model = hf.load(args.model)
    seeds = [args.seed + i for i in range(args.samples)]
    pert = hf.Perturbation()

    # -- before: a cold cache per distinct parameter set --------------------------------
    before, first_compile = [], None
    for s in seeds[:args.baseline_samples]:
        with tempfile.TemporaryDirectory(prefix="hf-bench-cold-") as cold:
            engine.clear_memo()
            t0 = time.perf_counter()
            m = hf.perturb(model, s, pert)
            eng = engine.compile_model(m, cache=Path(cold))
            t1 = time.perf_counter()
            hf.simulate(m)
            before.append(time.perf_counter() - t0)
            if first_compile is None:
                first_compile = (t1 - t0, eng.build_seconds, eng.compile_seconds)
        engine.clear_memo()

    # -- after: one library for the whole sweep ----------------------------------------
    with tempfile.TemporaryDirectory(prefix="hf-bench-warm-") as warm:
        os.environ["HYBRIDFORM_CACHE"] = warm  # also seen by pool workers
        engine.clear_memo()
        t0 = time.perf_counter()
        engine.compile_model(model)
        warm_compile = time.perf_counter() - t0
        runs0 = engine.compiler_runs()
        t0 = time.perf_counter()
        summaries = hf.sweep(model, seeds, pert)
        after_total = time.perf_counter() - t0
        after = [s.wall_seconds for s in summaries]
        recompiles = engine.compiler_runs() - runs0
        pool = None
        if args.workers > 0:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(args.workers) as ex:
                list(ex.map(int, range(args.workers)))  # start the workers before timing
                t0 = time.perf_counter()
                ps = hf.sweep(model, seeds, pert, executor=ex)
                pool = (time.perf_counter() - t0) / len(seeds)
            assert [p.switch_times for p in ps] == [s.switch_times for s in summaries]

    med_b = statistics.median(before) if before else float("nan")
    med_a = statistics.median(after)
    keys = {s.structure_key for s in summaries}
    print(f"model {model.name}: {args.samples} perturbed samples (gains x U(0.8, 1.2), positions ± N(0, 0.05 m))")
    if first_compile:
        print(f"first compile (cold cache): {first_compile[0]:.2f} s = structure build {first_compile[1]:.2f} s "
              f"+ code generation and gcc {first_compile[2]:.2f} s")
    print(f"before (cold cache per sample, {len(before)} samples): median {med_b:.3f} s per sample")
    print(f"after  (one library, {len(after)} samples, in-process): median {med_a * 1e3:.1f} ms per sample "
          f"(min {min(after) * 1e3:.1f}, max {max(after) * 1e3:.1f}); total {after_total:.2f} s "
          f"after a {warm_compile:.2f} s first compile; {len(keys)} library, {recompiles} recompiles")
    if pool is not None:
        print(f"after, ProcessPoolExecutor({args.workers}): {pool * 1e3:.1f} ms wall per sample")
    print(f"ratio before / after (medians per sample): {med_b / med_a:.0f}x")
    terms = {}
    for s in summaries:
        terms[s.termination] = terms.get(s.termination, 0) + 1
    print(f"outcomes: {terms}; switches per sample: "
          f"{sorted({len(s.switch_times) for s in summaries})}")
    if args.out:
        import platform
        import subprocess

        import casadi

        try:
            commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                    check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            commit = None
        Path(args.out).write_text(json.dumps({
            "git_commit": commit, "casadi": casadi.__version__, "python": platform.python_version(),
            "seed": args.seed, "perturbation": {"gain_spread": pert.gain_spread,
                                                "position_jitter": pert.position_jitter},
            "model": args.model, "samples": args.samples, "before_per_sample_s": before,
            "after_per_sample_s": after, "before_median_s": med_b, "after_median_s": med_a,
            "first_compile_s": first_compile, "pool_per_sample_s": pool, "recompiles": recompiles,
            "hybridform": hf.__version__}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
