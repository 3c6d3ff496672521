"""Neighbourhood types of the band claim (certification._types) and the proofs shared by type.

References: type counts are compared across sizes of the same family (a strip's count must not
grow with N) and against the edge count (a random Laman graph has almost no repeats); the
canonical form is checked against an independent relabelling of the robots (a random
permutation of the robot numbers must give the same multiset of keys).
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from cases import _model, laman, strip  # recurring test models (tests/cases.py)

from hybridform.certification import _schema, _types, verify_certificate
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


# -- per-type proofs in certificate files -----------------------------------------------------
def _copies_toml(k=3, n=7, factor=1.5, band=0.1) -> str:
    """k disjoint triangulated strips of n robots (> 30 pairs: the per-type route)."""
    pos, pairs = [], []
    for c in range(k):
        p, pr = strip(n)
        pairs += [(i + len(pos), j + len(pos)) for i, j in pr]
        pos += [(x + 10.0 * c, y) for x, y in p]
    dist = [float(np.hypot(pos[i][0] - pos[j][0], pos[i][1] - pos[j][1])) for i, j in pairs]
    delta = factor * max(dist)
    init = "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in pos) + "]"
    ds = "[" + ", ".join(f"[{i + 1}, {j + 1}, {d!r}]" for (i, j), d in zip(pairs, dist)) + "]"
    return (f'name = "strips"\n[team]\nrobots = {len(pos)}\ndynamics = "single_integrator"\nradius = 0.05\n'
            f"initial = {init}\n[formations.f]\ndistances = {ds}\n[sensing]\nrange = {delta!r}\nband = {band * delta!r}\n"
            "[certify]\ngain_bounds = [0.05, 1.0]\n")


@pytest.fixture(scope="module")
def copies(tmp_path_factory):
    import hybridform
    from hybridform.certification import certify

    d = tmp_path_factory.mktemp("types")
    mpath = d / "strips.toml"
    mpath.write_text(_copies_toml())
    m = hybridform.load(mpath)
    c = certify(m, formation="f", level="band")
    cpath = d / "strips.json"
    c.write_json(cpath)
    return m, mpath, cpath, json.loads(cpath.read_text())


def _reseal(data):
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    return data


def test_copies_are_certified_by_one_proof_per_type(copies):
    m, _, _, data = copies
    ep = data["exact_proof"]
    assert data["certified"] and ep["method"] == "putinar-sos-rational-types"
    assert len(ep["edge_types"]) == 33 and len(ep["types"]) <= 6  # three copies of one strip: its types once
    assert sum(t["count"] for t in ep["types"]) == 33
    v = verify_certificate(m, data)
    assert v.agrees, v.differences


def test_an_edge_reassigned_to_a_wrong_type_is_refused(copies):
    m, _, _, data = copies
    forged = copy.deepcopy(data)
    et = forged["exact_proof"]["edge_types"]
    e = next(e for e in range(len(et)) if et[e] != et[0] and et.count(et[e]) > 1)  # keep every type referenced
    et[e] = et[0]
    for n, ty in enumerate(forged["exact_proof"]["types"]):  # restate first/count so only the type is wrong
        ty["count"] = et.count(n)
    v = verify_certificate(m, _reseal(forged))
    assert not v.agrees and any("not that of pair" in d or "refused" in d or "verdict" in d for d in v.differences)


def test_a_perturbed_type_proof_is_refused(copies):
    m, _, _, data = copies
    forged = copy.deepcopy(data)
    ty = forged["exact_proof"]["types"][0]
    b = next(n for n, blk in enumerate(ty["blocks"]) if len(blk) == 3)  # a 2x2 band block (not h = 1: not absorbed)
    blk = ty["blocks"][b]
    # its off-diagonal entry far beyond sqrt(X11 X22): indefinite. (The projection only moves entries of
    # h = 1 blocks, so this block stays indefinite; a diagonal change there would be absorbed: still a proof.)
    blk[1] = 4 * (abs(blk[0]) + abs(blk[2])) + 2 ** 36
    v = verify_certificate(m, _reseal(forged))
    assert not v.agrees and v.recomputed is not None and not v.recomputed.certified


def test_one_changed_gain_is_refused(copies):
    m, _, _, data = copies
    forged = copy.deepcopy(data)
    forged["gains"][4]["gamma"] = forged["gains"][4]["gamma"] * 0.999
    v = verify_certificate(m, _reseal(forged))
    assert not v.agrees and not v.recomputed.certified
    assert "per-type rule" in v.recomputed.reason


def test_forged_file_exits_8_on_the_command_line(copies, tmp_path):
    from hybridform.cli._program import main

    m, mpath, _, data = copies
    forged = copy.deepcopy(data)
    ty = forged["exact_proof"]["types"][0]
    blk = next(blk for blk in ty["blocks"] if len(blk) == 3)
    blk[1] = 4 * (abs(blk[0]) + abs(blk[2])) + 2 ** 36  # indefinite (see above)
    out = tmp_path / "forged.json"
    out.write_text(json.dumps(_reseal(forged)))
    assert main(["certify", "--verify", str(out), str(mpath)]) == 8


def test_per_type_proof_equals_the_per_edge_proof_on_a_12_robot_strip():
    """Reference: the proof without reuse (each edge's identity built from its own neighbours,
    the per-edge route's construction) against the type's identity, at the same gains and claim."""
    from hybridform.certification import _exact_sos
    from hybridform.certification._witness import _neighbours
    from hybridform.certification.levels._band import _mutual

    m, g = _graph(*strip(12), factor=1.5, band=0.1)
    col = _types.arc_colours(g)
    gv = np.array([0.2 + 0.06 * ((7 * c) % 10) for c in col])  # gains by the per-type rule
    delta, band = m.sensing.range, m.sensing.band
    per, keys = _types.edge_types(g, col)
    fkeys = _types.edge_keys(g, gv)
    ctx = type("C", (), {"graph": g})()

    def own(e, margin):
        S, nbs, ks = _neighbours(ctx, gv, e)
        return _exact_sos.edge_problem((float(gv[2 * e]), float(gv[2 * e + 1])), float(g.tau[e]), float(g.dist[e]),
                                       nbs, delta, band, margin, _mutual(g, ks))

    unit = {e: _exact_sos.to_float(own(e, 1.0).t) for e in range(g.E)}
    t_type = {t: _exact_sos.max_t(_types.problem_of(fkeys[per.index(t)], delta, band, None, mutual=True))
              for t in range(len(keys))}
    t_edge = {e: _exact_sos.max_t(own(e, None)) for e in range(g.E)}
    compared = 0
    for e in range(g.E):
        # one problem up to relabelling and exchanging the ends: the same optimum, to Clarabel's
        # tolerance (1e-8 relative gaps; 1e-5 leaves room for the reflected frame's rounding).
        # (Clarabel may stop short of "optimal" in one frame: that edge is then decided exactly below.)
        if t_edge[e] is not None:
            compared += 1
            assert t_edge[e] == pytest.approx(t_type[per[e]], rel=1e-5, abs=1e-7), (e, g.edges[e])
    assert compared >= g.E - 2, compared
    # the claim both must prove: 1e-3 below the smallest optimum (at these gains on a strip the
    # optimum is below 0, so this identity bounds the growth rather than certifying the band)
    best = min(t_type[t] / unit[per.index(t)] for t in t_type)
    margin = best - 1e-3 * abs(best)
    for t in t_type:
        p = _types.problem_of(fkeys[per.index(t)], delta, band, margin, mutual=True)
        ints, _ = _exact_sos.find(p)
        assert ints is not None and _exact_sos.check(p, ints)[0]
    for e in range(g.E):
        p = own(e, margin)
        ints, _ = _exact_sos.find(p)
        assert ints is not None and _exact_sos.check(p, ints)[0], g.edges[e]
        # the type's identity is this edge's in its canonical frame: the same blocks (range_i and
        # range_j exchange with the ends) and exactly the same claimed bound
        q = _types.problem_of(fkeys[e], delta, band, margin, mutual=True)
        kinds = lambda pr: sorted((b.kind[:5], len(b.basis)) for b in pr.blocks)  # noqa: E731
        assert kinds(q) == kinds(p)
        assert q.t == p.t


def test_verify_decides_an_exact_only_file_by_its_stored_proof_first(monkeypatch):
    """A file whose certificate rests on the exact proof alone (its interval_bnb check is None)
    is re-checked by deciding that proof, without re-running the branch-and-bound first."""
    import hybridform
    from hybridform.certification.levels import _band

    root = __import__("pathlib").Path(__file__).resolve().parents[1] / "reports/certify/band_certificates"
    m = hybridform.load(root / "ladder6_1.2.toml")
    data = json.loads((root / "ladder6_1.2.json").read_text())
    assert next(c["passed"] for c in data["checks"] if c["name"] == "interval_bnb") is None
    calls = []
    real = _band.prove_edge
    monkeypatch.setattr(_band, "prove_edge", lambda *a, **k: calls.append(1) or real(*a, **k))
    v = verify_certificate(m, data)
    assert v.agrees, v.differences
    # before, the fixed gains' edges were bounded (to the first one the bounds cannot prove)
    # before the stored proof was decided
    assert len(calls) == 0


def test_the_report_describes_a_per_type_proof(copies):
    from hybridform.reporting._certificate_view import _proof_rows

    _, _, _, data = copies
    size = dict(_proof_rows(data))["size"]
    assert f"{len(data['exact_proof']['types'])} identities, one per neighbourhood type, for 33 edges" in size


def test_declared_gains_by_the_rule_are_proved_per_type_and_verified(copies, tmp_path):
    """Fixed (declared) gains that follow the per-type rule: the per-type route proves them at
    the largest margin its SOS programs reach, and --verify reproduces the certificate."""
    import hybridform
    from hybridform.certification import certify

    _, mpath, _, data = copies
    # the searched certificate's gains, declared in the model (robots from 1)
    pg = "[" + ", ".join(f"[{g['robot']}, {g['neighbor']}, {g['gamma']!r}]" for g in data["gains"]) + "]"
    text = mpath.read_text().replace("[formations.f]\n", f"[formations.f]\npair_gains = {pg}\n")
    p = tmp_path / "declared.toml"
    p.write_text(text)
    m = hybridform.load(p)
    c = certify(m, formation="f", level="band")
    assert c.certified and c.exact_proof["method"] == "putinar-sos-rational-types"
    # the margin is the SOS optimum at these gains (shrunk by 1e-3): at least the searched one's, which was
    # the joint program's optimum shrunk the same way (both are solver values, so to 1e-4 relative)
    assert c.margin >= data["margin"] * (1 - 1e-4)
    v = verify_certificate(m, json.loads(json.dumps(c.to_json())))
    assert v.agrees, v.differences
