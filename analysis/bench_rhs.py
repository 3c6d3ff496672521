"""Benchmark: the cost of one right-hand-side evaluation of a 1,000-robot team, the compiled
library against a JAX implementation of the same vector field (jit, float64, CPU).

The team is a triangulated strip of N robots (``analysis/strip_model.py``: two rows, every
triangle equilateral, 2N − 3 edges per formation, two formations) started on its first
formation's shape perturbed by ±``--jitter`` m, no obstacles, no sensing limit, the first
formation active: single integrators, and unicycles under the offset law (l = 0.1 m,
saturated at v0 = 1 m/s) with random headings. The formation behaviour of robot i is
``B_i = −Σ_k γ_ik ∂W_ik/∂x_i`` with ``W_e = 2 τ_e (‖x_i − x_k‖² − Δ_e²)²`` at the output
points (ẋ_i = B_i for single integrators).

Both sides are timed the same way: ``--evals`` evaluations in a loop inside the compiled
code, each at a new state (an Euler step ``z ← z + h f(z)`` with h = 1e-6 s, so no
evaluation can reuse the last one's work), median over ``--repeats`` loops:

* ours: the model library's flow (``f_rhs`` of the stepper, what every RK stage calls),
  looped by a timing harness compiled here around the library's sources (the production
  library carries no benchmark code);
* the same library built with ``-DHF_PER_EDGE_CALLS`` (one call of the generated pair
  kernel per edge through the context's argument tables: the path before the fused edge
  pass), for the gain of the fused pass in the same run;
* JAX: the vector field written with gather/scatter over the edge arrays
  (``x[ei] − x[ek]``, ``.at[ei].add``), ``jit`` of a ``lax.fori_loop`` of the same Euler
  steps — the fused XLA loop diffrax runs its stages in. Compile time excluded.

Before timing, both flows are evaluated at the start and compared (largest difference
relative to the largest |ż|; they are independent implementations of one formula, so they
agree to rounding, ~1e-13). With ``--run`` (default on) one whole run of ``--t-final`` s
follows with each: ``hybridform.simulate`` (DOP853, events: switching guards, collisions)
and ``diffrax.diffeqsolve`` (Dopri8, PID controller, the same rtol/atol, no events), with
steps, RHS evaluations and wall time, and wall time per evaluation.

JAX and diffrax are not dependencies of hybridform: ``pip install jax diffrax`` into the
environment that runs this script.

Usage::

    .venv/bin/python analysis/bench_rhs.py [--robots 1000] [--dynamics single_integrator,unicycle]
        [--evals 2000] [--repeats 7] [--no-run] [--t-final 10] [--out reports/simulate/bench_rhs.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

_TIMING_C = r"""
#include <time.h>
#include "stepper.c"

/* zdot of the flow at z (nz values) into out */
void bench_rhs_once(hf_ctx *c, const double *z, double *out) { f_rhs(c, z, out); }

/* wall time [s] of n evaluations of the flow, each at the state the last one's Euler step
 * (z <- z + h f(z)) reached; z (nz values) is advanced in place */
