"""Benchmark: ensembles on the engine's batch entry point against JAX + diffrax.

Two ensembles of ``--runs`` runs each (10,000 by default), the same starts on both sides
(the bundled model's initial positions plus N(0, ``--jitter``²) per coordinate, seeded by
``--seed``), the same tolerances (rtol = atol, each of ``--rtol``, by default 1e-9 and
1e-12), the same horizon:

* **fig1**: ``models/fig1_triangle.toml`` (3 single integrators, one formation, 10 s);
* **switch**: ``models/line_to_triangle.toml`` (3 single integrators, a line and a
  triangle; every start makes exactly one switch, line -> triangle, at 0.1-1.4 s). A draw
  that starts in the triangle (already the cheaper formation) is drawn again, so that
  diffrax's first flow is the line's (the count is printed).

Our side: :func:`hybridform.simulation._batch.simulate_batch` — one compiled call for all
runs, a summary per run (no rows stored); timed as a user calls it, from the model and an
array of starts (``initial_states``), Python included, and also from a list of perturbed
:class:`~hybridform.Model` objects (the models built beforehand). DOP853, its event
location on every step (guards, and body clearances: a collision would stop a run).

The other side: ``jax.jit(jax.vmap(run))`` with ``diffrax.diffeqsolve`` (float64, CPU,
all runs in one call, and also ``--diffrax-chunk`` runs per call,
``Dopri8`` — the same order as DOP853 —, ``PIDController(rtol, atol)``, the same
right-hand side written in ``jax.numpy`` from the model's numbers and checked against the
compiled one at random states). Compilation is excluded: the first call compiles, the
timed ones are later calls of the same function on the same arrays. For the switch
ensemble diffrax integrates the line flow with a terminating ``diffrax.Event`` on the guard
G_triangle - G_line (root finder ``optimistix.Newton`` at the same rtol/atol), then the
triangle flow from the switch to the end; ``throw=False`` so that a failed run is a row,
not the end of the batch (diffrax's default aborts the batch).

Accuracy, on the first ``--subsample`` starts (200 by default: an independent reference
of 10,000 runs at rtol 1e-13 would take longer than both sides together): an independent
``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-13, a terminal event on the
same guard for the switch ensemble) gives the reference switch times and final states.
Printed: median and max switch-time error of both sides, missed switches (a reference
switch that a side did not make), failed runs (over all runs), and the largest
final-state difference (ours from :func:`hybridform.simulate` of the same model and
start: the batch runs the same loop with the same arithmetic, but stores no states).

Timing: each side ``--rounds`` times, rotating, medians; wall time and the process's CPU
time (XLA may use more than one thread; the batch uses one), the load average beside
every figure. Writes ``reports/simulate/bench_ensemble.txt`` and ``.json`` (``--out``).
JAX and diffrax are the optional ``bench`` extra (``pip install -e '.[bench]'``); without
them the script says so in one line and exits 2.

Usage::

    .venv/bin/python analysis/bench_ensemble.py [--runs 10000] [--rounds 3] [--subsample 200]
        [--rtol 1e-9 1e-12] [--out reports/simulate/bench_ensemble]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import hybridform as hf  # noqa: E402
from hybridform._files import write_atomic  # noqa: E402
from hybridform.simulation import _batch  # noqa: E402

ENSEMBLES = {"fig1": "models/fig1_triangle.toml", "switch": "models/line_to_triangle.toml"}
REF_TOL = 1e-13


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def starts(model: hf.Model, runs: int, jitter: float, seed: int, keep=None) -> tuple[np.ndarray, int]:
    """(runs, N, 2) initial positions: the model's plus N(0, jitter²) per coordinate, drawn
    in order from one seeded generator; with ``keep``, a draw it rejects is drawn again.
    Returns the starts and how many draws were rejected."""
    x0 = np.asarray(model.team.initial, dtype=float)
    rng = np.random.default_rng(seed)
    out, rejected = [], 0
    while len(out) < runs:
        y = x0 + jitter * rng.standard_normal(x0.shape)
        if keep is None or keep(y):
            out.append(y)
        else:
            rejected += 1
    return np.array(out), rejected


class Team:
    """The model's formations as arrays: pairs, Δ, τ, gains, cost scale and offset."""

    def __init__(self, model: hf.Model):
        self.forms = []
        for f in model.formations:
            declared = {(i, k): v for i, k, v in f.pair_gains}
            self.forms.append(dict(
                i=np.array([i for i, _ in f.pairs]), k=np.array([k for _, k in f.pairs]),
                delta=np.array(f.distances, dtype=float), tau=np.array(f.weights, dtype=float),
                gik=np.array([declared.get((i, k), f.gain) for i, k in f.pairs], dtype=float),
                gki=np.array([declared.get((k, i), f.gain) for i, k in f.pairs], dtype=float),
                scale=float(f.cost_scale), offset=float(f.cost_offset)))
        self.names = model.formation_names
        self.n = model.team.robots

    # numpy versions (the scipy reference)
    def flow(self, j: int, y: np.ndarray) -> np.ndarray:
        f = self.forms[j]
        d = y[f["i"]] - y[f["k"]]
        g = 8.0 * f["tau"][:, None] * ((d * d).sum(1) - f["delta"] ** 2)[:, None] * d
        out = np.zeros_like(y)
        np.add.at(out, f["i"], -f["gik"][:, None] * g)
        np.add.at(out, f["k"], f["gki"][:, None] * g)
        return out

    def cost(self, j: int, y: np.ndarray) -> float:
        f = self.forms[j]
        d = y[f["i"]] - y[f["k"]]
        return f["scale"] * float((2.0 * f["tau"] * ((d * d).sum(1) - f["delta"] ** 2) ** 2).sum()) + f["offset"]


