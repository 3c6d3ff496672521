"""Benchmark of the certifier on sparse graphs.

Graphs: triangulated strips and random Laman graphs (Henneberg type-I; both minimally
rigid, 2N − 3 pairs), random trees and chains, N robots, all desired distances O(1), sensing range
δ = 1.5 × the longest desired distance, band 5 % of δ. Columns (seconds, median over
``--repeat`` runs after one warm-up):

* ``band_lp``    the band LP (closed-form bounds, sparse, Clarabel called directly);
  ``lp_cvxpy``  the same LP through cvxpy + Clarabel (baseline);
* ``bnb``        the interval branch-and-bound re-check of every edge at the LP's gains
                 (no solver; stops early on an edge it refutes);
* ``global``     ``certify(level="global")`` with the model's uniform bounds: facial
                 reduction (cycle basis, face dimension, node-wise collapse), closed-form
                 optimum, dense eigenvalue re-check;
* ``lmi``        the gain-search LMI (solver μ and the re-checked μ of the returned gains
                 by a dense generalized eigenvalue are both printed) with per-robot upper bounds drawn in [0.3, 1]
                 (without them the optimum is closed-form): the local LMI in edge coordinates
                 on rigid graphs, the global LMI ``sym Q ⪰ μ BᵀB`` on trees, split along a
                 chordal decomposition (``size/nnz`` = PSD matrix size / structurally nonzero entries);
  ``lmi_cvxpy``  the same LMI as one dense PSD constraint in cvxpy + Clarabel (baseline,
                 up to ``--baseline-max`` robots).

Second table (``--exact-sizes``, triangulated strips, and the bundled triangle model): the
global level of ``certify`` in-process split into its parts (median over ``--repeat`` runs
after one warm-up; the parts are timed inside the same runs by wrapping the two exact
routines):

* ``certify``    the whole in-process ``certify(level="global")`` call;
* ``functions``  building the formation's CasADi functions (done once per request);
* ``float``      the floating-point part of the global level: cycle basis, facial reduction,
                 closed-form optimum (or LMI), dense eigenvalue margin;
* ``face``       the exact rational face check ``sym Q(γ) Z = 0``;
* ``ldl``        the exact LDLᵀ proof of ``sym Q(γ) − m BᵀB ⪰ 0`` at the margin.

Third table (``--cli-sizes``): wall time of the command ``python -m hybridform certify MODEL
--level global`` on a strip model file written to a temporary directory (pairs (i, i+1) and
(i, i+2), unit distances, ``shape`` given, ``[sensing] range = 1.5``), median of
``--repeat`` runs after one warm-up run, next to the wall time of importing the CLI verb.

Fourth table (``--band-cases``, graphs with cycles from ``analysis/band_cycles.py`` at a
range factor δ/Δ): the band level's SOS search and exact proofs, medians over ``--repeat``
runs after one warm-up, each next to its same-run baseline:

* ``lp``         ``certify(level="band", sos_search=False, exact=False)``: the closed-form
                 LP + interval branch-and-bound alone (baseline of the two next columns);
* ``band``       the whole ``certify(level="band")``: LP, the joint SOS gain search where
                 the LP fails, SOS re-check, and the exact proof (found and decided);
* ``search``     the joint SOS gain search alone (one SDP, γ as variables);
* ``find``       finding the exact proof's Gram matrices at the certified margin (Clarabel,
                 one program per edge);
* ``exact``      the exact re-check alone from the stored proof (identities rebuilt from the
                 model, Peyrl–Parrilo projection, LDLᵀ over ℚ; no solver);
  ``float_sos``  baseline: the float-checked fixed-gain SOS bound of every edge (cvxpy + Clarabel);
* ``verify``     ``verify_certificate`` of the written file (everything re-decided, no solver).

Targets: band LP at N = 200 ≤ 1 s, LMIs at N = 100 ≤ 5 s; ``certify --level global`` on
the 60-robot strip ≤ 5 s (command, wall time); exact re-check (face + LDLᵀ) ≤ 2 s; triangle
band search ≤ 5 s and its exact re-check ≤ 2 s.

Band certificates by neighbourhood type (``--type-cases KIND:N ...``, one run each, in one
process): ``certify(level="band")`` on the triangulated strip, on disjoint 7-robot strips
(``copies``, band 0.1 δ: a formation the per-type route certifies), on a random Laman graph and
on a Delaunay triangulation of a jittered grid; for each: pairs, neighbourhood types, certify
time, and for certified files the in-process ``verify_certificate`` and the command-line
``certify --verify`` wall times and the file size; for uncertified strips the per-type SOS
program's optimum and each type's own optimum at its gains (``--no-evidence`` skips them);
``--free-strips N ...`` adds the free-gain joint SOS program's optimum on short strips.

Run: ``.venv/bin/python analysis/bench_certify.py --sizes 25 50 100 200 --repeat 3``; the
per-type table alone: ``--sizes --exact-sizes --cli-sizes --band-cases --type-cases strip:100
strip:1000 copies:100 copies:1000 laman:1000 delaunay:1000 --free-strips 10 14 18``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time


def strip_model(n: int, delta_factor: float = 1.5):
    """Triangulated strip: p_i = (i/2, (i mod 2)·√3/2), pairs (i, i+1), (i, i+2), all Δ = 1."""
    import numpy as np

    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    p = np.array([[0.5 * i, (i % 2) * np.sqrt(3) / 2] for i in range(n)])
    pairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)]
    return _model(f"strip{n}", p, pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team)


def laman_model(n: int, seed: int = 0, delta_factor: float = 1.5):
    """Random minimally rigid graph by Henneberg type-I steps on a random existing pair
    (a random 2-tree): robot v is joined to both robots of a uniformly chosen pair and
    placed near the apex of an equilateral triangle over it (random side, 10 % jitter), so
    lengths stay O(1) and the framework stays well away from flexible."""
    import numpy as np

    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    rng = np.random.default_rng(seed)
    p = [np.zeros(2), np.array([1.0, 0.0])]
    pairs = [(0, 1)]
    for v in range(2, n):
        a, b = pairs[int(rng.integers(len(pairs)))]
        d = p[b] - p[a]
        nrm = np.array([-d[1], d[0]])
        p.append(0.5 * (p[a] + p[b]) + rng.choice([-1.0, 1.0]) * np.sqrt(3) / 2 * nrm
                 + 0.1 * np.linalg.norm(d) * rng.normal(size=2))
        pairs += [(min(a, v), max(a, v)), (min(b, v), max(b, v))]
    return _model(f"laman{n}", np.array(p), pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team)


def tree_model(n: int, seed: int = 0, delta_factor: float = 1.5):
    """Random recursive tree (each robot hangs off one of the previous 6), unit distances."""
    import numpy as np

    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    rng = np.random.default_rng(seed)
    p = [np.zeros(2)]
    pairs = []
    for v in range(1, n):
        a = int(rng.integers(max(0, v - 6), v))
        ang = rng.uniform(0, 2 * np.pi)
        p.append(p[a] + np.array([np.cos(ang), np.sin(ang)]))
        pairs.append((a, v))
    return _model(f"tree{n}", np.array(p), pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team)


def path_model(n: int, seed: int = 0, delta_factor: float = 1.5):
    """A chain 1–2–…–N (unit distances, headings turning by at most 60° per link): a tree
    on which the band LP is exact and, with directed gains, feasible."""
    import numpy as np

    from hybridform.model import Dynamics, Formation, Model, Sensing, Team

    rng = np.random.default_rng(seed)
    p, ang = [np.zeros(2)], 0.0
    for _ in range(1, n):
        ang += rng.uniform(-np.pi / 3, np.pi / 3)
        p.append(p[-1] + np.array([np.cos(ang), np.sin(ang)]))
    pairs = [(i, i + 1) for i in range(n - 1)]
    return _model(f"path{n}", np.array(p), pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team)


def _model(name, p, pairs, delta_factor, Dynamics, Formation, Model, Sensing, Team):
    import numpy as np

    d = [float(np.linalg.norm(p[i] - p[k])) for i, k in pairs]
    delta = delta_factor * max(d)
    f = Formation(name="f", pairs=tuple(pairs), distances=tuple(d), shape=tuple(map(tuple, p.tolist())))
    team = Team(robots=len(p), initial=tuple(map(tuple, p.tolist())), dynamics=Dynamics.SINGLE_INTEGRATOR, speed=None)
    return Model(name=name, team=team, formations=(f,), sensing=Sensing(range=delta, band=0.05 * delta))


def _median(fn, repeat):
    fn()  # warm-up (imports, Clarabel's first-call set-up)
    ts = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def _band_lp(model):
    import numpy as np
    import scipy.sparse as sp

    from hybridform.certification._gainsets import Graph
    from hybridform.certification.solvers import _conic

    g = Graph.of(model.formations[0], model.team.robots)
    a, Alpha, _ = g.band_coefficients(model.sensing.range, model.sensing.band)
    Ssum = sp.csr_matrix((np.ones(g.V), (g.var_edge(), np.arange(g.V))), shape=(g.E, g.V))
    rows = (sp.diags(1.0 / a) @ (Alpha - sp.diags(a) @ Ssum)).tocsr()
    lo, hi = model.certify.gain_bounds

    def run():
        res, y, m = _conic.max_lp(sp.hstack([rows, np.ones((g.E, 1))]), np.zeros(g.E), np.full(g.V, lo), np.full(g.V, hi))
        return res.status, m

    def base():
        import cvxpy as cp

        y = cp.Variable(g.V)
        m = cp.Variable()
        prob = cp.Problem(cp.Maximize(m), [rows @ y + m <= 0, y >= lo, y <= hi])
        prob.solve(solver=cp.CLARABEL)
        return prob.status, m.value

    return run, base, g


def _lmi_parts(model, hi_vec):
    """The search LMI with per-variable upper bounds: local (edge coordinates) on rigid
    graphs, global (sym Q ⪰ μ BᵀB) on trees. Returns (ours, dense cvxpy baseline)."""
    import numpy as np
    import scipy.sparse as sp

    from hybridform.certification._gainsets import Graph
    from hybridform.certification.solvers import _conic

    g = Graph.of(model.formations[0], model.team.robots)
    B = g.incidence()
    terms = g.sym_q_terms()
    if g.E == g.n - 1:
        F, F0 = terms, sp.csr_matrix(B.T @ B)
    else:
        xs = np.asarray(model.formations[0].shape)
        ii = [i for i, _ in g.edges]
        kk = [k for _, k in g.edges]
        D = xs[ii] - xs[kk]
        K = D @ D.T
        F = [sp.csr_matrix(S.multiply(K)) for S in terms]
        F0 = sp.csr_matrix((B.T @ B).multiply(K))
    lo = model.certify.gain_bounds[0]
    hv = hi_vec[g.var_robot()]

    def run():
        res, y, mu, st = _conic.max_lmi(F, F0, sp.eye(g.V), np.full(g.V, lo), hv, mu_cap=10 * hv.max() * g.E)
        return res.status, mu, st, y

    def recheck(y):
        """Independent re-check of the returned gains: dense generalized eigenvalue."""
        import scipy.linalg as sla

        M = sum(float(v) * f for v, f in zip(y, F, strict=True)).toarray()
        return float(sla.eigh(M, F0.toarray(), eigvals_only=True)[0])

    def base():
        import cvxpy as cp

        y = cp.Variable(g.V)
        mu = cp.Variable()
        F0d = F0.toarray()
        expr = sum(y[j] * f.toarray() for j, f in enumerate(F))
        prob = cp.Problem(cp.Maximize(mu), [expr - mu * F0d >> 0, y >= lo, y <= hv])
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return "solver_error", float("nan")
        return prob.status, mu.value

    return run, base, recheck


def _exact_split(model, repeat):
    """Median seconds of (certify, functions, float, face, ldl) for the global level, and the certificate."""
    from hybridform.certification import _context, _exact
    from hybridform.certification._certifier import certify

    parts = {"functions": (_context, "build_formation"), "face": (_exact, "face_residual"),
             "ldl": (_exact, "global_margin_holds")}
    spent = dict.fromkeys(parts, 0.0)

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.perf_counter() - t0

        return wrapper

    real = {name: getattr(mod, attr) for name, (mod, attr) in parts.items()}
    for name, (mod, attr) in parts.items():
        setattr(mod, attr, timed(name, real[name]))
    try:
        cols = {k: [] for k in ("certify", *parts)}
        cert = None
        for r in range(repeat + 1):  # the first run is a warm-up
            for k in spent:
                spent[k] = 0.0
            t0 = time.perf_counter()
            cert = certify(model, formation=model.formations[0].name, level="global")
            total = time.perf_counter() - t0
            if r:
                cols["certify"].append(total)
                for k in parts:
                    cols[k].append(spent[k])
    finally:
        for name, (mod, attr) in parts.items():
            setattr(mod, attr, real[name])
    med = {k: statistics.median(v) for k, v in cols.items()}
    med["float"] = max(med["certify"] - med["functions"] - med["face"] - med["ldl"], 0.0)
    return med, cert


def _band_exact_rows(cases, repeat):
    """The fourth table: (name, factor) pairs of ``band_cycles.graphs()``; prints and returns rows."""
    import json
    import pathlib

    import numpy as np

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    import band_cycles

    from hybridform.certification import _exact_sos, certify, verify_certificate
    from hybridform.certification._gainsets import Graph
    from hybridform.certification._witness import _neighbours
    from hybridform.certification.levels._band import _mutual
    from hybridform.certification.solvers._sos import band_sos
    from hybridform.certification.solvers._sos_search import search_band_sos

    gs = band_cycles.graphs()
    print(f"\n{'band':15} {'δ/Δ':>5} {'E':>3} {'lp':>8} {'band':>8} {'search':>8} {'find':>8} {'exact':>8} "
          f"{'float_sos':>9} {'verify':>8}  notes")
    rows = []

    def one(name, fac):
        model = band_cycles.model(*gs[name], fac)
        d, eps = model.sensing.range, model.sensing.band
        g = Graph.of(model.formation("f"), model.team.robots)
        t_lp, lp = _median(lambda model=model: certify(model, formation="f", level="band", sos=False,
                                                       sos_search=False, exact=False), repeat)
        t_band, c = _median(lambda model=model: certify(model, formation="f", level="band"), repeat)
        a = g.band_coefficients(d, eps)[0]
        lo, hi = model.certify.gain_bounds
        t_srch, res = _median(lambda g=g, a=a: search_band_sos(g, d, eps, a, np.full(g.V, lo), np.full(g.V, hi)),
                              repeat)
        row = dict(graph=name, factor=fac, E=g.E, lp_s=t_lp, lp_certified=lp.certified, band_s=t_band,
                   certified=c.certified, margin=c.margin, proof=c.proof.split(":")[0], search_s=t_srch,
                   search_status=res.status, search_margin=res.margin)
        note = (f"LP {'certified' if lp.certified else 'not certified'}; band {'certified' if c.certified else 'not'}"
                f" m={c.margin:.4g} ({row['proof']}); search {res.status} m={res.margin:.4g}")
        t_find = t_exact = t_fsos = t_ver = None
        if c.exact_proof is not None:
            gv = g.gain_vector(c.gains)[0]
            ctx = type("Ctx", (), {"graph": g})()
            edges = c.exact_proof["edges"]
            bits = c.exact_proof["bits"]

            def problems(gv=gv, ctx=ctx, edges=edges, margin=c.margin):
                out = []
                for e, ent in enumerate(edges):
                    S, nbs, ks = _neighbours(ctx, gv, e)
                    out.append(_exact_sos.edge_problem((float(gv[2 * e]), float(gv[2 * e + 1])), float(g.tau[e]), float(g.dist[e]), nbs, d, eps, margin,
                                                       _mutual(g, ks) if ent["mutual"] else ()))
                return out

            ps = problems()
            t_find, _ = _median(lambda ps=ps: [_exact_sos.find(p) for p in ps], repeat)
            t_exact, oks = _median(lambda: [_exact_sos.check(p, ent["blocks"], bits)[0]
                                            for p, ent in zip(problems(), edges)], repeat)

            def float_sos(gv=gv, ctx=ctx):
                out = []
                for e in range(g.E):
                    S, nbs, _ = _neighbours(ctx, gv, e)
                    out.append(band_sos(S, float(g.tau[e]), float(g.dist[e]), nbs, d, eps).proved)
                return out

            t_fsos, fok = _median(float_sos, repeat)
            data = json.loads(json.dumps(c.to_json()))
            t_ver, v = _median(lambda data=data, model=model: verify_certificate(model, data), repeat)
            note += (f"; exact {sum(oks)}/{g.E} edges proved, float SOS {sum(fok)}/{g.E}; verify "
                     f"{'agrees' if v.agrees and v.certified else 'DISAGREES'}")
            row.update(find_s=t_find, exact_s=t_exact, float_sos_s=t_fsos, verify_s=t_ver,
                       exact_proved=int(sum(oks)), verify_agrees=bool(v.agrees and v.certified))

        def f(v, w=8):
            return f"{v:{w}.3f}" if v is not None else f"{'-':>{w}}"
        print(f"{name:15} {fac:5.2f} {g.E:3d} {f(t_lp)} {f(t_band)} {f(t_srch)} {f(t_find)} {f(t_exact)} "
              f"{f(t_fsos, 9)} {f(t_ver)}  {note}")
        sys.stdout.flush()
        return row

    for name, fac in cases:
        rows.append(one(name, fac))
    return rows


def strip_toml(n: int) -> str:
    """The strip of :func:`strip_model` as a model file: ``shape`` plus ``edges``, ``[sensing] range = 1.5``."""
    import math

    p = [(0.5 * i, (i % 2) * math.sqrt(3) / 2) for i in range(n)]
    pairs = [(i, i + 1) for i in range(n - 1)] + [(i, i + 2) for i in range(n - 2)]
    pts = "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in p) + "]"
    edges = "[" + ", ".join(f"[{i + 1}, {k + 1}]" for i, k in pairs) + "]"
    return (f'name = "strip{n}"\n[team]\nrobots = {n}\ndynamics = "single_integrator"\ninitial = {pts}\n'
            f"[formations.strip]\nshape = {pts}\nedges = {edges}\n[sensing]\nrange = 1.5\n")


def _cli_times(n: int, repeat: int):
    """Median wall seconds of ``python -m hybridform certify strip.toml --level global`` and of importing the verb."""
    import os
    import pathlib
    import subprocess
    import tempfile

    root = str(pathlib.Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))

    def wall(cmd):
        ts, rc = [], None
        for r in range(repeat + 1):  # the first run is a warm-up (bytecode caches)
            t0 = time.perf_counter()
            rc = subprocess.run(cmd, env=env, capture_output=True, check=False).returncode
            if r:
                ts.append(time.perf_counter() - t0)
        return statistics.median(ts), rc

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"strip{n}.toml")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(strip_toml(n))
        t_cli, rc = wall([sys.executable, "-m", "hybridform", "certify", path, "--level", "global"])
    t_imp, _ = wall([sys.executable, "-c", "import hybridform.cli._certify_verb"])
    return t_cli, rc, t_imp


def _provenance(args) -> dict:
    import os
    import platform
    import subprocess

    import clarabel
    import cvxpy
    import numpy
    import scipy

    import hybridform

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=os.path.dirname(os.path.abspath(__file__)), check=False).stdout.strip()
    except OSError:
        commit = None
    return {"hybridform": hybridform.__version__, "git_commit": commit, "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__, "cvxpy": cvxpy.__version__,
            "clarabel": getattr(clarabel, "__version__", None), "machine": platform.machine(),
            "cpus": os.cpu_count(), "args": vars(args)}


def _bench_ctx(model):
    from hybridform.certification._certifier import _context

    return _context(model, "f", "band", None, 0)[0]


def _lp_gains(model, g):
    import numpy as np
    import scipy.sparse as sp

    from hybridform.certification.solvers import _conic

    a, Alpha, _ = g.band_coefficients(model.sensing.range, model.sensing.band)
    Ssum = sp.csr_matrix((np.ones(g.V), (g.var_edge(), np.arange(g.V))), shape=(g.E, g.V))
    rows = (sp.diags(1.0 / a) @ (Alpha - sp.diags(a) @ Ssum)).tocsr()
    lo, hi = model.certify.gain_bounds
    _, y, _ = _conic.max_lp(sp.hstack([rows, np.ones((g.E, 1))]), np.zeros(g.E), np.full(g.V, lo), np.full(g.V, hi))
    return np.clip(y, lo, hi)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="*", type=int, default=[25, 50, 100, 200])
    ap.add_argument("--graphs", nargs="+", choices=["strip", "laman", "tree", "path"],
                    default=["strip", "laman", "tree", "path"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baseline-max", type=int, default=50, help="largest N for the dense cvxpy LMI baseline")
    ap.add_argument("--exact-sizes", nargs="*", type=int, default=[20, 60, 120, 200],
                    help="strip sizes of the global-level split (float / exact face / exact LDL^T); none to skip")
    ap.add_argument("--cli-sizes", nargs="*", type=int, default=[60],
                    help="strip sizes of the command-line wall time; none to skip")
    ap.add_argument("--band-cases", nargs="*", default=["triangle:1.5", "right triangle:1.2", "K4:1.5", "K4:1.19"],
                    help="band SOS/exact table: NAME:FACTOR of analysis/band_cycles.py's graphs (none: skip)")
    ap.add_argument("--type-cases", nargs="*", default=[],
                    help="band certificates by neighbourhood type, KIND:N with KIND strip, copies (disjoint "
                         "7-robot strips, band 0.1 delta), laman, delaunay (none: skip)")
    ap.add_argument("--type-out", help="directory for the certified per-type files (model .toml + .json)")
    ap.add_argument("--no-evidence", action="store_true", help="skip the per-type optimum of uncertified strips")
    ap.add_argument("--strip-scan", nargs="*", default=[],
                    help="FACTOR:BAND points (delta/Delta, band/delta) of the 1000-robot strip's per-type program")
    ap.add_argument("--verify-order", nargs="*", default=[],
                    help="shipped band certificates (reports/certify/band_certificates/NAME) re-checked both ways")
    ap.add_argument("--free-strips", nargs="*", type=int, default=[],
                    help="strip sizes of the free-gain joint SOS program (how its optimum falls with N)")
    ap.add_argument("--out", help="also write the tables as JSON here")
    args = ap.parse_args(argv)

    import numpy as np

    from hybridform.certification import certify
    from hybridform.certification._witness import _neighbours
    from hybridform.certification.solvers._interval import prove_edge

    rows = []
    print(f"{'graph':6} {'N':>4} {'E':>4} {'band_lp':>8} {'lp_cvxpy':>8} {'bnb':>8} {'global':>8} {'lmi':>8} "
          f"{'lmi_cvxpy':>9} {'size/nnz':>10}  notes")
    makers = {"strip": strip_model, "laman": lambda n: laman_model(n, seed=args.seed),
              "tree": lambda n: tree_model(n, seed=args.seed), "path": lambda n: path_model(n, seed=args.seed)}
    for kind in args.graphs:
        for n in args.sizes:
            model = makers[kind](n)
            run, base, g = _band_lp(model)
            t_lp, (st_lp, m_lp) = _median(run, args.repeat)
            t_lpb, (st_b, m_b) = _median(base, 1)
            # B&B re-check at the LP's gains, every edge

            ctx = _bench_ctx(model)
            gl = _lp_gains(model, g)

            def bnb(g=g, ctx=ctx, gl=gl):
                out = []
                for e in range(g.E):
                    S, nbs, _ = _neighbours(ctx, gl, e)
                    out.append(prove_edge(S, float(g.tau[e]), float(g.dist[e]), nbs, ctx.delta, ctx.band).proved)
                return sum(out)

            t_bnb, nproved = _median(bnb, 1)
            t_gl, cg = _median(lambda model=model: certify(model, formation="f", level="global"), args.repeat)
            hi_vec = np.random.default_rng(args.seed + n).uniform(0.3, 1.0, size=n)
            lrun, lbase, lrecheck = _lmi_parts(model, hi_vec)
            t_lmi, (st_l, mu_l, stats, y_l) = _median(lrun, args.repeat)
            mu_re = lrecheck(y_l) if y_l is not None else float("nan")
            if n <= args.baseline_max:
                t_lb, (st_lb, mu_lb) = _median(lbase, 1)
                lb = f"{t_lb:9.3f}"
                rel = abs((mu_lb if mu_lb is not None else np.nan) - (mu_l if mu_l is not None else np.nan))
                note_b = f"cvxpy mu {mu_lb:.5g} ({st_lb}), |diff| {rel:.1e}"
            else:
                t_lb, lb, note_b, st_lb = None, f"{'skip':>9}", "cvxpy LMI skipped", None
            mu_s = "n/a" if mu_l is None else f"{mu_l:.5g}"
            notes = (f"band m={m_lp:.4g} [{st_lp}; cvxpy {st_b}], bnb {nproved}/{g.E} proved; "
                     f"global {'certified' if cg.certified else 'not certified'} mu={cg.margin:.3g}; "
                     f"lmi mu={mu_s} [{st_l}] re-checked {mu_re:.5g}; {note_b}")
            print(f"{kind:6} {n:4d} {g.E:4d} {t_lp:8.3f} {t_lpb:8.3f} {t_bnb:8.3f} {t_gl:8.3f} {t_lmi:8.3f} {lb} "
                  f"{stats['matrix_size']:4d}/{stats['nonzeros']:<5d}  {notes}")
            sys.stdout.flush()
            rows.append(dict(graph=kind, N=n, E=g.E, band_lp_s=t_lp, band_lp_cvxpy_s=t_lpb, bnb_s=t_bnb,
                             bnb_proved=int(nproved), global_s=t_gl, lmi_s=t_lmi, lmi_status=st_l,
                             lmi_cvxpy_s=t_lb, lmi_cvxpy_status=st_lb, lmi_size=stats["matrix_size"],
                             lmi_nonzeros=stats["nonzeros"], band_margin=m_lp,
                             lmi_mu=mu_l, lmi_mu_rechecked=mu_re, global_certified=cg.certified, global_margin=cg.margin))
    exact_rows = []
    if args.exact_sizes:
        import pathlib

        import hybridform

        print(f"\n{'global':8} {'N':>4} {'E':>4} {'certify':>8} {'functions':>9} {'float':>8} {'face':>8} {'ldl':>8}  notes")
        tri = pathlib.Path(__file__).resolve().parents[1] / "models" / "triangle_limited_range.toml"
        cases = [("triangle", hybridform.load(tri))] + [("strip", strip_model(n)) for n in args.exact_sizes]
        for kind, model in cases:
            med, cert = _exact_split(model, args.repeat)
            n, e = model.team.robots, len(model.formations[0].pairs)
            ex = {c.name: c for c in cert.checks}.get("margin_exact")
            note = (f"{'certified' if cert.certified else 'not certified'} mu={cert.margin:.6g}; exact margin "
                    f"{'proven' if ex is not None and ex.passed else 'not proven'}; exact total "
                    f"{med['face'] + med['ldl']:.3f} s")
            print(f"{kind:8} {n:4d} {e:4d} {med['certify']:8.3f} {med['functions']:9.3f} {med['float']:8.3f} "
                  f"{med['face']:8.3f} {med['ldl']:8.3f}  {note}")
            sys.stdout.flush()
            exact_rows.append(dict(graph=kind, N=n, E=e, certify_s=med["certify"], functions_s=med["functions"],
                                   float_s=med["float"], face_exact_s=med["face"], ldl_exact_s=med["ldl"],
                                   certified=cert.certified, margin=cert.margin,
                                   margin_exact_proven=bool(ex is not None and ex.passed)))
    cli_rows = []
    if args.cli_sizes:
        print(f"\n{'command':8} {'N':>4} {'wall':>8} {'import':>8}  (python -m hybridform certify strip.toml --level global)")
        for n in args.cli_sizes:
            t_cli, rc, t_imp = _cli_times(n, args.repeat)
            print(f"{'strip':8} {n:4d} {t_cli:8.3f} {t_imp:8.3f}  exit {rc}")
            sys.stdout.flush()
            cli_rows.append(dict(graph="strip", N=n, wall_s=t_cli, exit_code=rc, import_s=t_imp))
    import bench_certify_types as bt  # the per-type tables (analysis/bench_certify_types.py)

    type_rows = bt.type_rows(args.type_cases, args.type_out, not args.no_evidence) if args.type_cases else []
    free_rows = bt.free_strips(args.free_strips) if args.free_strips else []
    order_rows = bt.verify_order(args.verify_order, args.repeat) if args.verify_order else []
    scan_rows = bt.strip_scan([tuple(map(float, p.split(":"))) for p in args.strip_scan]) if args.strip_scan else []
    band_rows = []
    if args.band_cases:
        band_rows = _band_exact_rows([(c.rsplit(":", 1)[0], float(c.rsplit(":", 1)[1])) for c in args.band_cases],
                                     args.repeat)
    if args.out:
        import json

        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump({"provenance": _provenance(args), "rows": rows, "global_split": exact_rows, "cli": cli_rows,
                       "band_exact": band_rows, "band_types": type_rows,
                       "free_strips": free_rows, "strip_scan": scan_rows, "verify_order": order_rows}, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
