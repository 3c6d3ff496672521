"""Benchmark: the compiled event-exact simulator against a numpy fixed-step Euler loop.

Runs the bundled Fig. 5 model (or ``--model``) in-process: one warm-up (which generates
and compiles the model, or loads it from the cache), then ``--repeats`` timed runs
(median and min reported); beside it, in the same process, the plain-numpy Euler loop of
:mod:`hybridform.reference` at ``dt = 0.01`` over the same horizon. Prints both times, the
ratio, the event-time error of each against a tight-tolerance reference run
(rtol = atol = ``--ref-tol``), a work-precision table over tolerances, and where the time
of one run goes (right-hand side, sonar samples, event functions, stepper/Python rest).

Usage::

    .venv/bin/python analysis/bench_simulate.py [--model models/fig5_line_triangle.toml] [--repeats 7]
        [--euler-repeats 1] [--out bench.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return ts, out


def _event_error(times, ref):
    if len(times) != len(ref):
        return float("nan")
    return max((abs(a - b) for a, b in zip(times, ref, strict=True)), default=0.0)


# The per-call timing is benchmark code, not part of the library: a timing function is
# compiled here with the stepper's translation unit (the library's own code and flags),
# into a library of its own.
_TIMING_C = r"""
#include <time.h>
#include "stepper.c"

/* mean wall time [s] of one call of a model function at the context's state: which 0 the
 * flow, 1 a sample of the held block, 2 the event vector */
