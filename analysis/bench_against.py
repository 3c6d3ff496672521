"""Benchmark the simulator against an earlier commit and against scipy, all measured in the same run.

Checks out ``--ref`` (a git commit, default ``HEAD~1``) into a temporary worktree and times
``hybridform.simulate`` on the bundled models with that code and with the working tree,
each in its own subprocess (its own import of hybridform, its own compiler cache, the
library compiled and loaded before timing). Rounds alternate between the two so machine
noise falls on both alike; the figure is the median over all rounds, and the ratio
new / old per model. Only the public API is used (``hybridform.load``,
``hybridform.simulate``), so any two commits can be compared.

In the same rounds, the Fig. 5 model (``--scipy``, repeatable; ``--scipy-repeats 0`` skips
it) is also run by an independent scipy implementation — ``solve_ivp`` (DOP853, rtol =
atol = 1e-9, events, restarted at the sampling instants and the switches) on the numpy
model of tests/reference.py (``scipy_reference`` of analysis/bench_simulate.py) — in a
subprocess of its own, and the benchmark prints scipy / engine (medians) for both commits,
whether scipy found the same switches, the load average, and where one engine run's time
goes (the compiled loop against the Python around it).

Usage::

    .venv/bin/python analysis/bench_against.py [--ref fecd471] [--rounds 5] [--repeats 9]
        [--model models/fig5_line_triangle.toml ...] [--scipy MODEL ...] [--scipy-repeats 1]
        [--ref-rtol 1e-12] [--out bench.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("models/fig5_line_triangle.toml", "models/fig1_triangle.toml", "models/fig3_wall.toml")

# runs inside the subprocess: warm up (compile or load), then time `repeats` runs
_CHILD = r"""
import json, os, sys, time
# `python -c` puts the working directory (the repository, for the model paths) first on
# sys.path, ahead of PYTHONPATH: drop it, so that `import hybridform` finds the code under
# test, not the working tree (every comparison before this fix timed the working tree twice).
sys.path = [os.environ["PYTHONPATH"]] + [p for p in sys.path if p not in ("", os.getcwd())]
import hybridform as hf
if os.path.dirname(os.path.dirname(os.path.abspath(hf.__file__))) != os.path.abspath(os.environ["PYTHONPATH"]):
    sys.exit("imported " + hf.__file__ + ", not the code under test in " + os.environ["PYTHONPATH"])
out = {}
equal = [] if sys.argv[2] == "-" else sys.argv[2].split(",")
for path in sys.argv[3:]:
    m = hf.load(path)
    # the model's own tolerances, then (for the models compared with scipy) scipy's rtol = atol
    for key, opts in [(path, {})] + [(path + "@equal", {"rtol": 1e-9, "atol": 1e-9})] * (path in equal):
        tr = hf.simulate(m, **opts)
        ts, loops = [], []
        for _ in range(int(sys.argv[1])):
            t0 = time.perf_counter(); tr = hf.simulate(m, **opts); ts.append(time.perf_counter() - t0)
            loops.append(tr.stats["integrate_seconds"])
        st = tr.stats
        out[key] = {"times": ts, "events": [e.t for e in tr.events], "termination": tr.termination.value,
                    "sequence": [(e.source_index, e.target_index) for e in tr.events],
                    "loops": loops, "steps": st["steps"], "rtol": st["rtol"],
                    "rejected": st["rejected_steps"], "rhs": st["rhs_evaluations"]}
print("RESULT " + json.dumps(out))
"""

# the independent scipy implementation (analysis/bench_simulate.py), timed in its own process
_SCIPY_CHILD = r"""
import json, os, sys, time
sys.path = [os.environ["PYTHONPATH"], os.path.join(os.environ["PYTHONPATH"], "analysis")] + [
    p for p in sys.path if p not in ("", os.getcwd())]
