"""Rigidity verdicts against an exact rank, realisations against their distances, and the
``edges = "rigid"`` rule.

Reference: the rank of the rigidity matrix in exact rational arithmetic (python-flint's
``fmpq_mat.rank``) on frameworks with rational coordinates — random ones, and degenerate
ones placed on purpose: collinear triples, cocircular points, Laman graphs placed on a
conic. Generic rank (for the pebble game and the "rigid" rule) is the exact rank at
random integer points, which equals the generic rank unless the points hit a proper
algebraic subset (probability ≈ 0 for coordinates up to 10⁶; a miss could only lower it,
and every assertion below that uses it asks for the full rank).
"""

from __future__ import annotations

import math
from fractions import Fraction

import flint
import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

import hybridform as hf
from hybridform.model import _rigidity, geometry, summary


def exact_rank(points, pairs) -> int:
    """Rank of the rigidity matrix, rows ``p_i − p_k`` / ``p_k − p_i``, over the rationals
    (each float converted exactly)."""
    n = len(points)
    rows = []
    for i, k in pairs:
        row = [flint.fmpq(0)] * (2 * n)
        for c in range(2):
            fr = Fraction(points[i][c]) - Fraction(points[k][c])
            q = flint.fmpq(fr.numerator, fr.denominator)
            row[2 * i + c] = q
            row[2 * k + c] = -q
        rows.append(row)
    if not rows:
        return 0
    return flint.fmpq_mat(rows).rank()


def random_integer_points(n, rng, span=10**6):
    return [(float(x), float(y)) for x, y in rng.integers(-span, span, size=(n, 2))]


# -- the collinear triangle and the boundary ------------------------------------------
def test_collinear_triangle_by_distances_is_not_rigid():
    """Distances (1, 2, 1): the middle robot lies on the segment, so the triangle is flat
    and flexes (exact rank 2 < 3). It used to be called rigid because the Gram
    realisation bent it by 7.7e-9."""
    pairs = [(0, 1), (0, 2), (1, 2)]
    d = [1.0, 2.0, 1.0]
    real = geometry.realise(3, pairs, d)
    assert real.realisable
    rig = geometry.rigidity(real.points, pairs, uncertainty=geometry.realisation_uncertainty(real, d))
    flat = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]
    assert exact_rank(flat, [(0, 1), (1, 2), (0, 2)]) == 2
    assert not rig.rigid and rig.collinear


def test_collinear_triangle_in_a_model_file_is_not_rigid():
    text = """
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0, 0], [2, 1], [4, 0]]
[formations.flat]
distances = [[1, 2, 1.0], [1, 3, 2.0], [2, 3, 1.0]]
"""
    s = hf.model.summarise(hf.loads(text, source="flat.toml"))
    (fs,) = s.formations
    assert not fs.rigidity.rigid and "not infinitesimally rigid" in fs.rigidity.explain()


@pytest.mark.parametrize("eps, rigid", [
    # height of the apex ≈ √eps: 1e-10 → 1e-5, far above the error bound of the realisation
    # (max Δ · √(8 ε_float) ≈ 8e-8 on the squared distances' rounding) → rigid
    (1e-10, True), (1e-6, True),
    # height ≈ 3e-8: below what squared distances of size 4 resolve (their rounding is
    # ≈ 1e-15, i.e. a height of ≈ 3e-8): indistinguishable from flat → not rigid
    (1e-15, False), (0.0, False),
])
def test_boundary_of_the_flat_triangle(eps, rigid):
    pairs = [(0, 1), (0, 2), (1, 2)]
    d = [1.0, 2.0 - eps, 1.0]
    real = geometry.realise(3, pairs, d)
    assert real.realisable
    rig = geometry.rigidity(real.points, pairs, uncertainty=geometry.realisation_uncertainty(real, d))
    assert rig.rigid == rigid