# --- JAX + diffrax ------------------------------------------------------------------------

def _jax():
    try:
        import jax
        jax.config.update("jax_enable_x64", True)
        jax.config.update("jax_platforms", "cpu")
        import diffrax
        import jax.numpy as jnp
        import optimistix
    except ImportError as exc:
        print(f"bench_ensemble: JAX + diffrax are not installed ({exc.name}); install the benchmark extra: "
              ".venv/bin/pip install -e '.[bench]'", file=sys.stderr)
        sys.exit(2)
    return jax, jnp, diffrax, optimistix


class DiffraxSide:
    """jit(vmap(diffeqsolve)) for one ensemble: Fig. 1 (one formation, no event) or the
    switch ensemble (line flow until the guard, then the triangle flow)."""

    def __init__(self, team: Team, t_final: float, rtol: float, switch: bool):
        jax, jnp, dfx, optx = _jax()
        self.jax, self.jnp = jax, jnp
        forms = [{k: (jnp.asarray(v) if isinstance(v, np.ndarray) else v) for k, v in f.items()} for f in team.forms]

        def flow(j):
            f = forms[j]

            def rhs(t, y, args):
                d = y[f["i"]] - y[f["k"]]
                g = 8.0 * f["tau"][:, None] * ((d * d).sum(1) - f["delta"] ** 2)[:, None] * d
                return jnp.zeros_like(y).at[f["i"]].add(-f["gik"][:, None] * g).at[f["k"]].add(f["gki"][:, None] * g)
            return rhs

        def cost(j, y):
            f = forms[j]
            d = y[f["i"]] - y[f["k"]]
            return f["scale"] * (2.0 * f["tau"] * ((d * d).sum(1) - f["delta"] ** 2) ** 2).sum() + f["offset"]

        self.flows = [flow(j) for j in range(len(forms))]
        ctrl = dfx.PIDController(rtol=rtol, atol=rtol)
        solver = dfx.Dopri8()
        kw = dict(stepsize_controller=ctrl, saveat=dfx.SaveAt(t1=True), max_steps=1_000_000, throw=False)
        ok = dfx.RESULTS.successful

        if not switch:
            def run(y0):
                sol = dfx.diffeqsolve(dfx.ODETerm(self.flows[0]), solver, 0.0, t_final, None, y0, **kw)
                return sol.ys[-1], jnp.nan, sol.result == ok, sol.stats["num_steps"]
        else:
            line, tri = team.names.index("line"), team.names.index("triangle")
            guard = dfx.Event(lambda t, y, args, **_: cost(tri, y) - cost(line, y),
                              root_finder=optx.Newton(rtol=rtol, atol=rtol))

            def run(y0):
                s1 = dfx.diffeqsolve(dfx.ODETerm(self.flows[line]), solver, 0.0, t_final, None, y0, event=guard, **kw)
                hit = s1.event_mask
                t_sw = jnp.where(hit, s1.ts[-1], t_final)
                s2 = dfx.diffeqsolve(dfx.ODETerm(self.flows[tri]), solver, t_sw, t_final, None, s1.ys[-1], **kw)
                # an event that ends the first solve is its success (RESULTS.event_occurred)
                good = ((s1.result == ok) | (s1.result == dfx.RESULTS.event_occurred)) & (s2.result == ok)
                return (jnp.where(hit, s2.ys[-1], s1.ys[-1]), jnp.where(hit, t_sw, jnp.nan), good,
                        s1.stats["num_steps"] + s2.stats["num_steps"])
        self.fn = jax.jit(jax.vmap(run))

    def rhs(self, j: int, y: np.ndarray) -> np.ndarray:
        return np.asarray(self.flows[j](0.0, self.jnp.asarray(y), None))

    def __call__(self, y0: np.ndarray):
        out = self.fn(self.jnp.asarray(y0))
        self.jax.block_until_ready(out)
        return tuple(np.asarray(v) for v in out)

    def chunked(self, y0: np.ndarray, size: int):
        """The same runs, ``size`` per call (a vmapped loop steps every run of a call until
        the slowest is done, so smaller calls can be cheaper per run)."""
        parts = [self(y0[i:i + size]) for i in range(0, len(y0), size)]
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(len(parts[0])))


