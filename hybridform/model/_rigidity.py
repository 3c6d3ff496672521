"""Combinatorial rigidity: the (2, 3) pebble game, Henneberg certificates, rigid edge sets.

Three tools that decide most rigidity questions of a formation without a numerical rank:

* :func:`pebble_game` — the Jacobs–Hendrickson pebble game (in Lee and Streinu's form,
  "Pebble game algorithms and sparse graphs", 2008) for the (2, 3)-sparsity matroid:
  which edges are independent for *generic* positions, hence the generic rank of the
  rigidity matrix. An upper bound on the rank at any particular positions.
* :func:`henneberg_certificate` — a proof that a framework *at its given points* is
  infinitesimally rigid: an order in which every robot after the first two is attached to
  two already placed robots that are not in line with it (a Henneberg type-I step). Each
  such step adds two rows to the rigidity matrix that are independent of everything
  before (they are the only rows touching the new robot's two columns, and they are not
  parallel), so the rank grows by exactly 2 each step and ends at 2N − 3. Triangulated
  patches, strips, Delaunay triangulations and trilaterated distance lists all have one.
* :func:`rigid_edges` — the ``edges = "rigid"`` rule: the shortest pairs first, each kept
  when the pebble game says it adds to the rank, until 2N − 3 (a minimally rigid graph of
  short edges), then K − 1 further edge-disjoint rounds on request.

Pure Python over adjacency lists (each robot has out-degree at most 2 in the pebble
game's orientation); numpy for the geometry. Pairs are 0-based ``(i, k)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PebbleResult", "pebble_game", "henneberg_certificate", "lined_robots", "rigid_edges", "MAX_RIGID_FOLD",
           "count_zero_singular_values"]

#: Most edge-disjoint minimally rigid rounds ``edges = "rigid:K"`` may ask for: each round
#: is 2N − 3 edges, and K rounds need every robot to have at least 2K near neighbours.
MAX_RIGID_FOLD = 4

#: The sparse route's candidates for zero singular values: eigenvalues of ``RᵀR`` (or
#: ``RRᵀ``) below ``SPARSE_CANDIDATE_RTOL · λ_max``, i.e. σ below ≈ 1e-5 σ_max. Lanczos on
#: the squared matrix resolves eigenvalues to ≈ 1e-15 λ_max only, far too coarse for the
#: 1e-9 threshold on σ itself, so each candidate's σ is then measured as ‖R v‖ on its
#: eigenvector (accurate to ≈ 1e-15 σ_max) and the same ``rtol`` as the dense route decides.
SPARSE_CANDIDATE_RTOL = 1e-10

#: The sparse route counts zero eigenvalues in blocks; past this many it stops and
#: reports an upper bound on the rank (the verdict "not rigid" is still a proof then).
SPARSE_NULLITY_MAX = 256


@dataclass(frozen=True)
class PebbleResult:
    """Outcome of :func:`pebble_game`.

    ``independent`` a boolean mask over the input edges (True: kept, independent of the
    edges kept before it); ``rank`` the generic rank of the rigidity matrix of the edges
    examined (the number kept); ``examined`` how many edges were looked at (all, unless
    the game stopped at ``stop_at``).
    """

    independent: np.ndarray
    rank: int
    examined: int


def pebble_game(n: int, edges, *, stop_at: int | None = None) -> PebbleResult:
    """The (2, 3) pebble game over ``edges`` in their order.

    Every robot starts with two pebbles; an edge ``(u, v)`` is independent when four
    pebbles can be gathered on u and v (by reversing directed paths to free pebbles), and
    is then directed u → v, using one of u's pebbles. When the fourth pebble cannot be
    found, the robots reachable from u and v form a rigid block (Lee and Streinu, Lemma 9);
    blocks are remembered, so a later edge inside a known block is rejected without a
    search. Rigidity only grows as edges are added, so a remembered block stays rigid.

    Parameters
    ----------
    n : int
        Number of robots.
    edges : sequence of (int, int)
        Pairs in the order they are offered.
    stop_at : int, optional
        Stop once this many edges are kept (e.g. 2N − 3: nothing can be added after).
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    pebbles = [2] * n
    out: list[list[int]] = [[] for _ in range(n)]
    block = [-1] * n
    nblocks = 0
    kept_nb: list[list[int]] = [[] for _ in range(n)]  # neighbours over kept edges
    keep = np.zeros(len(e), dtype=bool)
    rank = 0
    stamp = [0] * n
    visit_id = 0
    examined = 0

    def find(x: int, u: int, v: int) -> bool:
        """Move a free pebble (not u's or v's) onto x along a reversed path; True if found.

        Breadth-first, so the path reversed is a shortest one: a depth-first search finds
        far pebbles first and reverses paths of length O(N) along a chain or a strip."""
        nonlocal visit_id
        visit_id += 1
        stamp[x] = visit_id
        parent = {x: -1}
        queue = [x]
        head = 0
        while head < len(queue):
            a = queue[head]
            head += 1
            for b in out[a]:
                if stamp[b] == visit_id:
                    continue
                stamp[b] = visit_id
                parent[b] = a
                if pebbles[b] > 0 and b != u and b != v:
                    # reverse the path x → … → a → b: each edge a → b becomes b → a
                    pebbles[b] -= 1
                    while parent[b] != -1:
                        a = parent[b]
                        out[a].remove(b)
                        out[b].append(a)
                        b = a
                    pebbles[x] += 1
                    return True
                queue.append(b)
        return False

    def reach(u: int, v: int) -> list[int]:
        nonlocal visit_id
        visit_id += 1
        seen = [u, v]
        stamp[u] = stamp[v] = visit_id
        stack = [u, v]
        while stack:
            a = stack.pop()
            for b in out[a]:
                if stamp[b] != visit_id:
                    stamp[b] = visit_id
                    seen.append(b)
                    stack.append(b)
        return seen

    for idx in range(len(e)):
        if stop_at is not None and rank >= stop_at:
            break
        examined += 1
        u, v = int(e[idx, 0]), int(e[idx, 1])
        if u == v or (block[u] >= 0 and block[u] == block[v]):
            continue
        while pebbles[u] < 2 and find(u, u, v):
            pass
        while pebbles[v] < 2 and find(v, u, v):
            pass
        if pebbles[u] + pebbles[v] == 4:
            pebbles[u] -= 1
            out[u].append(v)
            keep[idx] = True
            rank += 1
            # A robot joined to a rigid block by two kept edges is rigid with it (a
            # Henneberg step): grow the block, so edges closing cells around it are
            # rejected without a search.
            for a, b in ((u, v), (v, u)):
                if block[a] >= 0 and block[b] != block[a]:
                    if any(block[w] == block[a] for w in kept_nb[b] if w != a):
                        block[b] = block[a]
            kept_nb[u].append(v)
            kept_nb[v].append(u)
        else:
            members = reach(u, v)
            for w in members:
                block[w] = nblocks
            # and every robot held to the block by two kept edges, transitively: the
            # block then covers a whole triangulated strip at once, instead of one
            # search per edge that closes a cell of it
            grow = list(members)
            while grow:
                a = grow.pop()
                for b in kept_nb[a]:
                    if block[b] != nblocks and sum(1 for w in kept_nb[b] if block[w] == nblocks) >= 2:
                        block[b] = nblocks
                        grow.append(b)
            nblocks += 1
    return PebbleResult(keep, rank, examined)