# -- random and degenerate frameworks against the exact rank ------------------------------
def _laman(n, rng):
    """A random Laman graph by Henneberg steps: type I (a new robot joined to two) and type
    II (an edge split: the new robot joined to its ends and to a third robot)."""
    edges = {(0, 1)}
    for v in range(2, n):
        if v >= 3 and rng.random() < 0.5:
            a, b = sorted(edges)[rng.integers(len(edges))]
            edges.remove((a, b))
            c = int(rng.choice([w for w in range(v) if w not in (a, b)]))
            new = [(a, v), (b, v), (c, v)]
        else:
            a, b = rng.choice(v, size=2, replace=False)
            new = [(int(a), v), (int(b), v)]
        edges.update((min(i, k), max(i, k)) for i, k in new)
    return sorted(edges)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(min_value=3, max_value=24), seed=st.integers(min_value=0, max_value=2**31),
       extra=st.integers(min_value=0, max_value=6), span=st.sampled_from([3, 10**6]))
def test_rank_matches_exact_rank_on_random_frameworks(n, seed, extra, span):
    """Random Laman graphs plus a few extra edges, at random integer points; span 3 puts
    many points on common lines and circles (degenerate placements)."""
    rng = np.random.default_rng(seed)
    pts = random_integer_points(n, rng, span)
    if len({p for p in pts}) < n:
        return  # two robots on one point: not a formation (the rules refuse it)
    e = set(_laman(n, rng))
    for _ in range(extra):
        i, k = sorted(rng.choice(n, size=2, replace=False).tolist())
        e.add((i, k))
    e = sorted(e)
    ref = exact_rank(pts, e)
    r = geometry.rigidity(np.asarray(pts), e)
    assert r.rank == ref
    assert r.rigid == (ref == 2 * n - 3)


@pytest.mark.parametrize("n", [160, 300])
def test_fast_routes_match_exact_rank_above_the_dense_limit(n):
    """Above DENSE_RIGIDITY_MAX: Henneberg certificates (type-I graphs), the pebble game
    (graphs short of 2N − 3 independent edges), robots with all pairs in line."""
    rng = np.random.default_rng(n)
    pts = random_integer_points(n, rng)
    e1 = _laman(n, rng)
    r = geometry.rigidity(np.asarray(pts), e1)
    assert r.rigid == (exact_rank(pts, e1) == 2 * n - 3)
    # drop 5 edges: never rigid, and the reported rank is at least the exact one
    e2 = e1[5:]
    r2 = geometry.rigidity(np.asarray(pts), e2)
    ref2 = exact_rank(pts, e2)
    assert not r2.rigid and (r2.rank == ref2 if r2.rank_exact else r2.rank >= ref2)


def test_laman_graph_on_a_conic_is_flexible():
    """K(3,3) is generically rigid (9 = 2·6 − 3 edges, Laman), but on a conic it has a
    flex (Bolker–Roth). Points on the circle x² + y² = 25 with rational coordinates."""
    pts = [(3.0, 4.0), (-4.0, 3.0), (-5.0, 0.0), (4.0, -3.0), (0.0, -5.0), (5.0, 0.0)]
    e = [(a, b) for a in range(3) for b in range(3, 6)]
    assert _rigidity.pebble_game(6, e).rank == 9  # generically rigid
    ref = exact_rank(pts, e)
    assert ref == 8
    r = geometry.rigidity(np.asarray(pts), e)
    assert r.rank == ref and not r.rigid
    moved = list(pts)
    moved[0] = (3.0, 5.0)  # off the circle: rigid again
    assert exact_rank(moved, e) == 9 and geometry.rigidity(np.asarray(moved), e).rigid


def test_henneberg_step_placed_in_line_is_flexible():
    """A triangle plus a robot on the line through two of its robots, joined to those two:
    a degenerate type-I step. Exact rank 2N − 4."""
    pts = [(0.0, 0.0), (2.0, 0.0), (1.0, 3.0), (4.0, 0.0)]
    e = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3)]
    assert exact_rank(pts, e) == 4
    r = geometry.rigidity(np.asarray(pts), e)
    assert r.rank == 4 and not r.rigid