# --- the independent reference --------------------------------------------------------------

def reference(team: Team, y0: np.ndarray, t_final: float, switch: bool) -> tuple[float, np.ndarray]:
    """(switch time or NaN, final state) by scipy's DOP853 at rtol = atol = 1e-13."""
    from scipy.integrate import solve_ivp
    n = team.n
    kw = dict(method="DOP853", rtol=REF_TOL, atol=REF_TOL)
    if not switch:
        s = solve_ivp(lambda t, y: team.flow(0, y.reshape(n, 2)).ravel(), (0.0, t_final), y0.ravel(), **kw)
        return float("nan"), s.y[:, -1].reshape(n, 2)
    line, tri = team.names.index("line"), team.names.index("triangle")

    def guard(t, y):
        return team.cost(tri, y.reshape(n, 2)) - team.cost(line, y.reshape(n, 2))
    guard.terminal, guard.direction = True, -1
    s1 = solve_ivp(lambda t, y: team.flow(line, y.reshape(n, 2)).ravel(), (0.0, t_final), y0.ravel(),
                   events=guard, **kw)
    if not s1.t_events[0].size:
        return float("nan"), s1.y[:, -1].reshape(n, 2)
    ts, ys = float(s1.t_events[0][0]), s1.y_events[0][0]
    s2 = solve_ivp(lambda t, y: team.flow(tri, y.reshape(n, 2)).ravel(), (ts, t_final), ys, **kw)
    return ts, s2.y[:, -1].reshape(n, 2)


# --- one ensemble -----------------------------------------------------------------------------

def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _rhs_check(model: hf.Model, team: Team, side: DiffraxSide, rng) -> float:
    """Largest relative difference of the jax.numpy flows (and of the numpy flows the
    reference integrates) from the compiled ones, each formation at 20 random states: the
    sides integrate the same equations."""
    from hybridform.simulation import _dynamics, _engine
    from hybridform.simulation._abi import Method
    eng = _engine.compile_model(model)
    opts = _engine.run_options(model, t_final=1.0, rtol=1e-9, atol=1e-9, method=Method.DOP853, nsub=4,
                               tie_rtol=1e-12, converge=False, sampled_control=False)
    ctx = eng.new(opts, _dynamics.parameters(model).values)
    worst = 0.0
    try:
        for j in range(len(team.forms)):
            for _ in range(20):
                y = rng.uniform(-2, 2, (team.n, 2))
                held = np.concatenate([eng.eval(ctx, "sample", y.ravel())[0], np.zeros(2 * team.n)])
                eng.set_held(ctx, j, held)
                ours = eng.eval(ctx, "rhs", y.ravel())[0].reshape(team.n, 2)
                scale = max(float(np.max(np.abs(ours))), 1e-300)
                for other in (team.flow(j, y), side.rhs(j, y)):
                    worst = max(worst, float(np.max(np.abs(other - ours))) / scale)
    finally:
        eng.free(ctx)
    return worst


