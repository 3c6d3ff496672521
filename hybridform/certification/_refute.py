"""Exact refutation of the band claim for every gain vector in the bounds.

Contract
--------
The band level certifies, edge by edge, the **edge-local claim**: for every configuration of
edge e = (i, j)'s neighbourhood N(e) (i, j and every robot paired with either) with
``δ − ε ≤ ρ_e < δ`` and every formation pair inside N(e) in range (``ρ ≤ δ``),
``dW_e/dt < 0`` (its margin, ``dW_e/dt ≤ −m·a_e·‖g_e‖`` with ``m > 0``, is stronger). Every
route of the level (closed-form bounds, interval branch-and-bound, SOS, exact SOS) proves
this claim from e's neighbourhood alone, so a refutation of it refutes every band
certificate the level could issue.

At a fixed configuration x, ``dW_e/dt(x; γ) = ⟨g_e, ẋ_i − ẋ_j⟩`` is linear in the directed
gains, ``c(e, x)·γ``, with ``c_v = ∓B_{r,f}⟨g_e, g_f⟩`` for the gain v of robot r ∈ {i, j}
on its pair f (− for r = i, + for r = j; ``B_{r,f} = ±1`` for the first / second robot of
f). A finite set of cuts (e_k, x_k), each x_k in e_k's domain, and nonnegative rational
multipliers λ_k (not all 0) with

    s = Σ_k λ_k c(e_k, x_k),      value = min over lo ≤ γ ≤ hi of s·γ = Σ_v min(lo_v s_v, hi_v s_v) ≥ 0

refute the claim for **every** γ in the bounds: a γ satisfying it has ``c(e_k, x_k)·γ < 0``
for every k, so ``s·γ < 0``, while ``s·γ ≥ value ≥ 0`` (Farkas' lemma, the bound
multipliers of ``lo ≤ γ ≤ hi`` being ``max(±s, 0)``). With ``value > 0`` even
``dW_e/dt ≤ 0`` at those configurations is impossible. :meth:`Refutation.check` decides this
over the rationals (python-flint ``fmpq``): configurations and multipliers are stored
exactly (floats are dyadic rationals), every coefficient is recomputed from the formation,
and every configuration is checked to lie in its edge's domain exactly. No float enters.

Subsets of edges: the cuts of any set of edges involve only the gains of arcs leaving those
edges' ends, all free in the bounds, so a refutation on a subset (``edges=``, e.g. the edges
of a window in the middle of a long strip, with the strip's own neighbourhoods) refutes the
claim for the whole formation and every gain vector in the bounds.

Full configurations: where a configuration of N(e) extends to the whole formation with every
pair in range, the refutation also refutes the formation-wide claim (every edge in range).
On a triangulated strip (pairs (r, r+1), (r, r+2)) every N(e) is a block of consecutive
robots, and the next robot outside it is paired only with the block's last two, which are
a pair (≤ δ apart): placing it at their midpoint keeps its pairs ≤ δ/2, and so on outward
(:func:`extend_strip` does this and the check re-decides every pair exactly).

The cuts are found by :func:`refute_band` (cutting planes): the LP ``max m`` over the gains
subject to ``c(e_k, x_k)·γ / ‖g_{e_k}(x_k)‖² ≤ −m`` (the certifier's one program builder,
:func:`~hybridform.certification.solvers._programs.max_lp`), then, at the LP's gains, for
each edge a local maximisation of ``dW_e/dt / ‖g_e‖²`` over e's domain (CasADi + Ipopt,
from the formation's shape and the edge's previous maximisers); violated configurations
become cuts. When the LP optimum is ≤ 0, the multipliers come from a second LP (the dual:
``max Σ_v z_v``, ``z_v ≤ lo_v s_v``, ``z_v ≤ hi_v s_v``, ``Σ λ ≥ 1``) and are decided exactly.
Nothing a solver returns is trusted: only :meth:`Refutation.check` decides.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import flint
import numpy as np
import scipy.sparse as sp

from hybridform.certification._gainsets import Graph
from hybridform.certification._rational import q
from hybridform.certification.solvers._programs import max_lp
from hybridform.errors import CertificationError

__all__ = ["Cut", "Refutation", "refute_band", "extend_strip", "from_json"]

#: The optimiser's domain is shrunk by this relative amount so that its points lie inside
#: the exact domain (Ipopt meets constraints to ~1e-8); a point outside is dropped, not used.
SHRINK = 1e-6


@dataclass(frozen=True)
class Cut:
    """Edge ``edge`` (0-based number in the graph) at positions ``x`` of its neighbourhood:
    ``robots`` (0-based, sorted) and their ``positions`` (floats, exact as dyadic rationals)."""

    edge: int
    robots: tuple[int, ...]
    positions: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Refutation:
    """The outcome of :func:`refute_band`: the cuts, the exact multipliers (``"p/q"``
    strings, one per cut; empty when not refuted) and the cut loop's record."""

    graph: Graph
    delta: float
    band: float
    lo: tuple[float, ...]  # per directed gain (graph.V)
    hi: tuple[float, ...]
    edges: tuple[int, ...]
    cuts: tuple[Cut, ...]
    multipliers: tuple[str, ...]
    lp_margin: float | None  # the last cut LP's optimum (normalised by ‖g_e‖²)
    rounds: int
    reason: str
    time_s: float
    history: tuple[tuple[int, float], ...] = field(default=())  # (cuts, LP optimum) per round

    @property
    def refuted(self) -> bool:
        return bool(self.multipliers) and self.check()[0]

    def check(self) -> tuple[bool, str]:
        """Decide the refutation over the rationals: every cut in its edge's domain, the
        multipliers nonnegative and not all zero, and ``min over the box of s·γ ≥ 0``."""
        g = self.graph
        if not self.multipliers:
            return False, "no multipliers: nothing is refuted"
        if len(self.multipliers) != len(self.cuts):
            return False, f"{len(self.multipliers)} multipliers for {len(self.cuts)} cuts"
        try:
            lam = [flint.fmpq(*map(int, m.split("/"))) if "/" in m else flint.fmpq(int(m)) for m in self.multipliers]
        except (ValueError, ZeroDivisionError):
            return False, "a multiplier is not a rational p/q"
        if any(v < 0 for v in lam) or all(v == 0 for v in lam):
            return False, "the multipliers must be nonnegative and not all zero"
        s: dict[int, flint.fmpq] = {}
        for k, (cut, lk) in enumerate(zip(self.cuts, lam)):
            bad = in_domain(g, cut, self.delta, self.band)
            if bad:
                return False, f"cut {k}: {bad}"
            if lk == 0:
                continue
            for v, c in coefficients(g, cut).items():
                s[v] = s.get(v, flint.fmpq(0)) + lk * c
        value = flint.fmpq(0)
        for v, sv in s.items():
            value += sv * (q(self.lo[v]) if sv >= 0 else q(self.hi[v]))
        if value < 0:
            return False, f"min over the gain box of the combined cut is {float(value):.6g} < 0: no contradiction"
        how = "> 0: even dW_e/dt <= 0 at these configurations is impossible" if value > 0 else "= 0"
        return True, (f"exact Farkas certificate over {len(self.cuts)} configurations: min over the gain box of "
                      f"sum_k lambda_k dW_(e_k)/dt(x_k) is {float(value):.6g} {how}")

    def to_json(self) -> dict:
        return {"delta": self.delta, "band": self.band, "edges": [list(self.graph.edges[e]) for e in self.edges],
                "refuted": self.refuted, "reason": self.reason, "lp_margin": self.lp_margin, "rounds": self.rounds,
                "time_s": self.time_s, "cuts": [{"edge": list(self.graph.edges[c.edge]), "robots": list(c.robots),
                                                 "positions": [list(p) for p in c.positions]} for c in self.cuts],
                "multipliers": list(self.multipliers)}


