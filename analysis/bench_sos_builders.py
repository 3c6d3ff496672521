"""The certifier's single program builder (cvxpy + Clarabel, :mod:`hybridform.certification.solvers._programs`)
against the direct conic builder it replaced (kept here only, as the baseline), in one run.

For the exact band proof's SOS program (``max t``, the identity of one edge) on three edge
shapes, and for the global level's LMI on a Laman framework, it prints the medians of
``--reps`` runs of both builders, their ratio, the optima (they must agree to solver
tolerance) and where the single builder's time goes: the first solve of a structure
(cvxpy builds and compiles the parametrised problem), a re-solve of the same structure
with new coefficients (what every further edge of that shape costs), and Clarabel's own
time inside it. The load average is recorded with the figures.

    .venv/bin/python analysis/bench_sos_builders.py [--reps 5] [--out reports/certify/bench_sos_builders.txt]
    .venv/bin/python analysis/bench_sos_builders.py --backends     # compare cvxpy canonicalisation backends
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from hybridform.certification import _exact_sos
from hybridform.certification._exact import to_float
from hybridform.certification.solvers import _programs
from hybridform.certification.solvers._interval import Neighbour

ROOT = Path(__file__).resolve().parents[1]
N1 = Neighbour(gi=1.0, ti=1.0, di=1.0, gj=1.0, tj=1.0, dj=1.0)
CASES = {
    "chain edge (1 neighbour)": ((1.0, 0.1), [Neighbour(gj=0.1, tj=1.0, dj=1.0)], 1.5, ()),
    "triangle edge (1 common neighbour)": ((1.0, 1.0), [N1], 1.6, ()),
    "strip edge (2 common neighbours, mutual)": ((1.0, 1.0), [N1, N1], 1.5, ((0, 1),)),
}


# -- the baseline: the direct conic builder the certifier used before (not used by the package) --
def _direct_solve(q, A, b, cones, tol=None, chordal=True):
    import clarabel

    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "psd": clarabel.PSDTriangleConeT}
    cl = [kinds[k](n) for k, n in cones if n > 0]
    settings = clarabel.DefaultSettings()
    opts = dict(_programs.CLARABEL_OPTIONS, chordal_decomposition_enable=bool(chordal))
    if tol is not None:
        opts.update(tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    for key, value in opts.items():
        setattr(settings, key, value)
    n = len(q)
    sol = clarabel.DefaultSolver(sp.csc_matrix((n, n)), np.asarray(q, float), sp.csc_matrix(A), np.asarray(b, float),
                                 cl, settings).solve()
    return str(sol.status), (np.array(sol.x) if sol.x is not None else None)


def direct_max_t(p):
    """``max t`` of edge problem ``p`` (built with margin None) as plain conic data for Clarabel."""
    feeds = _exact_sos._feeds(p)
    monos: dict = {(0,) * p.nv: 0}

    def row(m):
        if m not in monos:
            monos[m] = len(monos)
        return monos[m]

    r2 = 2.0 ** -0.5
    rows, cols, vals, offs = [], [], [], []
    off = 0
    for b, f in zip(p.blocks, feeds):
        n = len(b.basis)
        offs.append((off, n))
        for (a, c), poly in f.items():
            lo, hi = min(a, c), max(a, c)
            col = off + hi * (hi + 1) // 2 + lo
            w = 1.0 if a == c else r2
            for m, v in poly.items():
                rows.append(row(m))
                cols.append(col)
                vals.append(w * to_float(v))
        off += n * (n + 1) // 2
    for m in p.target:
        row(m)
    ns = off
    rows.append(0)
    cols.append(ns)
    vals.append(1.0)
    nm = len(monos)
    A_eq = sp.csc_matrix((vals, (rows, cols)), shape=(nm, ns + 1))
    target = np.zeros(nm)
    for m, v in p.target.items():
        target[monos[m]] = to_float(v)
    A = sp.vstack([A_eq, -sp.eye(ns, ns + 1, format="csc")], format="csc")
    b = np.concatenate([target, np.zeros(ns)])
    q = np.zeros(ns + 1)
    q[ns] = -1.0
    status, x = _direct_solve(q, A, b, [("zero", nm)] + [("psd", n) for _, n in offs])
    return float(x[-1]) if status == "Solved" else None


def direct_max_lmi(F, F0, lo, hi, mu_cap, tol=_programs.LMI_TOL):
    """``max μ`` s.t. ``Σ y_j F_j − μ F_0 ⪰ 0``, ``lo ≤ y ≤ hi`` as plain conic data (per-entry loop)."""
    p, n = len(F), F0.shape[0]
    F0 = sp.csc_matrix(F0)
    d = F0.diagonal()
    sc = sp.diags(np.where(d > 0, 1.0 / np.sqrt(np.where(d > 0, d, 1.0)), 1.0))
    F0 = sp.csc_matrix(sc @ F0 @ sc)
    Fs = [sp.csc_matrix(sc @ sp.csc_matrix(f) @ sc) for f in F]
    idx = {(r, c): c * (c + 1) // 2 + r for c in range(n) for r in range(c + 1)}
    rows, cols, vals = [], [], []
    for j, f in enumerate([*Fs, F0]):
        sign = -1.0 if j < p else 1.0
        fu = sp.triu(f).tocoo()
        for r, c, v in zip(fu.row, fu.col, fu.data):
            rows.append(idx[(int(r), int(c))])
            cols.append(j)
            vals.append(sign * v * (1.0 if r == c else math.sqrt(2.0)))
    m_psd = n * (n + 1) // 2
    A_psd = sp.csc_matrix((vals, (rows, cols)), shape=(m_psd, p + 1))
    Gy = sp.eye(p, p + 1, format="csc")
    emu = sp.csc_matrix(([1.0], ([0], [p])), shape=(1, p + 1))
    A = sp.vstack([Gy, -Gy, emu, -emu, A_psd], format="csc")
    b = np.concatenate([hi, -lo, [mu_cap, mu_cap], np.zeros(m_psd)])
    q = np.zeros(p + 1)
    q[p] = -1.0
    status, x = _direct_solve(q, A, b, [("nonneg", 2 * p + 2), ("psd", n)], tol=tol)
    return float(x[p]) if status == "Solved" else None


# -- measurement ------------------------------------------------------------------------------
def _median(fn, reps):
    out, v = [], None
    for _ in range(reps):
        t = time.perf_counter()
        v = fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out), v


def _single_max_t(p):
    """The package's builder; returns (t, wall, Clarabel's own time)."""
    idn, _ = _exact_sos._program(p, True)
    t0 = time.perf_counter()
    sol = _programs.solve_identity(idn)
    dt = time.perf_counter() - t0
    return (float(sol.u[0]) if sol.result.status == _programs.OPTIMAL else None), dt, sol.result.solve_s or 0.0


def _sos_rows(reps):
    lines = [f"{'SOS edge problem (max t)':42s} {'blocks':>6s} {'direct t*':>11s} {'cvxpy t*':>11s} {'direct':>8s} "
             f"{'1st':>8s} {'re-solve':>8s} {'clarabel':>8s} {'ratio':>6s}"]
    # warm-up: cvxpy's and Clarabel's first use in the process (imports, dispatch tables) is not a builder's cost
    warm = _exact_sos.edge_problem(1.0, 1.0, 1.0, [], 1.5, 0.1, None)
    direct_max_t(warm)
    _single_max_t(warm)
    for name, (S, nbs, delta, mut) in CASES.items():
        p = _exact_sos.edge_problem(S, 1.0, 1.0, nbs, delta, 0.1, None, mut)
        td, vd = _median(lambda p=p: direct_max_t(p), reps)
        _programs._CACHE.clear()
        _, first, _ = _single_max_t(p)  # builds and compiles this structure
        # the same structure with other coefficients (another band width): what the next edge of this shape costs
        p2 = _exact_sos.edge_problem(S, 1.0, 1.0, nbs, delta, 0.11, None, mut)
        res = [_single_max_t(p2 if k % 2 else p) for k in range(reps)]
        tre = statistics.median(r[1] for r in res)
        tcl = statistics.median(r[2] for r in res)
        vc = _single_max_t(p)[0]
        lines.append(f"{name:42s} {len(p.blocks):6d} {vd:11.8g} {vc:11.8g} {td:8.4f} {first:8.4f} {tre:8.4f} "
                     f"{tcl:8.4f} {tre / td:6.2f}")
    return lines


def _strip_edges(n):
    """The exact route's ``max t`` problem of every edge of an n-robot triangulated strip
    (gains 1, δ = 1.5Δ, band 0.05δ): few edge shapes, many edges."""
    import bench_certify

    from hybridform.certification._gainsets import Graph
    from hybridform.certification._witness import _neighbours

    m = bench_certify.strip_model(n)
    g = Graph.of(m.formations[0], n)
    ctx = type("C", (), {"graph": g})()
    eid = {pr: k for k, pr in enumerate(g.edges)}
    out = []
    for e in range(g.E):
        S, nbs, ks = _neighbours(ctx, np.ones(g.V), e)
        mut = tuple((c, d) for c in range(len(ks)) for d in range(c + 1, len(ks))
                    if (min(ks[c], ks[d]), max(ks[c], ks[d])) in eid)
        out.append(_exact_sos.edge_problem(S, float(g.tau[e]), float(g.dist[e]), nbs, m.sensing.range,
                                           m.sensing.band, None, mut))
    return out


def _strip_rows(sizes, reps):
    lines = [f"{'exact-route max t, every edge of a strip':42s} {'edges':>6s} {'max rel dt*':>11s} {'dir/single':>11s} {'direct':>8s} "
             f"{'single':>8s} {'compile':>8s} {'clarabel':>8s} {'ratio':>6s}"]
    for n in sizes:
        ps = _strip_edges(n)
        td, vd = _median(lambda ps=ps: [direct_max_t(p) for p in ps], max(1, reps // 2))
        cl = []

        def single(ps=ps, cl=cl):
            _programs._CACHE.clear()  # every run pays the compilation of each structure again
            out = []
            for p in ps:
                v, _, c = _single_max_t(p)
                out.append(v)
                cl.append(c)
            return out

        tc, vc = _median(single, max(1, reps // 2))
        tcl = sum(cl) / max(1, reps // 2)
        nstruct = len({idn.key(idn.matrix()) for idn in (_exact_sos._program(p, True)[0] for p in ps)})
        both = [(a, b) for a, b in zip(vd, vc) if a is not None and b is not None]
        dev = max((abs(a - b) / max(abs(a), 1.0) for a, b in both), default=float("nan"))
        solved = f"{sum(a is not None for a in vd)}/{sum(b is not None for b in vc)} solved"
        lines.append(f"{f'{n}-robot strip ({nstruct} structures)':42s} {len(ps):6d} {dev:11.2g} {solved:>11s} {td:8.3f} "
                     f"{tc:8.3f} {tc - tcl:8.3f} {tcl:8.3f} {tc / td:6.2f}")
    return lines


def _lmi_rows(sizes, reps):
    """The local level's LMI (edge coordinates) on random Laman frameworks, per-robot upper bounds."""
    import bench_certify

    from hybridform.certification._gainsets import Graph

    lines = [f"{'LMI (local level, Laman)':42s} {'size':>6s} {'direct mu*':>11s} {'cvxpy mu*':>11s} {'direct':>8s} "
             f"{'single':>8s} {'compile':>8s} {'clarabel':>8s} {'ratio':>6s}"]
    for n in sizes:
        m = bench_certify.laman_model(n, seed=0)
        g = Graph.of(m.formations[0], n)
        B = g.incidence()
        xs = np.asarray(m.formations[0].shape)
        D = xs[[i for i, _ in g.edges]] - xs[[k for _, k in g.edges]]
        K = D @ D.T
        F = [sp.csr_matrix(S.multiply(K)) for S in g.sym_q_terms()]
        F0 = sp.csr_matrix((B.T @ B).multiply(K))
        hv = np.random.default_rng(3).uniform(0.3, 1.0, n)[g.var_robot()]
        lo, cap = np.full(g.V, 0.05), 10.0 * hv.max() * g.E
        td, md = _median(lambda F=F, F0=F0, lo=lo, hv=hv, cap=cap: direct_max_lmi(F, F0, lo, hv, cap), reps)
        res: list = []

        def single(F=F, F0=F0, lo=lo, hv=hv, cap=cap, V=g.V, res=res):
            res.append(_programs.max_lmi(F, F0, sp.eye(V), lo, hv, mu_cap=cap))
            return res[-1]

        tc, out = _median(single, reps)
        r, _, mu, _ = out
        tcl = statistics.median(x[0].solve_s or 0.0 for x in res)
        lines.append(f"{f'{n} robots':42s} {g.E:6d} {md:11.8g} {mu:11.8g} {td:8.3f} {tc:8.3f} {tc - tcl:8.3f} "
                     f"{tcl:8.3f} {tc / td:6.2f}")
    return lines