def ensemble(key: str, args) -> dict:
    model = hf.load(ROOT / ENSEMBLES[key])
    switch = key == "switch"
    team = Team(model)
    tf = float(model.simulation.t_final)
    keep = None
    if switch:  # starts in the line (the cheaper formation at t = 0), so that diffrax's first flow is right
        line, tri = team.names.index("line"), team.names.index("triangle")
        keep = lambda y: team.cost(line, y) < team.cost(tri, y)  # noqa: E731
    Y0, rejected = starts(model, args.runs, args.jitter, args.seed, keep)
    sub = min(args.subsample, args.runs)
    t_ref0 = time.perf_counter()
    refs = [reference(team, Y0[i], tf, switch) for i in range(sub)]
    ref_seconds = time.perf_counter() - t_ref0
    ref_t = np.array([r[0] for r in refs])
    ref_z = np.array([r[1] for r in refs])
    models = [replace(model, team=replace(model.team, initial=tuple(map(tuple, y)))) for y in Y0]
    res: dict = dict(model=ENSEMBLES[key], runs=args.runs, subsample=sub, reference_seconds=ref_seconds,
                     reference_switches=int(np.isfinite(ref_t).sum()), starts_redrawn=rejected,
                     tolerances={})
    for rtol in args.rtol:
        side = DiffraxSide(team, tf, rtol, switch)
        if not res.get("rhs_check"):
            res["rhs_check"] = _rhs_check(model, team, side, np.random.default_rng(1))
        _, compile_s, _ = _timed(partial(side, Y0))
        chunk = f"diffrax ({args.diffrax_chunk} a call)"
        side.chunked(Y0, args.diffrax_chunk)  # compiles the chunk's shapes
        runs = {"ours (initial_states)": partial(_batch.simulate_batch, [model], initial_states=Y0, rtol=rtol,
                                                 atol=rtol),
                "ours (models)": partial(_batch.simulate_batch, models, rtol=rtol, atol=rtol),
                "diffrax": partial(side, Y0), chunk: partial(side.chunked, Y0, args.diffrax_chunk)}
        walls: dict = {k: [] for k in runs}
        cpus: dict = {k: [] for k in runs}
        loads: list = []
        outs: dict = {}
        for r in range(args.rounds):
            names = list(runs)
            names = names[r % len(names):] + names[:r % len(names)]
            for name in names:
                loads.append(_load())
                outs[name], w, c = _timed(runs[name])
                walls[name].append(w)
                cpus[name].append(c)
        s = outs["ours (initial_states)"]
        same = bool(np.array_equal(s.switch_times, outs["ours (models)"].switch_times, equal_nan=True)
                    and np.array_equal(s.steps, outs["ours (models)"].steps))
        dz, dt_sw, dok, dsteps = outs["diffrax"]
        ours_t = np.where(s.switches >= 1, s.switch_times[:, 0], np.nan)
        # our final states on the subsample: hf.simulate of the same model (the batch's loop)
        ours_z = np.array([hf.simulate(models[i], rtol=rtol, atol=rtol).states[-1] for i in range(sub)])
        term = [t.key for t in s.termination]
        med = {k: statistics.median(v) for k, v in walls.items()}
        row = dict(
            load=loads,
            diffrax_compile_seconds=compile_s,
            wall_ms_per_run={k: 1e3 * v / args.runs for k, v in med.items()},
            cpu_ms_per_run={k: 1e3 * statistics.median(v) / args.runs for k, v in cpus.items()},
            runs_per_second={k: args.runs / v for k, v in med.items()},
            ratio_ours_over_diffrax=med["diffrax"] / med["ours (initial_states)"],
            ratio_ours_models_over_diffrax=med["diffrax"] / med["ours (models)"],
            ratio_ours_over_diffrax_chunked=med[chunk] / med["ours (initial_states)"],
            cpu_ratio_ours_over_diffrax=statistics.median(cpus["diffrax"]) / statistics.median(cpus["ours (initial_states)"]),
            batch_paths_identical=same,
            ours=dict(failed=int(sum(t not in ("final_time", "converged") for t in term)),
                      terminations=sorted(set(term)), median_steps=float(np.median(s.steps)),
                      median_rhs=float(np.median(s.rhs_evaluations)),
                      switch_counts=sorted({int(v) for v in s.switches}),
                      **_accuracy(ours_t[:sub], ref_t, ours_z, ref_z)),
            diffrax=dict(failed=int((~dok).sum()), median_steps=float(np.median(dsteps)),
                         switch_counts=sorted({int(v) for v in np.isfinite(dt_sw)}) if switch else [0],
                         **_accuracy(dt_sw[:sub], ref_t, dz[:sub], ref_z)))
        if switch:
            row["ours"]["missed_all_runs"] = int((s.switches < 1).sum())
            row["diffrax"]["missed_all_runs"] = int((~np.isfinite(dt_sw)).sum())
            off = np.abs(ours_t - dt_sw)
            row["largest_switch_time_disagreement_ours_vs_diffrax"] = float(np.nanmax(off))
        res["tolerances"][f"{rtol:g}"] = row
    return res