def test_cocircular_grid_points():
    """The 12 rational points of x² + y² = 25 with a triangulated fan: rigid (exact rank)."""
    pts = [(5.0, 0.0), (4.0, 3.0), (3.0, 4.0), (0.0, 5.0), (-3.0, 4.0), (-4.0, 3.0), (-5.0, 0.0),
           (-4.0, -3.0), (-3.0, -4.0), (0.0, -5.0), (3.0, -4.0), (4.0, -3.0)]
    n = len(pts)
    e = sorted({(m, m + 1) for m in range(n - 1)} | {(0, m) for m in range(2, n)})
    ref = exact_rank(pts, e)
    assert ref == 2 * n - 3
    assert geometry.rigidity(np.asarray(pts), e).rigid


# -- realisations reproduce their distances --------------------------------------------
def _strip(n, s=1.0):
    pts = np.array([((m * s) / 2.0, (m % 2) * s * math.sqrt(3) / 2.0) for m in range(n)])
    pairs = [(m, m + 1) for m in range(n - 1)] + [(m, m + 2) for m in range(n - 2)]
    return pts, sorted(pairs)


@pytest.mark.parametrize("n", [10, 1000])
def test_strip_distance_list_is_trilaterated_exactly(n, monkeypatch):
    """No search at all (least_squares disabled); every distance reproduced to 1e-9 of the
    largest (measured ≈ 1e-13: trilateration rounds once per robot)."""
    import scipy.optimize

    monkeypatch.setattr(scipy.optimize, "least_squares", None)
    pts, pairs = _strip(n)
    d = geometry.distances_of(pts, pairs)
    real = geometry.realise(n, pairs, list(d))
    assert real.realisable and real.exact and real.method.startswith("trilateration")
    np.testing.assert_allclose(geometry.distances_of(real.points, pairs), d, rtol=0, atol=1e-9 * d.max())
    rig = geometry.rigidity(real.points, pairs, uncertainty=geometry.realisation_uncertainty(real, d))
    assert rig.rigid and "Henneberg" in rig.method


def _trilateration_graph(n, rng):
    """Robots 0, 1, 2 a triangle; every later robot v joined to v − 1, v − 2, v − 3 and to
    one more earlier robot at random: from any triangle of consecutive robots, every
    position is forced by three placed neighbours, in both directions."""
    e = {(0, 1), (0, 2), (1, 2)}
    for v in range(3, n):
        e.update({(v - 1, v), (v - 2, v), (v - 3, v), (int(rng.integers(v)), v)})
    return sorted(e)


@settings(max_examples=25, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(n=st.integers(min_value=4, max_value=80), seed=st.integers(min_value=0, max_value=2**31))
def test_trilateration_graphs_are_realised_exactly(n, seed):
    """Distances of random points over a trilateration graph (each robot joined to three
    earlier ones): placed without a search, every distance met to 1e-9 of the largest
    squared distance (trilateration rounds once per robot; measured ≈ 1e-14)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 10.0, size=(n, 2))
    pairs = _trilateration_graph(n, rng)
    d = geometry.distances_of(pts, pairs)
    real = geometry.realise(n, pairs, list(d))
    assert real.realisable and real.exact and real.method.startswith("trilateration")
    got = np.sum((real.points[[i for i, _ in pairs]] - real.points[[k for _, k in pairs]]) ** 2, axis=1)
    assert np.max(np.abs(got - d ** 2)) <= 1e-9 * np.max(d ** 2)


@settings(max_examples=15, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(n=st.integers(min_value=4, max_value=30), seed=st.integers(min_value=0, max_value=2**31))
def test_verdicts_on_general_graphs_are_never_false_proofs(n, seed):
    """Random Laman graphs (type-II steps included) plus a chord, from real points: always
    realisable. Whatever the route, a "realisable" verdict comes with points meeting every
    squared distance to REALISE_RTOL, and a "not realisable" one is never called exact
    (a search can miss the realisation of such a graph: that is not a proof)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 10.0, size=(n, 2))
    pairs = sorted(set(_laman(n, rng)) | {(0, n - 1)})
    d = geometry.distances_of(pts, pairs)
    real = geometry.realise(n, pairs, list(d))
    if real.realisable:
        got = np.sum((real.points[[i for i, _ in pairs]] - real.points[[k for _, k in pairs]]) ** 2, axis=1)
        assert np.max(np.abs(got - d ** 2)) <= geometry.REALISE_RTOL * np.max(d ** 2)
    else:
        assert not real.exact and not real.bad_triangles


