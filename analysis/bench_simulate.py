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


def _breakdown(model, traj):
    """Per-call cost of the model functions (loops over the kernels), measured in C, times
    the call counts."""
    import ctypes

    import numpy as np

    from hybridform.simulation import _dynamics as dynamics
    from hybridform.simulation import _engine as engine
    from hybridform.simulation._abi import Method, Option, TimedFunction

    eng = engine.compile_model(model)
    sim = model.simulation
    O = Option  # noqa: E741
    opts = {O.RTOL: sim.rtol, O.ATOL: sim.atol, O.H0: 0.01, O.HMAX: 0.05, O.T_FINAL: 1.0, O.SAMPLE_DT: 0.05,
            O.OUT_DT: 0.05, O.HYSTERESIS: 0.0, O.MIN_DWELL: 0.0, O.CHATTER_WINDOW: 0.1, O.CHATTER_COUNT: 6,
            O.MAX_STEPS: 10, O.MAX_EVENTS: 10, O.NSUB: 4, O.HOLD: 1.0, O.HAS_GOAL: float(model.goal is not None),
            O.SAMPLED_CONTROL: float(eng.structure.sampled_control), O.METHOD: float(Method.DOP853),
            O.TIE_RTOL: 1e-12, O.CONVERGE: 1.0, O.SLIDING: 0.0}
    ctx = eng.new(opts, dynamics.parameters(model).values)
    lay = dynamics.param_layout(model)
    try:
        z0 = np.ascontiguousarray(np.array(model.team.initial, dtype=float)[:, :lay.d].ravel())
        held = np.zeros(lay.np - lay.m)
        P = ctypes.POINTER(ctypes.c_double)
        eng.lib.hf_init(ctx, 0.0, z0.ctypes.data_as(P), 0, held.ctypes.data_as(P))
        per = {name: eng.lib.hf_time_fn(ctx, w, reps) for name, w, reps in
               (("rhs", TimedFunction.RHS, 20000), ("sample", TimedFunction.SAMPLE, 2000),
                ("events", TimedFunction.EVENTS, 20000))}
    finally:
        eng.free(ctx)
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
