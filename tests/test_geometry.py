"""Realisability and rigidity on examples with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybridform.model import geometry


def test_triangle_1_1_3_is_not_realisable():
    r = geometry.realise(3, [(0, 1), (0, 2), (1, 2)], [1.0, 1.0, 3.0])
    assert not r.realisable
    assert r.bad_triangles == ((0, 1, 2),)
    assert r.exact


def test_degenerate_triangle_is_realisable():
    # 1 + 1 = 2: collinear points realise it exactly (boundary of the inequality).
    r = geometry.realise(3, [(0, 1), (0, 2), (1, 2)], [1.0, 2.0, 1.0])
    assert r.realisable


def test_regular_tetrahedron_distances_are_not_planar():
    """Four robots all at distance 1 need 3-D space: the Gram matrix has rank 3."""
    pairs = geometry.pairwise_pairs(4)
    r = geometry.realise(4, pairs, [1.0] * 6)
    assert r.exact and not r.realisable
    assert r.bad_triangles == ()  # every face is a fine triangle; only the plane is wrong


@pytest.mark.parametrize("kind", geometry.NAMED_SHAPES)
@pytest.mark.parametrize("n", [3, 4, 7])
def test_named_shapes_are_realised_from_their_distances(kind, n):
    pts = geometry.named_shape(kind, n, 0.8)
    pairs = geometry.pairwise_pairs(n)
    d = geometry.distances_of(pts, pairs)
    assert d.min() > 0.0
    r = geometry.realise(n, pairs, d)
    # Gram-matrix realisation reproduces squared distances to round-off; 1e-9 relative
    # leaves ample room for eigen-decomposition error (~1e-14).
    assert r.realisable and r.residual < 1e-9


def test_named_shape_spacing():
    np.testing.assert_allclose(np.diff(geometry.named_shape("line", 4, 0.5)[:, 0]), 0.5)
    tri = geometry.named_shape("triangle", 3, 2.0)
    np.testing.assert_allclose(geometry.distances_of(tri, geometry.pairwise_pairs(3)), 2.0)
    circ = geometry.named_shape("circle", 6, 1.0)
    sides = [np.linalg.norm(circ[m] - circ[(m + 1) % 6]) for m in range(6)]
    np.testing.assert_allclose(sides, 1.0)


def test_partial_graph_realised_by_placement():
    # A square given by its four sides only: realisable (and flexible). Points that
    # reproduce every distance prove realisability, so the verdict is exact.
    pairs = [(0, 1), (1, 2), (2, 3), (0, 3)]
    r = geometry.realise(4, pairs, [1.0] * 4)
    assert r.realisable and r.exact
    np.testing.assert_allclose(geometry.distances_of(r.points, pairs), 1.0, rtol=1e-12)
    d = geometry.distances_of(r.points, pairs)
    np.testing.assert_allclose(d, 1.0, rtol=1e-6)


def test_triangle_is_rigid_and_line_is_not():
    tri = geometry.rigidity(geometry.named_shape("triangle", 3), geometry.pairwise_pairs(3))
    assert tri.rigid and tri.rank == 3 and tri.redundant == 0
    line = geometry.rigidity(geometry.named_shape("line", 3), geometry.pairwise_pairs(3))
    assert not line.rigid and line.collinear and line.rank == 2
    assert "collinear" in line.explain()


def test_square_without_diagonal_flexes():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    flex = geometry.rigidity(sq, [(0, 1), (1, 2), (2, 3), (0, 3)])
    assert not flex.rigid and flex.flexes == 1 and not flex.collinear
    braced = geometry.rigidity(sq, [(0, 1), (1, 2), (2, 3), (0, 3), (0, 2)])
    assert braced.rigid


def test_triangle_defect_matches_cayley_menger_sign():
    for a, b, c in [(1, 1, 1), (3, 4, 5), (1, 1, 3), (1, 2, 3.5)]:
        cm = (a + b + c) * (-a + b + c) * (a - b + c) * (a + b - c)  # 16·area²
        assert (geometry.triangle_defect(a, b, c) > 0) == (cm < 0 and max(a, b, c) > (a + b + c) / 2)
    assert geometry.triangle_defect(1, 1, 3) == pytest.approx(1 / 3)
    assert math.isclose(geometry.triangle_defect(3, 4, 5), 0.0)
