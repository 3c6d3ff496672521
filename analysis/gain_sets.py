"""Certified gain sets at the band level: relative radius per family and sensing range, and times.

Families: the chain of ``models/chain3_limited_range.toml`` (declared gains), the equilateral
triangle of ``models/triangle_limited_range.toml`` (searched gains) and a 6-robot triangulated
strip (a Laman graph: 9 = 2·6 − 3 edges; searched gains), each at δ = 1.2, 1.5 and 2.0 × the
longest desired distance with band = 0.1·δ. Per case: the point margin, the box's relative
radius r and its margin (half the point margin by construction), the radius at which the
closed-form margin reaches 0 (where it applies), the route, the time of ``certify`` without
and with ``gain_set=True`` (in-process, exact proofs off: the set's proof is in floats) and the
time of ``verify_certificate`` re-deciding the set. Then, per family at δ = 1.5Δ, the product's own
pictures: a model file with the certified gains declared (``<family>/<family>.toml``), its band
certificate with a gain set, a sweep (``hybridform sweep``) over the two gains of the first slice and
the report of a run with both (``write_report(..., certificate=..., sweep=...)``: slices shaded by
the certifier's margin, the set's slice on top, the sweep's outcomes on the first slice).

    MPLBACKEND=Agg .venv/bin/python analysis/gain_sets.py [--out reports/certify/gain_sets]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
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


def _model_toml(name, model, formation, gains, t_final=10.0) -> str:
    """A model file for one family at its range, the certified gains declared as pair_gains (a
    sweep varies a file's fields, and a report re-checks a certificate against the file)."""
    f = model.formation(formation)
    t = model.team
    init = ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in (row[:2] for row in t.initial))
    dist = ", ".join(f"[{i + 1}, {k + 1}, {float(d)!r}]" for (i, k), d in zip(f.pairs, f.distances))
    pg = ", ".join(f"[{i + 1}, {k + 1}, {float(g)!r}]" for i, k, g in gains)
    lo, hi = model.certify.gain_bounds
    return f"""# {name}: written by analysis/gain_sets.py (the family at delta = {model.sensing.range:g}, band 0.1 delta;
# pair_gains: the band level's certified gains)
name = "{name}"
[team]
robots = {t.robots}
dynamics = "single_integrator"
radius = {t.radius!r}
initial = [{init}]
[formations.{formation}]
distances = [{dist}]
pair_gains = [{pg}]
[sensing]
range = {model.sensing.range!r}
band = {model.sensing.band!r}
[certify]
gain_bounds = [{lo!r}, {hi!r}]
[simulation]
t_final = {t_final!r}
"""


def _study_toml(model_file, formation, pair_idx, ranges, runs=4, n=7) -> str:
    """A 7 x 7 grid over the first slice's axes of its two gains, 4 jittered starts per cell."""
    m = hf.load(model_file)
    f = m.formation(formation)
    where = {(i, k): n_ for n_, (i, k, _) in enumerate(f.pair_gains, start=1)}
    parts = ["[sweep]", "seed = 7", f"runs = {runs}", "jitter = { position = 0.02 }"]
    for (i, k), (a, b) in zip(pair_idx, ranges):
        parts += ["", "[[sweep.vary]]", f'field = "formations.{formation}.pair_gains[{where[(i, k)]}][3]"',
                  f"linspace = [{float(a)!r}, {float(b)!r}, {n}]"]
    return "\n".join(parts) + "\n"


def _rel(p: Path) -> str:
    """A path relative to the checkout when inside it (what committed files record), else as given."""
    p = Path(os.path.abspath(p))
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


def _report_family(out: Path, key: str, family: str, model, formation, cert, meta) -> None:
    """The family's model file, its band certificate with a gain set, a sweep over the first
    slice's two gains and the product's report of a run with both (``write_report``: the slices,
    the sweep on the first one)."""
    from hybridform.cli._program import main as cli
    from hybridform.reporting import _gain_figures as gf
    from hybridform.reporting import write_report

    os.chdir(ROOT)  # files record paths as given: relative to the checkout, not this machine's
    d = Path(_rel(out / key))
    d.mkdir(parents=True, exist_ok=True)
    mfile = d / f"{key}.toml"
    mfile.write_text(_model_toml(f"gain-sets-{key}", model, formation, cert.gains))
    m = hf.load(mfile)
    t0 = time.perf_counter()
    # the strip's exact set proof (240 rational identities, 1.4 MB of JSON) is measured in the table;
    # its report carries the float set proof, so the committed page stays small
    exact = key != "strip6"
    c = hf.certify(m, formation=formation, level="band", gain_set=True, exact=exact)
    t_cert = time.perf_counter() - t0
    data = c.to_json()
    first = gf.slices(m, data, grid=5)[0]
    claim = hf.certification.gain_claim(m, data)
    pair = (claim.variables[first.u], claim.variables[first.w])
    sfile = d / f"{key}_sweep.toml"
    sfile.write_text(_study_toml(mfile, formation, pair, ((first.xs[0], first.xs[-1]), (first.ys[0], first.ys[-1]))))
    sdir = d / "sweep"
    if sdir.exists():
        shutil.rmtree(sdir)
    t0 = time.perf_counter()
    cli(["sweep", _rel(mfile), "--study", _rel(sfile), "--out", _rel(sdir), "--workers", "1"])
    t_sweep = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = hf.simulate(m)
    write_report(m, traj, d / "report", certificate=data, sweep=sdir)
    t_rep = time.perf_counter() - t0
    meta.setdefault("reports", {})[key] = {
        "family": family, "model": _rel(mfile), "certificate": _rel(d / "report" / "certificate.json"), "exact_set_proof": exact,
        "sweep": _rel(sdir), "report": _rel(d / "report" / "index.html"),
        "slice_pair": [f"gamma_{pair[0][0] + 1}{pair[0][1] + 1}", f"gamma_{pair[1][0] + 1}{pair[1][1] + 1}"],
        "t_certify_gain_set_s": t_cert, "t_sweep_s": t_sweep, "t_report_s": t_rep}
    print(f"{key}: certificate {t_cert:.2f} s, sweep {t_sweep:.2f} s, report {t_rep:.2f} s", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "reports" / "certify" / "gain_sets"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, certs = [], {}
    for old in out.glob("slice_*_1.5.png"):  # the earlier separate plotting path's pictures
        old.unlink()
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
        key = {"chain": "chain", "triangle": "triangle", "f": "strip6"}[formation]
        _report_family(out, key, family, model, formation, cert, meta)
    (out / "gain_sets.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
