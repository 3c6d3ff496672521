"""Neighbourhood types of the band claim (certification._types) and the proofs shared by type.

References: type counts are compared across sizes of the same family (a strip's count must not
grow with N) and against the edge count (a random Laman graph has almost no repeats); the
canonical form is checked against an independent relabelling of the robots (a random
permutation of the robot numbers must give the same multiset of keys).
"""

from __future__ import annotations

import numpy as np
import pytest
from cases import _model, laman, strip  # recurring test models (tests/cases.py)

from hybridform.certification import _types
from hybridform.certification._gainsets import Graph


def _graph(pos, pairs, factor=1.5, band=0.05):
    m = _model(pos, pairs, factor, band)
    return m, Graph.of(m.formation("f"), m.team.robots)


def test_strip_type_count_does_not_grow_with_n():
    counts = {}
    for n in (12, 20, 61, 200):
        _, g = _graph(*strip(n))
        te, keys = _types.edge_types(g, _types.arc_colours(g))
        counts[n] = (len(keys), max(_types.arc_colours(g)) + 1)
        assert len(te) == g.E and sorted(set(te)) == list(range(len(keys)))
    # beyond a small N the ends are far apart: two interior types plus the end types (mirror-equal)
    assert len(set(counts.values())) == 1, counts
    assert counts[200][0] <= 12, counts


def test_laman_has_nearly_one_type_per_edge():
    _, g = _graph(*laman(60, seed=3))
    _, keys = _types.edge_types(g, _types.arc_colours(g))
    assert len(keys) >= 0.9 * g.E, (len(keys), g.E)


@pytest.mark.parametrize("make", [lambda: strip(14), lambda: laman(25, seed=1)])
def test_keys_do_not_depend_on_robot_numbering(make):
    pos, pairs = make()
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(pos))  # robot r is called perm[r] in the relabelled model
    pos2 = [None] * len(pos)
    for r, p in enumerate(pos):
        pos2[perm[r]] = p
    pairs2 = sorted((min(perm[i], perm[k]), max(perm[i], perm[k])) for i, k in pairs)
    _, g1 = _graph(pos, pairs)
    _, g2 = _graph(pos2, pairs2)
    # gains: a function of the robots (not of their numbers), so the two models carry the same gains
    inv = np.argsort(perm)

    def gains(g, name):
        idx = g.index()
        gv = np.zeros(g.V)
        for (a, b), v in idx.items():
            ra, rb = name(a), name(b)
            gv[v] = 0.1 + 0.01 * ((7 * ra + 3 * rb) % 13)
        return gv
    k1 = sorted(map(repr, _types.edge_keys(g1, gains(g1, lambda a: a))))
    k2 = sorted(map(repr, _types.edge_keys(g2, gains(g2, lambda a: int(inv[a])))))
    assert k1 == k2
    # colours are numbered in order of appearance (arbitrary): the partitions must agree, as
    # type sizes, and each type's edges must map to the other model's edges of one type
    t1, t2 = _types.edge_types(g1, _types.arc_colours(g1))[0], _types.edge_types(g2, _types.arc_colours(g2))[0]
    e2 = {p: m for m, p in enumerate(g2.edges)}
    image = {}
    for e, (i, k) in enumerate(g1.edges):
        image.setdefault(t1[e], set()).add(t2[e2[(min(perm[i], perm[k]), max(perm[i], perm[k]))]])
    assert all(len(v) == 1 for v in image.values()) and len(image) == len(set(t2))


def test_keys_are_exact_a_last_bit_makes_a_new_type():
    pos, pairs = strip(14)
    m, g = _graph(pos, pairs)
    _, keys = _types.edge_types(g, _types.arc_colours(g))
    d = np.array(g.dist, float)
    d[7] = np.nextafter(d[7], 2.0)
    g2 = Graph(n=g.n, edges=g.edges, dist=d, tau=g.tau, dropped=g.dropped)
    _, keys2 = _types.edge_types(g2, _types.arc_colours(g2))
    assert len(keys2) > len(keys)
