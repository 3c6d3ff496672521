"""Benchmark: a robustness sweep over perturbed Fig. 5 models, per-sample cost before/after.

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

    .venv/bin/python analysis/bench_sweep.py [--samples 40] [--baseline-samples 3] [--workers 2]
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "fig5_line_triangle.toml"))
    ap.add_argument("--samples", type=int, default=40, help="samples of the sweep with the cached library")
    ap.add_argument("--baseline-samples", type=int, default=3,
                    help="samples run with a cold cache each (the old one-compile-per-sample cost)")
    ap.add_argument("--workers", type=int, default=0, help="also run the sweep on a process pool of this size")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first sample (sample i uses seed + i)")
    ap.add_argument("--out", default=None, help="write the figures as JSON")
    args = ap.parse_args(argv)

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
