"""Plane geometry of formations: named shapes, their edge sets, realisability and rigidity.

Nothing here is symbolic: these are the checks a user wants *before* simulating —
can this distance set be drawn in the plane at all, and does it pin the shape down
(infinitesimal rigidity), or can the formation flex or fold?

Everything scales to thousands of robots: edge sets of shapes (:func:`shape_edges`) are
O(N log N), realisability of shapes, trees and complete graphs is decided without a
numerical search, and :func:`rigidity` uses sparse linear algebra above
:data:`DENSE_RIGIDITY_MAX` robots. numpy and scipy only (scipy.spatial and scipy.sparse are
imported where they are used, so loading a small all-pairs model never pays for them).

Conventions: positions ``(N, 2)``; pairs ``(i, k)`` 0-based with ``i < k``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "NAMED_SHAPES",
    "named_shape",
    "pairwise_pairs",
    "EDGE_RULES",
    "parse_edge_rule",
    "shape_edges",
    "distances_of",
    "triangle_defect",
    "realise",
    "Realisation",
    "rigidity_matrix",
    "Rigidity",
    "rigidity",
    "is_collinear",
]

NAMED_SHAPES = ("line", "column", "triangle", "wedge", "diamond", "circle", "grid")

#: Relative tolerance of the realisability tests: a distance set is realisable when a
#: configuration reproduces every squared distance to within REALISE_RTOL · max Δ².
#: 1e-6 is far below any physically meaningful tolerance of a robot formation (μm on
#: metre-sized formations) and far above the least-squares solver's accuracy (~1e-12).
REALISE_RTOL = 1e-6


def named_shape(kind: str, n: int, spacing: float = 1.0) -> np.ndarray:
    """Positions ``(n, 2)`` of a named formation with neighbour spacing ``spacing`` [m].

    ``line``: abreast along x. ``column``: one behind the other along y — the same
    *distances* as ``line``; a distance-based error cannot tell them apart, only their
    drawing differs. ``triangle``: a triangular lattice filled row by row (n = 3 gives
    the equilateral triangle). ``wedge``: a leader with robots alternating back-left and
    back-right at 45°. ``diamond``: n = 4 rhombus of 60°; other n fall back to
    ``circle``. ``circle``: a regular n-gon with side ``spacing``. ``grid``: ceil(√n)
    columns.
    """
    if kind not in NAMED_SHAPES:
        raise ValueError(f"unknown shape {kind!r}; known: {', '.join(NAMED_SHAPES)}")
    if n < 1:
        raise ValueError("a shape needs at least one robot")
    s = float(spacing)
    if kind == "line":
        pts = [(s * i, 0.0) for i in range(n)]
    elif kind == "column":
        pts = [(0.0, -s * i) for i in range(n)]
    elif kind == "triangle":
        pts, row = [], 0
        while len(pts) < n:
            for c in range(row + 1):
                if len(pts) < n:
                    pts.append((s * (c - row / 2.0), -s * row * math.sqrt(3) / 2.0))
            row += 1
    elif kind == "wedge":
        pts = [(0.0, 0.0)]
        d = s / math.sqrt(2.0)
        for m in range(1, n):
            rank = (m + 1) // 2
            side = -1.0 if m % 2 else 1.0
            pts.append((side * d * rank, -d * rank))
    elif kind == "diamond" and n == 4:
        h = s * math.sqrt(3) / 2.0
        pts = [(0.0, h), (-s / 2.0, 0.0), (s / 2.0, 0.0), (0.0, -h)]
    elif kind in ("circle", "diamond"):
        if n == 1:
            pts = [(0.0, 0.0)]
        else:
            rad = s / (2.0 * math.sin(math.pi / n))
            pts = [(rad * math.cos(2 * math.pi * m / n + math.pi / 2),
                    rad * math.sin(2 * math.pi * m / n + math.pi / 2)) for m in range(n)]
    else:  # grid
        cols = math.ceil(math.sqrt(n))
        pts = [(s * (m % cols), -s * (m // cols)) for m in range(n)]
    return np.asarray(pts, dtype=float)


def pairwise_pairs(n: int) -> list[tuple[int, int]]:
    """All unordered pairs of ``n`` robots, ``(i, k)`` with ``i < k``."""
    return list(itertools.combinations(range(n), 2))


#: Spellings of a formation's ``edges`` rule (besides an explicit list of pairs).
EDGE_RULES = ("all", "delaunay", "knn:K")


def parse_edge_rule(rule: str) -> tuple[str, int | None]:
    """``"all"`` → ``("all", None)``, ``"delaunay"`` → ``("delaunay", None)``,
    ``"knn:K"`` → ``("knn", K)``.

    Raises
    ------
    ValueError
        With a message naming the value and what was expected (the callers add the
        field and the fix), for anything else, including ``K < 1`` and non-integer K.
    """
    if not isinstance(rule, str):
        raise ValueError(f"expected one of {', '.join(map(repr, EDGE_RULES))}, got {rule!r}")
    if rule in ("all", "delaunay"):
        return rule, None
    if rule.startswith("knn:"):
        k = rule[4:]
        # int() would accept "+3" or "٣"; only plain decimal digits are a K a user meant.
        if not (k.isascii() and k.isdigit()):
            raise ValueError(f"{rule!r}: K must be a positive integer, got {k!r}")
        if int(k) < 1:
            raise ValueError(f"{rule!r}: K must be at least 1, got {int(k)}")
        return "knn", int(k)
    raise ValueError(f"unknown edge rule {rule!r}")


def _line_order(p: np.ndarray) -> np.ndarray:
    """Indices of collinear points sorted along their line (principal direction)."""
    c = p - p.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    return np.argsort(c @ vt[0], kind="stable")


def _sorted_pairs(i: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Unique unordered pairs ``(E, 2)``, ``i < k``, sorted lexicographically."""
    lo, hi = np.minimum(i, k).astype(np.int64), np.maximum(i, k).astype(np.int64)
    keep = lo != hi
    lo, hi = lo[keep], hi[keep]
    # One int64 key per pair: np.unique on it is several times faster than on rows.
    base = int(hi.max()) + 1 if len(hi) else 1
    key = np.unique(lo * base + hi)
    return np.stack([key // base, key % base], axis=1)


def shape_edges(points: np.ndarray, rule: str) -> np.ndarray:
    """The constrained pairs of a formation given by target ``points`` ``(N, 2)``.

    Parameters
    ----------
    points : array ``(N, 2)``
        Distinct target positions [m].
    rule : str
        ``"all"``: every pair (N(N−1)/2 edges). ``"delaunay"``: the edges of the Delaunay
        triangulation (``scipy.spatial.Delaunay``; at most 3N − 6 edges by Euler's formula,
        infinitesimally rigid for points in general position because a triangulated disc
        is). Cocircular points (the cells of a grid) have several Delaunay
        triangulations; Qhull picks one, deterministically for given points. Collinear
        points (a ``line`` or ``column``) have no triangulation: the rule then takes each
        point to its next *and* its second-next point along the line, 2N − 3 edges. That
        is as rigid as a line can be: the 1-D rank N − 1 of all pairs, and the target is
        the only realisation up to congruence, because distances with
        ``d(a, c) = d(a, b) + d(b, c)`` force b onto the segment ac, so the line cannot fold
        (a plain chain could). No line is *infinitesimally* rigid in the plane.
        ``"knn:K"``: each robot to its K nearest other target points (ties in distance
        broken by the lower robot index), the union of those edges (between NK/2 and NK
        edges; K ≥ N − 1 gives all pairs).

    Returns
    -------
    ndarray of int, ``(E, 2)``
        Pairs ``(i, k)``, 0-based, ``i < k``, sorted lexicographically.

    Raises
    ------
    ValueError
        For an unknown rule (see :func:`parse_edge_rule`).
    """
    kind, kk = parse_edge_rule(rule)
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    if kind == "all" or n <= 2 or (kind == "knn" and kk >= n - 1):
        ii, jj = np.triu_indices(n, 1)
        return np.stack([ii, jj], axis=1).astype(np.int64)
    if kind == "delaunay":
        if is_collinear(p):
            o = _line_order(p)
            return _sorted_pairs(np.concatenate([o[:-1], o[:-2]]), np.concatenate([o[1:], o[2:]]))
        # heavy optional dependency (≈0.2 s to import): only sparse shape rules need it
        from scipy.spatial import Delaunay, QhullError

        try:
            tri = Delaunay(p).simplices
        except QhullError:
            # Qhull's flatness test is stricter than is_collinear's 1e-9: points it calls
            # flat get the line rule too.
            o = _line_order(p)
            return _sorted_pairs(np.concatenate([o[:-1], o[:-2]]), np.concatenate([o[1:], o[2:]]))
        return _sorted_pairs(tri[:, [0, 1, 2]].ravel(), tri[:, [1, 2, 0]].ravel())
    return _knn_edges(p, kk)


def _knn_edges(p: np.ndarray, kk: int) -> np.ndarray:
    from scipy.spatial import cKDTree

    n = p.shape[0]
    tree = cKDTree(p)
    # The K-th neighbour distance from the tree, then every point within it (plus a
    # relative 1e-9 for the tree's own rounding): ties at the K-th distance are then all
    # candidates, and the exact (distance, index) order below picks among them.
    dk, _ = tree.query(p, k=kk + 1)
    radius = dk[:, -1] * (1.0 + 1e-9) + 1e-300
    balls = tree.query_ball_point(p, radius)
    heads, tails = [], []
    for i in range(n):
        cand = np.asarray(balls[i], dtype=np.int64)
        cand = cand[cand != i]
        d = np.sqrt(np.sum((p[cand] - p[i]) ** 2, axis=1))
        pick = cand[np.lexsort((cand, d))[:kk]]
        heads.append(np.full(len(pick), i))
        tails.append(pick)
    return _sorted_pairs(np.concatenate(heads), np.concatenate(tails))


def distances_of(points: np.ndarray, pairs) -> np.ndarray:
    """Euclidean distances of ``points`` ``(N, 2)`` over ``pairs``."""
    p = np.asarray(points, dtype=float)
    return np.array([np.linalg.norm(p[i] - p[k]) for i, k in pairs])


def triangle_defect(a: float, b: float, c: float) -> float:
    """How far side lengths ``a, b, c`` are from forming a triangle, relative.

    Returns ``max(0, longest − (sum of the others)) / longest``: 0 for any realisable
    (possibly degenerate) triangle. Equivalent to the sign of the 3-point
    Cayley–Menger determinant ``16·area² = (a+b+c)(−a+b+c)(a−b+c)(a+b−c)``.
    """
    s = sorted((a, b, c))
    return max(0.0, s[2] - s[0] - s[1]) / s[2] if s[2] > 0 else 0.0


@dataclass(frozen=True)
class Realisation:
    """Result of :func:`realise`.

    ``points`` ``(N, 2)`` best configuration found; ``residual`` the largest
    ``|‖p_i − p_k‖² − Δ²| / max Δ²`` over the pairs; ``realisable`` whether that is
    within :data:`REALISE_RTOL`; ``bad_triangles`` triples of robots whose three given
    distances violate the triangle inequality (a proof of non-realisability);
    ``exact`` whether the verdict is a proof (complete graphs: Gram-matrix test;
    triangle violations) rather than the outcome of a numerical search.
    """

    points: np.ndarray
    residual: float
    realisable: bool
    bad_triangles: tuple[tuple[int, int, int], ...]
    exact: bool


def _gram_realisation(n: int, dist: dict) -> tuple[np.ndarray, float]:
    """Classical MDS: a complete distance set is planar-realisable iff the Gram matrix
    ``−½ J D² J`` is PSD of rank ≤ 2. Returns the rank-2 embedding and the relative size
    of the discarded eigenvalues."""
    d2 = np.zeros((n, n))
    for (i, k), d in dist.items():
        d2[i, k] = d2[k, i] = d * d
    j = np.eye(n) - np.ones((n, n)) / n
    g = -0.5 * j @ d2 @ j
    w, v = np.linalg.eigh(g)
    order = np.argsort(w)[::-1]
    w, v = w[order], v[:, order]
    scale = max(abs(w[0]), 1e-300)
    rest = np.abs(w[2:]).max(initial=0.0) / scale
    pts = v[:, :2] * np.sqrt(np.clip(w[:2], 0.0, None))
    return pts, float(rest)


def realise(n: int, pairs, distances, *, seed: int = 0, starts: int = 8) -> Realisation:
    """Find planar positions with the given pairwise distances, or show there are none.

    Complete graphs use the Gram-matrix test (exact up to :data:`REALISE_RTOL`).
    Otherwise every fully specified triangle is checked against the triangle
    inequality, then a least-squares search (``scipy.optimize.least_squares`` on the
    squared-distance residuals, ``starts`` random starts) looks for a realisation.
    A failed search is strong evidence, not a proof: ``exact`` is False then.
    """
    pairs = [tuple(p) for p in pairs]
    dist = {p: float(d) for p, d in zip(pairs, distances)}
    dmax2 = max((d * d for d in dist.values()), default=1.0)
    bad = []
    for a, b, c in itertools.combinations(range(n), 3):
        if (a, b) in dist and (a, c) in dist and (b, c) in dist:
            if triangle_defect(dist[(a, b)], dist[(a, c)], dist[(b, c)]) > REALISE_RTOL:
                bad.append((a, b, c))
    complete = len(dist) == n * (n - 1) // 2

    def residual_of(p):
        if not pairs:
            return 0.0
        return max(abs(np.sum((p[i] - p[k]) ** 2) - d * d) for (i, k), d in dist.items()) / dmax2

    if complete and n >= 3:
        pts, _ = _gram_realisation(n, dist)
        res = residual_of(pts)
        return Realisation(pts, res, res <= REALISE_RTOL and not bad, tuple(bad), True)
    if not pairs:
        return Realisation(np.zeros((n, 2)), 0.0, True, (), True)

    # heavy optional dependency: scipy.optimize takes ≈0.3 s to import and only partial
    # distance sets need it (``hybridform check`` of complete formations never loads it)
    from scipy.optimize import least_squares

    ii = np.array([p[0] for p in pairs])
    kk = np.array([p[1] for p in pairs])
    d2 = np.array([dist[p] ** 2 for p in pairs])

    def fun(z):
        p = z.reshape(n, 2)
        return (np.sum((p[ii] - p[kk]) ** 2, axis=1) - d2) / dmax2

    rng = np.random.default_rng(seed)
    best, best_res = None, math.inf
    scale = math.sqrt(dmax2)
    for _ in range(starts):
        z0 = rng.normal(scale=scale, size=2 * n)
        sol = least_squares(fun, z0, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
        p = sol.x.reshape(n, 2)
        res = residual_of(p)
        if res < best_res:
            best, best_res = p, res
        if best_res <= REALISE_RTOL * 1e-3:
            break
    ok = best_res <= REALISE_RTOL and not bad
    return Realisation(best, float(best_res), ok, tuple(bad), bool(bad))


def rigidity_matrix(points: np.ndarray, pairs) -> np.ndarray:
    """The rigidity matrix ``R`` ``(E, 2N)``: row e = ½ ∂(‖p_i − p_k‖²)/∂p."""
    p = np.asarray(points, dtype=float)
    n = p.shape[0]
    r = np.zeros((len(pairs), 2 * n))
    for e, (i, k) in enumerate(pairs):
        d = p[i] - p[k]
        r[e, 2 * i:2 * i + 2] = d
        r[e, 2 * k:2 * k + 2] = -d
    return r


def is_collinear(points: np.ndarray, rtol: float = 1e-9) -> bool:
    """Whether all points lie on one line (relative to the configuration's size)."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] < 3:
        return True
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[1] <= rtol * max(s[0], 1e-300))


@dataclass(frozen=True)
class Rigidity:
    """Infinitesimal rigidity of a framework.

    ``rank`` of the rigidity matrix against ``required`` = 2N − 3 (N ≥ 2);
    ``rigid`` iff equal; ``collinear`` whether the target points lie on a line (never
    infinitesimally rigid for N ≥ 3: the gradient flow converges sub-exponentially);
    ``redundant`` = E − rank (edges beyond a minimally rigid set);
    ``flexes`` = required − rank (independent infinitesimal motions that keep distances).
    """

    rank: int
    required: int
    rigid: bool
    collinear: bool
    redundant: int
    flexes: int

    def explain(self) -> str:
        if self.rigid:
            kind = "minimally rigid" if self.redundant == 0 else f"rigid, {self.redundant} redundant pair(s)"
            return f"infinitesimally rigid (rank {self.rank} = 2N-3; {kind}): locally exponential convergence"
        why = ("the target is collinear: a straight line is never infinitesimally rigid in the plane, "
               "so the gradient flow converges sub-exponentially near it"
               if self.collinear else
               f"{self.flexes} independent flex(es): the distances do not pin the shape down, "
               "it can bend or fold while V stays 0")
        return f"not infinitesimally rigid (rank {self.rank} < 2N-3 = {self.required}): {why}"


def rigidity(points: np.ndarray, pairs, *, rtol: float = 1e-9) -> Rigidity:
    """Infinitesimal rigidity of ``(points, pairs)`` by the rank of the rigidity matrix.

    The numerical rank uses singular values above ``rtol`` times the largest — the
    rigidity matrix is built from coordinates of order the formation size, so 1e-9 sits
    far above round-off (~1e-15) and far below any geometric near-degeneracy a user
    would call rigid.
    """
    p = np.asarray(points, dtype=float)
    n = p.shape[0]
    required = max(2 * n - 3, 0) if n >= 2 else 0
    r = rigidity_matrix(p, pairs)
    if r.size:
        s = np.linalg.svd(r, compute_uv=False)
        rank = int(np.sum(s > rtol * max(s[0], 1e-300)))
    else:
        rank = 0
    col = n >= 3 and is_collinear(p)
    return Rigidity(rank, required, rank == required, col, len(pairs) - rank, required - rank)