def _accuracy(t, ref_t, z, ref_z) -> dict:
    have = np.isfinite(ref_t)
    out = dict(final_state_max_error=float(np.max(np.abs(z - ref_z))))
    if have.any():
        err = np.abs(t[have] - ref_t[have])
        missed = int(np.sum(~np.isfinite(err)))
        err = err[np.isfinite(err)]
        out.update(switch_time_error_median=float(np.median(err)) if err.size else float("nan"),
                   switch_time_error_max=float(np.max(err)) if err.size else float("nan"),
                   missed_switches_subsample=missed,
                   extra_switches_subsample=int(np.sum(np.isfinite(t[~have]))))
    return out


def report(results: dict, args) -> str:
    lines = [f"bench_ensemble: our batch (simulate_batch) against jit(vmap(diffrax.diffeqsolve)), "
             f"{args.runs} runs per ensemble, starts jittered by N(0, {args.jitter}^2) (seed {args.seed}), "
             f"rtol = atol, {args.rounds} rounds (medians), diffrax compile excluded",
             f"accuracy against scipy DOP853 at rtol = atol = {REF_TOL:g} on the first {args.subsample} starts; "
             f"machine: {os.cpu_count()} cores, shared", ""]
    for key, r in results.items():
        lines.append(f"== {key}: {r['model']}  (starts redrawn: {r['starts_redrawn']}, reference switches on the "
                     f"subsample: {r['reference_switches']}; "
                     f"jax.numpy and numpy RHS vs compiled: max rel. diff {r['rhs_check']:.1e})")
        for tol, row in r["tolerances"].items():
            w, c, rps = row["wall_ms_per_run"], row["cpu_ms_per_run"], row["runs_per_second"]
            lines.append(f"  rtol {tol}: load {row['load'][0]} .. {row['load'][-1]}; diffrax compile "
                         f"{row['diffrax_compile_seconds']:.1f} s")
            for name in w:
                lines.append(f"    {name:22s} {w[name]:8.4f} ms/run wall  {c[name]:8.4f} ms/run CPU  "
                             f"{rps[name]:9.0f} runs/s")
            lines.append(f"    ratio (ours / diffrax runs per second): {row['ratio_ours_over_diffrax']:.2f} "
                         f"(against diffrax in chunks: {row['ratio_ours_over_diffrax_chunked']:.2f}) "
                         f"(from a list of models: {row['ratio_ours_models_over_diffrax']:.2f}); by CPU time "
                         f"{row['cpu_ratio_ours_over_diffrax']:.2f}; the two batch paths identical: "
                         f"{row['batch_paths_identical']}")
            for side in ("ours", "diffrax"):
                a = row[side]
                acc = f"final-state max error {a['final_state_max_error']:.1e}"
                if "switch_time_error_median" in a:
                    acc += (f", switch time error median {a['switch_time_error_median']:.1e} s max "
                            f"{a['switch_time_error_max']:.1e} s, missed {a['missed_switches_subsample']} "
                            f"(all runs: {a['missed_all_runs']} without a switch)")
                lines.append(f"    {side:8s} failed runs {a['failed']}, median steps {a['median_steps']:.0f}; {acc}")
            if "largest_switch_time_disagreement_ours_vs_diffrax" in row:
                lines.append(f"    largest |t_ours - t_diffrax| over all runs: "
                             f"{row['largest_switch_time_disagreement_ours_vs_diffrax']:.1e} s")
        lines.append("")
    return "\n".join(lines)


def _relative(path: str) -> str:
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else "<elsewhere>"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--subsample", type=int, default=200)
    ap.add_argument("--rtol", type=float, nargs="+", default=[1e-9, 1e-12])
    ap.add_argument("--jitter", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--diffrax-chunk", type=int, default=1000, help="runs per call of diffrax's chunked row")
    ap.add_argument("--ensembles", nargs="+", choices=sorted(ENSEMBLES), default=list(ENSEMBLES))
    ap.add_argument("--out", default=str(ROOT / "reports" / "simulate" / "bench_ensemble"),
                    help="path stem: writes STEM.txt and STEM.json")
    args = ap.parse_args(argv)
    _jax()
    results = {key: ensemble(key, args) for key in args.ensembles}
    text = report(results, args)
    print(text)
    if args.out:
        write_atomic(args.out + ".txt", text + "\n")
        record = dict(vars(args), out=_relative(args.out))  # the checkout as '.', not this machine's path
        write_atomic(args.out + ".json", json.dumps(dict(args=record, results=results), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