def henneberg_certificate(points: np.ndarray, pairs, *, sin_tol: float) -> tuple[bool, int]:
    """Whether ``(points, pairs)`` is infinitesimally rigid by a Henneberg type-I order.

    Greedy: start from the longest-degree robot and a neighbour, then repeatedly attach a
    robot that has two placed neighbours a, b with ``|sin ∠(a − v, b − v)| > sin_tol``.
    Attaching only ever adds candidates, so the greedy order reaches every robot that any
    such order from that start reaches. Returns ``(certified, reached)``: certified is True
    when every robot was reached (a proof of rank 2N − 3; see the module docstring);
    False says nothing (the framework may still be rigid, by other means).

    ``sin_tol`` is the smallest sine that counts as "not in line": it must exceed the
    positions' own uncertainty relative to the edge lengths (1e-9 for given points, the
    realisation error for points realised from distances).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    e = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if n <= 1:
        return True, n
    if len(e) < 2 * n - 3:
        return False, 0
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, k in e.tolist():
        adj[i].append(k)
        adj[k].append(i)
    start = max(range(n), key=lambda v: len(adj[v]))
    if not adj[start]:
        return False, 0
    second = adj[start][0]
    if np.allclose(p[start], p[second], rtol=0.0, atol=0.0):
        return False, 0
    placed = bytearray(n)
    placed[start] = placed[second] = 1
    # for each robot, its placed neighbours so far (only the first few are kept: enough to
    # find a non-degenerate pair without quadratic work on dense graphs)
    have: list[list[int]] = [[] for _ in range(n)]
    queue = []
    for v in (start, second):
        for w in adj[v]:
            if not placed[w]:
                have[w].append(v)
                if len(have[w]) == 2:
                    queue.append(w)
    reached = 2
    head = 0
    keep_max = 6
    while head < len(queue):
        v = queue[head]
        head += 1
        if placed[v]:
            continue
        hv = have[v]
        ok = False
        for x in range(len(hv)):
            da = p[hv[x]] - p[v]
            la = math.hypot(da[0], da[1])
            for y in range(x):
                db = p[hv[y]] - p[v]
                lb = math.hypot(db[0], db[1])
                if la > 0 and lb > 0 and abs(da[0] * db[1] - da[1] * db[0]) > sin_tol * la * lb:
                    ok = True
                    break
            if ok:
                break
        if not ok:
            continue  # re-queued when it gains another placed neighbour
        placed[v] = 1
        reached += 1
        for w in adj[v]:
            if not placed[w] and len(have[w]) < keep_max:
                have[w].append(v)
                if len(have[w]) >= 2:
                    queue.append(w)
    return reached == n, reached


def lined_robots(points: np.ndarray, pairs, *, sin_tol: float) -> int:
    """How many robots have all their pairs along one line through them (|sin| of every
    angle between their edge directions at most ``sin_tol``; no pair, or one, included).

    Each such robot can move across that line alone, keeping every distance to first
    order: a flex supported on that robot only. Flexes on different robots are linearly
    independent, and independent of the 3 trivial motions while two other robots (at
    different points) stay fixed, so the rank of the rigidity matrix is at most
    2N − 3 − (this count) when at most N − 2 robots are counted. O(E).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    e = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(e) == 0:
        return n
    d = p[e[:, 1]] - p[e[:, 0]]
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(length > 0, length, 1.0)[:, None]
    ends = np.concatenate([e[:, 0], e[:, 1]])
    dirs = np.concatenate([u, u])  # a line's direction: the sign does not matter
    ref = np.zeros((n, 2))
    order = np.argsort(ends, kind="stable")
    first = order[np.concatenate(([True], ends[order][1:] != ends[order][:-1]))]
    ref[ends[first]] = dirs[first]
    cross = np.abs(dirs[:, 0] * ref[ends, 1] - dirs[:, 1] * ref[ends, 0])
    worst = np.zeros(n)
    np.maximum.at(worst, ends, cross)
    return int(np.sum(worst <= sin_tol))


