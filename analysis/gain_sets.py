"""Certified gain sets at the band level: relative radius per family and sensing range, and times.

Families: the chain of ``models/chain3_limited_range.toml`` (declared gains), the equilateral
triangle of ``models/triangle_limited_range.toml`` (searched gains) and a 6-robot triangulated
strip (a Laman graph: 9 = 2·6 − 3 edges; searched gains), each at δ = 1.2, 1.5 and 2.0 × the
longest desired distance with band = 0.1·δ. Per case: the point margin, the box's relative
radius r and its margin (half the point margin by construction), the radius at which the
closed-form margin reaches 0 (where it applies), the route, the time of ``certify`` without
and with ``gain_set=True`` (in-process, exact proofs off: the set's proof is in floats) and the
time of ``verify_certificate`` re-deciding the set. Also 2-D slices (PNG): two gains varying,
the others at their values; the certified box's slice against the region where the point claim
holds (closed-form margin > 0, exact for the chain).

    MPLBACKEND=Agg .venv/bin/python analysis/gain_sets.py [--out reports/certify/gain_sets]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import hybridform as hf
from hybridform.certification import _gain_set
from hybridform.certification._certifier import _context

ROOT = Path(__file__).resolve().parents[1]


def _strip6(delta: float) -> str:
    pos = [(0.5 * k, float((k % 2) * np.sqrt(3) / 2)) for k in range(6)]
    pairs = [(a, b) for a in range(6) for b in (a + 1, a + 2) if b < 6]
    d = ", ".join(f"[{a + 1}, {b + 1}, {float(np.hypot(pos[a][0] - pos[b][0], pos[a][1] - pos[b][1]))!r}]" for a, b in pairs)
    init = ", ".join(f"[{x!r}, {y!r}]" for x, y in pos)
    return f"""name = "strip6"