def test_search_starts_from_team_initial():
    """A 4-cycle plus a chord placed far from the trilateration's free choices: given the
    true points as initial, the realisation reproduces the distances."""
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0], [1.5, 5.0]])
    pairs = [(0, 1), (1, 2), (2, 3), (0, 3), (2, 4), (3, 4)]
    d = geometry.distances_of(pts, pairs)
    real = geometry.realise(5, pairs, list(d), initial=pts)
    assert real.realisable
    np.testing.assert_allclose(geometry.distances_of(real.points, pairs), d, atol=1e-6)


# -- edges = "rigid" -------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["line", "circle", "wedge", "grid", "triangle"])
@pytest.mark.parametrize("n", [40, 97])
def test_rigid_rule_is_minimally_rigid_and_local_on_shapes(kind, n):
    """2N − 3 pairs, independent: exact rank 2N − 3 at random integer points (generic).
    Local: no pair longer than 2 × the spacing (the second neighbour of a line or circle
    is at 2, a grid diagonal at √2). Where the target itself is not degenerate (circle,
    grid, triangle) the exact rank at the target is 2N − 3 too."""
    p = geometry.named_shape(kind, n)
    e = geometry.shape_edges(p, "rigid")
    assert len(e) == 2 * n - 3
    rng = np.random.default_rng(n)
    assert exact_rank(random_integer_points(n, rng), e.tolist()) == 2 * n - 3
    length = geometry.distances_of(p, e.tolist())
    assert length.max() <= 2.0 * (1 + 1e-9)
    if kind in ("circle", "grid", "triangle"):
        assert exact_rank([tuple(x) for x in p], e.tolist()) == 2 * n - 3
        assert geometry.rigidity(p, e).rigid


@pytest.mark.parametrize("seed", range(4))
def test_rigid_rule_on_random_clouds(seed):
    """Minimally rigid at the target itself (exact rank) and local: the longest pair at most
    6 × the median nearest-neighbour distance (measured ≤ 4.4 on five seeds)."""
    from scipy.spatial import cKDTree

    n = 120
    p = np.random.default_rng(seed).uniform(0.0, 10.0, size=(n, 2))
    e = geometry.shape_edges(p, "rigid")
    assert len(e) == 2 * n - 3
    assert exact_rank([tuple(x) for x in p], e.tolist()) == 2 * n - 3
    nn = cKDTree(p).query(p, k=2)[0][:, 1]
    assert geometry.distances_of(p, e.tolist()).max() <= 6.0 * np.median(nn)