double bench_time_fn(hf_ctx *c, int which, long reps) {
    struct timespec a, b;
    long r;
    double *buf = (double *)calloc(c->np + c->nz + c->ne, sizeof(double));
    double *saved = (double *)calloc(c->np, sizeof(double));
    memcpy(saved, c->p, sizeof(double) * c->np);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (r = 0; r < reps; r++) {
        if (which == 0) f_rhs(c, c->z, buf);
        else if (which == 1) f_sample(c, c->z);
        else f_events(c, c->z, buf);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    memcpy(c->p, saved, sizeof(double) * c->np);
    free(buf); free(saved);
    return ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / (double)reps;
}
"""
_TIMED = {"rhs": 0, "sample": 1, "events": 2}
_TIMING_LIBS: dict = {}


def _timing_library(model):
    """The stepper of ``model``'s structure with ``bench_time_fn``, compiled with the
    library's toolchain into a temporary directory (once per structure)."""
    import ctypes
    import subprocess
    import tempfile

    from hybridform.simulation import _dynamics as dynamics
    from hybridform.simulation import _engine as engine

    st = dynamics.structure(model)
    if st in _TIMING_LIBS:
        return _TIMING_LIBS[st]
    tc = engine.toolchain()
    d = Path(tempfile.mkdtemp(prefix="hf-bench-"))
    engine._generate(dynamics.build(st), d)
    engine._write_stepper(d)
    (d / "timing.c").write_text(_TIMING_C)
    cmd = [tc.compiler, *tc.cflags, tc.opt_stepper, "-shared", "-I", str(d), str(d / "timing.c"), "-o",
           str(d / "timing.so"), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    lib = ctypes.CDLL(str(d / "timing.so"))
    engine._declare(lib)
    lib.bench_time_fn.restype = ctypes.c_double
    lib.bench_time_fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_long]
    _TIMING_LIBS[st] = lib
    return lib


def per_call(model, which: str, reps: int) -> float:
    """Seconds per call of the model function ``which`` (``"rhs"``, ``"sample"``,
    ``"events"``), measured in C at the model's initial state with the held block zero."""
    import ctypes

    import numpy as np

    from hybridform.simulation import _dynamics as dynamics
    from hybridform.simulation import _engine as engine

    lib = _timing_library(model)
    opts = engine.run_options(model, t_final=1.0, hold=True, sample_dt=0.05, max_steps=10, max_events=10)
    arr = engine.option_vector(opts)
    par = np.ascontiguousarray(dynamics.parameters(model).values)
    P = ctypes.POINTER(ctypes.c_double)
    ctx = lib.hf_new(arr.ctypes.data_as(P), par.ctypes.data_as(P), par.size)
    lay = dynamics.param_layout(model)
    try:
        z0 = np.ascontiguousarray(np.array(model.team.initial, dtype=float)[:, :lay.d].ravel())
        held = np.zeros(lay.np - lay.m)
        lib.hf_init(ctx, 0.0, z0.ctypes.data_as(P), 0, held.ctypes.data_as(P))
        return float(lib.bench_time_fn(ctx, _TIMED[which], reps))
    finally:
        lib.hf_free(ctx)


def _breakdown(model, traj):
    """Per-call cost of the model functions (loops over the kernels), measured in C, times
    the call counts."""
    per = {name: per_call(model, name, reps) for name, reps in (("rhs", 20000), ("sample", 2000), ("events", 20000))}
    st = traj.stats
    parts = {
        "rhs": per["rhs"] * st["rhs_evaluations"],
        "sonar samples": per["sample"] * st["samples"],
        "event functions": per["events"] * st["event_evaluations"],
    }
    total = st["wall_seconds"]
    parts["stepper, root finding, Python (rest)"] = max(total - sum(parts.values()), 0.0)
    return per, parts, total


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "fig5_line_triangle.toml"))
    ap.add_argument("--law", choices=["paper", "offset"], default=None, help="override team.law")
    ap.add_argument("--repeats", type=int, default=7, help="timed runs of the compiled engine (median reported)")
    ap.add_argument("--euler-repeats", type=int, default=1, help="timed runs of the Euler baseline")
    ap.add_argument("--dt", type=float, default=0.01, help="Euler step [s]")
    ap.add_argument("--ref-tol", type=float, default=1e-13, help="tolerance of the reference run")
    ap.add_argument("--out", default=None, help="also write the figures as JSON")
    args = ap.parse_args(argv)

    import casadi
    import euler_baseline  # analysis/euler_baseline.py, beside this script
    import numpy as np

    import hybridform as hf

    model = hf.load(args.model)
    if args.law is not None:
        from dataclasses import replace

        from hybridform.model import InputLaw

        model = replace(model, team=replace(model.team, law=InputLaw(args.law)))
    t0 = time.perf_counter()
    warm = hf.simulate(model)
    warm_s = time.perf_counter() - t0
    horizon = float(warm.t[-1])  # run the baseline over the same simulated time
    ts, traj = _timed(lambda: hf.simulate(model), args.repeats)
    med = statistics.median(ts)
    ref = hf.simulate(model, rtol=args.ref_tol, atol=args.ref_tol)
    ref_t = [e.t for e in ref.events]
    ets, (et, ez, em, esw) = _timed(lambda: euler_baseline.euler(model, dt=args.dt, t_final=horizon), args.euler_repeats)
    emed = statistics.median(ets)

    print(f"hybridform {hf.__version__}, casadi {casadi.__version__}, numpy {np.__version__}, "
          f"python {platform.python_version()}, {platform.machine()}")
    print(f"model {model.name} ({args.model}); law {traj.stats['law']}, control {traj.stats['control']}, "
          f"sonar {traj.stats['sonar']}")
    print(f"run: {traj.termination.value} ({traj.detail}); {len(traj.events)} switches; "
          f"{traj.stats['steps']} steps, {traj.stats['rejected_steps']} rejected, "
          f"{traj.stats['rhs_evaluations']} rhs evaluations")
    print(f"warm-up (incl. code generation / cache load): {warm_s * 1e3:.0f} ms "
          f"(compile {warm.stats['compile_seconds']:.2f} s, cached library: {warm.stats['library_cached']})")
    print()
    print(f"compiled engine  : median {med * 1e3:8.2f} ms, min {min(ts) * 1e3:8.2f} ms over {args.repeats} runs "
          f"(rtol = atol = {traj.stats['rtol']:g})")
    print(f"numpy Euler dt={args.dt:g}: median {emed * 1e3:8.1f} ms over {args.euler_repeats} run(s), "
          f"{len(et) - 1} steps to t = {et[-1]:.2f} s")
    print(f"ratio (Euler / engine): {emed / med:.1f}x")
    print()
    print(f"reference: same engine (DOP853) at rtol = atol = {args.ref_tol:g}: switches at "
          + ", ".join(f"{t:.9f}" for t in ref_t))
    err = _event_error([e.t for e in traj.events], ref_t)
    per_ev = ", ".join(f"{abs(e.t - r):.1e}" for e, r in zip(traj.events, ref_t, strict=False))
    print(f"event-time error, engine (default tol): max {err:.2e} s; per switch: {per_ev}")
    # the model's own sensitivity: perturb robot 1's initial x by 1e-12 m
    from dataclasses import replace as _replace

    ini = [list(r) for r in model.team.initial]
    ini[0][0] += 1e-12
    pert = hf.simulate(_replace(model, team=_replace(model.team, initial=tuple(tuple(r) for r in ini))))
    per_p = ", ".join(f"{abs(a.t - b.t):.1e}" for a, b in zip(traj.events, pert.events, strict=False))
    print(f"sensitivity: initial x of robot 1 moved by 1e-12 m moves the switches by: {per_p}"
          + ("" if len(pert.events) == len(traj.events) else
             f" (and changes the number of switches: {len(traj.events)} -> {len(pert.events)})"))
    eerr = _event_error(esw, ref_t)
    print(f"event-time error, Euler: {eerr:.2e} s ({len(esw)} switches"
          + ("" if len(esw) == len(ref_t) else f", reference has {len(ref_t)}") + ")")
    print()
    print("work-precision (engine): method, tol, median ms of 3, steps, rhs evaluations, "
          "max event-time error [s] (nan: a different number of switches)")
    wp = []
    for method in ("dop853", "dopri5"):
        for tol in (1e-6, 1e-8, 1e-10, 1e-11, 1e-12):
            tts, tr = _timed(lambda tol=tol, method=method: hf.simulate(model, rtol=tol, atol=tol, method=method), 3)
            e = _event_error([x.t for x in tr.events], ref_t)
            wp.append((method, tol, statistics.median(tts), tr.stats["steps"], e))
            print(f"  {method:7s} {tol:7.0e}  {statistics.median(tts) * 1e3:8.2f}  {tr.stats['steps']:7d}  "
                  f"{tr.stats['rhs_evaluations']:7d}  {e:.2e}")
    print()
    per, parts, total = _breakdown(model, traj)
    print(f"where the time goes (one run, {total * 1e3:.2f} ms): per call rhs {per['rhs'] * 1e6:.2f} us, "
          f"sonar sample {per['sample'] * 1e6:.2f} us, event functions {per['events'] * 1e6:.2f} us")
    for k, v in parts.items():
        print(f"  {k:40s} {v * 1e3:8.2f} ms  ({100 * v / total:5.1f} %)")
    if args.out:
        Path(args.out).write_text(json.dumps({
            "model": args.model, "engine_median_s": med, "engine_min_s": min(ts), "engine_runs": ts,
            "euler_median_s": emed, "ratio": emed / med, "event_error_s": err, "euler_event_error_s": eerr,
            "reference_events": ref_t, "work_precision": wp, "breakdown_s": parts, "per_call_s": per,
        }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
