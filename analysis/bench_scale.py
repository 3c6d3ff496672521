"""Benchmark: compile time, wall time, memory and library size against team size.

Two families (``analysis/scale_models.py``), each case in a fresh Python process:

* single integrators on a triangulated strip with limited sensing (δ = 2 m) rallying to
  a point, switching between two spacings: N = 10, 30, 100, 300, 1,000, 10,000;
* unicycles (offset law) with a 16-beam sonar ring sampled at 20 Hz and 20 obstacles,
  two formations: N = 3, 10, 30, 100, 200.

Per case: load time, the first run in an empty library cache (code generation + gcc;
the library is the same for every N of a family, so it is compiled once per family),
then the median wall time of ``--repeats`` runs with the library cached, the time in
the compiled loop per simulated second, steps, switches, peak resident memory of the
process and the library's size. Beside them, the unrolled engine's figures measured on
this machine before the kernel engine (commit d10d24f; gcc time of the first run /
cached wall) where they exist. Ends with the fitted slope of log(cached wall) against
log N per family, and of the loop's time per step (the step count itself changes with
the scenario's stiffness as the team grows).

Usage::

    .venv/bin/python analysis/bench_scale.py [--si 10,30,100,300,1000,10000] [--uni 3,10,30,100,200]
        [--t-final 10] [--repeats 3] [--out reports/simulate/bench_scale.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The unrolled engine on this machine (gcc time of the first run, cached wall), as
# measured before the kernel engine replaced it; None: not measured / did not finish.
_TODAY = {("si", 10): ("2.3 s", "1.0 s"), ("si", 30): ("9 s", "1.5 s"), ("si", 100): ("155-322 s", "4.7 s"),
          ("si", 300): ("> 600 s", "—"), ("uni", 10): ("104 s", "5.7 s"), ("uni", 30): ("> 600 s", "—")}


def _case(family: str, n: int, t_final: float, repeats: int, cache: str, first: bool) -> dict:
    """Run one case in this process and return its figures."""
    import resource
    import statistics
    import time

    sys.path.insert(0, str(ROOT / "analysis"))
    import scale_models

    os.environ["HYBRIDFORM_CACHE"] = cache
    import hybridform as hf
    from hybridform.simulation import _engine

    text = scale_models.strip_text(n, t_final=t_final) if family == "si" else \
        scale_models.passage_text(n, t_final=t_final)
    t0 = time.perf_counter()
    model = hf.loads(text)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr = hf.simulate(model)
    first_s = time.perf_counter() - t0
    out = {"family": family, "n": n, "edges": sum(len(f.pairs) for f in model.formations), "load_s": load_s,
           "first_run_s": first_s, "compiled": not tr.stats["library_cached"],
           "compile_s": tr.stats["compile_seconds"] + tr.stats["engine_build_seconds"] if first else None}
    walls, loops = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tr = hf.simulate(model)
        walls.append(time.perf_counter() - t0)
        loops.append(tr.stats["integrate_seconds"])
    lib = _engine.compile_model(model).path
    out.update(wall_s=statistics.median(walls), loop_s=statistics.median(loops),
               loop_per_sim_s=statistics.median(loops) / float(tr.t[-1]), t_end=float(tr.t[-1]),
               steps=tr.stats["steps"], switches=len(tr.events), termination=tr.termination.key,
               peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
               library_kb=lib.stat().st_size / 1024.0)
    return out


def _slope(rows, y=lambda r: r["wall_s"]) -> float:
    xs = [math.log(r["n"]) for r in rows]
    ys = [math.log(y(r)) for r in rows]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum((x - mx) ** 2 for x in xs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--si", default="10,30,100,300,1000,10000", help="single-integrator team sizes")
    ap.add_argument("--uni", default="3,10,30,100,200", help="unicycle team sizes")
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated time per run [s]")
    ap.add_argument("--repeats", type=int, default=3, help="cached runs per case (median reported)")
    ap.add_argument("--out", default=None, help="also write the figures as JSON")
    ap.add_argument("--case", default=None, help=argparse.SUPPRESS)  # family:n:cache:first, in a child
    args = ap.parse_args(argv)
    if args.case:
        fam, n, cache, first = args.case.split(":")
        print(json.dumps(_case(fam, int(n), args.t_final, args.repeats, cache, first == "1")))
        return 0
    print(f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} cores; "
          f"t_final = {args.t_final:g} s, median of {args.repeats} cached runs")
    rows = []
    with tempfile.TemporaryDirectory(prefix="hf-bench-scale-") as tmp:
        for fam, sizes in (("si", args.si), ("uni", args.uni)):
            cache = str(Path(tmp) / fam)  # empty: the first case of the family compiles
            for q, n in enumerate(int(v) for v in sizes.split(",") if v):
                cmd = [sys.executable, __file__, "--case", f"{fam}:{n}:{cache}:{int(q == 0)}",
                       "--t-final", str(args.t_final), "--repeats", str(args.repeats)]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    print(f"{fam} N = {n}: failed\n{proc.stderr[-2000:]}", file=sys.stderr)
                    return 1
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                rows.append(r)
                today = _TODAY.get((fam, n), ("—", "—"))
                comp = f"{r['compile_s']:.1f} s" if r["compile_s"] is not None else "(cached)"
                print(f"{fam:3s} N = {n:6d} E = {r['edges']:6d}: load {r['load_s']:.2f} s, first run {r['first_run_s']:.2f} s "
                      f"(compile {comp}), cached wall {r['wall_s']:.3f} s, loop {r['loop_per_sim_s'] * 1e3:.1f} ms "
                      f"per simulated s, {r['steps']} steps, {r['switches']} switches, {r['termination']}, "
                      f"peak {r['peak_rss_mb']:.0f} MB, library {r['library_kb']:.0f} kB | unrolled: gcc {today[0]}, "
                      f"wall {today[1]}", flush=True)
    for fam in ("si", "uni"):
        sub = [r for r in rows if r["family"] == fam]
        if len(sub) >= 2:
            print(f"{fam}: fitted slope of log(cached wall) against log N = {_slope(sub):.2f}; "
                  f"of log(loop time per step) = {_slope(sub, lambda r: r['loop_s'] / r['steps']):.2f}")
    if args.out:
        path = Path(args.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmpf = path.with_suffix(".tmp")
        tmpf.write_text(json.dumps(rows, indent=1))
        tmpf.replace(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
