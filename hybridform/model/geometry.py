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

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from hybridform.model import _placement, _rigidity
from hybridform.model._rigidity import MAX_RIGID_FOLD, SPARSE_CANDIDATE_RTOL, SPARSE_NULLITY_MAX, rigid_edges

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
    "realisation_uncertainty",
    "rigidity_matrix",
    "rigidity_matrix_sparse",
    "DENSE_RIGIDITY_MAX",
    "SPARSE_CANDIDATE_RTOL",
    "SPARSE_NULLITY_MAX",
    "Rigidity",
    "rigidity",
    "is_collinear",
    "line_is_locked",
    "target_shape",
    "goal_slots",
]

MAX_PAIRS = 200_000
"""Most pairs a formation given by a shape may constrain with ``edges = "all"`` (N ≈ 630):
beyond it ``check`` and the simulator spend minutes and gigabytes on pairs a sparse rule
(``"delaunay"``, ``"knn:K"``) makes unnecessary; the loader refuses it with the estimate."""

BYTES_PER_PAIR = 300
"""Memory per constrained pair while checking (pair tuples, distances, the rigidity matrix;
measured ≈ 300 B on N = 200 and 400 lines with every pair), for that estimate."""

NAMED_SHAPES = ("line", "column", "triangle", "wedge", "diamond", "circle", "grid")

#: Relative tolerance of the realisability tests: a distance set is realisable when a
#: configuration reproduces every squared distance to within REALISE_RTOL · max Δ².
#: 1e-6 is far below any physically meaningful tolerance of a robot formation (μm on
#: metre-sized formations) and far above the least-squares solver's accuracy (~1e-12).
REALISE_RTOL = 1e-6

#: How often :func:`realise` retries a trilateration that missed a distance with its free
#: mirror images chosen at random, before it searches.
PLACEMENT_RETRIES = 32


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
EDGE_RULES = ("all", "delaunay", "rigid", "rigid:K", "knn:K")

#: ``edges = "delaunay"`` keeps a triangulation edge only when it is at most this many
#: times the larger nearest-neighbour distance of its two robots: points that do not fill
#: a patch (a circle, a wedge, a grid's partial last row) otherwise get chords across
#: the formation (318 m on a 1,000-robot circle of spacing 1), stiff by Δ² and beyond any
#: sensing range.
DELAUNAY_LOCAL = 3.0


def parse_edge_rule(rule: str) -> tuple[str, int | None]:
    """``"all"`` → ``("all", None)``, ``"delaunay"`` → ``("delaunay", None)``,
    ``"rigid"`` → ``("rigid", 1)``, ``"rigid:K"`` → ``("rigid", K)``, ``"knn:K"`` → ``("knn", K)``.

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
    if rule == "rigid":
        return "rigid", 1
    if rule.startswith("rigid:"):
        k = rule[6:]
        if not (k.isascii() and k.isdigit()) or not 1 <= int(k) <= MAX_RIGID_FOLD:
            raise ValueError(f"{rule!r}: K (edge-disjoint rigid rounds) must be an integer from 1 to "
                             f"{MAX_RIGID_FOLD}, got {k!r}")
        return "rigid", int(k)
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
    key = np.sort(lo * base + hi)  # unique by sort and compare: np.unique imports numpy.ma (≈ 0.1 s) on first use
    key = key[np.concatenate(([True], key[1:] != key[:-1]))] if len(key) else key
    return np.stack([key // base, key % base], axis=1)


def shape_edges(points: np.ndarray, rule: str) -> np.ndarray:
    """See :func:`_shape_edges`; cached on the points and the rule (the reader builds the
    edges, the rules compare them with the rule's: the sparse rules are built once)."""
    if not isinstance(rule, str):
        return _shape_edges(points, rule)  # raises, naming the value
    p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
    return _shape_edges_cached(p.tobytes(), p.shape[0], rule).copy()


@functools.lru_cache(maxsize=16)
def _shape_edges_cached(data: bytes, n: int, rule: str) -> np.ndarray:
    return _shape_edges(np.frombuffer(data, dtype=float).reshape(n, 2), rule)


def _shape_edges(points: np.ndarray, rule: str) -> np.ndarray:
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
        edges; K ≥ N − 1 gives all pairs). ``"rigid"``: the shortest pairs that make the
        formation generically rigid, 2N − 3 of them (each kept when the pebble game finds
        it independent of the shorter ones, :func:`hybridform.model._rigidity.rigid_edges`);
        ``"rigid:K"``: K edge-disjoint such sets (still rigid after losing any K − 1
        pairs). ``"delaunay"`` drops triangulation edges longer than
        :data:`DELAUNAY_LOCAL` times the larger nearest-neighbour distance of their robots.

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
        e = _sorted_pairs(tri[:, [0, 1, 2]].ravel(), tri[:, [1, 2, 0]].ravel())
        return e[_local(p, e)]
    if kind == "rigid":
        return rigid_edges(p, kk)
    return _knn_edges(p, kk)


