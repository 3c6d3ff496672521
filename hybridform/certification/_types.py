"""Neighbourhood types of the band claim: edges whose band problems are one problem.

Contract
--------
The band claim of an edge e = (i, j) (:mod:`~hybridform.certification.solvers._interval`,
:mod:`~hybridform.certification._exact_sos`) is a statement about free positions of the
robots next to e; it depends on the model only through the *neighbourhood data*

    (γ_ij, γ_ji), τ_e, Δ_e, and per neighbour k: (γ_ik, τ_ik, Δ_ik, γ_jk, τ_jk, Δ_jk)
    (absent when k is not a pair of that end), and which neighbours are pairs themselves,

and on δ and ε. Rigid motions do not enter: the frame x_i = 0, x_j = (ρ, 0) already fixes
them, and exchanging the ends (x ↦ (ρ − x_1, x_2), a reflection) states the same claim in the
other end's frame. :func:`edge_key` writes the data in a canonical form: both orientations of
the edge, the neighbours sorted by their data and, among neighbours with equal data, every
ordering (up to :data:`MAX_ORDERINGS`) tried for the least list of mutual pairs; the least
result is the key. The key *is* the problem: :func:`problem_of` builds the edge's identity
from the key alone, so two edges with equal keys have literally the same identity (in their
own frames and neighbour labelling), and one exact proof decides both. Soundness does not
rest on the canonical form being minimal (a key that is not minimal only costs reuse).

Keys are **exact**: the model's floats (distances, weights, gains) are compared as the
dyadic rationals they are, with no tolerance; two edges whose distances differ in the last
bit are different types. (A tolerance would make two different problems one type, and the
proof of one would not decide the other.)

Gains shared by type (:func:`arc_colours`): a directed gain γ_ik is a function of the
*structural* type of its pair {i, k} (the key with every present gain replaced by one
symbol) and of i's role in that type (first or second end; one role when the type is
symmetric under exchanging the ends). Any such rule is sound for the proof — the re-check
recomputes every key from the model and the file's gains — and it makes the band claims of
all edges with one gain-symbolic key (:func:`edge_types`) one claim, so one SOS program with
one constraint block per type searches the gains of the whole formation.
"""

from __future__ import annotations

import itertools
import math

from hybridform.certification import _exact_sos
from hybridform.certification.solvers._interval import Neighbour

__all__ = ["edge_key", "edge_keys", "arc_colours", "edge_types", "problem_of", "MAX_ORDERINGS", "NONE"]

#: Orderings of neighbours with equal data tried for the canonical form (beyond: the sorted
#: order as found, still sound, possibly fewer repeats).
MAX_ORDERINGS = 720
#: Marks a neighbour that is not a pair of that end (gains, weights and distances are ≥ 0).
NONE = -1.0


def _orient(graph, e, flip, label, nbr, eid):
    i, j = graph.edges[e]
    if flip:
        i, j = j, i
    ks = sorted((nbr[i] | nbr[j]) - {i, j})
    descs = []
    for k in ks:
        d = []
        for end in (i, j):
            if k in nbr[end]:
                f = eid[(min(end, k), max(end, k))]
                d += [label(end, k), float(graph.tau[f]), float(graph.dist[f])]
            else:
                d += [NONE, 0.0, 0.0]
        descs.append(tuple(d))
    adj = [(c, d) for c, d in itertools.combinations(range(len(ks)), 2)
           if (min(ks[c], ks[d]), max(ks[c], ks[d])) in eid]
    head = (tuple(sorted((label(i, j), label(j, i)))), float(graph.tau[e]), float(graph.dist[e]))
    return head, descs, adj