double bench_rhs_loop(hf_ctx *c, double *z, long n, double h) {
    struct timespec a, b;
    long r;
    int i;
    double *f = (double *)calloc(c->nz, sizeof(double));
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (r = 0; r < n; r++) {
        f_rhs(c, z, f);
        for (i = 0; i < c->nz; i++) z[i] += h * f[i];
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    free(f);
    return (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
}
"""
_H = 1e-6


def strip_model(n: int, jitter: float, seed: int, *, unicycle: bool = False):
    """The N-robot strip of analysis/strip_model.py, started on its first formation
    (side 1 m) with every coordinate perturbed uniformly by ±jitter; with ``unicycle``,
    unicycles (offset law, l = 0.1 m, speed limit 1 m/s) with random headings whose output
    points start there."""
    import math

    import numpy as np
    import strip_model as sm  # analysis/strip_model.py, beside this script

    import hybridform as hf

    model = hf.model.loads(sm.strip_text(n), source=f"<strip of {n} robots>")
    rng = np.random.default_rng(seed)
    x = np.array([[0.5 * m, (math.sqrt(3) / 2) * (m % 2)] for m in range(n)])
    x += rng.uniform(-jitter, jitter, size=x.shape)
    if not unicycle:
        return replace(model, team=replace(model.team, initial=tuple(tuple(map(float, r)) for r in x)))
    from hybridform.model import Dynamics, InputLaw

    th = rng.uniform(-math.pi, math.pi, size=n)
    body = x - 0.1 * np.stack([np.cos(th), np.sin(th)], axis=1)
    init = tuple((float(a), float(b), float(t)) for (a, b), t in zip(body, th, strict=True))
    team = replace(model.team, dynamics=Dynamics.UNICYCLE, law=InputLaw.OFFSET, offset=0.1, speed=1.0, initial=init)
    return replace(model, team=team)


def timing_library(model, extra: tuple[str, ...] = ()):
    """The stepper of ``model``'s structure with the timing harness, compiled with the
    library's toolchain (and the flags ``extra``) into a temporary directory."""
    import ctypes
    import subprocess
    import tempfile

    from hybridform.simulation import _dynamics as dynamics
    from hybridform.simulation import _engine as engine

    tc = engine.toolchain()
    d = Path(tempfile.mkdtemp(prefix="hf-bench-rhs-"))
    engine._generate(dynamics.build(dynamics.structure(model)), d)
    engine._write_stepper(d)
    (d / "timing.c").write_text(_TIMING_C)
    cmd = [tc.compiler, *tc.cflags, *extra, tc.opt_stepper, "-shared", "-I", str(d), str(d / "timing.c"), "-o",
           str(d / "timing.so"), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True)
    lib = ctypes.CDLL(str(d / "timing.so"))
    engine._declare(lib)
    P = ctypes.POINTER(ctypes.c_double)
    lib.bench_rhs_once.restype, lib.bench_rhs_once.argtypes = None, [ctypes.c_void_p, P, P]
    lib.bench_rhs_loop.restype = ctypes.c_double
    lib.bench_rhs_loop.argtypes = [ctypes.c_void_p, P, ctypes.c_long, ctypes.c_double]
    return lib


class Ours:
    """A context of the timing library at the model's start, mode 0, held block sampled."""

    def __init__(self, model, extra: tuple[str, ...] = ()):
        import ctypes

        import numpy as np

        from hybridform.simulation import _dynamics as dynamics
        from hybridform.simulation import _engine as engine

        self.lib = lib = timing_library(model, extra)
        self.P = P = ctypes.POINTER(ctypes.c_double)
        arr = engine.option_vector(engine.run_options(model, t_final=1.0, hold=True, sample_dt=0.05))
        self._par = par = np.ascontiguousarray(dynamics.parameters(model).values)
        self.ctx = lib.hf_new(arr.ctypes.data_as(P), par.ctypes.data_as(P), par.size)
        lay = dynamics.param_layout(model)
        self.z0 = np.ascontiguousarray(np.array(model.team.initial, dtype=float)[:, :lay.d].ravel())
        held = np.zeros(lay.np - lay.m)
        lib.hf_init(self.ctx, 0.0, self.z0.ctypes.data_as(P), 0, held.ctypes.data_as(P))

    def rhs(self, z):
        import numpy as np

        z = np.ascontiguousarray(z, dtype=float)
        out = np.empty_like(z)
        self.lib.bench_rhs_once(self.ctx, z.ctypes.data_as(self.P), out.ctypes.data_as(self.P))
        return out

    def loop(self, n: int) -> float:
        z = self.z0.copy()
        return float(self.lib.bench_rhs_loop(self.ctx, z.ctypes.data_as(self.P), n, _H)) / n

    def close(self):
        self.lib.hf_free(self.ctx)


def jax_field(model):
    """The flow of the strip's first formation as a jitted JAX function of the flat state
    (every pair sensed), written from the formula in this module's docstring over the edge
    arrays; for unicycles the offset law ``u1 = h·v``, ``u2 = h⊥·v / l`` with v the
    behaviour at the output points ``p + l h`` saturated at the speed v0."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from hybridform.simulation import _dynamics as dynamics

    par = dynamics.parameters(model)
    fs = par["fstart"].astype(int)
    a, b = fs[0], fs[1]
    ei = jnp.asarray(par["ei"][a:b].astype(np.int32))
    ek = jnp.asarray(par["ek"][a:b].astype(np.int32))
    dw = par["dw"].reshape(-1, 2)[a:b]
    delta2, tau = jnp.asarray(dw[:, 0] ** 2), jnp.asarray(dw[:, 1])
    gik, gki = jnp.asarray(par["gik"][a:b]), jnp.asarray(par["gki"][a:b])
    n = model.team.robots

    uni = model.team.state_dim == 3
    l, v0 = model.team.offset, model.team.speed  # noqa: E741

    def flow(x):  # the formation behaviour at the output points x (n, 2)
        d = x[ei] - x[ek]
        r = jnp.sum(d * d, axis=1) - delta2
        g = (8.0 * tau * r)[:, None] * d  # ∂W_e/∂x_i
        return jnp.zeros((n, 2)).at[ei].add(-gik[:, None] * g).at[ek].add(gki[:, None] * g)

    def f(z):
        if not uni:
            return flow(z.reshape(n, 2)).reshape(-1)
        s = z.reshape(n, 3)
        c, si = jnp.cos(s[:, 2]), jnp.sin(s[:, 2])
        B = flow(s[:, :2] + l * jnp.stack([c, si], axis=1))
        n2 = jnp.sum(B * B, axis=1)
        v = B * jnp.where(n2 > v0 * v0, v0 / jnp.sqrt(n2), 1.0)[:, None]  # saturated at v0
        u1 = c * v[:, 0] + si * v[:, 1]  # offset law: the output point moves with v
        u2 = (-si * v[:, 0] + c * v[:, 1]) / l
        return jnp.stack([u1 * c, u1 * si, u2], axis=1).reshape(-1)

    return jax.jit(f), f


def jax_loop(f, z0, n: int):
    """Seconds per evaluation of ``n`` Euler steps of ``f`` in one jitted fori_loop
    (compiled on the first call, which is not timed)."""
    import jax

    @jax.jit
    def run(z):
        return jax.lax.fori_loop(0, n, lambda i, z: z + _H * f(z), z)

    run(z0).block_until_ready()

    def timed():
        t0 = time.perf_counter()
        run(z0).block_until_ready()
        return (time.perf_counter() - t0) / n

    return timed


def whole_runs(model, f, t_final: float, rtol: float):
    """One run of ``t_final`` s with hybridform.simulate and with diffrax (after a warm-up
    of each); figures of each."""
    import diffrax
    import jax
    import jax.numpy as jnp
    import numpy as np

    import hybridform as hf

    hf.simulate(model, t_final=t_final, rtol=rtol, atol=rtol)
    t0 = time.perf_counter()
    tr = hf.simulate(model, t_final=t_final, rtol=rtol, atol=rtol)
    ours_wall = time.perf_counter() - t0
    st = tr.stats
    ours = {"termination": tr.termination.value, "switches": len(tr.events), "steps": int(st["steps"]),
            "rejected_steps": int(st["rejected_steps"]), "rhs_evaluations": int(st["rhs_evaluations"]),
            "event_evaluations": int(st["event_evaluations"]), "rate_evaluations": int(st["rate_evaluations"]),
            "wall_s": ours_wall, "integrate_s": float(st["integrate_seconds"]),
            "us_per_rhs": 1e6 * ours_wall / st["rhs_evaluations"]}
    z0 = jnp.asarray(np.array(model.team.initial, dtype=float).ravel())
    term = diffrax.ODETerm(lambda t, y, args: f(y))

    @jax.jit
    def solve(y0):
        sol = diffrax.diffeqsolve(term, diffrax.Dopri8(), 0.0, t_final, 0.01, y0,
                                  stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol),
                                  saveat=diffrax.SaveAt(t1=True), max_steps=1_000_000)
        return sol.ys[-1], sol.stats

    y, stats = solve(z0)
    y.block_until_ready()
    t0 = time.perf_counter()
    y, stats = solve(z0)
    y.block_until_ready()
    dwall = time.perf_counter() - t0
    nacc, nrej = int(stats["num_accepted_steps"]), int(stats["num_rejected_steps"])
    tab = diffrax.Dopri8.tableau
    per_step = len(tab.a_lower) + 1 - (1 if tab.fsal else 0)  # stages, the first reused (first same as last)
    nrhs = per_step * (nacc + nrej) + 1
    zf = np.asarray(tr.states[-1], dtype=float).ravel()
    dx = {"steps": nacc, "rejected_steps": nrej, "rhs_evaluations": nrhs, "stages_per_step": per_step, "wall_s": dwall,
          "us_per_rhs": 1e6 * dwall / nrhs,
          "final_state_max_diff": float(np.max(np.abs(np.asarray(y) - zf))) if tr.termination.name == "FINAL_TIME" and not tr.events else None}
    return ours, dx


def measure(model, label: str, args) -> tuple[list[str], dict]:
    """Per-evaluation timings (and, unless --no-run, the whole runs) of one team."""
    import jax.numpy as jnp
    import numpy as np

    E = len(model.formations[0].pairs)
    ours = Ours(model)
    per_edge = Ours(model, ("-DHF_PER_EDGE_CALLS",))
    try:
        fj, f_raw = jax_field(model)
        z0 = ours.z0
        a, b = ours.rhs(z0), np.asarray(fj(jnp.asarray(z0)))
        rel = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
        same = bool(np.array_equal(a, per_edge.rhs(z0)))
        jt = jax_loop(f_raw, jnp.asarray(z0), args.evals)
        ts_o, ts_j, ts_p = [], [], []
        for _ in range(args.repeats):  # interleaved, so a change of load hits every side
            ts_o.append(ours.loop(args.evals))
            ts_j.append(jt())
            ts_p.append(per_edge.loop(args.evals))
    finally:
        ours.close()
        per_edge.close()
    mo, mj, mp = statistics.median(ts_o), statistics.median(ts_j), statistics.median(ts_p)
    load = os.getloadavg()
    lines = [f"team: {args.robots}-robot triangulated strip, {label}, {E} edges in the active formation "
             f"(start: its shape ± {args.jitter:g} m)",
             f"zdot at the start, ours against JAX: max |difference| / max |zdot| = {rel:.1e}",
             f"per RHS evaluation ({args.evals} Euler-advanced evaluations per loop, median of {args.repeats} loops):",
             f"  hybridform library : median {mo * 1e6:7.2f} us (min {min(ts_o) * 1e6:.2f})",
             f"  JAX jit fori_loop  : median {mj * 1e6:7.2f} us (min {min(ts_j) * 1e6:.2f})",
             f"  hybridform, one kernel call per edge (-DHF_PER_EDGE_CALLS, the path before the fused pass; "
             f"zdot {'bit-identical' if same else 'DIFFERENT'}): median {mp * 1e6:7.2f} us (min {min(ts_p) * 1e6:.2f})",
             f"  ratio (ours / JAX) : {mo / mj:.2f}; per-edge calls / fused: {mp / mo:.2f}   "
             f"(load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})"]
    out = {"dynamics": label, "robots": args.robots, "edges_active": E, "zdot_rel_diff": rel, "evals": args.evals,
           "ours_us": [t * 1e6 for t in ts_o], "jax_us": [t * 1e6 for t in ts_j], "ours_median_us": mo * 1e6,
           "jax_median_us": mj * 1e6, "ratio": mo / mj,
           "per_edge_calls_us": [t * 1e6 for t in ts_p], "per_edge_calls_median_us": mp * 1e6,
           "per_edge_calls_bit_identical": same, "loadavg": list(load)}
    print("\n".join(lines), flush=True)
    if not args.no_run:
        o, d = whole_runs(model, f_raw, args.t_final, args.rtol)
        load = os.getloadavg()
        more = [f"whole run, t = 0 .. {args.t_final:g} s, rtol = atol = {args.rtol:g} (warm: library cached, jit compiled):",
                f"  hybridform.simulate (DOP853, events): {o['termination']}, {o['switches']} switches, {o['steps']} steps "
                f"({o['rejected_steps']} rejected), {o['rhs_evaluations']} RHS, {o['event_evaluations']} event and "
                f"{o['rate_evaluations']} rate evaluations, wall {o['wall_s'] * 1e3:.1f} ms (in C {o['integrate_s'] * 1e3:.1f} ms) = "
                f"{o['us_per_rhs']:.1f} us per RHS evaluation",
                f"  diffrax Dopri8 (no events)          : {d['steps']} steps ({d['rejected_steps']} rejected), "
                f"{d['rhs_evaluations']} RHS evaluations ({d['stages_per_step']} per step), wall {d['wall_s'] * 1e3:.1f} ms = "
                f"{d['us_per_rhs']:.1f} us per RHS evaluation",
                "  final states, max |difference|: " + ("n/a (the run switched or stopped early)"
                                                        if d["final_state_max_diff"] is None else
                                                        f"{d['final_state_max_diff']:.1e}"),
                f"  ratio of wall per RHS evaluation (ours / diffrax): {o['us_per_rhs'] / d['us_per_rhs']:.2f}   "
                f"(load average {load[0]:.2f})"]
        print("\n".join(more), flush=True)
        lines += more
        out["run"] = {"t_final": args.t_final, "rtol": args.rtol, "hybridform": o, "diffrax": d, "loadavg": list(load)}
    return lines, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--dynamics", default="single_integrator,unicycle",
                    help="comma-separated: single_integrator, unicycle (offset law, l = 0.1 m, v0 = 1 m/s)")
    ap.add_argument("--jitter", type=float, default=0.05, help="start perturbation [m]")
    ap.add_argument("--evals", type=int, default=2000, help="evaluations per timed loop")
    ap.add_argument("--repeats", type=int, default=7, help="timed loops per side (median reported)")
    ap.add_argument("--no-run", action="store_true", help="skip the whole runs")
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--rtol", type=float, default=1e-9, help="rtol = atol of the whole runs")
    ap.add_argument("--out", default=None, help="also write the figures as JSON (and the text beside it, .txt)")
    args = ap.parse_args(argv)
    kinds = [k.strip() for k in args.dynamics.split(",") if k.strip()]
    bad = [k for k in kinds if k not in ("single_integrator", "unicycle")]
    if bad or not kinds:
        print(f"bench_rhs: --dynamics {args.dynamics!r}: unknown kind {bad[0] if bad else '(none)'}; "
              "fix: give single_integrator, unicycle or both", file=sys.stderr)
        return 2
    try:
        import jax
    except ImportError:
        print("bench_rhs: JAX is not installed; fix: pip install jax diffrax", file=sys.stderr)
        return 2
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    import casadi
    import numpy as np

    import hybridform as hf

    head = (f"hybridform {hf.__version__}, casadi {casadi.__version__}, jax {jax.__version__}, numpy {np.__version__}, "
            f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cpus")
    print(head, flush=True)
    lines, out = [head], {"teams": []}
    for kind in kinds:
        model = strip_model(args.robots, args.jitter, seed=1, unicycle=kind == "unicycle")
        label = "unicycles (offset law, l = 0.1 m, speed limit 1 m/s)" if kind == "unicycle" else "single integrators"
        more, fig = measure(model, label, args)
        lines += [""] + more
        out["teams"].append(fig)
    if args.out:
        outp = Path(args.out)
        tmp = outp.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(out, indent=2) + "\n")
        os.replace(tmp, outp)
        txt = outp.with_suffix(".txt")
        tmp = txt.with_suffix(".txt.tmp")
        tmp.write_text("\n".join(lines) + "\n")
        os.replace(tmp, txt)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