def _local(p: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Mask of the edges at most :data:`DELAUNAY_LOCAL` times the larger nearest-neighbour
    distance of their two robots."""
    from scipy.spatial import cKDTree

    nn = cKDTree(p).query(p, k=2)[0][:, 1]
    length = np.sqrt(np.sum((p[e[:, 0]] - p[e[:, 1]]) ** 2, axis=1))
    return length <= DELAUNAY_LOCAL * np.maximum(nn[e[:, 0]], nn[e[:, 1]]) * (1.0 + 1e-9)


def delaunay_dropped(points: np.ndarray) -> tuple[int, float]:
    """How many Delaunay edges of ``points`` ``edges = "delaunay"`` drops as not local, and
    the longest of them [m] (0, 0.0 for collinear points or none dropped)."""
    from scipy.spatial import Delaunay, QhullError

    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if p.shape[0] <= 2 or is_collinear(p):
        return 0, 0.0
    try:
        tri = Delaunay(p).simplices
    except QhullError:
        return 0, 0.0
    e = _sorted_pairs(tri[:, [0, 1, 2]].ravel(), tri[:, [1, 2, 0]].ravel())
    far = ~_local(p, e)
    if not far.any():
        return 0, 0.0
    length = np.sqrt(np.sum((p[e[far, 0]] - p[e[far, 1]]) ** 2, axis=1))
    return int(far.sum()), float(length.max())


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

    ``points`` ``(N, 2)`` best configuration found (read-only); ``residual`` the largest
    ``|‖p_i − p_k‖² − Δ²| / max Δ²`` over the pairs; ``realisable`` whether that is
    within :data:`REALISE_RTOL`; ``bad_triangles`` triples of robots whose three given
    distances violate the triangle inequality (a proof of non-realisability);
    ``exact`` whether the verdict is a proof (complete graphs: Gram-matrix test; forests:
    always realisable; triangle violations) rather than the outcome of a numerical
    search; ``method`` names how it was decided, for messages.
    """

    points: np.ndarray
    residual: float
    realisable: bool
    bad_triangles: tuple[tuple[int, int, int], ...]
    exact: bool
    method: str = ""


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


def _triangles(n: int, pairs) -> list[tuple[int, int, int]]:
    """Every triple ``a < b < c`` whose three pairs are all constrained.

    Through adjacency sets, O(E · max degree), instead of the O(N³) scan of all triples
    (166 million for 1,000 robots).
    """
    adj: list[set[int]] = [set() for _ in range(n)]
    for i, k in pairs:
        adj[i].add(k)
        adj[k].add(i)
    out = []
    for a, b in sorted(pairs):
        for c in adj[a] & adj[b]:
            if c > b:
                out.append((a, b, c))
    return sorted(out)


def _forest(n: int, pairs) -> bool:
    """Whether the graph has no cycle (union–find)."""
    parent = list(range(n))

    def root(v):
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for i, k in pairs:
        a, b = root(i), root(k)
        if a == b:
            return False
        parent[a] = b
    return True


def _frozen(p: np.ndarray) -> np.ndarray:
    p = np.array(p, dtype=float)
    p.flags.writeable = False
    return p


def realise(n: int, pairs, distances, *, seed: int = 0, starts: int = 8, initial=None) -> Realisation:
    """Find planar positions with the given pairwise distances, or show there are none.

    In order, each step only when the previous one did not settle it:

    1. every fully specified triangle is checked against the triangle inequality (a
       violation proves there is no realisation);
    2. trilateration (:func:`hybridform.model._placement.place`): robots placed one by one
       from two placed neighbours, the mirror image chosen by a third neighbour, by the
       orientation in ``initial`` (``team.initial``'s x, y) or by unfolding. Exact and
       linear for every graph built that way (triangulated patches, strips, ladders,
       grids with diagonals, trees, complete graphs). Points that reproduce every
       distance are a proof of realisability; a distance missed while every choice was
       forced by the distances is a proof of the opposite;
    3. complete graphs not settled so: the Gram-matrix (classical MDS) test;
    4. otherwise a least-squares search (:func:`hybridform.model._placement.search`,
       analytic sparse Jacobian) from the placement, from ``initial`` and, for up to
       200 robots, from ``starts`` random configurations: a failed search is strong
       evidence, not a proof (``exact`` False).

    Results are cached on the arguments (``hybridform check`` asks twice: the rules,
    then the summary).
    """
    key = (int(n), tuple((int(i), int(k)) for i, k in pairs), tuple(float(d) for d in distances))
    init = None
    if initial is not None:
        init = tuple((float(r[0]), float(r[1])) for r in initial)
        if len(init) != n or not all(math.isfinite(x) and math.isfinite(y) for x, y in init):
            init = None
    return _realise_cached(*key, seed=int(seed), starts=int(starts), initial=init)


@functools.lru_cache(maxsize=16)
def _realise_cached(n: int, pairs, distances, *, seed: int, starts: int, initial) -> Realisation:
    dist = dict(zip(pairs, distances))
    dmax2 = max((d * d for d in dist.values()), default=1.0)
    bad = [(a, b, c) for a, b, c in _triangles(n, pairs)
           if triangle_defect(dist[(a, b)], dist[(a, c)], dist[(b, c)]) > REALISE_RTOL]
    complete = len(dist) == n * (n - 1) // 2
    ii = np.array([p[0] for p in pairs], dtype=np.int64)
    kk = np.array([p[1] for p in pairs], dtype=np.int64)
    d2 = np.array([dist[p] ** 2 for p in pairs])

    def residual_of(p):
        return _placement.relative_residual(p, ii, kk, d2, dmax2)

    if bad:
        pts = np.zeros((n, 2))
        return Realisation(_frozen(pts), residual_of(pts), False, tuple(bad), True, "triangle inequality")
    pl = _placement.place(n, pairs, distances, initial=initial)
    res = residual_of(pl.points)
    if res <= REALISE_RTOL:
        how = ("trilateration: each robot placed from two placed neighbours" if pl.steps == max(n - 2, 0) else
               "placed robot by robot (trilateration where two neighbours were placed, "
               "free directions elsewhere)")
        if not pairs or _forest(n, pairs):
            how = "a forest: always realisable, placed edge by edge"
        return Realisation(_frozen(pl.points), res, True, (), True, how)
    if pl.forced:
        return Realisation(_frozen(pl.points), res, False, (), True,
                           f"trilateration: the distances force every position, and robot {pl.missed + 1}'s "
                           "distances then cannot all hold")
    if complete and n >= 3:
        pts, _ = _gram_realisation(n, dist)
        gres = residual_of(pts)
        return Realisation(_frozen(pts), gres, gres <= REALISE_RTOL, (), True, "Gram-matrix test")
    # Free mirror choices may be what missed: retry them at random (each placement is
    # O(E)); a hit is a realisation, the best misses are starts for the search.
    rng = np.random.default_rng(seed)
    retries = []
    for _ in range(PLACEMENT_RETRIES):
        alt = _placement.place(n, pairs, distances, initial=initial, flips=rng)
        ares = residual_of(alt.points)
        if ares <= REALISE_RTOL:
            return Realisation(_frozen(alt.points), ares, True, (), True,
                               "trilateration, with mirror images chosen by retrying")
        retries.append((ares, alt.points))
    retries.sort(key=lambda t: t[0])
    tried = [pl.points] + [pts for _, pts in retries[:3]]
    if initial is not None:
        tried.append(np.asarray(initial, dtype=float))
    if n <= 200:
        tried += [rng.normal(scale=math.sqrt(dmax2), size=(n, 2)) for _ in range(starts)]
    best, best_res = _placement.search(n, ii, kk, d2, dmax2, tried)
    if res < best_res:
        best, best_res = pl.points, res
    ok = best_res <= REALISE_RTOL
    return Realisation(_frozen(best), float(best_res), ok, (), ok,
                       "least-squares search from the trilateration" + (" and team.initial" if initial else "")
                       + (": only a search could place these distances" if ok else ""))


def realisation_uncertainty(real: Realisation, distances) -> float:
    """A bound δ [m] on how far a realisation's points may sit from an exact one (for
    :func:`rigidity`'s ``uncertainty``): ``max Δ · √(ρ + 8 ε)``, ρ the relative
    squared-distance residual and ε the float epsilon. A squared-distance error ρ·Δ²
    leaves a point free by about √ρ·Δ across its edges, and squares carry rounding of a
    few ε even when ρ is 0: distances (1, 2, 1) pin the middle robot only to ≈ 3e-8."""
    dmax = max((float(d) for d in distances), default=0.0)
    return dmax * math.sqrt(max(float(real.residual), 0.0) + 8.0 * float(np.finfo(float).eps))


def rigidity_matrix(points: np.ndarray, pairs) -> np.ndarray:
    """The rigidity matrix ``R`` ``(E, 2N)``, dense: row e = ½ ∂(‖p_i − p_k‖²)/∂p (the
    entries of :func:`rigidity_matrix_sparse`, built in numpy: small models never import
    scipy.sparse, ≈ 0.1 s)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    e = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    d = p[e[:, 0]] - p[e[:, 1]]
    r = np.zeros((len(e), 2 * p.shape[0]))
    rows = np.arange(len(e))
    for c in range(2):
        r[rows, 2 * e[:, 0] + c] += d[:, c]
        r[rows, 2 * e[:, 1] + c] -= d[:, c]
    return r


def rigidity_matrix_sparse(points: np.ndarray, pairs):
    """The rigidity matrix ``R`` ``(E, 2N)`` as a ``scipy.sparse.csr_matrix`` (4 entries a
    row: ``p_i − p_k`` in robot i's columns, its negative in robot k's)."""
    from scipy import sparse

    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    e = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    d = p[e[:, 0]] - p[e[:, 1]]
    rows = np.repeat(np.arange(len(e)), 4)
    cols = np.stack([2 * e[:, 0], 2 * e[:, 0] + 1, 2 * e[:, 1], 2 * e[:, 1] + 1], axis=1).ravel()
    vals = np.concatenate([d, -d], axis=1).ravel()
    return sparse.csr_matrix((vals, (rows, cols)), shape=(len(e), 2 * n))


def is_collinear(points: np.ndarray, rtol: float = 1e-9, uncertainty: float = 0.0) -> bool:
    """Whether all points lie on one line: the second principal extent of the centred
    points is at most ``rtol`` times the first, or at most ``2 √N · uncertainty`` (each point
    known to within ``uncertainty`` [m] only: see :func:`rigidity`)."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] < 3:
        return True
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return bool(s[1] <= max(rtol * max(s[0], 1e-300), 2.0 * math.sqrt(p.shape[0]) * uncertainty))




#: Up to this many robots :func:`rigidity` takes the singular values of the dense rigidity
#: matrix (exact rank at ``rtol``, ≤ 50 ms); above it, sparse methods that scale to
#: tens of thousands of robots.
DENSE_RIGIDITY_MAX = 150

@dataclass(frozen=True)
class Rigidity:
    """Infinitesimal rigidity of a framework.

    ``rank`` of the rigidity matrix against ``required`` = 2N − 3 (N ≥ 2);
    ``rigid`` iff equal; ``collinear`` whether the target points lie on a line (never
    infinitesimally rigid for N ≥ 3: the gradient flow converges sub-exponentially);
    ``redundant`` = E − rank (edges beyond a minimally rigid set);
    ``flexes`` = required − rank (independent infinitesimal motions that keep distances);
    ``method`` how the rank was found; ``rank_exact`` False when ``rank`` is only an upper
    bound (more than :data:`SPARSE_NULLITY_MAX` zero eigenvalues on the sparse route:
    ``rigid`` is False for certain then).
    """

    rank: int
    required: int
    rigid: bool
    collinear: bool
    redundant: int
    flexes: int
    method: str = "singular values of the rigidity matrix"
    rank_exact: bool = True

    def explain(self) -> str:
        if self.rigid:
            kind = "minimally rigid" if self.redundant == 0 else f"rigid, {self.redundant} redundant pair(s)"
            return f"infinitesimally rigid (rank {self.rank} = 2N-3; {kind}): locally exponential convergence"
        rank = f"rank {self.rank}" if self.rank_exact else f"rank at most {self.rank}"
        why = ("the target is collinear: a straight line is never infinitesimally rigid in the plane, "
               "so the gradient flow converges sub-exponentially near it"
               if self.collinear else
               f"{self.flexes}{'' if self.rank_exact else ' or more'} independent flex(es): the distances do not "
               "pin the shape down, it can bend or fold while V stays 0")
        return f"not infinitesimally rigid ({rank} < 2N-3 = {self.required}): {why}"


def rigidity(points: np.ndarray, pairs, *, rtol: float = 1e-9, uncertainty: float = 0.0) -> Rigidity:
    """Infinitesimal rigidity of ``(points, pairs)``: the rank of the rigidity matrix at the points.

    The rank is *at the target points*, not generic: a triangulated line is generically
    rigid, yet no collinear framework is infinitesimally rigid, and it is the rank at the
    target that decides whether the formation flow converges exponentially there.

    Parameters
    ----------
    points : array ``(N, 2)``
    pairs : sequence of ``(i, k)``
    rtol : float
        Singular values below ``rtol`` times the largest count as zero (and points whose
        second principal extent is below ``rtol`` times the first are collinear): the
        tolerance of points *given* as data. 1e-9 sits far above round-off (~1e-15) and
        far below any geometric near-degeneracy a user would call rigid.
    uncertainty : float
        A bound δ [m] on how far each point may be from a true realisation — for points
        *realised* from distances with relative squared-distance error ρ, about
        ``max Δ · √(ρ + 8 ε)`` (the transverse freedom a squared-distance error leaves,
        ε the float epsilon). By Weyl's inequality the singular values of the rigidity
        matrix move by at most ``‖ΔR‖₂ ≤ 4 δ √(max degree)`` under such a perturbation, so
        any singular value below that is indistinguishable from 0 and is counted as 0.

    The routes, cheapest first, all giving the rank:

    * fewer than 2N − 3 pairs: never rigid. Collinear targets: rank N − (components).
      Forests: rank E (each edge's row is independent of the rest once its leaf is
      peeled). Otherwise up to :data:`DENSE_RIGIDITY_MAX` robots the singular values,
      above it the pebble game's generic rank, an upper bound (``rank_exact`` False);
    * a Henneberg certificate (:func:`hybridform.model._rigidity.henneberg_certificate`):
      every robot attached to two placed neighbours not in line with it — rank 2N − 3,
      a proof, O(E). Triangulations, strips and trilaterated distance lists have one;
    * up to :data:`DENSE_RIGIDITY_MAX` robots, the singular values of the dense matrix;
    * not generically rigid by the pebble game (:func:`hybridform.model._rigidity.pebble_game`):
      not rigid, rank at most the generic rank;
    * otherwise sparse: the zero eigenvalues of the smaller of ``RᵀR`` and ``RRᵀ``, found by
      shift-invert Lanczos in blocks up to :data:`SPARSE_NULLITY_MAX`, their singular
      values re-measured as ``‖R v‖`` against the threshold.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    required = max(2 * n - 3, 0) if n >= 2 else 0
    delta = max(float(uncertainty), 0.0)
    col = n >= 3 and is_collinear(p, rtol, delta)

    def result(rank, method, exact=True):
        return Rigidity(rank, required, rank == required and exact, col, len(pairs) - rank, required - rank,
                        method, exact)

    if len(pairs) == 0:
        return result(0, "no pairs")
    deg = np.bincount(pairs.ravel(), minlength=n)
    floor = 4.0 * delta * math.sqrt(float(deg.max()))  # Weyl bound on the singular values' error

    def dense():
        sv = np.linalg.svd(rigidity_matrix(p, pairs), compute_uv=False)
        thr = max(rtol * max(sv[0], 1e-300), floor)
        how = "singular values of the rigidity matrix"
        if floor > rtol * sv[0]:
            how += f" (zero below the realisation's error bound {floor:.1e})"
        return result(int(np.sum(sv > thr)), how)

    if col:
        if n <= DENSE_RIGIDITY_MAX:
            return dense()
        from scipy import sparse
        from scipy.sparse.csgraph import connected_components

        adj = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        comps, _ = connected_components(adj, directed=False)
        return result(n - comps, "collinear target: rank N - components of the graph")
    if len(pairs) < required:
        if n <= DENSE_RIGIDITY_MAX:
            return dense()
        if _forest(n, pairs.tolist()) and bool(np.all(np.any(p[pairs[:, 0]] != p[pairs[:, 1]], axis=1))):
            return result(len(pairs), f"a forest: {len(pairs)} pairs < 2N-3, every row independent")
        peb = _rigidity.pebble_game(n, pairs)
        return result(peb.rank, f"{len(pairs)} pairs < 2N-3; generic rank by the pebble game", exact=False)
    lengths = np.sqrt(np.sum((p[pairs[:, 0]] - p[pairs[:, 1]]) ** 2, axis=1))
    shortest = float(lengths.min()) if len(lengths) else 0.0
    if shortest > 0:
        sin_tol = max(rtol, 4.0 * delta / shortest)
        certified, _ = _rigidity.henneberg_certificate(p, pairs, sin_tol=sin_tol)
        if certified:
            return result(required, "Henneberg certificate: every robot attached to two placed neighbours "
                                    "not in line with it")
    if n <= DENSE_RIGIDITY_MAX:
        return dense()
    lined = _rigidity.lined_robots(p, pairs, sin_tol=max(rtol, 4.0 * delta / max(shortest, 1e-300)))
    if 0 < lined <= n - 2:
        return result(required - lined, f"{lined:,} robot(s) have all their pairs in line: each can move across "
                                         "that line alone (a flex per robot)", exact=False)
    peb = _rigidity.pebble_game(n, pairs, stop_at=required)
    if peb.rank < required:
        return result(peb.rank, "not generically rigid (pebble game): rank at most the generic rank", exact=False)
    r = rigidity_matrix_sparse(p, pairs)
    gram_of_rows = len(pairs) <= 2 * n
    a = (r @ r.T) if gram_of_rows else (r.T @ r)
    # the zero eigenvalues a rigid framework has: E − (2N − 3) of RRᵀ, 3 of RᵀR
    rigid_zeros = len(pairs) - required if gram_of_rows else 3
    zeros, exact, how = _rigidity.count_zero_singular_values(r.T if gram_of_rows else r, a.tocsc(), rtol, floor,
                                                    enough=rigid_zeros)
    # a is (E, E) or (2N, 2N); either way its zero eigenvalues are dim − rank(R)
    return result(a.shape[0] - zeros, f"sparse: {how} of R's Gram matrix, σ = |R v| re-measured", exact)


def line_is_locked(points: np.ndarray, pairs) -> bool:
    """Whether the distances of collinear ``points`` over ``pairs`` force a straight line.

    A sufficient test, O(E): true when the pairs contain, in the order along the line,
    every consecutive pair and either every second-neighbour pair (each triple then has
    ``d(a, c) = d(a, b) + d(b, c)``, which puts b on the segment ac: the
    :func:`shape_edges` ``"delaunay"`` rule for lines) or the end-to-end pair (the chain's
    length then equals the ends' distance). A chain alone can fold at every joint.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    if n <= 2:
        return True
    have = {(min(int(i), int(k)), max(int(i), int(k))) for i, k in pairs}
    o = [int(v) for v in _line_order(p)]

    def has(a, b):
        return (min(a, b), max(a, b)) in have

    if not all(has(o[j], o[j + 1]) for j in range(n - 1)):
        return False
    return has(o[0], o[-1]) or all(has(o[j], o[j + 2]) for j in range(n - 2))


def target_shape(formation, n: int) -> np.ndarray | None:
    """The target shape ``(n, 2)`` of a formation, unique up to congruence, or None.

    The formation's ``shape`` when it has one (a file's ``shape = ...``, named or a list of
    points); else, for a complete distance set (every pair given), its Gram-matrix (classical
    MDS) realisation from :func:`realise` — complete distances fix the shape up to rotation,
    translation and mirror image. None for a partial distance list (a chain, a star, any
    graph with a missing pair): its realisations are not unique, so it names no shape.
    Point i is robot i's place (0-based), in the formation's own numbering.
    """
    if formation.shape is not None:
        pts = np.asarray(formation.shape, dtype=float)
        return pts if pts.shape == (n, 2) else None
    if len(set(formation.pairs)) != n * (n - 1) // 2:
        return None
    real = realise(n, formation.pairs, formation.distances)
    return np.array(real.points, dtype=float) if real.realisable else None


def goal_slots(model) -> tuple[np.ndarray, ...]:
    """Slot offsets ``o_j`` ``(N, 2)`` of every formation j (declaration order) for
    ``[goal] target = "slots"``: robot i's slot in formation j is ``x_g + o_j[i]``.

    Fixed once per run, from the model alone:

    * shape: :func:`target_shape` (robot i takes point i: no reassignment);
    * centre: the shape's centroid sits on the goal (``Σ_i o_j[i] = 0``);
    * rotation: the orthogonal matrix Q of the least-squares fit of the centred shape to
      the centred initial positions ``team.initial`` (x, y) — orthogonal Procrustes,
      ``Q = V Uᵀ`` from the SVD ``U Σ Vᵀ`` of ``Sᵀ P`` (S the centred shape, P the centred
      start, rows per robot). Q may include a mirror image: the formation error cannot
      tell a shape from its mirror image, and the fit then keeps each robot on the side of
      the team it starts on. So the team arrives oriented as it started. Where the fit does
      not determine Q (a team starting at one point, or a start collinear with a
      non-collinear shape's symmetry), numpy's SVD picks it; ``hybridform check`` prints
      the slots.

    Raises ``ValueError`` naming the formation when one has no target shape (the model
    rules report that as a problem of ``goal.target`` first).
    """
    n = model.team.robots
    start = np.asarray([row[:2] for row in model.team.initial], dtype=float)
    start = start - start.mean(axis=0)
    out = []
    for f in model.formations:
        s = target_shape(f, n)
        if s is None:
            raise ValueError(f"formation {f.name!r} has no target shape (give it a shape or every pair's distance)")
        s = s - s.mean(axis=0)
        u, _, vt = np.linalg.svd(s.T @ start)
        q = vt.T @ u.T
        o = s @ q.T
        o.flags.writeable = False
        out.append(o)
    return tuple(out)