def from_json(graph: Graph, data: dict, *, lo, hi) -> Refutation:
    """A refutation read back from :meth:`Refutation.to_json` for ``graph`` (re-check it with
    :meth:`Refutation.check`; nothing of the file is trusted but its numbers)."""
    eid = {tuple(p): f for f, p in enumerate(graph.edges)}
    try:
        cuts = tuple(Cut(eid[tuple(c["edge"])], tuple(int(r) for r in c["robots"]),
                         tuple((float(a), float(b)) for a, b in c["positions"])) for c in data["cuts"])
        edges = tuple(eid[tuple(p)] for p in data["edges"])
        mult = tuple(str(m) for m in data["multipliers"])
        delta, band = float(data["delta"]), float(data["band"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CertificationError(f"refutation: malformed field ({exc}); fix: write it with Refutation.to_json") from None
    lo = np.broadcast_to(np.asarray(lo, float), (graph.V,))
    hi = np.broadcast_to(np.asarray(hi, float), (graph.V,))
    return Refutation(graph, delta, band, tuple(lo), tuple(hi), edges, cuts, mult, data.get("lp_margin"),
                      int(data.get("rounds", 0)), str(data.get("reason", "")), 0.0)


# -- exact pieces -----------------------------------------------------------------------------
_TABLES: dict = {}


def _tables(g: Graph):
    """(incident, neighbours, index, pair → edge) of ``g``, computed once per graph object."""
    t = _TABLES.get(id(g))
    if t is None or t[0] is not g:
        if len(_TABLES) > 16:
            _TABLES.clear()
        t = (g, g.incident(), g.neighbours(), g.index(), {p: f for f, p in enumerate(g.edges)})
        _TABLES[id(g)] = t
    return t[1:]


def neighbourhood(g: Graph, e: int) -> tuple[int, ...]:
    i, j = g.edges[e]
    nb = _tables(g)[1]
    return tuple(sorted(nb[i] | nb[j] | {i, j}))


def _local_pairs(g: Graph, robots) -> list[int]:
    inc = _tables(g)[0]
    rs = set(robots)
    return sorted({f for r in rs for f in inc[r] if g.edges[f][0] in rs and g.edges[f][1] in rs})


def in_domain(g: Graph, cut: Cut, delta: float, band: float) -> str | None:
    """Why ``cut`` is not in its edge's domain (decided exactly), or None."""
    if not 0 <= cut.edge < g.E:
        return f"edge number {cut.edge} is not a pair of the formation"
    if tuple(cut.robots) != neighbourhood(g, cut.edge) or len(cut.positions) != len(cut.robots):
        return "the robots are not the edge's neighbourhood"
    X = {r: (q(p[0]), q(p[1])) for r, p in zip(cut.robots, cut.positions)}
    d2, lo2 = q(delta) ** 2, (q(delta) - q(band)) ** 2
    for f in _local_pairs(g, cut.robots):
        a, b = g.edges[f]
        r2 = (X[a][0] - X[b][0]) ** 2 + (X[a][1] - X[b][1]) ** 2
        if r2 > d2:
            return f"pair {a + 1}-{b + 1} is out of range"
        if f == cut.edge and not (lo2 <= r2 < d2):
            return f"pair {a + 1}-{b + 1} is not in the band [delta - band, delta)"
    return None


def coefficients(g: Graph, cut: Cut) -> dict[int, flint.fmpq]:
    """Exact ``c(e, x)``: directed-gain number → coefficient of ``dW_e/dt``."""
    X = {r: (q(p[0]), q(p[1])) for r, p in zip(cut.robots, cut.positions)}

    def grad(f):
        a, b = g.edges[f]
        d = (X[a][0] - X[b][0], X[a][1] - X[b][1])
        s = 8 * q(g.tau[f]) * (d[0] * d[0] + d[1] * d[1] - q(g.dist[f]) ** 2)
        return s * d[0], s * d[1]

    e = cut.edge
    i, j = g.edges[e]
    ge = grad(e)
    inc, _, idx, _ = _tables(g)
    out = {}
    for r, sign in ((i, -1), (j, 1)):
        for f in inc[r]:
            a, b = g.edges[f]
            gf = grad(f)
            B = 1 if a == r else -1
            out[idx[(r, b if a == r else a)]] = sign * B * (ge[0] * gf[0] + ge[1] * gf[1])
    return out


def extend_strip(g: Graph, cut: Cut, delta: float) -> np.ndarray | None:
    """A full configuration extending ``cut`` with every pair in range (decided exactly), by
    placing each robot outside the neighbourhood at the midpoint of two placed robots it is
    paired with (outward from the block; see the module docstring), or None if that fails."""
    x = np.full((g.n, 2), np.nan)
    for r, p in zip(cut.robots, cut.positions):
        x[r] = p
    nb = _tables(g)[1]
    todo = [r for r in cut.robots]
    while todo:  # breadth first from the placed robots
        nxt = []
        for a in todo:
            for r in sorted(nb[a]):
                if not np.isnan(x[r, 0]):
                    continue
                placed = sorted(k for k in nb[r] if not np.isnan(x[k, 0]))
                if len(placed) >= 2:
                    x[r] = 0.5 * (x[placed[0]] + x[placed[1]])
                elif len(nb[r]) == 1:
                    x[r] = x[placed[0]]
                else:
                    continue
                nxt.append(r)
        todo = nxt
    if np.isnan(x).any():
        return None
    X = [(q(a), q(b)) for a, b in x.tolist()]
    d2 = q(delta) ** 2
    for a, b in g.edges:
        if (X[a][0] - X[b][0]) ** 2 + (X[a][1] - X[b][1]) ** 2 > d2:
            return None
    return x


# -- float pieces (guidance only) ---------------------------------------------------------------
class _EdgeSearch:
    """CasADi + Ipopt maximiser of ``dW_e/dt / ‖g_e‖²`` over e's (shrunk) domain, gains as
    parameters; one solver per local structure (equal structures share it)."""

    _cache: dict = {}

    def __init__(self, g: Graph, e: int, delta: float, band: float):
        import casadi as ca

        self.e = e
        self.robots = neighbourhood(g, e)
        loc = {r: n for n, r in enumerate(self.robots)}
        i, j = g.edges[e]
        pairs = _local_pairs(g, self.robots)
        inc, _, idx, _ = _tables(g)
        arcs = []  # (variable, pair f, B, sign)
        for r, sign in ((i, -1.0), (j, 1.0)):
            for f in inc[r]:
                a, b = g.edges[f]
                arcs.append((idx[(r, b if a == r else a)], f, 1.0 if a == r else -1.0, sign))
        self.vars = [v for v, *_ in arcs]
        key = (len(self.robots), loc[i], loc[j], tuple((loc[g.edges[f][0]], loc[g.edges[f][1]], float(g.tau[f]),
                                                        float(g.dist[f]), f == e) for f in pairs),
               tuple((loc[g.edges[f][0]], loc[g.edges[f][1]], B, s) for _, f, B, s in arcs), delta, band)
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            n = len(self.robots)
            X = ca.SX.sym("x", n, 2)
            P = ca.SX.sym("p", len(arcs))

            def grad(f):
                a, b = loc[g.edges[f][0]], loc[g.edges[f][1]]
                d = X[a, :] - X[b, :]
                return 8.0 * float(g.tau[f]) * (ca.dot(d, d) - float(g.dist[f]) ** 2) * d

            ge = grad(e)
            num = sum(P[m] * s * B * ca.dot(ge, grad(f)) for m, (_, f, B, s) in enumerate(arcs))
            obj = num / ca.dot(ge, ge)
            cons, lbg, ubg = [], [], []
            for f in pairs:
                a, b = loc[g.edges[f][0]], loc[g.edges[f][1]]
                d = X[a, :] - X[b, :]
                cons.append(ca.dot(d, d))
                lbg.append(((delta - band) ** 2) * (1 + SHRINK) if f == e else 0.0)
                ubg.append(delta ** 2 * (1 - SHRINK))
            nlp = {"x": ca.vec(X), "p": P, "f": -obj, "g": ca.vertcat(*cons)}
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 200}
            self._cache[key] = (ca.nlpsol("band_cut", "ipopt", nlp, opts), lbg, ubg)
        self.solver, self.lbg, self.ubg = self._cache[key]
        n = len(self.robots)
        lbx, ubx = np.full(2 * n, -np.inf), np.full(2 * n, np.inf)
        for c in (0, 1):  # x_i = 0, x_j on the x-axis (dW_e/dt is invariant under rigid motions)
            lbx[loc[i] + c * n] = ubx[loc[i] + c * n] = 0.0
        lbx[loc[j] + n] = ubx[loc[j] + n] = 0.0
        self.lbx, self.ubx = lbx, ubx
        self.loc_i, self.loc_j = loc[i], loc[j]

    def frame(self, x: np.ndarray) -> np.ndarray:
        """Positions (n, 2) moved so that x_i = 0 and x_j is on the positive x-axis."""
        y = x - x[self.loc_i]
        ang = np.arctan2(y[self.loc_j, 1], y[self.loc_j, 0])
        c, s = np.cos(-ang), np.sin(-ang)
        y = y @ np.array([[c, s], [-s, c]])
        y[self.loc_j, 1] = 0.0
        return y

    def maximise(self, gam: np.ndarray, x0: np.ndarray) -> tuple[float, np.ndarray]:
        sol = self.solver(x0=self.frame(x0).ravel(order="F"), p=gam[self.vars], lbx=self.lbx, ubx=self.ubx,
                          lbg=self.lbg, ubg=self.ubg)
        x = np.array(sol["x"]).reshape(-1, 2, order="F")
        x[self.loc_i] = 0.0
        x[self.loc_j, 1] = 0.0
        return -float(sol["f"]), x


def _float_row(g: Graph, cut: Cut) -> tuple[dict[int, float], float]:
    c = coefficients(g, cut)
    x = {r: p for r, p in zip(cut.robots, cut.positions)}
    i, j = g.edges[cut.edge]
    d = np.subtract(x[i], x[j])
    ge = 8.0 * g.tau[cut.edge] * (d @ d - g.dist[cut.edge] ** 2) * d
    return {v: float(cv) for v, cv in c.items()}, float(ge @ ge)


def _lp(rows, norms, cols, lo, hi):
    p = len(cols)
    pos = {v: n for n, v in enumerate(cols)}
    R, C, D = [], [], []
    for k, (row, nrm) in enumerate(zip(rows, norms)):
        for v, c in row.items():
            R.append(k), C.append(pos[v]), D.append(c / nrm)
        R.append(k), C.append(p), D.append(1.0)
    K = len(rows)
    A = sp.csr_matrix((D, (R, C)), shape=(K + 1, p + 1)).tolil()
    A[K, p] = 1.0  # m ≤ 10: bounded while few cuts
    b = np.zeros(K + 1)
    b[K] = 10.0
    res, y, t = max_lp(A.tocsr(), b, lo[cols], hi[cols])
    return res, y, t


def _farkas(rows, norms, cols, lo, hi) -> list[str] | None:
    """Multipliers of the normalised cuts from the dual LP, as exact rationals of the raw cuts."""
    K, p = len(rows), len(cols)
    pos = {v: n for n, v in enumerate(cols)}
    scale = max(float(np.max(hi[cols])), 1.0)
    # variables: λ (K) in [0, 1], z (p) in [−Z, Z]; maximise t ≤ Σ z
    R, C, D = [], [], []
    for k, (row, nrm) in enumerate(zip(rows, norms)):
        for v, c in row.items():
            for h, bound in ((0, lo), (1, hi)):  # z_v − b_v Σ_k λ_k ĉ_kv ≤ 0
                R.append(2 * pos[v] + h), C.append(k), D.append(-bound[v] * c / nrm)
    for n in range(p):
        for h in (0, 1):
            R.append(2 * n + h), C.append(K + n), D.append(1.0)
    r0 = 2 * p
    for n in range(p):  # t − Σ z ≤ 0
        R.append(r0), C.append(K + n), D.append(-1.0)
    R.append(r0), C.append(K + p), D.append(1.0)
    for k in range(K):  # −Σ λ ≤ −1
        R.append(r0 + 1), C.append(k), D.append(-1.0)
    A = sp.csr_matrix((D, (R, C)), shape=(r0 + 2, K + p + 1))
    b = np.zeros(r0 + 2)
    b[r0 + 1] = -1.0
    Z = 10.0 * scale * max(1.0, max(sum(abs(c) / nrm for c in row.values()) for row, nrm in zip(rows, norms)))
    _, y, t = max_lp(A, b, np.r_[np.zeros(K), np.full(p, -Z)], np.r_[np.ones(K), np.full(p, Z)])
    if y is None:
        return None
    lam = np.clip(y[:K], 0.0, None)
    lam[lam < 1e-12 * max(float(lam.max()), 1e-300)] = 0.0
    out = []
    for lk, nrm in zip(lam.tolist(), norms):
        r = q(lk) / q(nrm)  # the raw cut's multiplier: λ_k / ‖g_e‖², as floats' exact rationals
        out.append(f"{r.p}/{r.q}")
    return out


# -- the cut loop -------------------------------------------------------------------------------
def _setup(source, formation, delta, band, lo, hi):
    if isinstance(source, Graph):
        if None in (delta, band, lo, hi):
            raise CertificationError("refute_band: with a Graph, give delta=, band=, lo= and hi=")
        g = source
        shape = None
    else:
        model = source
        if model.sensing is None or model.sensing.band is None:
            raise CertificationError(f"{model.source or '<model>'}: sensing: refute_band needs [sensing] range and band; "
                                     "fix: add them")
        f = model.formation(formation if formation is not None else model.formation_names[0])
        g = Graph.of(f, model.team.robots)
        shape = np.asarray(f.shape, float) if f.shape is not None else np.array([r[:2] for r in model.team.initial])
        glo, ghi = model.certify.gain_bounds
        delta = model.sensing.range if delta is None else delta
        band = model.sensing.band if band is None else band
        lo = glo if lo is None else lo
        hi = ghi if hi is None else hi
    lo = np.broadcast_to(np.asarray(lo, float), (g.V,)).copy()
    hi = np.broadcast_to(np.asarray(hi, float), (g.V,)).copy()
    if not (np.all(lo > 0) and np.all(hi >= lo)):
        raise CertificationError(f"refute_band: gain bounds lo = {lo.min():g}, hi = {hi.min():g}: need 0 < lo <= hi")
    if not 0 < band < delta:
        raise CertificationError(f"refute_band: band = {band:g}, delta = {delta:g}: need 0 < band < delta")
    return g, shape, float(delta), float(band), lo, hi


def _seed(g, e, shape, delta, band, rng):
    """Starts: the shape (or a ring) with the edge stretched into the band, and jittered copies."""
    robots = neighbourhood(g, e)
    i, j = g.edges[e]
    if shape is None:
        ang = 2 * np.pi * np.arange(len(robots)) / len(robots)
        x = 0.4 * delta * np.c_[np.cos(ang), np.sin(ang)]
    else:
        x = shape[list(robots)].copy()
    li, lj = robots.index(i), robots.index(j)
    x -= x[li]
    d = np.linalg.norm(x[lj])
    x *= (delta - 0.5 * band) / max(d, 1e-12)
    yield x
    for _ in range(2):
        yield x + rng.normal(scale=0.1 * delta, size=x.shape)


def refute_band(source, *, formation: str | None = None, edges=None, delta: float | None = None,
                band: float | None = None, lo=None, hi=None, max_rounds: int = 60, tol: float = 1e-7,
                seed: int = 0, max_seconds: float | None = None) -> Refutation:
    """Refute the band claim for every gain vector in ``[lo, hi]``, or report that the cut loop
    could not (see the module docstring for the argument).

    Parameters
    ----------
    source : Model or Graph
        A model (its formation ``formation``, range, band and ``[certify] gain_bounds``; a
        refutation over those bounds covers any tighter per-robot bounds too) or a
        :class:`~hybridform.certification._gainsets.Graph` with ``delta``, ``band``, ``lo``, ``hi``.
    edges : sequence of int, optional
        Numbers of the graph's edges to cut (default all): a refutation on a subset refutes
        the whole formation.
    max_rounds, max_seconds : int, float
        Budget of the cut loop.
    tol : float
        A configuration becomes a cut when its normalised ``dW_e/dt/‖g_e‖²`` exceeds the LP's
        ``−m`` by more than ``tol``.

    Returns
    -------
    Refutation
        ``refuted`` True only when :meth:`Refutation.check` decides the certificate exactly.
    """
    t0 = time.perf_counter()
    g, shape, delta, band, lo, hi = _setup(source, formation, delta, band, lo, hi)
    E = tuple(range(g.E)) if edges is None else tuple(int(e) for e in edges)
    if not E or any(not 0 <= e < g.E for e in E):
        raise CertificationError(f"refute_band: edges must be numbers in 0..{g.E - 1}")
    rng = np.random.default_rng(seed)
    searches = {e: _EdgeSearch(g, e, delta, band) for e in E}
    starts = {e: list(_seed(g, e, shape, delta, band, rng)) for e in E}
    cuts, rows, norms = [], [], []

    def add(e, x) -> bool:
        cut = Cut(e, searches[e].robots, tuple(map(tuple, x.tolist())))
        if in_domain(g, cut, delta, band) is not None:
            return False
        row, nrm = _float_row(g, cut)
        cuts.append(cut), rows.append(row), norms.append(nrm)
        return True

    gam = np.sqrt(lo * hi)  # the first round's gains: any point of the box
    history, m, reason, rounds = [], None, "", 0
    for rounds in range(1, max_rounds + 1):
        new = 0
        for e in E:
            best = None
            for x0 in starts[e]:
                val, x = searches[e].maximise(gam, x0)
                if best is None or val > best[0]:
                    best = (val, x)
            if best is not None and (m is None or best[0] > -m + tol) and add(e, best[1]):
                new += 1
                starts[e] = [best[1]] + starts[e][:2]
        cols = sorted({v for row in rows for v in row})
        if not rows:
            reason = "no configuration of any edge's domain was found (the optimiser's points all fell outside)"
            break
        res, y, m = _lp(rows, norms, cols, lo, hi)
        if y is None:
            reason = f"the cut LP failed (status {res.status!r})"
            m = None
            break
        history.append((len(cuts), float(m)))
        gam = np.sqrt(lo * hi)
        gam[cols] = np.clip(y, lo[cols], hi[cols])
        if m <= 0:
            break
        if new == 0 and rounds > 1:
            reason = (f"not refuted: the cut LP's optimum is {m:.4g} > 0 and no configuration violating its gains was "
                      "found (these gains may satisfy the claim)")
            break
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            reason = f"not refuted within {max_seconds:g} s: the cut LP's optimum is still {m:.4g} > 0"
            break
    else:
        reason = f"not refuted in {max_rounds} rounds: the cut LP's optimum is still {m:.4g} > 0"
    mult: tuple[str, ...] = ()
    if m is not None and m <= 0:
        cols = sorted({v for row in rows for v in row})
        lam = _farkas(rows, norms, cols, lo, hi)
        mult = tuple(lam) if lam is not None else ()
        probe = Refutation(g, delta, band, tuple(lo), tuple(hi), E, tuple(cuts), mult, m, rounds, "", 0.0)
        ok, how = probe.check()
        reason = (f"refuted for every gain vector in the bounds: {how}" if ok else
                  f"the cut LP's optimum is {m:.4g} <= 0 but the exact check refuses the multipliers: {how}")
        if not ok:
            mult = ()
    return Refutation(g, delta, band, tuple(lo), tuple(hi), E, tuple(cuts), mult, None if m is None else float(m),
                      rounds, reason, time.perf_counter() - t0, tuple(history))
