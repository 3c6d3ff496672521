"""Sensitivity of the Fig. 5 switch times to each discontinuity treatment.

For every named treatment parameter of :mod:`hybridform.simulation._dynamics` — the sonar sampling
rate, the paper law's regularisation ε, the goal smoothing ε_AT — re-run the model over a
range of values and print the switch times, so one can see whether they converge as the
parameter goes to its limit. Also prints the tolerance sweep (the integration error)
for scale. All runs are tight (rtol = atol = 1e-12) so that differences are modelling,
not integration.

Usage::

    .venv/bin/python analysis/sensitivity_simulate.py [--model models/fig5_line_triangle.toml] [--out sens.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _row(label, tr):
    ev = " ".join(f"{e.t:12.7f}({e.target[:3]})" for e in tr.events[:6])
    more = f" +{len(tr.events) - 6}" if len(tr.events) > 6 else ""
    print(f"  {label:>10s}  {tr.termination.key:13s} t_end {tr.t[-1]:8.4f}  {ev}{more}")
    return {"value": label, "termination": tr.termination.key, "t_end": float(tr.t[-1]),
            "events": [[e.t, e.source, e.target] for e in tr.events]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models" / "fig5_line_triangle.toml"))
    ap.add_argument("--tol", type=float, default=1e-12)
    ap.add_argument("--continuous-steps", type=int, default=100_000,
                    help="step limit of the continuous-sonar run (it can stall)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)

    import hybridform as hf
    from hybridform.model import InputLaw

    m = hf.load(args.model)
    tol = dict(rtol=args.tol, atol=args.tol)
    out = {}
    if m.avoidance is not None:
        print(f"sonar sampling rate [Hz] (held between samples), law {m.team.law.value}:")
        out["sonar_rate"] = [_row(f"{r:g}", hf.simulate(replace(m, avoidance=replace(m.avoidance, rate=r)), **tol))
                             for r in (10.0, 20.0, 40.0, 80.0, 160.0, 320.0)]
        # the limit: ray casting inside the flow (may stall; bounded by max_steps)
        mc = replace(m, avoidance=replace(m.avoidance, rate=None))
        out["sonar_rate"].append(_row("continuous", hf.simulate(mc, max_steps=args.continuous_steps, **tol)))
    if m.goal is not None:
        print("goal smoothing eps_AT [m]:")
        out["goal_smoothing"] = [_row(f"{e:g}", hf.simulate(replace(m, goal=replace(m.goal, smoothing=e)), **tol))
                                 for e in (0.2, 0.1, 0.05, 0.02, 0.01)]
    if m.team.dynamics.value == "unicycle":
        print("paper law (sampled control), regularisation eps (u2 scaled by r_B^2/(r_B^2 + eps^2)):")
        mp = replace(m, team=replace(m.team, law=InputLaw.PAPER))
        out["paper_epsilon"] = [_row(f"{e:g}", hf.simulate(replace(mp, team=replace(mp.team, paper_epsilon=e)), **tol))
                                for e in (1e-3, 1e-4, 1e-5, 1e-6, 0.0)]
    print("tolerance (integration error, for scale):")
    out["tolerance"] = [_row(f"{t:g}", hf.simulate(m, rtol=t, atol=t)) for t in (1e-8, 1e-10, 1e-11, 1e-12, 1e-13)]
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
