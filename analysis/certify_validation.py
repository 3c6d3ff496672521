"""Validation of the band/global certificates by simulation.

Runs :func:`hybridform.simulate` on the bundled chain model under limited sensing
(single integrators, no goal, no obstacles: exactly the flow the certificates are about)
and records edge lengths against δ and the pair terms W_e over time:

1. the declared (certified) gains from the model's initial state;
2. the same certified gains from a *stressed* start: the band counterexample of the
   failing gains below (one edge at the band, the other neighbour where it pulls hardest);
3. failing gains (the middle robot pulls hard on robot 1, weakly on robot 3) from their
   own band counterexample: what goes wrong, if anything.

Writes ``OUT/validation.json`` (per run: verdicts, max edge length, time of the first
exit from range, W_tot monotonicity, provenance), ``OUT/validation.txt`` and
``OUT/validation.png`` (edge lengths and W_e against time).

Run: ``MPLBACKEND=Agg .venv/bin/python analysis/certify_validation.py --out reports/certify``.
"""

from __future__ import annotations

import argparse
import json
import os


def _run(model, gains, x0, t_final):
    from dataclasses import replace

    import numpy as np

    from hybridform import simulate

    f = model.formations[0]
    f2 = replace(f, pair_gains=tuple(gains))
    team = replace(model.team, initial=tuple(map(tuple, np.asarray(x0, float).tolist())))
    m = replace(model, team=team, formations=(f2,))
    traj = simulate(m, t_final=t_final)
    x = np.asarray(traj.states)[:, :, :2]
    ii = [i for i, _ in f.pairs]
    kk = [k for _, k in f.pairs]
    rho = np.linalg.norm(x[:, ii] - x[:, kk], axis=2)  # (T, E)
    w = 2 * np.asarray(f.weights) * (rho ** 2 - np.asarray(f.distances) ** 2) ** 2
    return m, np.asarray(traj.t), rho, w, traj


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=os.path.join(os.path.dirname(__file__), "..", "models",
                                                    "chain3_limited_range.toml"))
    ap.add_argument("--out", default="reports/certify")
    ap.add_argument("--t-final", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0, help="seed of the counterexample search")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")

    import matplotlib.pyplot as plt
    import numpy as np

    import hybridform
    from hybridform.certification import certify

    model = hybridform.load(args.model)
    f = model.formations[0]
    delta, band = model.sensing.range, model.sensing.band
    good = list(f.pair_gains)
    bad = [(0, 1, 0.05), (1, 0, 1.0), (1, 2, 0.05), (2, 1, 0.05)]
    verdicts = {}
    for name, g in (("certified", good), ("failing", bad)):
        verdicts[name] = {lev: certify(model, formation=f.name, level=lev, gains=g, seed=args.seed)
                          for lev in ("global", "band")}
    cx = verdicts["failing"]["band"].counterexample
    x_init = np.array([r[:2] for r in model.team.initial])
    runs = [("certified gains, model start", good, x_init),
            ("certified gains, stressed start", good, np.array(cx)),
            ("failing gains, their counterexample", bad, np.array(cx))]
    os.makedirs(args.out, exist_ok=True)
    fig, axes = plt.subplots(2, len(runs), figsize=(4.2 * len(runs), 6), sharex=True)
    summary = []
    lines = [f"model {model.name}: delta = {delta:g}, band = {band:g}, t_final = {args.t_final:g} s"]
    for name in ("certified", "failing"):
        v = verdicts[name]
        lines.append(f"  {name} gains: global {'certified' if v['global'].certified else 'NOT certified'} "
                     f"(margin {v['global'].margin:.4g}), band {'certified' if v['band'].certified else 'NOT certified'} "
                     f"(margin {v['band'].margin:.4g})")
    for col, (title, g, x0) in enumerate(runs):
        _, t, rho, w, traj = _run(model, g, x0, args.t_final)
        out = np.flatnonzero(np.any(rho > delta, axis=1))
        wt = w.sum(axis=1)
        rec = {"run": title, "gains": [{"robot": i + 1, "neighbor": k + 1, "gamma": v} for i, k, v in g],
               "initial": x0.tolist(), "termination": str(getattr(traj.termination, "value", traj.termination)),
               "max_edge_length": float(rho.max()), "delta": delta,
               "first_exit_t": float(t[out[0]]) if out.size else None,
               "edge_max": rho.max(axis=0).tolist(), "W_tot_start": float(wt[0]), "W_tot_end": float(wt[-1]),
               "W_tot_max_increase": float(np.max(np.diff(wt), initial=0.0)),
               "samples": int(t.size)}
        summary.append(rec)
        lines.append(f"  {title}: max edge length {rho.max():.4f} (delta {delta:g}), "
                     + (f"first exit at t = {t[out[0]]:.3f} s" if out.size else "never leaves range")
                     + f"; W_tot {wt[0]:.4g} -> {wt[-1]:.4g}, largest increase between samples {rec['W_tot_max_increase']:.3g}")
        ax = axes[0, col]
        for e, (i, k) in enumerate(f.pairs):
            ax.plot(t, rho[:, e], label=f"{i + 1}-{k + 1}")
        ax.axhline(delta, color="k", ls="--", lw=1, label="delta")
        ax.axhspan(delta - band, delta, color="0.85")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("edge length [m]")
        ax.legend(fontsize=7)
        ax = axes[1, col]
        for e, (i, k) in enumerate(f.pairs):
            ax.semilogy(t, np.maximum(w[:, e], 1e-16), label=f"W_{i + 1}{k + 1}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("W_e")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "validation.png"), dpi=110)
    prov = {"hybridform": hybridform.__version__, "model": os.path.relpath(args.model), "seed": args.seed,
            "t_final": args.t_final}
    with open(os.path.join(args.out, "validation.json"), "w", encoding="utf-8") as fh:
        json.dump({"provenance": prov, "runs": summary,
                   "verdicts": {n: {lev: c.to_json() for lev, c in v.items()} for n, v in verdicts.items()}}, fh, indent=2)
    with open(os.path.join(args.out, "validation.txt"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
