"""Exact refutation of the band claim on middle windows of the 1,000-robot triangulated strip.

For each window size W, the edges of the 1,000-robot strip (pairs (r, r+1), (r, r+2), all
Δ = 1, δ = 1.5 Δ, band 5 % of δ, gains in the model's default bounds [0.05, 1]) with both
robots among the W middle robots are cut (:func:`hybridform.certification._refute.refute_band`,
with the strip's own neighbourhoods; every other gain is free): per case the cuts, the cut
LP's optimum (normalised by ‖g_e‖²), the exact verdict and the time. A window that is refuted
refutes the whole strip for every gain vector in the bounds (a subset of the edges'
claims already admits no gains); each cut of a refuted window is also extended to a full
1,000-robot configuration with every pair in range (decided exactly). Writes
reports/certify/band_refutation.txt and .json (atomically; the JSON holds every cut and
multiplier of the smallest refuted window, and the summary of every case).

    .venv/bin/python analysis/band_refute.py [--sizes 10 14 18 ... 24 30 40 60] [--n 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridform.certification._gainsets import Graph
from hybridform.certification._refute import extend_strip, refute_band

OUT = Path(__file__).resolve().parent.parent / "reports" / "certify"


def strip_graph(n: int) -> Graph:
    p = np.array([[0.5 * i, (i % 2) * np.sqrt(3) / 2] for i in range(n)])
    pairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)]
    d = [float(np.linalg.norm(p[i] - p[k])) for i, k in pairs]
    return Graph(n=n, edges=tuple(pairs), dist=np.array(d), tau=np.ones(len(pairs)), dropped=())


def _write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="*", type=int, default=[10, 14, 18, 19, 20, 21, 22, 23, 24, 30, 40, 60])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--band", type=float, default=0.05, help="band as a fraction of delta")
    ap.add_argument("--max-rounds", type=int, default=80)
    ap.add_argument("--scan", nargs="*", default=["1.5:0.01", "2:0.05", "3:0.005"], metavar="FACTOR:BAND",
                    help="further (range factor, band fraction) cases, at windows --scan-sizes")
    ap.add_argument("--scan-sizes", nargs="*", type=int, default=[30, 60, 120, 200])
    args = ap.parse_args(argv)
    g = strip_graph(args.n)
    delta = 1.5 * float(np.max(g.dist))
    band = args.band * delta
    lo, hi = 0.05, 1.0
    scan = []
    for item in args.scan:
        fac, _, bf = item.partition(":")
        scan.append((float(fac), float(bf)))
    lines = [f"Band refutation on middle windows of the {args.n}-robot triangulated strip: delta = 1.5 D = {delta:g}, "
             f"band = {args.band:g} delta, gains in [{lo:g}, {hi:g}] (load: {os.getloadavg()[0]:.1f})",
             f"{'W':>4} {'edges':>6} {'rounds':>6} {'cuts':>6} {'LP optimum':>12} {'verdict':>10} {'time s':>8}"]
    print(lines[0], flush=True)
    print(lines[1], flush=True)
    rows, first = [], None
    for w in args.sizes:
        c0 = args.n // 2 - w // 2
        E = [e for e, (a, b) in enumerate(g.edges) if c0 <= a and b < c0 + w]
        t0 = time.perf_counter()
        r = refute_band(g, delta=delta, band=band, lo=lo, hi=hi, edges=E, max_rounds=args.max_rounds)
        ok, how = r.check()
        dt = time.perf_counter() - t0
        ext = None
        if ok:
            ext = sum(extend_strip(g, c, delta) is not None for c in r.cuts)
            first = w if first is None else min(first, w)
        row = {"window": w, "robots": [c0 + 1, c0 + w], "edges": len(E), "rounds": r.rounds, "cuts": len(r.cuts),
               "lp_margin": r.lp_margin, "refuted": ok, "check": how, "reason": r.reason, "time_s": dt,
               "extended_cuts": ext, "history": r.history,
               "certificate": r.to_json() if ok else None}
        rows.append(row)
        line = (f"{w:>4} {len(E):>6} {r.rounds:>6} {len(r.cuts):>6} {r.lp_margin if r.lp_margin is not None else float('nan'):>12.5g} "
                f"{'refuted' if ok else 'not':>10} {dt:>8.1f}")
        lines.append(line)
        print(line, flush=True)
        lines.append(f"     {r.reason}" + (f"; {ext}/{len(r.cuts)} cuts extended to full {args.n}-robot configurations "
                                              "with every pair in range (exact)" if ok else ""))
        print(lines[-1], flush=True)
    for row in rows:  # the file keeps the certificate of the smallest refuted window (the others: re-run the script)
        if row["window"] != first:
            row["certificate"] = None
    if first is not None:
        lines.append(f"the {args.n}-robot strip at 1.5 D, band {args.band * 100:g} %, cannot be band-certified with gains "
                     f"in [{lo:g}, {hi:g}]: exact refutation on the middle {first}-robot window")
    else:
        lines.append("no window was refuted: the cut LP's optimum stayed > 0 (the claim may hold for some gains)")
    print(lines[-1], flush=True)
    scanned = []
    if scan:
        lines += ["", "Other ranges and bands (same strip, same gain bounds):",
                  f"{'range':>6} {'band':>6} {'W':>4} {'edges':>6} {'rounds':>6} {'cuts':>6} {'LP optimum':>12} "
                  f"{'verdict':>10} {'time s':>8}"]
        print("\n".join(lines[-3:]), flush=True)
    for fac, bf in scan:
        dl = fac * float(np.max(g.dist))
        for w in args.scan_sizes:
            c0 = args.n // 2 - w // 2
            E = [e for e, (a, b) in enumerate(g.edges) if c0 <= a and b < c0 + w]
            t0 = time.perf_counter()
            r = refute_band(g, delta=dl, band=bf * dl, lo=lo, hi=hi, edges=E, max_rounds=args.max_rounds)
            ok, how = r.check()
            dt = time.perf_counter() - t0
            scanned.append({"range_factor": fac, "band_fraction": bf, "window": w, "edges": len(E), "rounds": r.rounds,
                            "cuts": len(r.cuts), "lp_margin": r.lp_margin, "refuted": ok, "check": how,
                            "reason": r.reason, "time_s": dt})
            lines.append(f"{fac:>5g}D {bf * 100:>5g}% {w:>4} {len(E):>6} {r.rounds:>6} {len(r.cuts):>6} "
                         f"{r.lp_margin if r.lp_margin is not None else float('nan'):>12.5g} "
                         f"{'refuted' if ok else 'not':>10} {dt:>8.1f}")
            print(lines[-1], flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    _write(OUT / "band_refutation.txt", "\n".join(lines) + "\n")
    _write(OUT / "band_refutation.json", json.dumps({"n": args.n, "delta": delta, "band": band, "lo": lo, "hi": hi,
                                                     "smallest_refuted_window": first, "cases": rows,
                                                     "scan": scanned}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