[team]
robots = 6
dynamics = "single_integrator"
radius = 0.05
initial = [{init}]
[formations.f]
distances = [{d}]
[sensing]
range = {delta!r}
band = {0.1 * delta!r}
[certify]
gain_bounds = [0.05, 1.0]
"""


def _at_range(model, delta):
    return replace(model, sensing=replace(model.sensing, range=float(delta), band=0.1 * float(delta)))


def _families():
    chain = hf.load(ROOT / "models" / "chain3_limited_range.toml")
    tri = hf.load(ROOT / "models" / "triangle_limited_range.toml")
    tri = replace(tri, certify=replace(tri.certify, gain_bounds=(0.05, 1.0)))
    for ratio in (1.2, 1.5, 2.0):
        yield "chain (declared gains)", ratio, _at_range(chain, ratio), "chain"
        yield "triangle (searched)", ratio, _at_range(tri, ratio), "triangle"
        yield "Laman strip6 (searched)", ratio, hf.loads(_strip6(ratio)), "f"


def _row(family, ratio, model, formation):
    t0 = time.perf_counter()
    hf.certify(model, formation=formation, level="band", sos=False)  # the point alone, for its time
    t_point = time.perf_counter() - t0
    t0 = time.perf_counter()
    cert = hf.certify(model, formation=formation, level="band", sos=False, gain_set=True)
    t_set = time.perf_counter() - t0
    row = {"family": family, "range_ratio": ratio, "robots": model.team.robots, "directed_gains": len(cert.gains),
           "point_certified": cert.certified, "point_margin": cert.margin, "t_certify_s": t_point,
           "t_certify_gain_set_s": t_set}
    chk = cert.check("gain_box")
    if cert.gain_set is None:
        row.update(radius=None, set_margin=None, r_zero=None, route=None if chk is None else chk.detail, t_verify_s=None)
        return row, cert
    gvec, _ = cert_ctx(model, formation, cert).graph.gain_vector(cert.gains)
    lo = np.array([v for *_, v in cert.gain_set["lower"]])
    row["radius"] = _gain_set._radius(gvec, lo, np.array([v for *_, v in cert.gain_set["upper"]]))
    row["set_margin"] = cert.gain_set["margin"]
    det = chk.detail
    row["r_zero"] = float(det.split("reaches 0 at r = ")[1].split(";")[0]) if "reaches 0 at r = " in det else None
    row["route"] = ("closed form + interval" if "closed-form bounds, worst case" in det else "interval bounds") + (
        " + exact" if cert.gain_set.get("exact_proof") is not None else "")
    row["exact_identities"] = (sum(len(e["corners"]) for e in cert.gain_set["exact_proof"]["edges"])
                               if cert.gain_set.get("exact_proof") is not None else 0)
    t0 = time.perf_counter()
    v = hf.verify_certificate(model, cert.to_json())
    row["t_verify_s"] = time.perf_counter() - t0
    row["verified"] = v.certified
    return row, cert


def cert_ctx(model, formation, cert):
    return _context(model, formation, "band", cert.gains, 0)[0]


def _sweep(model, cert, pair, grid=9, t_final=5.0):
    """Simulated outcomes on the slice's axes (chain): two gains on a grid over [0, 2 gamma], the
    others at their values, from one stressed start (edge 1-2 inside the band, robot 3 at the
    range's edge beyond robot 2, pulling it away from robot 1): kept = every edge stays within
    delta for t_final. One start per gain pair: a simulation can refute, never prove."""
    f = model.formations[0]
    d, eps = model.sensing.range, model.sensing.band
    x0 = ((0.0, 0.0), (d - 0.5 * eps, 0.0), (d - 0.5 * eps + 0.999 * d, 0.0))
    base = {(i, k): v for i, k, v in cert.gains}
    out = []
    for a in np.linspace(0.0, 2.0, grid):
        for b in np.linspace(0.0, 2.0, grid):
            g = dict(base)
            g[pair[0]], g[pair[1]] = a * base[pair[0]], b * base[pair[1]]
            fm = replace(f, pair_gains=tuple((i, k, float(v)) for (i, k), v in g.items()))
            m = replace(model, team=replace(model.team, initial=x0), formations=(fm,))
            tr = hf.simulate(m, t_final=t_final)
            x = np.asarray(tr.states)[:, :, :2]
            ii = [i for i, _ in f.pairs]
            kk = [k for _, k in f.pairs]
            rho = np.linalg.norm(x[:, ii] - x[:, kk], axis=2)
            out.append((g[pair[0]], g[pair[1]], bool(rho.max() <= d)))
    return out


def _slice(model, formation, cert, pair, path, title, sweep=None):
    import matplotlib.pyplot as plt

    ctx = cert_ctx(model, formation, cert)
    g = ctx.graph
    gvec, _ = g.gain_vector(cert.gains)
    idx = g.index()
    u, w = idx[pair[0]], idx[pair[1]]
    _, R = _gain_set._band_rows(ctx)
    s = np.linspace(0.0, 2.0, 161)
    X, Y = np.meshgrid(s * gvec[u], s * gvec[w])
    M = np.empty_like(X)
    for a in range(X.shape[0]):
        for b in range(X.shape[1]):
            gg = gvec.copy()
            gg[u], gg[w] = X[a, b], Y[a, b]
            M[a, b] = float((R @ gg).min())
    lo = {(i - 1, k - 1): v for i, k, v in cert.gain_set["lower"]}
    hi = {(i - 1, k - 1): v for i, k, v in cert.gain_set["upper"]}
    fig, ax = plt.subplots(figsize=(5, 4.2))
    cs = ax.contourf(X, Y, M, levels=[-1e9, 0, cert.gain_set["margin"], 1e9], colors=["#f3d0d0", "#d8ead3", "#a9d39e"])
    ax.contour(X, Y, M, levels=[0], colors="k", linewidths=0.8)
    ax.add_patch(plt.Rectangle((lo[pair[0]], lo[pair[1]]), hi[pair[0]] - lo[pair[0]], hi[pair[1]] - lo[pair[1]],
                               fill=False, ec="#1f4e9c", lw=2, label="certified box (slice)"))
    ax.plot(gvec[u], gvec[w], "o", color="#1f4e9c", label="certified gains")
    if sweep:
        kept = np.array([(a, b) for a, b, ok in sweep if ok])
        lost = np.array([(a, b) for a, b, ok in sweep if not ok])
        if kept.size:
            ax.plot(kept[:, 0], kept[:, 1], "+", color="#2b6d22", ms=6, label="simulated: edges kept in range")
        if lost.size:
            ax.plot(lost[:, 0], lost[:, 1], "x", color="#b00020", ms=6, label="simulated: an edge left the range")
    ax.set_xlim(-0.04 * X.max(), 1.04 * X.max())
    ax.set_ylim(-0.04 * Y.max(), 1.04 * Y.max())
    ax.set_xlabel(f"gamma_{pair[0][0] + 1}{pair[0][1] + 1}")
    ax.set_ylabel(f"gamma_{pair[1][0] + 1}{pair[1][1] + 1}")
    ax.set_title(title, fontsize=9)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in ("#f3d0d0", "#d8ead3", "#a9d39e")]
    ax.legend(handles + ax.get_legend_handles_labels()[0],
              ["closed-form margin <= 0", f"0 < margin < {cert.gain_set['margin']:.3g}",
               f"margin >= {cert.gain_set['margin']:.3g}"] + ax.get_legend_handles_labels()[1], fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    del cs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "reports" / "certify" / "gain_sets"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, certs = [], {}
    for family, ratio, model, formation in _families():
        row, cert = _row(family, ratio, model, formation)
        rows.append(row)
        certs[(family, ratio)] = (model, formation, cert)
        print(f"{family:26s} {ratio:4.1f}  r={row['radius']!s:.8}  {row['t_certify_gain_set_s']:.2f} s", flush=True)
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    meta = {"git_commit": commit, "python": platform.python_version(), "numpy": np.__version__, "load_1min": load,
            "keep": _gain_set.KEEP}
    (out / "gain_sets.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    lines = [f"Certified gain sets, band level (box of one relative radius r around the certified gains, margin over "
             f"the box = {_gain_set.KEEP:g} x the point margin); band = 0.1 delta; exact proofs on (the toolkit's default "
             "for <= 30 pairs: the point's and, per edge and corner of its neighbour gains, the box's); in-process "
             "times [s] (certify: the point alone; +set: the point and its set); load (1 min) at the end: " + (f"{load:.2f}" if load is not None else "?"),
             "", f"{'family':26s} {'delta/D':>7s} {'gains':>5s} {'point m':>9s} {'r':>8s} {'set m':>9s} {'r at m=0':>8s}  "
             f"{'route':32s} {'ids':>4s} {'certify':>7s} {'+set':>7s} {'verify':>7s}"]
    for r in rows:
        f = lambda v, fmt: "-".rjust(int(fmt.split(".")[0])) if v is None else format(v, fmt)  # noqa: E731
        lines.append(f"{r['family']:26s} {r['range_ratio']:7.1f} {r['directed_gains']:5d} "
                     f"{f(r['point_margin'] if r['point_certified'] else None, '9.4g')} {f(r['radius'], '8.4f')} "
                     f"{f(r['set_margin'], '9.4g')} {f(r['r_zero'], '8.4f')}  "
                     f"{(r['route'] if r['point_certified'] else 'point not certified')[:32]:32s} "
                     f"{r.get('exact_identities', 0):4d} "
                     f"{r['t_certify_s']:7.2f} {r['t_certify_gain_set_s']:7.2f} {f(r['t_verify_s'], '7.2f')}")
    lines += ["", "Global level (dW_tot/dt <= -m |grad W_tot|^2 for every state with the edges in range; independent of "
              "delta): trees a box, graphs with cycles a box of the free gains inside the face sym Q(gamma) Z = 0",
              f"{'family':26s} {'kind':>8s} {'free':>5s} {'point m':>9s} {'r':>8s} {'set m':>9s} {'certify+set':>11s} "
              f"{'verify':>7s}"]
    for family, ratio, model, formation in _families():
        if ratio != 1.5:
            continue
        t0 = time.perf_counter()
        c = hf.certify(model, formation=formation, level="global", gain_set=True)
        tc = time.perf_counter() - t0
        gs = c.gain_set
        if gs is None:
            lines.append(f"{family:26s} {'-':>8s}  ({(c.check('gain_box') or c).detail if c.check('gain_box') else c.reason})")
            continue
        t0 = time.perf_counter()
        ok = hf.verify_certificate(model, c.to_json()).certified
        tv = time.perf_counter() - t0
        r = float(c.check("gain_box").detail.split("r = ")[1].split(" ")[0].rstrip(","))
        lines.append(f"{family:26s} {gs['kind']:>8s} {len(gs['lower']):5d} {c.margin:9.4g} {r:8.4f} {gs['margin']:9.4g} "
                     f"{tc:11.2f} {tv:7.2f}" + ("" if ok else "  (NOT VERIFIED)"))
    lines += ["", json.dumps(meta)]
    (out / "gain_sets.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    for (family, ratio), (model, formation, cert) in certs.items():
        if ratio != 1.5 or cert.gain_set is None:
            continue
        pair = {"chain": ((0, 1), (1, 0)), "triangle": ((0, 1), (1, 0)), "f": ((0, 1), (1, 0))}[formation]
        name = family.split()[0].lower().replace("laman", "strip6")
        sweep = _sweep(model, cert, pair) if formation == "chain" else None
        if sweep:
            meta.setdefault("sweep", {})[name] = {"kept": sum(ok for *_, ok in sweep), "lost": sum(not ok for *_, ok in sweep),
                                                  "points": [[a, b, ok] for a, b, ok in sweep]}
        _slice(model, formation, cert, pair, out / f"slice_{name}_1.5.png",
               f"{family}, delta = 1.5 D: slice through the certified gains", sweep)
    (out / "gain_sets.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
