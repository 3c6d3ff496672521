"""Benchmark: robustness sweeps over perturbed Fig. 5 models — throughput of `hybridform sweep`
(``--mode throughput``, the default) and the per-sample cost before/after the compiled library
became structure-only (``--mode compile``).

Throughput (one run of this script measures every configuration, same study, same machine):

* **bare loop**: ``hf.run_sample(model, seed_i)`` in a Python loop — the baseline, no chunks,
  no rows, no files;
* **in-process**: :func:`run_study` with ``workers=0`` (the ``--workers 0`` path: study draws,
  run statistics, Parquet chunks, manifest);
* **process pool** with 1 and 2 workers and **Dask LocalCluster** with 1 and 2 worker
  processes, each timed end to end (start-up included, as a user sees it) and, for Dask,
  also on an already-started cluster, with its start-up timed separately;
* the per-run overhead of each path against the bare loop: (wall − bare wall) / runs;
* optionally (``--big N``) N runs on the fastest 2-worker configuration (the issue's 10,000).

The study is the default perturbation (``--runs N`` without a study: hf.Perturbation(), seeded
per run). Rows are checked identical (all columns but wall time) across configurations.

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

    python analysis/bench_sweep.py [--runs 1000] [--big 10000] [--out reports/sweep/bench_throughput.json]
    python analysis/bench_sweep.py --mode compile [--samples 40] [--baseline-samples 3] [--workers 2]
        [--model models/fig5_line_triangle.toml] [--out bench_sweep.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rows_equal(a, b) -> bool:
    import math

    def norm(t):
        t = t.drop_columns(["wall_seconds"])
        return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in t.to_pylist()]

    return norm(a) == norm(b)


def _throughput(args) -> int:
    import platform

    import hybridform as hf
    from hybridform.simulation._campaign import read_results, run_study
    from hybridform.simulation._study import load_study, run_seed

    model = hf.load(args.model)
    n = args.runs
    study = load_study(args.model, None, runs=n, seed=args.seed)
    hf.run_sample(model, 0)  # library compiled / loaded, first-call costs paid
    import pyarrow.parquet  # noqa: F401  (a one-off import, ≈0.5 s, not a per-run cost)
    res: dict = {"model": os.path.relpath(args.model, ROOT), "runs": n, "seed": args.seed,
                 "load_average_before": os.getloadavg(), "cores": os.cpu_count(), "python": platform.python_version(),
                 "hybridform": hf.__version__}
    class _Lines(list):  # printed as measured, so a long run shows its figures as it goes
        def append(self, line):
            print(line, flush=True)
            super().append(line)

    lines = _Lines()
    lines += [f"model {model.name}: {n} runs of the default perturbation (seed {args.seed}); "
             f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start"]
    print(lines[0], flush=True)

    t0 = time.perf_counter()
    for i in range(n):
        hf.run_sample(model, run_seed(args.seed, i))
    bare = time.perf_counter() - t0
    res["bare_loop_s"] = bare
    lines.append(f"bare loop of run_sample:            {bare:7.2f} s  {n / bare:6.1f} runs/s  (baseline)")

    tables = {}

    def timed(label, key, **kw):
        with tempfile.TemporaryDirectory(prefix="hf-bench-sweep-") as d:
            t0 = time.perf_counter()
            run_study(study, Path(d) / "out", model_path=args.model, **kw)
            wall = time.perf_counter() - t0
            tables[key] = read_results(Path(d) / "out")
        res[f"{key}_s"] = wall
        over = (wall - bare) / n
        lines.append(f"{label:<36}{wall:7.2f} s  {n / wall:6.1f} runs/s  {n / wall / (n / bare):5.2f}x bare, "
                     f"overhead {1e3 * over:+6.2f} ms/run")
        return wall

    timed("in-process (--workers 0):", "in_process", workers=0)
    for k in (1, 2):
        timed(f"process pool, {k} worker(s):", f"pool_{k}", workers=k, pool="process")
    if not args.skip_dask:
        from distributed import Client, LocalCluster

        for k in (1, 2):
            timed(f"dask LocalCluster, {k} worker(s), e2e:", f"dask_{k}_e2e", workers=k, pool="dask")
            t0 = time.perf_counter()
            with LocalCluster(n_workers=k, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=None, silence_logs=50) as cl, Client(cl) as client:
                start = time.perf_counter() - t0
                res[f"dask_{k}_startup_s"] = start
                lines.append(f"  dask start-up ({k} worker(s)):      {start:7.2f} s")
                timed(f"dask, {k} worker(s), started cluster:", f"dask_{k}", client=client)
    ref = tables["in_process"]
    same = {k: _rows_equal(ref, t) for k, t in tables.items()}
    res["rows_identical"] = same
    lines.append(f"rows identical to in-process (all columns but wall time): {all(same.values())} {same}")
    best = min((k for k in res if k.endswith("_s") and k[:-2] in ("pool_2", "dask_2_e2e")), key=res.get)
    if args.big:
        cfg = best[:-2]
        big = load_study(args.model, None, runs=args.big, seed=args.seed)
        with tempfile.TemporaryDirectory(prefix="hf-bench-big-") as d:
            t0 = time.perf_counter()
            kw = {"workers": 2, "pool": "process" if cfg.startswith("pool") else "dask"}
            run_study(big, Path(d) / "out", model_path=args.model, **kw)
            wall = time.perf_counter() - t0
        res["big"] = {"runs": args.big, "config": cfg, "wall_s": wall}
        lines.append(f"{args.big} runs on {cfg} (2 workers): {wall:.1f} s wall = {args.big / wall:.1f} runs/s "
                     f"(goal: <= 120 s, >= 85 runs/s)")
    ratio = res["in_process_s"] / res[best]
    res["two_workers_vs_in_process"] = ratio
    lines.append(f"fastest 2-worker path ({best[:-2]}) vs in-process serial: {ratio:.2f}x (goal >= 1.7x)")
    res["load_average_after"] = os.getloadavg()
    lines.append(f"load average at end {os.getloadavg()[0]:.2f}")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
        Path(args.out).with_suffix(".txt").write_text("\n".join(lines) + "\n")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("throughput", "compile"), default="throughput")
    ap.add_argument("--runs", type=int, default=1000, help="throughput: runs per configuration")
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
    if args.mode == "throughput":
        return _throughput(args)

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
