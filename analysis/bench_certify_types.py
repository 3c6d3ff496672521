"""Per-type band tables of ``analysis/bench_certify.py`` (``--type-cases``, ``--free-strips``,
``--strip-scan``, ``--verify-order``; read that script's docstring): band certificates by
neighbourhood type on 1,000-robot formations, the free-gain program on short strips, the
1,000-robot strip's per-type optimum over range and band, and the re-check order of stored proofs.
"""

from __future__ import annotations

import sys
import time

from bench_certify import _bench_ctx, _median, _model, laman_model, strip_model


def copies_model(n: int, size: int = 7, band_frac: float = 0.1, delta_factor: float = 1.5):
    """About n robots as disjoint triangulated strips of ``size`` robots (10 m apart), band ``band_frac``·δ."""
    import numpy as np

    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    k = max(1, round(n / size))
    p, pairs = [], []
    for c in range(k):
        base = len(p)
        p += [(0.5 * i + 10.0 * c, (i % 2) * np.sqrt(3) / 2) for i in range(size)]
        pairs += [(base + i, base + i + 1) for i in range(size - 1)] + [(base + i, base + i + 2) for i in range(size - 2)]
    m = _model(f"copies{k}x{size}", np.array(p), pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team)
    return _with_band(m, band_frac)


