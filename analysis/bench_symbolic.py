"""Benchmark of the symbolic layer: construction time, evaluation time per function, and
whether generating C pays.

For each team size it builds the model's CasADi functions (``hybridform.symbolic.build``),
then times one evaluation of every function from Python (median of ``--reps`` calls
after a warm-up), the same function batched over 1,000 states with ``Function.map``
(per state), and the same function compiled to C (``gcc -O1``) and loaded back with
``casadi.external``. It prints a table; nothing is written.

Run::

    .venv/bin/python analysis/bench_symbolic.py [--sizes 3 10 50] [--reps 2000] [--no-codegen]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time


def _median_call(fn, args, reps):
    for _ in range(min(50, reps)):
        fn(*args)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*args)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _model(n):
    from hybridform import Formation, Model, Team
    from hybridform.model import geometry

    tri = geometry.named_shape("triangle", n, 1.0)
    line = geometry.named_shape("line", n, 0.5)
    # Sparse rigid graph for larger teams: pairs closer than 1.5 spacings.
    pairs = [p for p in geometry.pairwise_pairs(n) if n <= 5 or geometry.distances_of(tri, [p])[0] < 1.5]
    lpairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)]
    fs = (
        Formation("triangle", tuple(pairs), tuple(geometry.distances_of(tri, pairs))),
        Formation("line", tuple(lpairs), tuple(geometry.distances_of(line, lpairs))),
    )
    team = Team(robots=n, initial=tuple((float(i), 0.0, 0.0) for i in range(n)))
    return Model(name=f"bench{n}", team=team, formations=fs)


def _compile(fn, workdir):
    import casadi as ca

    cname = f"{fn.name()}.c"
    gen = ca.CodeGenerator(cname, {"with_header": False})
    gen.add(fn)
    cwd = os.getcwd()
    os.chdir(workdir)
    try:
        gen.generate()
        lib = os.path.join(workdir, f"{fn.name()}.so")
        t0 = time.perf_counter()
        subprocess.run(["gcc", "-O1", "-fPIC", "-shared", cname, "-o", lib], check=True)
        t_cc = time.perf_counter() - t0
    finally:
        os.chdir(cwd)
    return ca.external(fn.name(), lib), t_cc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 10, 50])
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--no-codegen", action="store_true")
    args = ap.parse_args(argv)

    import casadi as ca
    import numpy as np

    from hybridform import symbolic

    print(f"{'N':>4} {'function':<10} {'nodes':>7} {'numpy µs':>9} {'DM µs':>7} {'map µs/state':>13} {'C µs':>8} {'gcc s':>6}")
    for n in args.sizes:
        model = _model(n)
        t0 = time.perf_counter()
        sm = symbolic.build(model)
        t_build = time.perf_counter() - t0
        print(f"N = {n}: symbolic construction of {len(sm.formations)} formations + guards: {t_build * 1e3:.1f} ms "
              f"({sum(len(f.pairs) for f in model.formations)} pairs)")
        rng = np.random.default_rng(0)
        x = rng.normal(size=(n, 2))
        gam = rng.uniform(0.1, 1.0, size=(n, n))
        f0 = sm.formations[0]
        cases = [("V", f0.V, (x,)), ("grad", f0.grad, (x,)), ("dWdt", f0.dWdt, (x, gam, 2.0)),
                 ("costs", sm.costs, (x,)), ("guards", sm.guards, (x,))]
        with tempfile.TemporaryDirectory() as tmp:
            for name, fn, fargs in cases:
                t_py = _median_call(fn, fargs, args.reps)
                t_dm = _median_call(fn, [ca.DM(a) for a in fargs], args.reps)
                batch = 1000
                mapped = fn.map(batch)
                margs = [np.tile(np.asarray(a, dtype=float).reshape(-1, 1) if np.ndim(a) == 0 else a, (1, batch))
                         for a in fargs]
                t_map = _median_call(mapped, margs, max(5, args.reps // 200)) / batch
                c_txt, cc_txt = "-", "-"
                if not args.no_codegen:
                    ext, t_cc = _compile(fn, tmp)
                    t_c = _median_call(ext, fargs, args.reps)
                    ref = np.asarray(fn(*fargs))
                    got = np.asarray(ext(*fargs))
                    assert np.allclose(ref, got, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(ref).max()))
                    c_txt, cc_txt = f"{t_c * 1e6:8.2f}", f"{t_cc:6.2f}"
                print(f"{n:>4} {name:<10} {fn.n_nodes():>7} {t_py * 1e6:>9.2f} {t_dm * 1e6:>7.2f} {t_map * 1e6:>13.3f} {c_txt:>8} {cc_txt:>6}")
    print("numpy µs: one call from Python with numpy arguments (conversion dominates: a 50x50 gamma costs"
          " ~0.3 ms); DM µs: the same with casadi.DM arguments;"
          "\nmap µs/state: per state in a 1,000-state Function.map; C: generated code, gcc -O1.")


if __name__ == "__main__":
    main()
