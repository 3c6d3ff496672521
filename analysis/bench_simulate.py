"""Benchmark: the compiled event-exact simulator against a numpy fixed-step Euler loop and
an independent scipy implementation.

Runs the bundled Fig. 5 model (or ``--model``) in-process: one warm-up (which generates
and compiles the model, or loads it from the cache), then ``--repeats`` timed runs
(median and min reported); beside it, in the same process, the plain-numpy Euler loop of
analysis/euler_baseline.py at ``dt = 0.01`` and scipy's ``solve_ivp`` (DOP853, rtol 1e-9,
events, restarted at sampling instants and switches; :func:`scipy_reference`) on the
numpy model of tests/reference.py, over the same horizon. Prints the times, the ratios
(with the load average), whether scipy found the same switches, the event-time error of each against a tight-tolerance reference run
(rtol = atol = ``--ref-tol``), a work-precision table over tolerances, and where the time
of one run goes (right-hand side, sonar samples, event functions, stepper/Python rest).

Usage::

    .venv/bin/python analysis/bench_simulate.py [--model models/fig5_line_triangle.toml] [--repeats 7]
        [--euler-repeats 1] [--scipy-repeats 3] [--out bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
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


def per_call(model, which: str, reps: int, z=None, mode: int = 0) -> float:
    """Seconds per call of the model function ``which`` (``"rhs"``, ``"sample"``,
    ``"events"``), measured in C at state ``z`` (default the model's initial state) in
    ``mode``, with the held block sampled there (at a start far from every obstacle the
    sonar terms vanish and a flow costs a fraction of one mid-run)."""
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
        z0 = np.array(model.team.initial, dtype=float)[:, :lay.d].ravel() if z is None else np.asarray(z, float)
        z0 = np.ascontiguousarray(z0.ravel())
        held = np.zeros(lay.np - lay.m)
        lib.hf_init(ctx, 0.0, z0.ctypes.data_as(P), int(mode), held.ctypes.data_as(P))
        return float(lib.bench_time_fn(ctx, _TIMED[which], reps))
    finally:
        lib.hf_free(ctx)


def _breakdown(model, traj):
    """Per-call cost of the model functions (loops over the kernels), measured in C at a
    state of the run, times the call counts."""
    import numpy as np

    # at the row a third into the run (Fig. 5: near the obstacles, sonar readings non-zero)
    k = len(traj.t) // 3
    z, mode = np.asarray(traj.states[k]).ravel(), int(traj.modes[k])
    per = {name: per_call(model, name, reps, z, mode)
           for name, reps in (("rhs", 20000), ("sample", 2000), ("events", 20000))}
    st = traj.stats
    parts = {
        "rhs": per["rhs"] * st["rhs_evaluations"],
        "sonar samples": per["sample"] * st["samples"],
        "event functions": per["events"] * st["event_evaluations"],
    }
    total = st["wall_seconds"]
    parts["stepper, root finding, Python (rest)"] = max(total - sum(parts.values()), 0.0)
    return per, parts, total


def scipy_reference(model, *, rtol: float = 1e-9, t_final: float | None = None):
    """An independent implementation of a team-scope run with scipy: ``solve_ivp`` (DOP853,
    rtol = atol = ``rtol``) on the numpy flow of tests/reference.py, restarted at every
    sampling instant of the held sonar / sensing block (resampled there with the numpy
    sonar) and at every switch (terminal events on the guards G_k − G_j of the current
    mode, direction −1, the target the argmin of the costs there), stopped by the goal
    event (‖x_r − x_g‖² − R² at the goal's reference point: the team's centroid or each
    robot). No hybridform code runs. Returns the switches ``(t, source, target)``, the end
    time and the right-hand-side evaluations."""
    import math

    import numpy as np
    from scipy.integrate import solve_ivp

    sys.path.insert(0, str(ROOT / "tests"))
    import reference  # tests/reference.py: the plain-numpy restatement of the model

    from hybridform.model.spec import GoalTarget

    tf = float(model.simulation.t_final if t_final is None else t_final)
    rate = model.avoidance.rate if model.avoidance is not None and model.avoidance.rate else 20.0
    dt = 1.0 / rate
    z = np.array(model.team.initial, dtype=float).ravel()
    mode = int(np.argmin(reference.costs(model, z)))
    M = len(model.formations)
    goal = model.goal

    def goal_fn(_t, y):
        _, pts, _ = reference.positions(model, y)
        refs = pts.mean(axis=0)[None] if goal.target is GoalTarget.CENTROID else pts
        return float(np.max(np.sum((refs - np.asarray(goal.position)) ** 2, axis=1))) - goal.stop_radius ** 2
    goal_fn.terminal, goal_fn.direction = True, -1

    def guard(k, j):
        g = lambda _t, y: reference.costs(model, y)[k] - reference.costs(model, y)[j]  # noqa: E731
        g.terminal, g.direction = True, -1
        return g

    t, k_s, out, nfev, done = 0.0, 0, [], 0, False
    while t < tf and not done:
        held = reference.sample(model, z)
        t_next = min((k_s + 1) * dt, tf)
        while t < t_next and not done:
            evs = [guard(k, mode) for k in range(M) if k != mode] + ([goal_fn] if goal is not None else [])
            sol = solve_ivp(lambda _t, y, j=mode, hb=held: reference.rhs(model, y, j, hb), (t, t_next), z,
                            method="DOP853", rtol=rtol, atol=rtol, events=evs)
            nfev += sol.nfev
            z, t = sol.y[:, -1], float(sol.t[-1])
            if sol.status != 1:
                break
            hits = [e[0] if len(e) else math.inf for e in sol.t_events]
            q = hits.index(min(hits))
            if goal is not None and q == len(evs) - 1:
                done = True
                break
            target = int(np.argmin(reference.costs(model, z)))
            if target == mode:
                target = [k for k in range(M) if k != mode][q]
            out.append((t, mode, target))
            mode = target
        k_s += 1
    return out, t, nfev


def _batch_figures(model, k: int) -> dict:
    """Wall time of k perturbed runs as one simulate_batch call and as a loop of simulate
    (each once, in this process), and whether their switch times agree bitwise."""
    import numpy as np

    import hybridform as hf
    from hybridform.simulation._batch import simulate_batch
    from hybridform.simulation._ensemble import Perturbation, perturb

    models = [perturb(model, seed, Perturbation(position_jitter=0.05, gain_spread=0.1)) for seed in range(k)]
    simulate_batch(models[:1])  # warm
    t0 = time.perf_counter()
    got = simulate_batch(models)
    batch_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    runs = [hf.simulate(m) for m in models]
    loop_s = time.perf_counter() - t0
    s = got.switch_times.shape[1]
    equal = all(np.array_equal(got.switch_times[i, :min(len(r.events), s)], [e.t for e in r.events][:s])
                for i, r in enumerate(runs))
    return {"batch_s": batch_s, "loop_s": loop_s, "equal": equal}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "fig5_line_triangle.toml"))
    ap.add_argument("--law", choices=["paper", "offset"], default=None, help="override team.law")
    ap.add_argument("--repeats", type=int, default=7, help="timed runs of the compiled engine (median reported)")
    ap.add_argument("--euler-repeats", type=int, default=1, help="timed runs of the Euler baseline")
    ap.add_argument("--scipy-repeats", type=int, default=3, help="timed runs of the scipy reference (0: skip it)")
    ap.add_argument("--batch", type=int, default=100,
                    help="perturbed runs timed as one simulate_batch call against a loop of simulate (0: skip)")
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
    sts, sref = _timed(lambda: scipy_reference(model, t_final=horizon), args.scipy_repeats) if args.scipy_repeats \
        else ([], None)
    smed = statistics.median(sts) if sts else float("nan")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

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
    if sref is not None:
        same = [(a, b) for _, a, b in sref[0]] == [(e.source_index, e.target_index) for e in traj.events]
        dts = ", ".join(f"{abs(e.t - r[0]):.1e}" for e, r in zip(traj.events, sref[0], strict=False))
        print(f"scipy solve_ivp DOP853 rtol = atol = 1e-9, events (independent numpy model): median "
              f"{smed * 1e3:8.1f} ms over {len(sts)} run(s), {sref[2]} rhs evaluations; "
              f"{'the same switches' if same else 'DIFFERENT switches'} (|dt| {dts} s)")
        print(f"ratio (scipy / engine): {smed / med:.0f}x   (load average {load:.2f})")
    batch = _batch_figures(model, args.batch) if args.batch else None
    if batch is not None:
        print(f"batch of {args.batch} perturbed runs (position jitter 0.05 m, gains +-10 %): simulate_batch "
              f"{batch['batch_s'] / args.batch * 1e3:.2f} ms a run, a loop of simulate {batch['loop_s'] / args.batch * 1e3:.2f}"
              f" ms a run: {batch['loop_s'] / batch['batch_s']:.2f}x; switch times equal bitwise: {batch['equal']}  "
              f"(load average {os.getloadavg()[0]:.2f})")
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
            "euler_median_s": emed, "ratio": emed / med, "scipy_median_s": smed, "scipy_ratio": smed / med,
            "load_average": load, "batch": batch, "event_error_s": err, "euler_event_error_s": eerr,
            "reference_events": ref_t, "work_precision": wp, "breakdown_s": parts, "per_call_s": per,
        }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