def delaunay_model(n: int, seed: int = 0, delta_factor: float = 1.5):
    """A jittered grid of n robots (rows of 25, spacing 1, 10 % jitter), pairs = its Delaunay edges."""
    import numpy as np
    from scipy.spatial import Delaunay

    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    rng = np.random.default_rng(seed)
    p = np.array([[float(i % 25), float(i // 25)] for i in range(n)]) + 0.1 * rng.normal(size=(n, 2))
    tri = Delaunay(p)
    pairs = sorted({(int(min(a, b)), int(max(a, b))) for s in tri.simplices for a, b in ((s[0], s[1]), (s[1], s[2]),
                                                                                         (s[0], s[2]))})
    return _model(f"delaunay{n}", p, pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team)


def _with_band(model, band_frac):
    from dataclasses import replace

    from hybridform.model import Sensing

    return replace(model, sensing=Sensing(range=model.sensing.range, band=band_frac * model.sensing.range))


def _model_toml(model) -> str:
    """A model of :func:`_model` as a model file (for ``certify --verify`` on the command line)."""
    f = model.formations[0]
    init = "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in model.team.initial) + "]"
    ds = "[" + ", ".join(f"[{i + 1}, {k + 1}, {d!r}]" for (i, k), d in zip(f.pairs, f.distances)) + "]"
    return (f'name = "{model.name}"\n[team]\nrobots = {model.team.robots}\ndynamics = "single_integrator"\n'
            f"initial = {init}\n[formations.f]\ndistances = {ds}\n[sensing]\nrange = {model.sensing.range!r}\n"
            f"band = {model.sensing.band!r}\n")


def _type_evidence(model):
    """The per-type SOS program's optimum (with the neighbours' mutual range) and, at its gains,
    each type's own SOS optimum (margin units): what the per-type route can reach."""
    import numpy as np

    from hybridform.certification import _exact_sos, _types
    from hybridform.certification.levels import _band_types
    from hybridform.certification.solvers._sos_search import search_band_sos

    ctx = _bench_ctx(model)
    g = ctx.graph
    T = _band_types.typing(g)
    a, _, _ = g.band_coefficients(ctx.delta, ctx.band)
    res = search_band_sos(g, ctx.delta, ctx.band, a, np.full(g.V, ctx.lo), ctx.hi_vec, mutual=True,
                          edges=list(T.reps), share=list(T.colours))
    per = []
    if res.gains is not None:
        keys = _types.edge_keys(g, res.gains)
        for e in T.reps:
            t = _exact_sos.max_t(_types.problem_of(keys[e], ctx.delta, ctx.band, None, mutual=True))
            unit = _exact_sos.to_float(_types.problem_of(keys[e], ctx.delta, ctx.band, 1.0, mutual=False).t)
            per.append(None if t is None else t / unit)
    return res.status, res.margin, per


def type_rows(cases, outdir, evidence):
    """certify(level='band') per case, in one run: verdict, proof, types, times; verify of certified files."""
    import json
    import os
    import subprocess
    import tempfile

    from hybridform.certification import certify, verify_certificate
    from hybridform.certification.levels import _band_types

    makers = {"strip": strip_model, "copies": copies_model, "laman": laman_model, "delaunay": delaunay_model}
    rows = []
    print("\nBand level by neighbourhood type: delta = 1.5 x the longest desired distance, band 0.05 delta (copies: "
          "0.1 delta), gain bounds [0.05, 1]; certify = certify(level='band') in-process, verify = verify_certificate "
          "in-process, cli = `python -m hybridform certify --verify` wall time; load average at start "
          + "/".join(f"{x:.1f}" for x in os.getloadavg()))
    print(f"\n{'band/types':10} {'N':>5} {'E':>5} {'types':>6} {'certify':>8} {'verify':>8} {'cli':>7} {'kB':>6}  notes")
    tmp = tempfile.mkdtemp()
    for case in cases:
        kind, n = case.split(":")
        model = makers[kind](int(n))
        ctx = _bench_ctx(model)
        t0 = time.perf_counter()
        T = _band_types.typing(ctx.graph)
        t_types = time.perf_counter() - t0
        t0 = time.perf_counter()
        cert = certify(model, formation="f", level="band")
        t_cert = time.perf_counter() - t0
        chk = {c.name: c for c in cert.checks}
        sos = [chk[k].value for k in ("sos_search", "sos_search_mutual") if k in chk]
        t_ver = t_cli = kb = cli_exit = None
        if cert.certified:
            path = os.path.join(outdir or tmp, f"{kind}{n}_band.json")
            cert.write_json(path)
            kb = os.path.getsize(path) / 1024
            data = json.loads(open(path, encoding="utf-8").read())
            t0 = time.perf_counter()
            v = verify_certificate(model, data)
            t_ver = time.perf_counter() - t0
            mpath = path[:-5] + ".toml"
            with open(mpath, "w", encoding="utf-8") as fh:
                fh.write(_model_toml(model))
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "hybridform", "certify", "--verify", path, mpath],
                               capture_output=True, text=True, check=False)
            t_cli = time.perf_counter() - t0
            cli_exit = r.returncode
            if not v.agrees or r.returncode != 0:
                print(f"  verify: agrees={v.agrees} {v.differences}; command exit {r.returncode}: "
                      f"{(r.stderr.strip().splitlines() or [''])[-1][:200]}")
        ev = _type_evidence(model) if evidence and kind == "strip" and not cert.certified and T.count <= 64 else None
        note = (f"{'certified' if cert.certified else 'not certified'}"
                + (f" margin {cert.margin:.4g}" if cert.certified else
                   f" (closed-form LP margin {chk['lp_margin'].value:.4g})" if "lp_margin" in chk else "") + f"; proof: {cert.proof.split(';')[0][:60]}"
                + f"; typing {t_types:.2f} s"
                + ("" if not sos else "; per-type SOS optimum " + "/".join(f"{v:.4g}" for v in sos if v is not None)
                   + " (plain/mutual)")
                + ("" if T.count <= _band_types.MAX_TYPES else f"; {T.count} types > {_band_types.MAX_TYPES}: "
                   "per-type route not tried")
                + ("" if ev is None else f"; at the mutual program's gains ({ev[0]}, {ev[1]:.4g}) per type: "
                   + ", ".join("n/a" if x is None else f"{x:.3g}" for x in ev[2])))
        fmt = lambda x, w: f"{x:{w}.2f}" if x is not None else f"{'-':>{w}}"  # noqa: E731
        print(f"{kind:10} {model.team.robots:5d} {ctx.graph.E:5d} {T.count:6d} {t_cert:8.2f} {fmt(t_ver, 8)} "
              f"{fmt(t_cli, 7)} {fmt(kb, 6)}  {note}")
        sys.stdout.flush()
        rows.append(dict(graph=kind, N=model.team.robots, E=ctx.graph.E, types=T.count, typing_s=t_types,
                         certify_s=t_cert, verify_s=t_ver, verify_cli_s=t_cli, file_kB=kb, certified=cert.certified,
                         margin=cert.margin, proof=cert.proof, sos_optimum=sos, verify_cli_exit=cli_exit,
                         evidence=None if ev is None else dict(status=ev[0], margin=ev[1], per_type=ev[2])))
    by = {(r["graph"], r["N"]): r for r in rows}
    for kind in ("strip", "copies"):
        small = [r for r in rows if r["graph"] == kind and r["N"] < 300]
        big = [r for r in rows if r["graph"] == kind and r["N"] >= 900]
        if small and big:
            ratio = big[0]["certify_s"] / small[0]["certify_s"]
            print(f"{kind}: certify time N={big[0]['N']} / N={small[0]['N']} = {ratio:.2f} (target <= 12)")
            big[0]["ratio_to_small"] = ratio
    del by
    return rows


def free_strips(sizes):
    """The joint SOS program with free (per-edge) gains and the mutual range on short strips at
    the same delta and band: its optimum as the strip grows (the gains taper towards the middle)."""
    import numpy as np

    from hybridform.certification.solvers._sos_search import search_band_sos

    out = []
    print("\nfree gains (joint SOS program, one block per edge, mutual range), strips at delta = 1.5, band 0.05 delta:")
    for n in sizes:
        ctx = _bench_ctx(strip_model(n))
        g = ctx.graph
        a, _, _ = g.band_coefficients(ctx.delta, ctx.band)
        r = search_band_sos(g, ctx.delta, ctx.band, a, np.full(g.V, ctx.lo), ctx.hi_vec, mutual=True)
        print(f"  strip{n}: E {g.E}, status {r.status}, program margin {r.margin:.4g} ({r.time_s:.1f} s)")
        sys.stdout.flush()
        out.append(dict(N=n, E=g.E, status=r.status, margin=r.margin, time_s=r.time_s))
    return out


def strip_scan(points, n=1000):
    """The per-type SOS program (mutual range) of the n-robot strip over range factors and band
    widths ``points`` = [(delta/Delta, band/delta), ...]: where could the per-type route certify?"""
    import numpy as np

    from hybridform.certification.levels import _band_types
    from hybridform.certification.solvers._sos_search import search_band_sos

    out = []
    print(f"\nper-type SOS optimum of the {n}-robot strip (mutual range) over range and band:")
    for fac, bf in points:
        ctx = _bench_ctx(_with_band(strip_model(n, delta_factor=fac), bf))
        g = ctx.graph
        T = _band_types.typing(g)
        a, _, _ = g.band_coefficients(ctx.delta, ctx.band)
        r = search_band_sos(g, ctx.delta, ctx.band, a, np.full(g.V, ctx.lo), ctx.hi_vec, mutual=True,
                            edges=list(T.reps), share=list(T.colours))
        print(f"  delta = {fac:g} Delta, band {bf:g} delta: {T.count} types, status {r.status}, margin "
              f"{r.margin:.4g} ({r.time_s:.1f} s)")
        sys.stdout.flush()
        out.append(dict(delta_factor=fac, band_frac=bf, types=T.count, status=r.status, margin=r.margin))
    return out


def verify_order(names, repeat):
    """Re-check of shipped band certificates (reports/certify/band_certificates) with the stored
    exact proof decided first (the file's interval_bnb is null: its certificate rests on that
    proof) against the former order (every fixed-gain route, interval branch-and-bound first),
    in one run: median seconds of the band level's re-check, and whether both certify."""
    import json
    import pathlib

    import hybridform
    from hybridform.certification import Level
    from hybridform.certification._certifier import _certify, _context
    from hybridform.certification.levels import Stored

    root = pathlib.Path(__file__).resolve().parents[1] / "reports/certify/band_certificates"
    out = []
    print("\nre-check of a stored band proof: stored proof first vs the former order (median of "
          f"{repeat}, seconds)")
    for name in names:
        model = hybridform.load(root / f"{name}.toml")
        data = json.loads((root / f"{name}.json").read_text())
        gains = [(g["robot"] - 1, g["neighbor"] - 1, float(g["gamma"])) for g in data["gains"]]
        bnb = next((c["passed"] for c in data["checks"] if c["name"] == "interval_bnb"), False)
        ctx, _ = _context(model, "f", Level.BAND, gains, 0)
        ctx.functions()
        res = {}
        for label, hint in (("former", False), ("stored first", bnb)):
            t, cert = _median(lambda hint=hint, ctx=ctx, model=model, data=data: _certify(
                ctx, Level.BAND, model, None, False, None, Stored(data["margin"], data["exact_proof"], hint)), repeat)
            res[label] = (t, cert.certified, cert.margin)
        print(f"  {name:20} interval_bnb {bnb!s:5}  former {res['former'][0]:7.2f} ({res['former'][1]})  stored first "
              f"{res['stored first'][0]:7.2f} ({res['stored first'][1]})  ratio "
              f"{res['former'][0] / res['stored first'][0]:.2f}")
        sys.stdout.flush()
        out.append(dict(case=name, interval_bnb=bnb, former_s=res["former"][0], stored_first_s=res["stored first"][0],
                        certified=[res["former"][1], res["stored first"][1]]))
    return out

