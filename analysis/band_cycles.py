"""Where the band level certifies on graphs with cycles: closed-form LP against the joint SOS search.

For each graph (equilateral triangle, the paper's right triangle 1–√2–1, K4 = unit square
with diagonals, triangulated strips of N = 4..8 robots with pairs (i, i+1), (i, i+2): an
equilateral-triangle strip and a unit-square ladder) and range δ = f·Δ (Δ the longest
desired distance, f in ``--factors``), band = 0.1·δ, gain bounds [0.05, 1.0], it runs
``certify(level="band")`` twice: closed-form LP only (``sos_search=False, exact=False``)
and the full level (SOS search, SOS re-check, exact rational proof), and records verdicts,
margins, which proof each certificate carries, and times. For every certificate with an
exact proof it times the exact re-check alone (rebuild each edge's identity from the model,
project, LDLᵀ; no solver) and the whole ``verify_certificate`` of the written file.

Verdicts: ``LP`` (closed-form bounds + interval branch-and-bound), ``SOS`` (gains of the
joint SOS search, proved by interval branch-and-bound), ``exact`` (gains proved only by the
exact SOS identity, which uses the range constraint between neighbours that are a pair; the
interval bounds drop it), else ``neither`` — then sampled as below. Certificates on the
``exact`` route are sampled as well, at their gains (a violation would be a soundness bug).

Where neither certifies, it samples: configurations with one edge in the band and every
formation edge in range (neighbours of the edge's ends drawn in their disks, the rest
completed at the centroid of their placed neighbours, infeasible draws dropped; then random
hill climbing from the 20 worst draws, staying feasible), with
``dW_e/dt`` written from the chain rule in numpy (not the package's code). Two questions:

* at the best gains found (the SOS search's, else the LP's): is there a sample with
  ``dW_e/dt ≥ 0``? (a real violation: nothing can certify those gains);
* for *any* gains in the bounds: a scenario LP over the sampled points, refined by a few
  cutting-plane rounds (sample again at its gains). Its optimum is an upper bound on every
  gain set's band margin at real configurations, so an optimum ≤ 0 means no gains within
  the bounds satisfy the band claim (a refutation, not a probabilistic certificate; an
  optimum > 0 with no violations found only says the certifiers may be conservative there).

Usage::

    .venv/bin/python analysis/band_cycles.py [--factors 1.2,1.5,2.0] [--samples 20000] [--seed 0]
        [--out reports/certify/band_cycles.txt]   # also writes the .json next to it
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LO, HI = 0.05, 1.0
BAND = 0.1  # band width as a fraction of δ


def graphs():
    s3 = math.sqrt(3.0) / 2.0
    out = {
        "triangle": ([(0, 0), (1, 0), (0.5, s3)], [(0, 1), (0, 2), (1, 2)]),
        "right triangle": ([(0, 0), (1, 0), (1, 1)], [(0, 1), (0, 2), (1, 2)]),
        "K4": ([(0, 0), (1, 0), (1, 1), (0, 1)], [(0, 1), (1, 2), (2, 3), (0, 3), (0, 2), (1, 3)]),
    }
    for n in range(4, 9):
        pairs = sorted([(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)])
        out[f"strip{n}"] = ([(0.5 * i, 0.0 if i % 2 == 0 else s3) for i in range(n)], pairs)
        out[f"ladder{n}"] = ([(float(i // 2), float(i % 2)) for i in range(n)], pairs)
    return out


def family(name):
    for fam in ("strip", "ladder"):
        if name.startswith(fam):
            return fam + " (triangulated, pairs (i, i+1), (i, i+2))"
    return name


def model(pos, pairs, factor):
    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    pos = np.asarray(pos, float)
    dist = [float(np.linalg.norm(pos[i] - pos[k])) for i, k in pairs]
    f = Formation(name="f", pairs=tuple(pairs), distances=tuple(dist), shape=None)
    team = Team(robots=len(pos), initial=tuple(map(tuple, pos.tolist())), dynamics=Dynamics.SINGLE_INTEGRATOR,
                speed=None)
    delta = factor * max(dist)
    return Model(name="band-cycles", team=team, formations=(f,), sensing=Sensing(range=delta, band=BAND * delta))


# -- sampling, from first principles ---------------------------------------------------------
def dwdt_rows(x, pairs, dist, delta, e):
    """Rows R (S, V) with dW_e/dt = R γ at positions x (S, N, 2); also ‖g_e‖ (S,).

    Variable 2f is robot a's gain on b for pair f = (a, b), 2f + 1 robot b's gain on a.
    ẋ_r = −Σ_k γ_rk ∂W_rk/∂x_r over sensed pairs, ∂W_ab/∂x_a = 8(ρ² − Δ²)(x_a − x_b) (τ = 1),
    dW_e/dt = Σ_r ⟨∂W_e/∂x_r, ẋ_r⟩ (chain rule).
    """
    S = x.shape[0]
    i, j = pairs[e]
    grad = {}
    for f, (a, b) in enumerate(pairs):
        d = x[:, a] - x[:, b]
        rho2 = np.sum(d * d, axis=1)
        s = 8.0 * (rho2 - dist[f] ** 2) * (rho2 <= delta * delta)
        grad[(a, f)] = s[:, None] * d
        grad[(b, f)] = -s[:, None] * d
    R = np.zeros((S, 2 * len(pairs)))
    for f, (a, b) in enumerate(pairs):
        for v, r in ((2 * f, a), (2 * f + 1, b)):
            if r in (i, j):
                R[:, v] -= np.sum(grad[(r, e)] * grad[(r, f)], axis=1)
    return R, np.linalg.norm(grad[(i, e)], axis=1)


def sample(pairs, n, dist, delta, e, count, rng, relaxed=False):
    """Configurations (S, N, 2) with edge e in the band and every pair in range (``relaxed``:
    only the pairs at the edge's ends, the certifiers' edge-local domain)."""
    band = BAND * delta
    nbr = [set() for _ in range(n)]
    for a, b in pairs:
        nbr[a].add(b)
        nbr[b].add(a)
    i, j = pairs[e]
    x = np.full((count, n, 2), np.nan)
    x[:, i] = 0.0
    x[:, j, 0] = rng.uniform(delta - band, delta, count)
    x[:, j, 1] = 0.0
    placed = {i, j}
    for k in sorted((nbr[i] | nbr[j]) - {i, j}):
        c = i if k in nbr[i] else j
        # half uniform in the disk, half near its rim (where the attraction peaks)
        r = delta * np.where(rng.uniform(size=count) < 0.5, np.sqrt(rng.uniform(size=count)),
                             rng.uniform(0.8, 1.0, count))
        ph = rng.uniform(0, 2 * np.pi, count)
        x[:, k] = x[:, c] + r[:, None] * np.c_[np.cos(ph), np.sin(ph)]
        placed.add(k)
    rest = [k for k in range(n) if k not in placed]
    while rest:  # centroid of the placed neighbours, nearest robots first
        k = next((k for k in rest if nbr[k] & placed), rest[0])
        ns = sorted(nbr[k] & placed)
        x[:, k] = x[:, ns].mean(axis=1) + 0.05 * delta * rng.standard_normal((count, 2))
        placed.add(k)
        rest.remove(k)
    ok = np.ones(count, bool)
    for a, b in pairs:
        if relaxed and not {a, b} & {i, j}:
            continue
        ok &= np.linalg.norm(x[:, a] - x[:, b], axis=1) <= delta
    return x[ok]


def _feasible(x, pairs, delta, e, relaxed):
    i, j = pairs[e]
    ok = np.linalg.norm(x[:, j] - x[:, i], axis=1) >= delta * (1.0 - BAND)
    for a, b in pairs:
        if relaxed and not {a, b} & {i, j}:
            continue
        ok &= np.linalg.norm(x[:, a] - x[:, b], axis=1) <= delta
    return ok


def climb(x, pairs, dist, delta, gains, e, rng, relaxed, steps=300):
    """Random-perturbation hill climbing of dW_e/dt/‖g_e‖ from the starts x (S, N, 2), staying feasible
    (edge e in the band, pairs in range); robot i of the edge stays at the origin."""
    i = pairs[e][0]

    def val(z):
        R, gn = dwdt_rows(z, pairs, dist, delta, e)
        with np.errstate(invalid="ignore", divide="ignore"):  # ‖g_e‖ = 0 only at rejected (infeasible) proposals
            v = (R @ gains) / gn
        return np.where(np.isfinite(v), v, -np.inf)

    v = val(x)
    for t in range(steps):
        step = 0.1 * delta * (0.02 ** (t / steps))
        z = x + step * rng.standard_normal(x.shape)
        z[:, i] = 0.0
        vz = val(z)
        up = _feasible(z, pairs, delta, e, relaxed) & (vz > v)
        x[up], v[up] = z[up], vz[up]
    return x, v


def violations(pairs, n, dist, delta, gains, count, rng, relaxed=False):
    """Per edge: largest dW_e/dt/‖g_e‖ at ``gains`` over samples, then hill climbing from the 20
    largest; the samples kept (for the scenario LP)."""
    worst, kept = [], []
    for e in range(len(pairs)):
        x = sample(pairs, n, dist, delta, e, count, rng, relaxed)
        R, gn = dwdt_rows(x, pairs, dist, delta, e)
        val = (R @ gains) / gn
        if val.size:
            top = np.argsort(val)[-20:]
            xc, vc = climb(x[top].copy(), pairs, dist, delta, gains, e, rng, relaxed)
            x = np.concatenate([x, xc])
            R, gn = dwdt_rows(x, pairs, dist, delta, e)
            val = (R @ gains) / gn
        worst.append(float(val.max()) if val.size else -math.inf)
        top = np.argsort(val)[-200:]
        kept.append((e, R[top] / gn[top, None]))
    return worst, kept


def scenario_lp(kept, a, V):
    """max m s.t. (R γ)/‖g_e‖ ≤ −m a_e at the kept samples, LO ≤ γ ≤ HI (scipy HiGHS)."""
    from scipy.optimize import linprog

    A = np.vstack([np.c_[R, np.full(len(R), a[e])] for e, R in kept])
    res = linprog(np.r_[np.zeros(V), -1.0], A_ub=A, b_ub=np.zeros(len(A)),
                  bounds=[(LO, HI)] * V + [(None, None)], method="highs")
    return (float(-res.fun), res.x[:V]) if res.status == 0 else (None, None)


def refute(pairs, n, dist, delta, a, gains, count, rng, rounds=6):
    worst, kept = violations(pairs, n, dist, delta, gains, count, rng)
    out = {"worst_dwdt_over_g_at_best_gains": max(worst), "violation_at_best_gains": max(worst) >= 0}
    # the same gains on the certifiers' edge-local domain (pairs between neighbours not required in range)
    out["worst_dwdt_over_g_relaxed"] = max(violations(pairs, n, dist, delta, gains, count, rng, relaxed=True)[0])
    pool = list(kept)
    m = None
    for _ in range(rounds):
        m, g = scenario_lp(pool, a, len(gains))
        if m is None or m <= 0:
            break
        w2, k2 = violations(pairs, n, dist, delta, g, count, rng)
        pool += k2
        if max(w2) < 0:  # these gains pass every sample: the certifiers may be conservative at them
            out["scenario_gains_without_violation"] = g.tolist()
            break
    out["scenario_lp_margin_upper_bound"] = m  # over the pooled samples: bounds every gain set's true margin
    out["no_gains_can_certify"] = m is not None and m <= 0
    return out


# -- driver ------------------------------------------------------------------------------------
def run_case(name, pos, pairs, factor, count, rng):
    from hybridform.certification import certify
    from hybridform.certification._gainsets import Graph

    m = model(pos, pairs, factor)
    t0 = time.perf_counter()
    lp = certify(m, formation="f", level="band", sos=False, sos_search=False, exact=False)
    t_lp = time.perf_counter() - t0
    t0 = time.perf_counter()
    ss = certify(m, formation="f", level="band", sos=True, sos_search=True)
    t_ss = time.perf_counter() - t0
    sch = next((c for c in ss.checks if c.name == "sos_search"), None)
    row = {"graph": name, "family": family(name), "robots": len(pos), "pairs": len(pairs), "factor": factor,
           "delta": m.sensing.range, "band": m.sensing.band,
           "lp": {"certified": lp.certified, "margin": lp.margin, "time_s": t_lp},
           "sos_search": {"certified": ss.certified, "margin": ss.margin, "time_s": t_ss,
                          "program_margin": None if sch is None else sch.value,
                          "program_detail": None if sch is None else sch.detail, "reason": ss.reason,
                          "proof": ss.proof}}
    bnb = ss.check("interval_bnb")
    row["verdict"] = ("LP" if lp.certified else "neither" if not ss.certified else
                      "SOS" if bnb is not None and bnb.passed else "exact")
    if ss.certified:
        row["exact"] = exact_timing(m, ss)
    if row["verdict"] == "exact":
        g = Graph.of(m.formation("f"), len(pos))
        gv = g.gain_vector(ss.gains)[0]
        worst, _ = violations(list(g.edges), len(pos), g.dist, m.sensing.range, gv, count, rng)
        row["sampling_certified"] = {"worst_dwdt_over_g": max(worst), "violation": max(worst) >= 0,
                                     "samples_per_edge": count}
    if row["verdict"] == "neither":
        g = Graph.of(m.formation("f"), len(pos))
        a = g.band_coefficients(m.sensing.range, m.sensing.band)[0]
        if np.all(a > 0):
            # not certified: the certificate carries the LP's gains (best closed-form margin)
            gv = g.gain_vector(ss.gains)[0] if ss.gains else np.full(g.V, LO)
            t0 = time.perf_counter()
            row["sampling"] = refute(list(g.edges), len(pos), g.dist, m.sensing.range, a, gv, count, rng)
            row["sampling"]["time_s"] = time.perf_counter() - t0
            row["sampling"]["samples_per_edge"] = count
        else:
            row["sampling"] = {"note": "a desired length lies in the band: the edge rests there, no gains can help"}
    return row


def exact_timing(m, cert):
    """Seconds of the exact re-check alone (identities rebuilt from the model, projection,
    LDLᵀ; no solver) and of ``verify_certificate`` on the written file; None without a proof."""
    from hybridform.certification import _exact_sos, verify_certificate
    from hybridform.certification._gainsets import Graph
    from hybridform.certification._witness import _neighbours
    from hybridform.certification.levels._band import _mutual

    if cert.exact_proof is None:
        return {"proof": "float", "check_s": None, "verify_s": None}
    g = Graph.of(m.formation("f"), m.team.robots)
    gv = g.gain_vector(cert.gains)[0]
    ctx = type("Ctx", (), {"graph": g})()
    t0 = time.perf_counter()
    for e, ent in enumerate(cert.exact_proof["edges"]):
        S, nbs, ks = _neighbours(ctx, gv, e)
        p = _exact_sos.edge_problem((float(gv[2 * e]), float(gv[2 * e + 1])), float(g.tau[e]), float(g.dist[e]), nbs, m.sensing.range, m.sensing.band,
                                    cert.margin, _mutual(g, ks) if ent["mutual"] else ())
        ok, how = _exact_sos.check(p, ent["blocks"], cert.exact_proof["bits"])
        if not ok:
            raise AssertionError(f"the certificate's own exact proof fails: {how}")
    t_check = time.perf_counter() - t0
    data = json.loads(json.dumps(cert.to_json()))
    t0 = time.perf_counter()
    v = verify_certificate(m, data)
    t_verify = time.perf_counter() - t0
    if not (v.agrees and v.certified):
        raise AssertionError(f"the written certificate does not verify: {v.differences}")
    return {"proof": "exact", "check_s": t_check, "verify_s": t_verify}


def provenance():
    import clarabel
    import cvxpy

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = "unknown"
    return {"git_commit": commit, "python": platform.python_version(), "cvxpy": cvxpy.__version__,
            "clarabel": getattr(clarabel, "__version__", "unknown"), "numpy": np.__version__}


def outcome(r):
    """LP / SOS / exact (certified) or refuted / conservative / undecided (sampled)."""
    if r["verdict"] != "neither":
        return r["verdict"]
    smp = r.get("sampling", {})
    if "note" in smp or smp.get("no_gains_can_certify"):
        return "refuted"
    if not smp.get("violation_at_best_gains", True) or "scenario_gains_without_violation" in smp:
        return "conservative"
    return "undecided"


def summary(rows):
    """Per family and δ/Δ: how many band searches end in each outcome."""
    kinds = ("LP", "SOS", "exact", "refuted", "conservative", "undecided")
    lines = ["\n== summary: band searches per family and range (LP / SOS / exact = certified; refuted = no gains "
             "can certify; conservative = clean gains sampled, not certified) ==",
             f"{'family':<16}{'δ/Δ':>6}  " + "".join(f"{k:>13}" for k in kinds) + f"{'exact proofs':>14}"]
    fams = {}
    for r in rows:
        key = (r["family"].split(" (")[0], r["factor"])
        fams.setdefault(key, []).append(r)
    for (fam, fac), rs in fams.items():
        cnt = {k: sum(outcome(r) == k for r in rs) for k in kinds}
        nex = sum(r.get("exact", {}).get("proof") == "exact" for r in rs)
        ncert = sum(r["sos_search"]["certified"] for r in rs)
        lines.append(f"{fam:<16}{fac:>6.2f}  " + "".join(f"{cnt[k]:>13}" for k in kinds) + f"{f'{nex}/{ncert}':>14}")
    return "\n".join(lines)


README_BEGIN = "<!-- band_cycles.py: generated from band_cycles.json, do not edit by hand -->"
README_END = "<!-- band_cycles.py: end of generated block -->"


def readme_block(rows) -> str:
    """The README's summary of a run (table per family and range, totals), generated from
    the same rows as the table so the two cannot drift."""
    facs = sorted(dict.fromkeys(r["factor"] for r in rows))
    fams = list(dict.fromkeys(r["family"].split(" (")[0] for r in rows))
    label = {"triangle": "equilateral triangle", "right triangle": "right triangle (1, √2, 1)",
             "K4": "K4 (unit square + diagonals)"}
    lines = ["| family | " + " | ".join(f"{f:g}Δ" for f in facs) + " |", "|---|" + "---|" * len(facs)]
    for fam in fams:
        rs = [r for r in rows if r["family"].split(" (")[0] == fam]
        ns = sorted({r["robots"] for r in rs})
        name = label.get(fam, f"{fam}s N = {ns[0]}–{ns[-1]}" if len(ns) > 1 else fam)
        cells = []
        for f in facs:
            here = [r for r in rs if r["factor"] == f]
            if not here:
                cells.append("—")
                continue
            if len(here) == 1:
                r = here[0]
                m = r["sos_search"]["margin"]
                cells.append(outcome(r) + (f" (margin {m:.1g})" if r["sos_search"]["certified"] and m < 1e-2 else ""))
                continue
            parts = []
            for k in dict.fromkeys(outcome(r) for r in here):
                ks = [r for r in here if outcome(r) == k]
                who = "" if len(ks) == len(here) or k == "LP" else f" (N = {', '.join(str(r['robots']) for r in ks)})"
                parts.append(f"{len(ks)} {k}{who}")
            cells.append(", ".join(parts))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    kinds = ("LP", "SOS", "exact", "refuted", "conservative", "undecided")
    cnt = {k: sum(outcome(r) == k for r in rows) for k in kinds}
    cert = [r for r in rows if r["sos_search"]["certified"]]
    nex = sum(r.get("exact", {}).get("proof") == "exact" for r in cert)
    checks = [r["exact"]["check_s"] for r in cert if r.get("exact", {}).get("check_s") is not None]
    lines += ["", f"Totals over the {len(rows)} searches: " + ", ".join(f"{cnt[k]} {k}" for k in kinds if cnt[k] or
                                                                          k in ("LP", "exact", "refuted"))
              + f". {nex} of the {len(cert)} certified cases carry an exact proof"
              + (f"; its re-check takes at most {max(checks):.2g} s" if checks else "") + "."]
    return README_BEGIN + "\n" + "\n".join(lines) + "\n" + README_END


def write_readme(rows, path: Path) -> None:
    """Replace the generated block of ``path`` (between the markers) with :func:`readme_block`."""
    text = path.read_text(encoding="utf-8")
    a, b = text.find(README_BEGIN), text.find(README_END)
    if a < 0 or b < a:
        raise SystemExit(f"{path}: no generated block (the markers {README_BEGIN!r} ... {README_END!r})")
    path.write_text(text[:a] + readme_block(rows) + text[b + len(README_END):], encoding="utf-8")


def table(rows):
    lines = []
    for fam in dict.fromkeys(r["family"] for r in rows):
        lines.append(f"\n== {fam} ==")
        lines.append(f"{'graph':<15}{'N':>3}{'E':>4}{'δ/Δ':>6}  {'LP':<6}{'margin':>9}{'t[s]':>7}  "
                     f"{'full':<6}{'margin':>9}{'prog m':>9}{'t[s]':>7}  {'proof':<6}{'exact[s]':>9}{'verify[s]':>10}"
                     "  verdict  sampling")
        for r in rows:
            if r["family"] != fam:
                continue
            lp, ss = r["lp"], r["sos_search"]

            def f(v):
                return f"{v:9.4f}" if v is not None else f"{'-':>9}"

            def t(v, w=9):
                return f"{v:{w}.3f}" if v is not None else f"{'-':>{w}}"
            smp = r.get("sampling", {})
            if "note" in smp:
                s = smp["note"]
            elif smp:
                why = {"refuted": "refuted: no gains in the bounds satisfy the band claim",
                       "conservative": "conservative: gains with no sampled violation exist",
                       "undecided": "undecided: the cutting-plane rounds neither refuted nor found clean gains"}[outcome(r)]
                s = (f"max dW/dt/|g| at LP gains {smp['worst_dwdt_over_g_at_best_gains']:+.3g} "
                     f"({'VIOLATION' if smp['violation_at_best_gains'] else 'none'}; edge-local relaxation "
                     f"{smp['worst_dwdt_over_g_relaxed']:+.3g}); scenario LP margin <= "
                     f"{smp['scenario_lp_margin_upper_bound']:+.3g} -> {why}")
            elif "sampling_certified" in r:
                sc = r["sampling_certified"]
                s = (f"at the certified gains max dW/dt/|g| {sc['worst_dwdt_over_g']:+.3g} "
                     f"({'VIOLATION' if sc['violation'] else 'none'})")
            else:
                s = ""
            ex = r.get("exact", {})
            lines.append(f"{r['graph']:<15}{r['robots']:>3}{r['pairs']:>4}{r['factor']:>6.2f}  "
                         f"{str(lp['certified']):<6}{f(lp['margin'])}{lp['time_s']:7.2f}  "
                         f"{str(ss['certified']):<6}{f(ss['margin'])}{f(ss['program_margin'])}{ss['time_s']:7.2f}  "
                         f"{ex.get('proof', '-'):<6}{t(ex.get('check_s'))}{t(ex.get('verify_s'), 10)}  "
                         f"{r['verdict']:<8} {s}")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--factors", default="1.2,1.5,2.0", help="δ/Δ values, comma-separated")
    p.add_argument("--graphs", default="", help="comma-separated subset of graph names (default: all)")
    p.add_argument("--samples", type=int, default=20000, help="samples per edge and sampling round")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(ROOT / "reports/certify/band_cycles.txt"))
    p.add_argument("--readme", default=str(ROOT / "reports/certify/README.md"),
                   help="README whose generated block gets the summary of this run ('' to skip)")
    p.add_argument("--from-json", action="store_true",
                   help="re-run nothing: regenerate OUT (.txt) and the README block from OUT's .json")
    args = p.parse_args(argv)
    if args.from_json:
        out = Path(args.out)
        data = json.loads(out.with_suffix(".json").read_text())
        rows = data["rows"]
        head = out.read_text().split("\n== ")[0] if out.exists() else ""
        out.write_text(head.rstrip("\n") + "\n" + table(rows) + "\n" + summary(rows) + "\n")
        if args.readme:
            write_readme(rows, Path(args.readme))
        print(readme_block(rows))
        return 0
    rng = np.random.default_rng(args.seed)
    factors = [float(v) for v in args.factors.split(",")]
    gs = graphs()
    names = [n for n in gs if not args.graphs or n in args.graphs.split(",")]
    rows = []
    for name in names:
        pos, pairs = gs[name]
        for fac in factors:
            rows.append(run_case(name, pos, pairs, fac, args.samples, rng))
            print(name, fac, rows[-1]["verdict"], flush=True)
    head = (f"band level on graphs with cycles: band = {BAND}·δ, gain bounds [{LO}, {HI}], τ = 1, "
            f"seed {args.seed}, {args.samples} samples per edge and round\n"
            "LP = closed-form bounds only; full = the whole band level (joint SOS gain search where the LP fails, "
            "exact rational SOS proof; prog m = the search program's own common margin); proof = what the "
            "certificate rests on (exact: rational Gram matrices decided over Q); exact[s] = the exact re-check "
            "alone, verify[s] = verify_certificate of the written file (both without a solver)\n"
            "strip = equilateral triangles (all Δ = 1), ladder = unit squares with one diagonal each (Δ 1 and √2); "
            "pairs (i, i+1), (i, i+2)\n"
            "sampling (only where neither certifies): max dW_e/dt/|g_e| over samples at the LP's gains, and the "
            "scenario LP over all gains (cutting-plane rounds); 'edge-local relaxation' = the same maximum when only "
            "the pairs at the band edge's ends must be in range (the domain the LP, SOS and interval bounds use); "
            "times in seconds")
    prov = provenance()
    text = head + "\n" + json.dumps(prov) + "\n" + table(rows) + "\n" + summary(rows) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps({"provenance": prov, "band_fraction": BAND, "gain_bounds": [LO, HI],
                                                    "seed": args.seed, "samples": args.samples, "rows": rows},
                                                   indent=1, default=float))
    if args.readme:
        write_readme(rows, Path(args.readme))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
