"""Benchmark: the cost of the goal target per evaluation grows like O(N), not O(N²).

``[goal] target = "centroid"`` couples every robot to all others (each receives the
approach-target vector of the team's centroid). The compiled engine computes the centroid
once per state (one O(N) pass) and evaluates the approach-target kernel once; ``"slots"``
evaluates it once per robot at ``x_i − o_i``. This script measures, in C
(analysis/bench_simulate.py's timing library), the time of one right-hand-side evaluation and of one event-vector
evaluation for the rally strip of ``analysis/scale_models.py`` (single integrators, limited
sensing, 2N − 3 edges) at several team sizes, for the three targets, and prints the ratio
of each target's time to ``"each"`` measured in the same process — the baseline. If the
coupling cost grew like N², the ratio would grow about tenfold per decade of N; with
O(N) it stays flat (about 1).

Usage::

    .venv/bin/python analysis/bench_goal_target.py [--sizes 100 1000 10000] [--repeats 5] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _per_call(model, which, reps: int) -> float:
    """Seconds per call of ``which`` (``"rhs"`` or ``"events"``) at the model's initial state
    (analysis/bench_simulate.py's timing library)."""
    import bench_simulate

    return bench_simulate.per_call(model, which, reps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--repeats", type=int, default=5, help="timings per case (median reported)")
    ap.add_argument("--out", default=None, help="also write the figures as JSON")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT / "analysis"))
    import scale_models

    import hybridform as hf

    rows = []
    print(f"{'N':>6} {'function':>8} {'each [us]':>10} {'centroid/each':>14} {'slots/each':>11}")
    for n in args.sizes:
        text = scale_models.strip_text(n)
        models = {t: hf.loads(text.replace("[goal]\n", f'[goal]\ntarget = "{t}"\n')) for t in ("each", "centroid", "slots")}
        reps = max(20, 200_000 // n)
        for fname, which in (("rhs", "rhs"), ("events", "events")):
            # alternate the targets within each repeat, so drifting machine load hits all alike
            times = {t: [] for t in models}
            for _ in range(args.repeats):
                for t, m in models.items():
                    times[t].append(_per_call(m, which, reps))
            med = {t: statistics.median(v) for t, v in times.items()}
            row = {"n": n, "function": fname, **{f"{t}_s": v for t, v in med.items()},
                   "centroid_ratio": med["centroid"] / med["each"], "slots_ratio": med["slots"] / med["each"]}
            rows.append(row)
            print(f"{n:>6} {fname:>8} {med['each'] * 1e6:>10.1f} {row['centroid_ratio']:>14.3f} {row['slots_ratio']:>11.3f}")
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
