"""Planar positions from a distance list: trilateration first, a sparse search only if needed.

:func:`place` realises a partial distance list the way it is usually drawn by hand: a
first pair of robots on a line, then each further robot from two already placed
neighbours (the intersection of two circles: a Henneberg type-I step, exact and O(1)),
the mirror image chosen by a third placed neighbour when there is one, else by the
orientation the robots have in ``team.initial`` (else by unfolding away from the
triangle already on that side). A robot with a single placed neighbour is put at the
given distance in the direction it has from that neighbour in ``team.initial`` (else
along the golden angle). This is linear in the number of pairs and exact for every graph
built by such steps: triangulated patches, strips, ladders, grids with diagonals, trees.

When the placement misses a given distance, :func:`search` runs
``scipy.optimize.least_squares`` on the squared-distance residuals with their analytic
sparse Jacobian (four entries a row), started from the placement and from
``team.initial``. Pairs are 0-based ``(i, k)``; distances > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Placement", "place", "search", "relative_residual"]

#: Squared quantities computed from distances carry a rounding error of a few ulps of the
#: largest square involved; a circle-intersection height² within this many ulps of 0 is 0
#: (the robot lies on the line of its two neighbours: distances (1, 2, 1) give a straight
#: line, not one bent by 1e-8).
_ULPS = 8.0 * np.finfo(float).eps

_GOLDEN = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True)
class Placement:
    """Result of :func:`place`.

    ``points`` ``(N, 2)``; ``forced`` whether every choice made was forced by the
    distances (up to one congruence per connected component: no free mirror image and no
    free direction), in which case a missed distance proves the list unrealisable;
    ``missed`` a robot whose distances could not all be met when it was placed (−1: none);
    ``steps`` how many robots were placed from two or more neighbours.
    """

    points: np.ndarray
    forced: bool
    missed: int
    steps: int


def relative_residual(points: np.ndarray, ii: np.ndarray, kk: np.ndarray, d2: np.ndarray, dmax2: float) -> float:
    """Largest ``|‖p_i − p_k‖² − Δ²| / max Δ²`` over the pairs."""
    if len(ii) == 0:
        return 0.0
    p = np.asarray(points, dtype=float)
    return float(np.max(np.abs(np.sum((p[ii] - p[kk]) ** 2, axis=1) - d2)) / dmax2)


def place(n: int, pairs, distances, *, initial=None, keep: int = 6, flips=None) -> Placement:
    """Place robots by trilateration (see the module docstring).

    Parameters
    ----------
    n : int
        Number of robots.
    pairs, distances
        The distance list, 0-based pairs.
    initial : array ``(N, 2)``, optional
        Start positions: they choose mirror images, free directions and where each
        component sits (without them: components side by side along x).
    keep : int
        How many placed neighbours of a robot are used to place it (the first ones).
    flips : numpy.random.Generator, optional
        Make every free mirror choice at random instead (for retries when the
        deterministic choices miss a distance).
    """
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for (i, k), d in zip(pairs, distances):
        adj[i].append((k, float(d)))
        adj[k].append((i, float(d)))
    init = None if initial is None else np.asarray(initial, dtype=float).reshape(-1, 2)[:, :2]
    if init is not None and (init.shape[0] != n or not np.all(np.isfinite(init))):
        init = None
    px = [0.0] * n
    py = [0.0] * n
    placed = bytearray(n)
    have: list[list[tuple[int, float]]] = [[] for _ in range(n)]  # placed neighbours (first `keep`)
    forced = True
    missed = -1
    steps = 0
    three: list[int] = []  # robots with >= 3 placed neighbours: placed first (forced)
    two: list[int] = []  # robots with 2 placed neighbours
    one: list[int] = []  # robots with 1 placed neighbour
    offset = 0.0
    mirror_free = True

    def put(v: int, x: float, y: float) -> None:
        px[v], py[v] = x, y
        placed[v] = 1
        for w, d in adj[v]:
            if not placed[w] and len(have[w]) < keep:
                have[w].append((v, d))
                m = len(have[w])
                (three if m >= 3 else two if m == 2 else one).append(w)

    def side_of(a: int, b: int, v: int) -> float:
        """+1/−1: which side of a → b robot v should go, from initial or by unfolding."""
        if init is not None:
            ax, ay = init[a]
            cr = (init[b][0] - ax) * (init[v][1] - ay) - (init[b][1] - ay) * (init[v][0] - ax)
            scale = math.hypot(init[b][0] - ax, init[b][1] - ay) * math.hypot(init[v][0] - ax, init[v][1] - ay)
            if abs(cr) > 1e-9 * scale:
                return 1.0 if cr > 0 else -1.0
        # unfold: away from a robot already placed next to both a and b
        nb_a = {w for w, _ in adj[a] if placed[w]}
        for w, _ in adj[b]:
            if placed[w] and w in nb_a and w != v:
                cr = (px[b] - px[a]) * (py[w] - py[a]) - (py[b] - py[a]) * (px[w] - px[a])
                if cr != 0.0:
                    return -1.0 if cr > 0 else 1.0
        return 1.0

    order = sorted(range(n), key=lambda v: -len(adj[v]))
    root_at = 0
    while True:
        while three or two or one:
            if three or two:
                v = three.pop() if three else two.pop()
                if placed[v]:
                    continue
                hv = have[v]
                # the two placed neighbours farthest apart (best conditioned intersection)
                best, bl = None, 0.0
                for x in range(len(hv)):
                    for y in range(x):
                        a, b = hv[x][0], hv[y][0]
                        ll = (px[a] - px[b]) ** 2 + (py[a] - py[b]) ** 2
                        if ll > bl:
                            best, bl = (x, y), ll
                if best is None:  # all placed neighbours on one point: treat as one
                    a, da = hv[0]
                    ang = _GOLDEN * v
                    put(v, px[a] + da * math.cos(ang), py[a] + da * math.sin(ang))
                    forced = False
                    continue
                (a, da), (b, db) = hv[best[0]], hv[best[1]]
                ll = math.sqrt(bl)
                ex, ey = (px[b] - px[a]) / ll, (py[b] - py[a]) / ll
                t = (da * da - db * db + bl) / (2.0 * ll)
                h2 = da * da - t * t
                if abs(h2) <= _ULPS * max(da * da, db * db, bl):
                    h2 = 0.0
                if h2 < 0.0:
                    if missed < 0:
                        missed = v
                    h2 = 0.0
                h = math.sqrt(h2)
                cands = [(px[a] + t * ex - h * ey, py[a] + t * ey + h * ex),
                         (px[a] + t * ex + h * ey, py[a] + t * ey - h * ex)]
                others = [(w, d) for m, (w, d) in enumerate(hv) if m not in best]
                errs = [sum(((cx - px[w]) ** 2 + (cy - py[w]) ** 2 - d * d) ** 2 for w, d in others)
                        for cx, cy in cands]
                scale2 = max(da, db, ll) ** 4
                if h == 0.0:
                    pick = 0
                elif others and abs(errs[0] - errs[1]) > 1e-12 * scale2:
                    pick = 0 if errs[0] < errs[1] else 1
                else:
                    # only a and b fix v (or the others lie on line ab): a free mirror image
                    s = side_of(a, b, v) if flips is None else (1.0 if flips.random() < 0.5 else -1.0)
                    pick = 0 if s > 0 else 1
                    if mirror_free:
                        mirror_free = False  # the component's one mirror image (a congruence)
                    else:
                        forced = False
                if others and min(errs) > 1e-12 * scale2 * len(others) and missed < 0:
                    missed = v
                steps += 1
                put(v, *cands[pick])
            else:
                v = one.pop()
                if placed[v] or len(have[v]) >= 2:
                    continue
                a, da = have[v][0]
                if init is not None and (init[v] != init[a]).any():
                    dx, dy = init[v] - init[a]
                    r = math.hypot(dx, dy)
                    ux, uy = dx / r, dy / r
                else:
                    ux, uy = math.cos(_GOLDEN * v), math.sin(_GOLDEN * v)
                put(v, px[a] + da * ux, py[a] + da * uy)
                forced = False
        while root_at < n and placed[order[root_at]]:
            root_at += 1
        if root_at >= n:
            break
        root = order[root_at]
        mirror_free = True
        # a new component: its first robot, then its first neighbour along the
        # direction they have in team.initial (one congruence per component is free)
        if init is not None:
            x0, y0 = float(init[root][0]), float(init[root][1])
        else:
            x0, y0 = offset, 0.0
        put(root, x0, y0)
        if adj[root]:
            # the neighbour sharing most neighbours with the root: its triangles then
            # force the most positions before any free choice
            mine = {x for x, _ in adj[root]}
            w, d = max(adj[root], key=lambda wd: sum(1 for x, _ in adj[wd[0]] if x in mine))
            if not placed[w] and len(have[w]) < 2:
                if init is not None and (init[w] != init[root]).any():
                    dx, dy = init[w] - init[root]
                    r = math.hypot(dx, dy)
                    put(w, x0 + d * dx / r, y0 + d * dy / r)
                else:
                    put(w, x0 + d, y0)
        if init is None:
            offset = max(px[v] for v in range(n) if placed[v]) + 1.0
    pts = np.column_stack([np.asarray(px), np.asarray(py)]) if n else np.zeros((0, 2))
    return Placement(pts, forced, missed, steps)


def search(n: int, ii: np.ndarray, kk: np.ndarray, d2: np.ndarray, dmax2: float, starts, *,
           max_nfev: int = 200) -> tuple[np.ndarray, float]:
    """Least squares on ``(‖p_i − p_k‖² − Δ²) / max Δ²`` from each start in turn, with the
    analytic sparse Jacobian; stops at the first start that reaches round-off. Returns the
    best points and their :func:`relative_residual`."""
    from scipy import sparse
    from scipy.optimize import least_squares

    e = len(ii)
    rows = np.repeat(np.arange(e), 4)
    cols = np.stack([2 * ii, 2 * ii + 1, 2 * kk, 2 * kk + 1], axis=1).ravel()

    def fun(z):
        p = z.reshape(n, 2)
        return (np.sum((p[ii] - p[kk]) ** 2, axis=1) - d2) / dmax2

    def jac(z):
        p = z.reshape(n, 2)
        dd = 2.0 * (p[ii] - p[kk]) / dmax2
        vals = np.concatenate([dd, -dd], axis=1).ravel()
        return sparse.csr_matrix((vals, (rows, cols)), shape=(e, 2 * n))

    best, best_res = None, math.inf
    for z0 in starts:
        z0 = np.asarray(z0, dtype=float).reshape(-1)
        sol = least_squares(fun, z0, jac=jac, method="trf", tr_solver="lsmr", x_scale="jac",
                            xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=max_nfev)
        p = sol.x.reshape(n, 2)
        res = relative_residual(p, ii, kk, d2, dmax2)
        if res < best_res:
            best, best_res = p, res
        if best_res <= 1e-12:
            break
    return best, best_res
