"""The linear algebra of directed-gain formation flows (the exact temporal differences and the Q(γ) form of dW_tot/dt), in numpy.

Contract
--------
A :class:`Graph` holds one formation's constrained pairs (τ > 0; pairs with τ = 0 have
W_e ≡ 0 and are dropped) and the directed gain variables: variable ``2e`` is robot i's
gain on k, ``2e + 1`` robot k's gain on i, for edge e = (i, k), i < k. With
``g_e = ∂W_e/∂x_i`` ((E, 2), first robot of the pair) and ``ẋ_i = −Σ_e γ_{i,e} B_{i,e} g_e``:

    dW_f/dt = −Σ_e Q_{f,e}(γ) ⟨g_f, g_e⟩,   Q(γ) = Bᵀ C(γ),   C_{i,e} = γ_{i,e} B_{i,e},

so ``sym Q(γ) = Σ_v γ_v S_v`` with sparse ``S_v`` (:meth:`Graph.sym_q_terms`). Everything
here is independent of CasADi; the certifier cross-checks it against
:mod:`hybridform.symbolic` (AD) at random configurations.

The band coefficients (:meth:`Graph.band_coefficients`) bound each neighbour's term of
dW_e/dt / ‖g_e‖ over the band by closed-form maxima: Cauchy–Schwarz with the length of
``g_f`` maximised over [0, δ] (exact for trees), and, when the neighbour is adjacent to
both ends of e (a triangle), maximised over the lens where it is in range of both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hybridform.model.spec import Formation

__all__ = ["Graph", "band_alpha"]


@dataclass(frozen=True)
class Graph:
    n: int
    edges: tuple[tuple[int, int], ...]
    dist: np.ndarray  # (E,) Δ_e
    tau: np.ndarray  # (E,) τ_e > 0
    dropped: tuple[tuple[int, int], ...]  # pairs with τ = 0

    @staticmethod
    def of(f: Formation, n: int) -> Graph:
        keep = [e for e, w in enumerate(f.weights) if w > 0]
        return Graph(n=n, edges=tuple(f.pairs[e] for e in keep),
                     dist=np.array([f.distances[e] for e in keep], float),
                     tau=np.array([f.weights[e] for e in keep], float),
                     dropped=tuple(f.pairs[e] for e, w in enumerate(f.weights) if w <= 0))

    @property
    def E(self) -> int:
        return len(self.edges)

    @property
    def V(self) -> int:
        return 2 * len(self.edges)

    def var_robot(self) -> np.ndarray:
        return np.array([p for e in self.edges for p in e], int)

    def var_neighbor(self) -> np.ndarray:
        return np.array([p for i, k in self.edges for p in (k, i)], int)

    def var_edge(self) -> np.ndarray:
        return np.repeat(np.arange(self.E), 2)

    def var_sign(self) -> np.ndarray:
        """B_{i,e} of each variable's robot: +1 for the first robot of the pair, −1 for the second."""
        return np.tile([1.0, -1.0], self.E)

    def incidence(self) -> sp.csr_matrix:
        """B (N, E): +1 at the first robot of each pair, −1 at the second."""
        ii = [i for i, _ in self.edges]
        kk = [k for _, k in self.edges]
        e = np.arange(self.E)
        return sp.csr_matrix((np.r_[np.ones(self.E), -np.ones(self.E)], (np.r_[ii, kk], np.r_[e, e])),
                             shape=(self.n, self.E))

    def incident(self) -> list[list[int]]:
        out = [[] for _ in range(self.n)]
        for e, (i, k) in enumerate(self.edges):
            out[i].append(e)
            out[k].append(e)
        return out

    def neighbours(self) -> list[set[int]]:
        out = [set() for _ in range(self.n)]
        for i, k in self.edges:
            out[i].add(k)
            out[k].add(i)
        return out

    def index(self) -> dict[tuple[int, int], int]:
        """Directed pair (robot, neighbour) → variable number."""
        return {(int(r), int(k)): v for v, (r, k) in enumerate(zip(self.var_robot(), self.var_neighbor()))}

    # -- gains -------------------------------------------------------------------------
    def gain_vector(self, gains) -> tuple[np.ndarray, list[tuple[int, int]]]:
        """Directed gains ``[(i, k, γ)]`` (0-based) → vector; also the variables left at 0."""
        idx = self.index()
        v = np.zeros(self.V)
        given = set()
        for i, k, g in gains:
            if (i, k) in idx:
                v[idx[(i, k)]] = g
                given.add((i, k))
        missing = [key for key in idx if key not in given]
        return v, missing

    def gain_matrix(self, gvec: np.ndarray) -> np.ndarray:
        """Vector → (N, N) matrix Γ with Γ[i, k] = γ_ik (the ``gamma`` port of symbolic.flow)."""
        G = np.zeros((self.n, self.n))
        G[self.var_robot(), self.var_neighbor()] = gvec
        return G

    def gain_list(self, gvec: np.ndarray) -> tuple[tuple[int, int, float], ...]:
        return tuple((int(r), int(k), float(g)) for r, k, g in zip(self.var_robot(), self.var_neighbor(), gvec))

    # -- flows -------------------------------------------------------------------------
    def grads(self, x: np.ndarray) -> np.ndarray:
        """g_e = ∂W_e/∂x_i = 8 τ_e (ρ_e² − Δ_e²)(x_i − x_k), (E, 2)."""
        ii = np.array([i for i, _ in self.edges], int)
        kk = np.array([k for _, k in self.edges], int)
        d = x[ii] - x[kk]
        s = 8.0 * self.tau * (np.sum(d * d, axis=1) - self.dist ** 2)
        return s[:, None] * d

    def lengths(self, x: np.ndarray) -> np.ndarray:
        ii = np.array([i for i, _ in self.edges], int)
        kk = np.array([k for _, k in self.edges], int)
        return np.linalg.norm(x[ii] - x[kk], axis=1)

    def dwdt_matrix(self, g: np.ndarray) -> sp.csr_matrix:
        """A (E, V) with dW/dt = A γ at gradients ``g`` (E, 2): A[f, v] = −B_{r,f} B_{r,e_v} ⟨g_f, g_{e_v}⟩."""
        rows, cols, vals = [], [], []
        inc = self.incident()
        B = self.incidence().toarray() if self.n * self.E <= 4_000_000 else None
        for v, (r, e) in enumerate(zip(self.var_robot(), self.var_edge())):
            for f in inc[r]:
                bf = B[r, f] if B is not None else (1.0 if self.edges[f][0] == r else -1.0)
                be = B[r, e] if B is not None else (1.0 if self.edges[e][0] == r else -1.0)
                rows.append(f)
                cols.append(v)
                vals.append(-bf * be * float(g[f] @ g[e]))
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.E, self.V))

    def sym_q_terms(self) -> list[sp.csr_matrix]:
        """S_v with sym Q(γ) = Σ_v γ_v S_v (E, E each)."""
        inc = self.incident()
        out = []
        sign = self.var_sign()
        for v, (r, e) in enumerate(zip(self.var_robot(), self.var_edge())):
            rows, cols, vals = [], [], []
            for f in inc[r]:
                bf = 1.0 if self.edges[f][0] == r else -1.0
                w = 0.5 * bf * sign[v]
                rows += [f, e]
                cols += [e, f]
                vals += [w, w]
            out.append(sp.csr_matrix((vals, (rows, cols)), shape=(self.E, self.E)))
        return out

    def sym_q(self, gvec: np.ndarray, terms=None) -> np.ndarray:
        terms = self.sym_q_terms() if terms is None else terms
        M = sp.csr_matrix((self.E, self.E))
        for gv, S in zip(gvec, terms):
            if gv != 0.0:
                M = M + gv * S
        return M.toarray()

    def spanning_forest(self) -> tuple[list[int], list[int]]:
        """Edges of a BFS spanning forest (tree) and the others (cotree), both sorted."""
        tree = set(self._bfs()[1].values())
        return sorted(tree), [e for e in range(self.E) if e not in tree]

    def _bfs(self) -> tuple[dict, dict]:
        """BFS forest from robot 0, 1, ...: parent robot and edge to the parent of each robot."""
        parent, pedge = {}, {}
        inc = self.incident()
        for root in range(self.n):
            if root in parent:
                continue
            parent[root] = None
            queue = [root]
            while queue:
                a = queue.pop(0)
                for e in inc[a]:
                    i, k = self.edges[e]
                    b = k if a == i else i
                    if b not in parent:
                        parent[b], pedge[b] = a, e
                        queue.append(b)
        return parent, pedge

    def cycle_basis(self) -> sp.csr_matrix:
        """Fundamental cycles of the BFS spanning forest: sparse (E, E − rank B), entries ±1,
        B z = 0, and the identity on the cotree edges (column c is cotree edge c's cycle)."""
        parent, pedge = self._bfs()
        tree = set(pedge.values())

        def path(v):  # edges from v up to its root, with the orientation sign of walking upwards
            out = []
            while parent[v] is not None:
                e = pedge[v]
                out.append((e, 1.0 if v == self.edges[e][0] else -1.0))
                v = parent[v]
            return out

        rows, cols, vals = [], [], []
        c = 0
        for e, (i, k) in enumerate(self.edges):
            if e in tree:
                continue
            # cycle: i → k along e (z_e = +1: B z gets +1 at i, −1 at k), then k → root → i
            coef = {e: 1.0}
            for f, sgn in path(k):
                coef[f] = coef.get(f, 0.0) + sgn
            for f, sgn in path(i):
                coef[f] = coef.get(f, 0.0) - sgn
            for f, v in coef.items():
                if v != 0.0:
                    rows.append(f)
                    cols.append(c)
                    vals.append(v)
            c += 1
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.E, c))

    def nodewise_basis(self) -> np.ndarray:
        """(V, N') one column per robot with neighbours: 1 on that robot's variables."""
        rob = self.var_robot()
        used = sorted(set(rob.tolist()))
        P = np.zeros((self.V, len(used)))
        for c, r in enumerate(used):
            P[rob == r, c] = 1.0
        return P

    # -- band ----------------------------------------------------------------------------
    def band_coefficients(self, delta: float, band: float):
        """For each edge e: ``a_e`` = min ‖g_e‖ over the band and the sparse (E, V) matrix
        ``Alpha`` of per-unit-gain bounds, so that for ρ_e ∈ [δ − band, δ] and the other
        edges in range, ``dW_e/dt ≤ −‖g_e‖ (S_e a_e − (Alpha γ)_e)`` with S_e = γ_ij + γ_ji.
        Also returns, per (e, v), whether the lens bound was used."""
        rlo = delta - band
        a = 8.0 * self.tau * (rlo * rlo - self.dist ** 2) * rlo
        nbr = self.neighbours()
        rob, nei, ed = self.var_robot(), self.var_neighbor(), self.var_edge()
        inc = self.incident()
        rows, cols, vals, lens = [], [], [], []
        for e, (i, j) in enumerate(self.edges):
            for end, other in ((i, j), (j, i)):
                for f in inc[end]:
                    if f == e:
                        continue
                    for v in (2 * f, 2 * f + 1):
                        if rob[v] != end:
                            continue
                        k = nei[v]
                        both = k in nbr[other]
                        rows.append(e)
                        cols.append(v)
                        vals.append(band_alpha(self.tau[ed[v]], self.dist[ed[v]], delta, rlo, both))
                        lens.append(both)
        return a, sp.csr_matrix((vals, (rows, cols)), shape=(self.E, self.V)), lens


