"""Benchmark the simulator against an earlier commit, both measured in the same run.

Checks out ``--ref`` (a git commit, default ``HEAD~1``) into a temporary worktree and times
``hybridform.simulate`` on the bundled models with that code and with the working tree,
each in its own subprocess (its own import of hybridform, its own compiler cache, the
library compiled and loaded before timing). Rounds alternate between the two so machine
noise falls on both alike; the figure is the median over all rounds, and the ratio
new / old per model. Only the public API is used (``hybridform.load``,
``hybridform.simulate``), so any two commits can be compared.

Usage::

    .venv/bin/python analysis/bench_against.py [--ref fecd471] [--rounds 5] [--repeats 9]
        [--model models/fig5_line_triangle.toml ...] [--out bench.json]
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
for path in sys.argv[2:]:
    m = hf.load(path)
    tr = hf.simulate(m)
    ts = []
    for _ in range(int(sys.argv[1])):
        t0 = time.perf_counter(); tr = hf.simulate(m); ts.append(time.perf_counter() - t0)
    out[path] = {"times": ts, "events": [e.t for e in tr.events], "termination": tr.termination.value}
print("RESULT " + json.dumps(out))
"""


def _run(code_root: Path, cache: Path, repeats: int, models) -> dict:
    env = dict(os.environ, PYTHONPATH=str(code_root), HYBRIDFORM_CACHE=str(cache))
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(repeats), *models], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark child failed for {code_root}:\n{proc.stderr[-2000:]}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="HEAD~1", help="git commit to compare against (default HEAD~1)")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (old, new) per model set")
    ap.add_argument("--repeats", type=int, default=9, help="timed runs per round")
    ap.add_argument("--model", action="append", default=None, help="model file (repeatable; default: three bundled)")
    ap.add_argument("--out", default=None, help="also write the figures as JSON")
    args = ap.parse_args(argv)
    models = args.model or list(MODELS)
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
            res = {"old": {m: [] for m in models}, "new": {m: [] for m in models}}
            last = {}
            for r in range(args.rounds):
                for side, code in (("old", old), ("new", ROOT)):
                    print(f"round {r + 1}/{args.rounds}: {side} ...", file=sys.stderr, flush=True)
                    out = _run(code, tmp / f"cache-{side}", args.repeats, models)
                    for m in models:
                        res[side][m] += out[m]["times"]
                    last[side] = out
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=False)
    print(f"old: {commit[:12]} ({args.ref}); new: working tree at {head[:12]}{'+dirty' if dirty else ''}; "
          f"python {sys.version.split()[0]}; {args.rounds} alternating rounds x {args.repeats} runs")
    print(f"{'model':40s} {'old median ms':>14s} {'new median ms':>14s} {'new/old':>8s}  switches equal")
    rows = []
    for m in models:
        mo, mn = statistics.median(res["old"][m]), statistics.median(res["new"][m])
        same = last["old"][m]["events"] == last["new"][m]["events"]
        rows.append({"model": m, "old_median_s": mo, "new_median_s": mn, "ratio": mn / mo,
                     "switch_times_identical": same, "old_times": res["old"][m], "new_times": res["new"][m]})
        print(f"{m:40s} {mo * 1e3:14.2f} {mn * 1e3:14.2f} {mn / mo:8.3f}  {'yes (bitwise)' if same else 'NO'}")
    if args.out:
        Path(args.out).write_text(json.dumps({"ref": args.ref, "old_commit": commit, "new_commit": head,
                                              "new_dirty": dirty, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