def _backend_rows(reps):
    """First solve (build + compile) and re-solve of each SOS case under each cvxpy backend."""
    lines = [f"{'cvxpy canon_backend':20s} " + " ".join(f"{n.split(' (')[0] + ' 1st':>12s} {'re-solve':>9s}" for n in CASES)]
    keep = _programs.CANON_BACKEND
    for be in ("CPP", "SCIPY", "COO"):
        _programs.CANON_BACKEND = be
        cells = []
        for S, nbs, delta, mut in CASES.values():
            p = _exact_sos.edge_problem(S, 1.0, 1.0, nbs, delta, 0.1, None, mut)
            p2 = _exact_sos.edge_problem(S, 1.0, 1.0, nbs, delta, 0.11, None, mut)
            firsts = []
            for _ in range(max(1, reps // 2)):
                _programs._CACHE.clear()
                firsts.append(_single_max_t(p)[1])
            res = statistics.median(_single_max_t(p2 if k % 2 else p)[1] for k in range(reps))
            cells.append(f"{statistics.median(firsts):12.4f} {res:9.4f}")
        lines.append(f"{be:20s} " + " ".join(cells))
    _programs.CANON_BACKEND = keep
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "reports" / "certify" / "bench_sos_builders.txt"))
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--strips", type=int, nargs="*", default=[12, 30], help="strip sizes for the all-edges rows")
    ap.add_argument("--laman", type=int, nargs="*", default=[25, 50, 100], help="Laman sizes for the LMI rows")
    ap.add_argument("--backends", action="store_true", help="time the SOS rows under each cvxpy canonicalisation backend")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    if args.backends:
        print("\n".join(_backend_rows(args.reps)) + f"\nload (1 min) {os.getloadavg()[0]:.2f}; medians [s]")
        return 0
    lines = ["# direct = the conic data built by hand and handed to Clarabel (the builder the single one replaced;",
             "# kept in this script only); single = the certifier's builder (cvxpy, then Clarabel); 1st = first solve",
             "# of a structure (cvxpy builds and compiles it), re-solve = the same structure with new coefficients;",
             "# compile = single minus Clarabel's own time; ratio = single (re-solve for one edge) / direct.", ""]
    lines += _sos_rows(args.reps) + [""] + _strip_rows(args.strips, args.reps) + [""] + _lmi_rows(args.laman, args.reps)
    lines.append(f"load (1 min) {load0:.2f} at start, {os.getloadavg()[0]:.2f} at end; medians of {args.reps} [s]; "
                 f"same Clarabel and options; cvxpy backend {_programs.CANON_BACKEND}")
    text = "\n".join(lines) + "\n"
    Path(args.out).write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