import hybridform as hf
from bench_simulate import scipy_reference
out = {}
for path in sys.argv[3:]:
    m = hf.load(path)
    horizon = float(hf.simulate(m).t[-1])  # the engine's end (goal reached): the same simulated time
    ts = []
    for _ in range(int(sys.argv[1])):
        t0 = time.perf_counter(); sw, t_end, nfev = scipy_reference(m, t_final=horizon); ts.append(time.perf_counter() - t0)
    out[path] = {"times": ts, "events": [s[0] for s in sw], "sequence": [(s[1], s[2]) for s in sw], "nfev": nfev}
    if sys.argv[2] != "-":  # the tight reference of the switch times (same implementation, tighter tolerance)
        sw, _, _ = scipy_reference(m, t_final=horizon, rtol=float(sys.argv[2]))
        out[path]["reference"] = [s[0] for s in sw]
print("RESULT " + json.dumps(out))
"""


def _run(code_root: Path, cache: Path, repeats: int, models, child: str = _CHILD, extra: str = "-") -> dict:
    env = dict(os.environ, PYTHONPATH=str(code_root), HYBRIDFORM_CACHE=str(cache))
    proc = subprocess.run([sys.executable, "-c", child, str(repeats), extra, *models], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark child failed for {code_root}:\n{proc.stderr[-2000:]}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def _err_list(times, ref):
    if len(times) != len(ref):
        return None
    return [abs(a - b) for a, b in zip(times, ref, strict=True)]


def _errs(times, ref) -> str:
    e = _err_list(times, ref)
    return "a different number of switches" if e is None else "|dt| " + ", ".join(f"{x:.1e}" for x in e) + " s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="HEAD~1", help="git commit to compare against (default HEAD~1)")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (old, new) per model set")
    ap.add_argument("--repeats", type=int, default=9, help="timed runs per round")
    ap.add_argument("--model", action="append", default=None, help="model file (repeatable; default: three bundled)")
    ap.add_argument("--scipy", action="append", default=None,
                    help="model also timed with the independent scipy implementation (repeatable; default Fig. 5)")
    ap.add_argument("--scipy-repeats", type=int, default=1, help="scipy runs per round (0: no scipy baseline)")
    ap.add_argument("--ref-rtol", type=float, default=1e-12,
                    help="tolerance of the tight scipy reference run the switch-time errors are measured against")
    ap.add_argument("--out", default=None, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    models = args.model or list(MODELS)
    scipy_models = (args.scipy or [MODELS[0]]) if args.scipy_repeats > 0 else []
    missing = [m for m in scipy_models if m not in models]
    if missing:
        raise SystemExit(f"--scipy {missing[0]}: not among the timed models; give it with --model too")
    commit = subprocess.run(["git", "rev-parse", args.ref], cwd=ROOT, capture_output=True, text=True, check=True)
    commit = commit.stdout.strip()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip())
    with tempfile.TemporaryDirectory(prefix="hf-bench-") as tmp:
        tmp = Path(tmp)
        old = tmp / "old"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old), commit], cwd=ROOT, check=True)
        try:
            res = {"old": {m: [] for m in models}, "new": {m: [] for m in models}, "scipy": {m: [] for m in scipy_models}}
            loops = {"old": {m: [] for m in models}, "new": {m: [] for m in models}}
            loads = []
            last = {}
            for r in range(args.rounds):
                for side, code in (("old", old), ("new", ROOT)):
                    print(f"round {r + 1}/{args.rounds}: {side} ...", file=sys.stderr, flush=True)
                    out = _run(code, tmp / f"cache-{side}", args.repeats, models, extra=",".join(scipy_models) or "-")
                    for m in out:
                        res[side].setdefault(m, []).extend(out[m]["times"])
                        loops[side].setdefault(m, []).extend(out[m]["loops"])
                    last[side] = out
                    loads.append(os.getloadavg()[0])
                if scipy_models:
                    print(f"round {r + 1}/{args.rounds}: scipy ...", file=sys.stderr, flush=True)
                    out = _run(ROOT, tmp / "cache-new", args.scipy_repeats, scipy_models, _SCIPY_CHILD,
                               extra=repr(args.ref_rtol) if r == 0 else "-")
                    for m in scipy_models:
                        res["scipy"][m] += out[m]["times"]
                    last["scipy"] = {m: dict(last.get("scipy", {}).get(m, {}), **out[m]) for m in out}
                    loads.append(os.getloadavg()[0])
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=False)
    print(f"old: {commit[:12]} ({args.ref}); new: working tree at {head[:12]}{'+dirty' if dirty else ''}; "
          f"python {sys.version.split()[0]}; {args.rounds} alternating rounds x {args.repeats} runs")
    print(f"{'model':40s} {'old median ms':>14s} {'new median ms':>14s} {'new/old':>8s}  switches equal")
    rows = []
    for m in models:
        mo, mn = statistics.median(res["old"][m]), statistics.median(res["new"][m])
        lo, ln = last["old"][m], last["new"][m]
        same = lo["events"] == ln["events"]
        same_seq = lo["sequence"] == ln["sequence"]
        moved = max((abs(a - b) for a, b in zip(lo["events"], ln["events"], strict=False)), default=0.0)
        rows.append({"model": m, "old_median_s": mo, "new_median_s": mn, "ratio": mn / mo,
                     "switch_times_identical": same, "same_sequence": same_seq, "max_switch_time_change_s": moved,
                     "old_times": res["old"][m], "new_times": res["new"][m]})
        verdict = "yes (bitwise)" if same else (f"same sequence, times moved <= {moved:.1e} s" if same_seq else "NO")
        print(f"{m:40s} {mo * 1e3:14.2f} {mn * 1e3:14.2f} {mn / mo:8.3f}  {verdict}")
    against = []
    for m in scipy_models:
        ms = statistics.median(res["scipy"][m])
        sq = last["scipy"][m]
        row = {"model": m, "scipy_median_s": ms, "scipy_times": res["scipy"][m], "scipy_rhs": sq["nfev"],
               "scipy_events": sq["events"]}
        print(f"\n{m} against scipy solve_ivp (DOP853, rtol = atol = 1e-9, events; independent numpy model): "
              f"median {ms:.3f} s over {len(res['scipy'][m])} run(s), {sq['nfev']} rhs evaluations")
        ref = sq.get("reference")
        if ref is not None:
            row["reference_rtol"], row["reference_events"] = args.ref_rtol, ref
            print(f"  switch-time errors below are against the same scipy implementation at rtol = atol = "
                  f"{args.ref_rtol:g}: scipy at 1e-9 {_errs(sq['events'], ref)}")
        for side, key, what in (("old", m, "model's tolerances"), ("new", m, "model's tolerances"),
                                ("old", m + "@equal", "rtol = atol = 1e-9, as scipy"),
                                ("new", m + "@equal", "rtol = atol = 1e-9, as scipy")):
            me, lr = statistics.median(res[side][key]), last[side][key]
            same = [tuple(x) for x in sq["sequence"]] == [tuple(x) for x in lr["sequence"]]
            dts = ", ".join(f"{abs(a - b):.1e}" for a, b in zip(lr["events"], sq["events"], strict=False))
            loop = statistics.median(loops[side][key])
            name = side if key == m else side + "_equal_tolerance"
            row[name] = {"engine_median_s": me, "ratio": ms / me, "same_switches": same, "rtol": lr["rtol"],
                         "loop_median_s": loop, "steps": lr["steps"], "rejected": lr["rejected"], "rhs": lr["rhs"],
                         "switch_error_s": None if ref is None else _err_list(lr["events"], ref)}
            print(f"  {side} ({what}, rtol {lr['rtol']:g}): engine median {me * 1e3:7.2f} ms -> scipy / engine "
                  f"{ms / me:6.0f}x; {'the same switches' if same else 'DIFFERENT switches'} (|dt| vs scipy {dts} s"
                  f"{'' if ref is None else '; vs the reference ' + _errs(lr['events'], ref)}); "
                  f"{lr['steps']} steps, {lr['rejected']} rejected, {lr['rhs']} rhs evaluations; of a run (medians) "
                  f"the compiled loop {loop * 1e3:.2f} ms, Python around it {(me - loop) * 1e3:.2f} ms")
        against.append(row)
    if loads:
        print(f"load average (1 min) during the rounds: {min(loads):.2f}-{max(loads):.2f}, "
              f"median {statistics.median(loads):.2f} (2-core machine)")
    if args.out:
        Path(args.out).write_text(json.dumps({"ref": args.ref, "old_commit": commit, "new_commit": head,
                                              "new_dirty": dirty, "rows": rows, "against_scipy": against,
                                              "load_average": loads}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