def band_alpha(tau: float, dist: float, delta: float, rho_lo: float, lens: bool) -> float:
    """Upper bound of ``−s_f(x_k) ⟨x_k − x_r, u⟩`` (u the unit vector from robot r towards
    the edge's other end) over neighbour positions in range: of r only (a disk, Cauchy–Schwarz
    with ‖g_f‖ maximised over ρ_f ∈ [0, δ]) or of both ends (the lens, ρ_e ≥ rho_lo).

    Repulsion (ρ_f < Δ_f): ``8τ max_{r ≤ min(Δ, δ)} (Δ² − r²) r``, attained on the segment
    towards the other end, which lies in the lens too. Attraction (ρ_f > Δ_f): in the disk
    ``8τ (δ² − Δ²) δ``; in the lens ``cos φ ≥ (r² + ρ² − δ²)/(2 r ρ)`` gives
    ``8τ max_u (u − Δ²)(δ² − ρ² − u)/(2ρ) ≤ 8τ ((δ² − ρ² − Δ²)/2)² / (2ρ)``, largest at ρ = rho_lo.
    """
    d2 = dist * dist
    r = dist / math.sqrt(3.0)
    rep = (d2 - r * r) * r if r <= delta else max((d2 - delta * delta) * delta, 0.0)
    attr_disk = (delta * delta - d2) * delta if delta > dist else 0.0
    attr = attr_disk
    if lens:
        c = delta * delta - rho_lo * rho_lo
        attr = min(attr_disk, ((c - d2) / 2.0) ** 2 / (2.0 * rho_lo)) if c > d2 else 0.0
    val = 8.0 * tau * max(rep, attr)
    return float(val * (1.0 + 1e-12))  # a hair outwards: the closed form is evaluated in floats
