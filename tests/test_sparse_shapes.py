"""Sparse edge sets of shapes (``edges = "delaunay"`` / ``"knn:K"``), their rigidity, and
load/check of large teams.

References: hand-derived edge sets (small grids and lattices), brute force (k nearest
neighbours), dense singular values of the rigidity matrix (for the sparse route), the
Euler bound E ≤ 3N − 6 of planar triangulations.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import hybridform as hf
from hybridform.cli._program import main
from hybridform.model import geometry


def _pairs(a) -> set[tuple[int, int]]:
    return {(int(i), int(k)) for i, k in a}


def _model(n: int, formation: str, *, cols: int | None = None) -> str:
    """A valid single-integrator team of n robots on a unit grid, with one formation."""
    cols = cols or math.ceil(math.sqrt(n))
    init = ", ".join(f"[{float(m % cols)}, {-float(m // cols)}]" for m in range(n))
    return f"""
name = "big"
[team]
robots = {n}
dynamics = "single_integrator"
initial = [{init}]
[formations.f]
{formation}
"""


def _dense_rank(points, pairs, rtol=1e-9) -> int:
    s = np.linalg.svd(geometry.rigidity_matrix(points, pairs), compute_uv=False)
    return int(np.sum(s > rtol * s[0]))


# -- edge sets ---------------------------------------------------------------------
def test_delaunay_of_a_2x3_grid_is_its_sides_and_one_diagonal_per_cell():
    """Points 0 1 2 / 3 4 5 at unit spacing. Every side of the two unit squares is a
    Delaunay edge; each square is cocircular, so its triangulation takes exactly one of its
    two diagonals (which one is Qhull's choice): 7 sides + 2 diagonals = 3N − 3 − h with
    h = 6 hull points."""
    e = _pairs(geometry.shape_edges(geometry.named_shape("grid", 6), "delaunay"))
    sides = {(0, 1), (1, 2), (3, 4), (4, 5), (0, 3), (1, 4), (2, 5)}
    assert sides <= e and len(e) == 9
    assert len(e & {(0, 4), (1, 3)}) == 1 and len(e & {(1, 5), (2, 4)}) == 1


def test_delaunay_of_a_triangular_lattice_is_its_unit_triangles():
    """Rows 0 / 1 2 / 3 4 5 of the equilateral lattice: the Delaunay triangulation is unique
    (no four points cocircular), the four unit triangles (0,1,2), (1,3,4), (1,2,4), (2,4,5)."""
    e = _pairs(geometry.shape_edges(geometry.named_shape("triangle", 6), "delaunay"))
    assert e == {(0, 1), (0, 2), (1, 2), (1, 3), (1, 4), (2, 4), (2, 5), (3, 4), (4, 5)}


def test_delaunay_of_a_line_is_next_and_second_next_neighbours():
    """Collinear points have no triangulation; the documented rule is each point to the next
    two along the line (2N − 3 pairs), whatever the order of the robots in the file."""
    pts = np.array([[3.0, 0.0], [0.0, 0.0], [1.0, 0.0], [4.5, 0.0], [2.0, 0.0]])  # order along x: 1 2 4 0 3
    e = _pairs(geometry.shape_edges(pts, "delaunay"))
    assert e == {(1, 2), (2, 4), (0, 4), (0, 3), (1, 4), (0, 2), (3, 4)}
    assert len(e) == 2 * 5 - 3


def _knn_brute(p, k):
    n = len(p)
    out = set()
    for i in range(n):
        others = np.array([j for j in range(n) if j != i])
        d = np.sqrt(np.sum((p[others] - p[i]) ** 2, axis=1))
        for j in others[np.lexsort((others, d))[:k]]:
            out.add((min(i, int(j)), max(i, int(j))))
    return out


@pytest.mark.parametrize("k", [1, 3, 5])
@pytest.mark.parametrize("kind", ["random", "grid"])
def test_knn_edges_match_brute_force(kind, k):
    """Against an O(N²) brute force with the same tie rule (equal distances → lower index
    first); the grid is full of ties, random points have none. Exact set equality."""
    p = (np.random.default_rng(7).uniform(0, 10, size=(60, 2)) if kind == "random"
         else geometry.named_shape("grid", 60, 0.7))
    assert _pairs(geometry.shape_edges(p, f"knn:{k}")) == _knn_brute(p, k)


def test_edge_rules_give_all_pairs_only_when_asked():
    p = geometry.named_shape("grid", 7)
    assert len(geometry.shape_edges(p, "all")) == 21
    assert len(geometry.shape_edges(p, "knn:6")) == 21  # K = N − 1: every other robot


@pytest.mark.parametrize("bad", ["knn:0", "knn:x", "knn:", "knn:-2", "knn:1.5", "foo", "Delaunay"])
def test_parse_edge_rule_rejects(bad):
    with pytest.raises(ValueError, match="knn|edge rule"):
        geometry.parse_edge_rule(bad)


# -- rigidity ----------------------------------------------------------------------
def test_rigidity_verdicts_on_known_graphs():
    tri = geometry.rigidity(geometry.named_shape("triangle", 3), [(0, 1), (0, 2), (1, 2)])
    assert tri.rigid and tri.rank == 3
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    flex = geometry.rigidity(sq, [(0, 1), (1, 2), (2, 3), (0, 3)])
    assert not flex.rigid and flex.flexes == 1
    g = geometry.named_shape("grid", 30)
    assert geometry.rigidity(g, geometry.shape_edges(g, "delaunay")).rigid
    line = geometry.named_shape("line", 30)
    lr = geometry.rigidity(line, geometry.shape_edges(line, "delaunay"))
    # a line: rank N − 1 (the 1-D rank, the same as all pairs), never infinitesimally rigid
    assert lr.collinear and not lr.rigid and lr.rank == 29 == geometry.rigidity(line, geometry.pairwise_pairs(30)).rank


@pytest.mark.parametrize("kind, rule, how", [
    ("grid", "delaunay", "Henneberg"), ("grid", "knn:3", "pebble"), ("triangle", "knn:2", "pebble"),
    ("grid", "knn:1", "forest"), ("circle", "rigid", "Henneberg"), ("wedge", "rigid", "in line"),
])
def test_fast_rank_routes_agree_with_the_dense_rank(kind, rule, how):
    """N = 600 > DENSE_RIGIDITY_MAX takes the fast routes (Henneberg certificate, forest,
    pebble game, robots with all pairs in line); the reference is the dense SVD rank at
    the same rtol = 1e-9. An exact route gives that rank; a bound (rank_exact False)
    is at least it and then says "not rigid"."""
    n = 600
    assert geometry.DENSE_RIGIDITY_MAX < n
    p = geometry.named_shape(kind, n)
    e = geometry.shape_edges(p, rule)
    r = geometry.rigidity(p, e)
    ref = _dense_rank(p, e)
    assert how in r.method
    if r.rank_exact:
        assert r.rank == ref
    else:
        assert r.rank >= ref and not r.rigid and ref < 2 * n - 3
    assert r.rigid == (ref == 2 * n - 3)


def test_sparse_rank_equals_dense_rank():
    """A generically rigid graph with no Henneberg certificate (the "rigid" rule on a
    random cloud) takes the sparse Lanczos route; reference: the dense SVD rank."""
    n = 400
    p = np.random.default_rng(3).uniform(0.0, 20.0, size=(n, 2))
    e = geometry.shape_edges(p, "rigid")
    r = geometry.rigidity(p, e)
    assert r.method.startswith("sparse") and r.rank_exact
    assert r.rank == _dense_rank(p, e) and r.rigid


def test_sparse_route_sees_the_flexes_of_a_grid_without_diagonals():
    """A 16 × 16 grid braced only by its sides flexes (every row of squares shears): the
    dense rank says how much; the sparse route must agree."""
    p = geometry.named_shape("grid", 256)
    e = [(i, k) for i, k in geometry.shape_edges(p, "knn:4").tolist()
         if math.isclose(float(np.linalg.norm(p[i] - p[k])), 1.0)]
    r = geometry.rigidity(p, e)
    assert not r.rigid and r.flexes > 0 and r.rank == _dense_rank(p, e)


def test_line_locking():
    line = geometry.named_shape("line", 6)
    chain = [(m, m + 1) for m in range(5)]
    assert not geometry.line_is_locked(line, chain)
    assert geometry.line_is_locked(line, chain + [(0, 5)])
    assert geometry.line_is_locked(line, geometry.shape_edges(line, "delaunay"))


def test_forest_is_realised_without_a_search(monkeypatch):
    """A chain and a star: always realisable; the placement reproduces every distance to
    round-off (1e-12 relative on squared distances of order 1)."""
    import scipy.optimize

    monkeypatch.setattr(scipy.optimize, "least_squares", None)  # any search would fail loudly
    pairs = [(0, 1), (1, 2), (2, 3), (1, 4), (5, 6)]
    d = [1.0, 2.0, 0.5, 1.5, 3.0]
    r = geometry.realise(7, pairs, d)
    assert r.realisable and r.exact and r.method.startswith("a forest")
    np.testing.assert_allclose(geometry.distances_of(r.points, pairs), d, rtol=1e-12)
    assert r.residual < 1e-12


# -- model files -------------------------------------------------------------------
def test_load_of_1000_robots_on_a_delaunay_grid_is_sparse_and_quick():
    """O(N) pairs: a planar triangulation has at most 3N − 6 edges (Euler). The time bound
    is loose (1 s is the goal, measured ≈ 0.25 s; 5 s allows a loaded shared machine) and
    catches a return of the quadratic paths (6–25 s before)."""
    n = 1000
    text = _model(n, 'shape = "grid"\nspacing = 1.5\nedges = "delaunay"')
    t0 = time.perf_counter()
    m = hf.loads(text, source="big.toml")
    elapsed = time.perf_counter() - t0
    f = m.formations[0]
    assert f.edges == "delaunay" and len(f.pairs) <= 3 * n - 6 and len(f.pairs) >= 2 * n - 3
    assert _pairs(f.pairs) == _pairs(geometry.shape_edges(np.asarray(f.shape), "delaunay"))
    np.testing.assert_allclose(f.distances, geometry.distances_of(np.asarray(f.shape), f.pairs), rtol=1e-15)
    assert elapsed < 5.0


def test_check_of_1000_robots_in_a_line(capsys):
    """The case that did not finish in 5 minutes: now rank N − 1, collinear, not folding."""
    with_file = _model(1000, 'shape = "line"\nedges = "delaunay"')
    m = hf.loads(with_file, source="line.toml")
    s = hf.model.summarise(m)
    (fs,) = s.formations
    assert fs.rigidity.rank == 999 and fs.rigidity.collinear
    assert not any("can fold" in w for w in fs.warnings)
    assert f"… {len(fs.pairs) - 40:,} more" in s.text()  # the pair list is cut short (40 shown)


def test_weights_and_listed_edges_still_work_with_shapes():
    m = hf.loads(_model(4, 'shape = "grid"\nedges = [[1, 2], [2, 4], [1, 3], [3, 4], [1, 4]]\n'
                           'weights = [[1, 4, 0.5]]'), source="w.toml")
    f = m.formations[0]
    assert f.edges is None and f.weights[f.pairs.index((0, 3))] == 0.5


@pytest.mark.parametrize("value, pattern", [
    ('"knn:0"', r"formations\.f\.edges: 'knn:0': K must be at least 1.*fix: .*knn:K"),
    ('"knn:x"', r"formations\.f\.edges: 'knn:x': K must be a positive integer.*fix: "),
    ('"foo"', r"formations\.f\.edges: unknown edge rule 'foo'.*fix: .*delaunay"),
    ('"knn:9"', r"formations\.f\.edges: 'knn:9': each robot has only 4 other robots.*fix: use K ≤ 4"),
])
def test_bad_edge_values_are_one_line_errors(value, pattern, tmp_path, capsys):
    text = _model(5, f'shape = "grid"\nedges = {value}')
    with pytest.raises(hf.ModelError, match=r"^bad\.toml:\d+: " + pattern) as info:
        hf.loads(text, source="bad.toml")
    assert len(info.value.problems) == 1
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["check", str(path)]) == 2
    cap = capsys.readouterr()
    (line,) = cap.err.strip().splitlines()
    assert line.startswith(f"error: {path}:9: formations.f.edges: ") and "Traceback" not in cap.err  # line 9: edges =


def test_edges_without_a_shape_is_an_error():
    text = _model(3, 'distances = [[1, 2, 1.0], [2, 3, 1.0]]\nedges = "delaunay"')
    with pytest.raises(hf.ModelError, match=r"formations\.f\.edges: edges = 'delaunay' is only used with `shape`"
                                            r"; fix: remove `edges`"):
        hf.loads(text, source="m.toml")


def test_python_built_formation_with_a_rule_is_checked():
    pts = tuple(map(tuple, geometry.named_shape("grid", 4)))
    team = hf.Team(robots=4, initial=tuple((2.0 * x, 2.0 * y) for x, y in pts),
                   dynamics=hf.Dynamics.SINGLE_INTEGRATOR, speed=None)
    good = geometry.shape_edges(np.asarray(pts), "delaunay")
    pairs = tuple(map(tuple, good.tolist()))
    dist = tuple(geometry.distances_of(np.asarray(pts), pairs))
    ok = hf.Formation("f", pairs, dist, shape=pts, edges="delaunay")
    hf.validate(hf.Model("m", team, (ok,)))
    wrong = hf.Formation("f", pairs[:-1], dist[:-1], shape=pts, edges="delaunay")
    with pytest.raises(hf.ModelError, match=r"formations\.f\.edges: the 4 pairs are not the 5 'delaunay' edges"):
        hf.validate(hf.Model("m", team, (wrong,)))
    no_shape = hf.Formation("f", pairs, dist, edges="knn:2")
    with pytest.raises(hf.ModelError, match=r"only used with `shape`"):
        hf.validate(hf.Model("m", team, (no_shape,)))


def test_robots_sharing_a_target_point_are_found_even_when_not_paired():
    text = _model(4, 'shape = [[0, 0], [1, 0], [0, 1], [0, 0]]\nedges = [[1, 2], [2, 3]]')
    with pytest.raises(hf.ModelError, match=r"robots 1 and 4 share the point \(0\.0, 0\.0\)"):
        hf.loads(text, source="m.toml")
