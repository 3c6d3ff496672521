"""Load and check times of large teams with sparse formations (``edges = "delaunay"``).

For each team size N and each shape (``grid``, ``line``), a model file of N single
integrators on a unit grid with two formations of that shape (spacings 1.0 and 1.5) is
written to a temporary directory; the script then times ``hybridform.load`` (read + every
validation rule) and ``hybridform.model.summarise`` (what ``hybridform check`` computes:
realisability, sparse rigidity, warnings), ``--repeats`` times each, and prints the
medians with the pair count and the rigidity verdict. Import time is not counted.

Run: ``.venv/bin/python analysis/bench_load.py [--sizes 10 100 1000 10000] [--repeats 3] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time


def model_text(n: int, shape: str, edges: str) -> str:
    """A valid model file: N single integrators on a unit grid, two formations of ``shape``."""
    cols = math.ceil(math.sqrt(n))
    init = ", ".join(f"[{float(m % cols)}, {-float(m // cols)}]" for m in range(n))
    forms = "".join(f'\n[formations.{shape}{m}]\nshape = "{shape}"\nspacing = {s}\nedges = "{edges}"\n'
                    for m, s in enumerate((1.0, 1.5)))
    return (f'name = "bench-{shape}-{n}"\n[team]\nrobots = {n}\ndynamics = "single_integrator"\n'
            f"initial = [{init}]\n{forms}")


def measure(path: str, repeats: int) -> dict:
    import hybridform as hf
    from hybridform.model import summarise

    loads, checks = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model = hf.load(path)
        t1 = time.perf_counter()
        summary = summarise(model)
        summary.text()
        t2 = time.perf_counter()
        loads.append(t1 - t0)
        checks.append(t2 - t1)
    fs = summary.formations[0]
    return {"load_s": statistics.median(loads), "check_s": statistics.median(checks),
            "pairs": len(fs.pairs), "rigid": fs.rigidity.rigid, "rank": fs.rigidity.rank,
            "required": fs.rigidity.required}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000, 10000], help="team sizes N")
    ap.add_argument("--shapes", nargs="+", default=["grid", "line"], help="named shapes")
    ap.add_argument("--edges", default="delaunay", help='edge rule, e.g. "delaunay", "knn:4", "all"')
    ap.add_argument("--repeats", type=int, default=3, help="repeats per case; medians are printed")
    ap.add_argument("--out", help="also write the rows as JSON to this file")
    args = ap.parse_args(argv)
    import hybridform  # noqa: F401  (imported once up front: import time is not part of the figures)

    rows = []
    print(f"{'shape':6} {'N':>6} {'pairs':>7} {'load [s]':>9} {'check [s]':>10}  rigidity (median of {args.repeats})")
    with tempfile.TemporaryDirectory() as tmp:
        for shape in args.shapes:
            for n in args.sizes:
                path = os.path.join(tmp, f"{shape}-{n}.toml")
                with open(path, "w", encoding="utf-8") as fh:
                    fh.write(model_text(n, shape, args.edges))
                row = {"shape": shape, "n": n, "edges": args.edges, **measure(path, args.repeats)}
                rows.append(row)
                verdict = "rigid" if row["rigid"] else "not rigid"
                print(f"{shape:6} {n:>6} {row['pairs']:>7} {row['load_s']:>9.3f} {row['check_s']:>10.3f}  "
                      f"{verdict} (rank {row['rank']} of 2N-3 = {row['required']})", flush=True)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