def _walk_order(n: int, edges: np.ndarray) -> np.ndarray:
    """Each robot's place in a depth-first walk over ``edges`` (components one after the
    other, each from its lowest robot)."""
    adj: list[list[int]] = [[] for _ in range(n)]
    for i, k in edges.tolist():
        adj[i].append(k)
        adj[k].append(i)
    rank = np.full(n, -1, dtype=np.int64)
    count = 0
    for root in range(n):
        if rank[root] >= 0:
            continue
        stack = [root]
        while stack:
            v = stack.pop()
            if rank[v] >= 0:
                continue
            rank[v] = count
            count += 1
            stack.extend(w for w in reversed(adj[v]) if rank[w] < 0)
    return rank


def rigid_edges(points: np.ndarray, fold: int = 1) -> np.ndarray:
    """The ``edges = "rigid"`` (``fold = 1``) or ``"rigid:K"`` (``fold = K``) rule.

    Candidate pairs are each robot's nearest neighbours (the 4K + 4 nearest, more when
    that is not enough), offered shortest first (ties by robot indices). Round 1 keeps
    each pair the pebble game finds independent of those kept before, until 2N − 3: a
    generically minimally rigid graph of the shortest pairs that make one. Each further
    round does the same on the candidates not yet used, so ``"rigid:K"`` is K
    edge-disjoint minimally rigid graphs: losing any K − 1 edges leaves one of them whole,
    and the formation generically rigid.

    Returns pairs ``(E, 2)``, ``i < k``, sorted lexicographically.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n = p.shape[0]
    if n <= 3:
        ii, jj = np.triu_indices(n, 1)
        return np.stack([ii, jj], axis=1).astype(np.int64)
    need = 2 * n - 3
    kk = min(n - 1, 4 * fold + 4)
    tree = cKDTree(p)
    while True:
        _, nb = tree.query(p, k=kk + 1)
        heads = np.repeat(np.arange(n), kk)
        tails = nb[:, 1:].ravel()
        lo, hi = np.minimum(heads, tails), np.maximum(heads, tails)
        key = np.unique(lo.astype(np.int64) * n + hi)
        cand = np.stack([key // n, key % n], axis=1)
        length = np.sqrt(np.sum((p[cand[:, 0]] - p[cand[:, 1]]) ** 2, axis=1))
        # Lengths equal to 9 significant digits are ties (a lattice's equal edges differ by
        # rounding only), broken by a depth-first walk over the candidates from robot 0:
        # an edge is offered when the walk has reached both its robots. The walk follows
        # one part of the formation to its end before the next (one arm of a wedge, then
        # the other), so the pebble game grows one front and its searches stay short;
        # offering ties in index order alternates between a wedge's two arms and makes
        # every search cross the formation.
        scale = float(np.max(length)) if len(length) else 1.0
        length = np.round(length / scale, 9)
        rank = _walk_order(n, cand)
        late = np.maximum(rank[cand[:, 0]], rank[cand[:, 1]])
        cand = cand[np.lexsort((cand[:, 1], cand[:, 0], late, length))]
        chosen = []
        rest = cand
        ok = True
        for _ in range(fold):
            res = pebble_game(n, rest, stop_at=need)
            if res.rank < need:
                ok = False
                break
            chosen.append(rest[res.independent])
            rest = rest[~res.independent]
        if ok or kk >= n - 1:
            break
        kk = min(n - 1, 2 * kk)
    out = np.concatenate(chosen) if chosen else np.zeros((0, 2), dtype=np.int64)
    out = out[np.lexsort((out[:, 1], out[:, 0]))]
    return out.astype(np.int64)


def count_zero_singular_values(r, a, rtol: float, floor: float = 0.0,
                                 enough: int | None = None) -> tuple[int, bool, str]:
    """How many singular values of ``r`` are ``≤ max(rtol · σ_max, floor)``, with ``a = rᵀr``
    sparse, whether that count is exact (False: at least that many — past
    :data:`SPARSE_NULLITY_MAX`, or past ``enough`` when the caller only needs to know that
    there are more than ``enough``), and how the candidates were found."""
    from scipy.sparse.linalg import eigsh

    dim = a.shape[0]
    rng = np.random.default_rng(0)  # fixed start vectors: the same verdict every run
    if a.nnz == 0:
        return dim, True, "no entries"
    dense = dim <= 400 or a.nnz > 0.05 * dim * dim
    if dense:
        # small or nearly dense (e.g. all pairs of 1,000 robots): dense eigenvalues, then
        # σ re-measured on the eigenvectors as below
        w, v = np.linalg.eigh(a.toarray())
        lam = float(w[-1])
    else:
        lam = float(eigsh(a, k=1, which="LA", return_eigenvectors=False, v0=rng.standard_normal(dim))[0])
        # Shift a little below 0 so A + sI is non-singular; the eigenvalues nearest −s are
        # the smallest. s = 1e-6 λ keeps the factorisation's condition number ≈ 1e6.
        k = 8
        while True:
            k = min(k, dim - 1)
            w, v = eigsh(a, k=k, sigma=-1e-6 * lam, which="LM", v0=rng.standard_normal(dim))
            found = int(np.sum(w <= SPARSE_CANDIDATE_RTOL * lam))
            if found < k or k >= min(SPARSE_NULLITY_MAX, dim - 1):
                break
            if enough is not None and found > enough:
                # more zero candidates than the rigid case has: their σ decide below, and
                # the count stays a lower bound (a degenerate target can have ~N flexes,
                # and counting them all costs minutes)
                sub = w <= SPARSE_CANDIDATE_RTOL * lam
                basis, _ = np.linalg.qr(v[:, sub])
                sig = np.linalg.svd(np.asarray(r @ basis), compute_uv=False)
                zeros = int(np.sum(sig <= max(rtol * math.sqrt(lam), floor)))
                if zeros > enough:
                    return zeros, False, "shift-invert Lanczos (stopped once the flexes were certain)"
            k *= 2
    cand = w <= SPARSE_CANDIDATE_RTOL * lam
    how = "dense eigenvalues" if dense else "shift-invert Lanczos"
    if not np.any(cand):
        return 0, True, how
    basis, _ = np.linalg.qr(v[:, cand])
    sig = np.linalg.svd(np.asarray(r @ basis), compute_uv=False)
    zeros = int(np.sum(sig <= max(rtol * math.sqrt(lam), floor)))
    exact = dense or int(np.sum(cand)) < min(SPARSE_NULLITY_MAX, dim - 1)
    return zeros, bool(exact or zeros < int(np.sum(cand))), how