def test_rigid_2_is_two_disjoint_minimally_rigid_sets():
    n = 60
    p = geometry.named_shape("grid", n)
    e = [tuple(x) for x in geometry.shape_edges(p, "rigid:2").tolist()]
    assert len(e) == len(set(e)) == 2 * (2 * n - 3)
    rng = np.random.default_rng(1)
    q = random_integer_points(n, rng)
    # remove any one edge: still generically rigid (one of the two sets is whole)
    for drop in (0, len(e) // 2, len(e) - 1):
        rest = e[:drop] + e[drop + 1:]
        assert exact_rank(q, rest) == 2 * n - 3


def test_parse_rigid_rule():
    assert geometry.parse_edge_rule("rigid") == ("rigid", 1)
    assert geometry.parse_edge_rule("rigid:3") == ("rigid", 3)
    for bad in ("rigid:0", "rigid:5", "rigid:x", "rigid:"):
        with pytest.raises(ValueError, match="K"):
            geometry.parse_edge_rule(bad)


# -- delaunay and long edges ---------------------------------------------------------
def _shape_model(n, shape, edges):
    cols = math.ceil(math.sqrt(n))
    init = ", ".join(f"[{2.0 * (m % cols)}, {-2.0 * (m // cols)}]" for m in range(n))
    return (f'[team]\nrobots = {n}\ndynamics = "single_integrator"\ninitial = [{init}]\n'
            f'[formations.f]\nshape = "{shape}"\nedges = "{edges}"\n')


def test_delaunay_on_a_circle_is_refused_with_the_fix():
    with pytest.raises(hf.errors.ModelError) as exc:
        hf.loads(_shape_model(200, "circle", "delaunay"), source="c.toml")
    (p,) = exc.value.problems
    assert p.field == "formations.f.edges" and "joins far robots" in p.message and 'edges = "rigid"' in p.fix
    hf.loads(_shape_model(200, "circle", "rigid"), source="c.toml")  # the fix works


def test_delaunay_on_a_partial_grid_keeps_only_local_edges():
    """A 1,000-robot grid has a partial last row (32 columns, 8 robots in row 32): the
    triangulation's slivers to it (up to 24 m before) are dropped; what is left is still a
    triangulated patch (rigid) with every edge ≤ DELAUNAY_LOCAL = 3 spacings (the rule's
    bound: every robot of a grid has a neighbour at 1; measured: one edge of √5, at the
    end of the partial row, the rest ≤ √2)."""
    n = 1000
    p = geometry.named_shape("grid", n)
    e = geometry.shape_edges(p, "delaunay")
    assert geometry.distances_of(p, e.tolist()).max() <= geometry.DELAUNAY_LOCAL * (1 + 1e-9)
    assert geometry.rigidity(p, e).rigid


def test_check_warns_about_long_edges():
    """A 10-robot line with its end-to-end pair: 9 m against a spacing of 1 m, (9/1)² = 81×
    stiffer than a typical pair."""
    n = 10
    rows = [f"[{m}, {m + 1}, 1.0]" for m in range(1, n)] + [f"[{m}, {m + 2}, 2.0]" for m in range(1, n - 1)]
    rows.append(f"[1, {n}, {n - 1:.1f}]")
    init = ", ".join(f"[{2.0 * m}, 0.0]" for m in range(n))
    text = (f'[team]\nrobots = {n}\ndynamics = "single_integrator"\ninitial = [{init}]\n'
            f'[formations.f]\ndistances = [{", ".join(rows)}]\n')
    s = hf.model.summarise(hf.loads(text, source="l.toml"))
    (w,) = [w for w in s.formations[0].warnings if "typical spacing" in w]
    assert "1-10: 9 m" in w and "81x stiffer" in w


def test_heartbeat_when_rigidity_is_slow(monkeypatch, capsys):
    import time as _time

    real_rigidity = geometry.rigidity

    def slow(*a, **k):
        _time.sleep(0.3)
        return real_rigidity(*a, **k)

    monkeypatch.setattr(summary, "HEARTBEAT_S", 0.05)
    monkeypatch.setattr(geometry, "rigidity", slow)
    hf.model.summarise(hf.loads(_shape_model(9, "grid", "rigid"), source="g.toml"))
    assert "still working after 0.05 s" in capsys.readouterr().err


def test_the_1000_robot_distance_list_model():
    """models/strip1000_distances.toml: realised by trilateration (no search), every given
    distance reproduced to 1e-9 of the largest, rigid by a Henneberg certificate."""
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "models" / "strip1000_distances.toml"
    m = hf.load(path)
    s = hf.model.summarise(m)
    for f, fs in zip(m.formations, s.formations, strict=True):
        assert fs.realisable and fs.realisation_method.startswith("trilateration") and fs.rigidity.rigid
        got = geometry.distances_of(fs.target, f.pairs)
        np.testing.assert_allclose(got, f.distances, rtol=0, atol=1e-9 * max(f.distances))