def _canon(descs, adj):
    """The least (neighbour data, mutual pairs) over orderings sorted by the data."""
    order = sorted(range(len(descs)), key=lambda c: descs[c])
    groups = [list(g) for _, g in itertools.groupby(order, key=lambda c: descs[c])]
    count = math.prod(math.factorial(len(g)) for g in groups)
    perms = (itertools.product(*[itertools.permutations(g) for g in groups]) if count <= MAX_ORDERINGS
             else [tuple(tuple(g) for g in groups)])
    best = None
    for choice in perms:
        seq = [c for g in choice for c in g]
        pos = {c: p for p, c in enumerate(seq)}
        mut = tuple(sorted((min(pos[c], pos[d]), max(pos[c], pos[d])) for c, d in adj))
        cand = (tuple(descs[c] for c in seq), mut)
        if best is None or cand < best:
            best = cand
    return best


def _keys2(graph, e, label, nbr, eid):
    out = []
    for flip in (False, True):
        head, descs, adj = _orient(graph, e, flip, label, nbr, eid)
        out.append(head + _canon(descs, adj))
    return out


def edge_key(graph, e, label, *, _nbr=None, _eid=None) -> tuple:
    """Canonical neighbourhood data of edge ``e`` (see the module docstring).

    ``label(a, b)`` gives the directed gain γ_ab (a float) or its symbol (an int ≥ 0)."""
    nbr = graph.neighbours() if _nbr is None else _nbr
    eid = {p: m for m, p in enumerate(graph.edges)} if _eid is None else _eid
    return min(_keys2(graph, e, label, nbr, eid))


def edge_keys(graph, gvec) -> list[tuple]:
    """Every edge's key at the float gains ``gvec`` (V,)."""
    idx = graph.index()
    nbr, eid = graph.neighbours(), {p: m for m, p in enumerate(graph.edges)}
    lab = lambda a, b: float(gvec[idx[(a, b)]])  # noqa: E731
    return [edge_key(graph, e, lab, _nbr=nbr, _eid=eid) for e in range(graph.E)]


def arc_colours(graph) -> list[int]:
    """Per directed gain variable v (V,): its colour, numbered in order of first appearance.

    The colour of γ_ik is (structural type of the pair {i, k}, role of i in it)."""
    idx = graph.index()
    nbr, eid = graph.neighbours(), {p: m for m, p in enumerate(graph.edges)}
    struct = lambda a, b: 0  # noqa: E731  (every present gain one symbol)
    colour_of: dict = {}
    out = [0] * graph.V
    for e, (i, k) in enumerate(graph.edges):
        k0, k1 = _keys2(graph, e, struct, nbr, eid)
        key = min(k0, k1)
        roles = (0, 0) if k0 == k1 else ((0, 1) if k0 < k1 else (1, 0))  # role of i, role of k
        for (a, b), role in (((i, k), roles[0]), ((k, i), roles[1])):
            out[idx[(a, b)]] = colour_of.setdefault((key, role), len(colour_of))
    return out


def edge_types(graph, colours) -> tuple[list[int], list[tuple]]:
    """Edges grouped by their key with gains as colours: ``(type per edge, key per type)``,
    types numbered in order of first appearance."""
    idx = graph.index()
    nbr, eid = graph.neighbours(), {p: m for m, p in enumerate(graph.edges)}
    lab = lambda a, b: int(colours[idx[(a, b)]])  # noqa: E731
    ids: dict = {}
    per_edge = []
    for e in range(graph.E):
        key = edge_key(graph, e, lab, _nbr=nbr, _eid=eid)
        per_edge.append(ids.setdefault(key, len(ids)))
    return per_edge, list(ids)


def problem_of(key, delta: float, band: float, margin, *, mutual: bool):
    """The exact identity (:func:`~hybridform.certification._exact_sos.edge_problem`) of every
    edge with float-gain key ``key``; ``mutual``: with the neighbours' mutual-range blocks."""
    (g1, g2), tau, dist, descs, mut = key
    nbs = []
    for gi, ti, di, gj, tj, dj in descs:
        kw = {}
        if gi != NONE:
            kw.update(gi=gi, ti=ti, di=di)
        if gj != NONE:
            kw.update(gj=gj, tj=tj, dj=dj)
        nbs.append(Neighbour(**kw))
    return _exact_sos.edge_problem((g1, g2), tau, dist, nbs, delta, band, margin, mut if mutual else ())
