"""The exact band proof's SOS program: conic data handed to Clarabel directly vs the same program
through cvxpy (compile + solve), medians of 5 runs per edge problem, in one run.

    .venv/bin/python analysis/bench_sos_builders.py [--out reports/certify/bench_sos_builders.txt]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from hybridform.certification import _exact_sos
from hybridform.certification.solvers._interval import Neighbour

ROOT = Path(__file__).resolve().parents[1]
N1 = Neighbour(gi=1.0, ti=1.0, di=1.0, gj=1.0, tj=1.0, dj=1.0)
CASES = {
    "chain edge (1 neighbour)": ((1.0, 0.1), [Neighbour(gj=0.1, tj=1.0, dj=1.0)], 1.5, ()),
    "triangle edge (1 common neighbour)": ((1.0, 1.0), [N1], 1.6, ()),
    "strip edge (2 common neighbours, mutual)": ((1.0, 1.0), [N1, N1], 1.5, ((0, 1),)),
}


def _median(fn, reps=5):
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        v = fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out), v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "reports" / "certify" / "bench_sos_builders.txt"))
    args = ap.parse_args(argv)
    lines = [f"{'edge problem':42s} {'blocks':>6s} {'direct max_t':>12s} {'cvxpy max_t':>12s} {'t direct':>9s} "
             f"{'t cvxpy':>9s} {'ratio':>6s}"]
    for name, (S, nbs, delta, mut) in CASES.items():
        p = _exact_sos.edge_problem(S, 1.0, 1.0, nbs, delta, 0.1, None, mut)
        td, vd = _median(lambda p=p: _exact_sos.max_t(p))
        tc, vc = _median(lambda p=p: _exact_sos.max_t_cvxpy(p))
        lines.append(f"{name:42s} {len(p.blocks):6d} {vd:12.8g} {vc:12.8g} {td:9.4f} {tc:9.4f} {tc / td:6.1f}")
    lines.append(f"load (1 min) {os.getloadavg()[0]:.2f}; medians of 5 [s]; same Clarabel, default tolerances")
    text = "\n".join(lines) + "\n"
    Path(args.out).write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
