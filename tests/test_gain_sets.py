"""Certified gain sets checked from first principles, and the file form refused when widened.

Reference for every set: the exact temporal difference dW_e/dt = ∂W_e/∂x_i·ẋ_i + ∂W_e/∂x_j·ẋ_j with
W_ik = 2τ(ρ² − Δ²)², ∂W_ik/∂x_i = 8τ(ρ² − Δ²)(x_i − x_k) and ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i over the
formation's pairs in range, written here in numpy from those definitions (not through the
certifier). It is linear in γ at fixed positions, so at each sampled configuration the worst
gain vector of the box is the corner with each gain at its upper bound where its coefficient
is positive and at its lower bound otherwise; the tests also enumerate every corner explicitly
(small formations) and draw random interior gains. Adversarial positions: dense random samples
with the edge in the band and every pair in range, the worst refined by SLSQP; only feasible
points count.
"""

from __future__ import annotations

import copy
import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

import hybridform as hf
from hybridform.certification import _schema
from hybridform.errors import CertificationError

ROOT = Path(__file__).resolve().parents[1]
CHAIN = ROOT / "models" / "chain3_limited_range.toml"
TRIANGLE = ROOT / "models" / "triangle_limited_range.toml"
STRIP6 = ROOT / "reports" / "certify" / "band_certificates" / "strip6_1.5.toml"


# -- first principles ----------------------------------------------------------------------
def _setup(model, formation):
    f = model.formation(formation)
    pairs = [p for p, w in zip(f.pairs, f.weights) if w > 0]
    dist = {p: d for p, d, w in zip(f.pairs, f.distances, f.weights) if w > 0}
    tau = {p: w for p, w in zip(f.pairs, f.weights) if w > 0}
    return pairs, dist, tau


def _h(x, a, b, dist, tau):
    """∂W_ab/∂x_a at configurations x (S, N, 2)."""
    p = (min(a, b), max(a, b))
    d = x[:, a] - x[:, b]
    return 8.0 * tau[p] * (np.sum(d * d, axis=1) - dist[p] ** 2)[:, None] * d


def _coefficients(x, e, pairs, dist, tau, delta):
    """dW_e/dt = Σ_(r,k) c_rk γ_rk at x (S, N, 2): dict (r, k) → c (S,), and ‖∂W_e/∂x_i‖ (S,)."""
    i, j = e
    ge = _h(x, i, j, dist, tau)
    out = {}
    for r, sign in ((i, 1.0), (j, -1.0)):  # ∂W_e/∂x_j = −g_e
        for p in pairs:
            if r not in p:
                continue
            k = p[1] if p[0] == r else p[0]
            inr = np.linalg.norm(x[:, r] - x[:, k], axis=1) <= delta
            out[(r, k)] = -sign * np.sum(ge * _h(x, r, k, dist, tau), axis=1) * inr
    return out, np.linalg.norm(ge, axis=1)


def _a(e, dist, tau, delta, band):
    lo = delta - band
    return 8.0 * tau[e] * (lo * lo - dist[e] ** 2) * lo


def _feasible(x, e, pairs, delta, band):
    rho = np.linalg.norm(x[:, e[0]] - x[:, e[1]], axis=1)
    ok = (rho >= delta - band) & (rho <= delta)
    for p in pairs:
        ok &= np.linalg.norm(x[:, p[0]] - x[:, p[1]], axis=1) <= delta
    return ok


def _samples(rng, n, e, pairs, delta, band, count):
    """Configurations with edge e in the band and every pair in range: x_i = 0, x_j = (ρ, 0),
    then robot by robot (breadth first) uniformly in the disk of a placed partner, kept when
    within δ of every placed partner."""
    i, j = e
    x = np.zeros((count, n, 2))
    x[:, j, 0] = rng.uniform(delta - band, delta, count)
    placed = {i, j}
    adj = {r: {p[1] if p[0] == r else p[0] for p in pairs if r in p} for r in range(n)}
    while len(placed) < n:
        r = next(r for r in range(n) if r not in placed and adj[r] & placed)
        part = sorted(adj[r] & placed)
        todo = np.arange(x.shape[0])
        for _ in range(200):
            ang = rng.uniform(0, 2 * np.pi, todo.size)
            rad = delta * np.sqrt(rng.uniform(0, 1, todo.size))
            cand = x[todo, part[0]] + np.c_[rad * np.cos(ang), rad * np.sin(ang)]
            ok = np.ones(todo.size, bool)
            for k in part[1:]:
                ok &= np.linalg.norm(cand - x[todo, k], axis=1) <= delta
            x[todo[ok], r] = cand[ok]
            todo = todo[~ok]
            if todo.size == 0:
                break
        x = np.delete(x, todo, axis=0)
        placed.add(r)
    return x


def _worst_ratio(x, e, pairs, dist, tau, delta, band, lower, upper, gains=None):
    """max over the box (or at ``gains``) of dW_e/dt / (a_e ‖g_e‖), per configuration."""
    c, gn = _coefficients(x, e, pairs, dist, tau, delta)
    v = np.zeros(x.shape[0])
    for key, cv in c.items():
        if gains is not None:
            v += cv * gains[key]
        else:
            v += np.where(cv > 0, upper[key], lower[key]) * cv
    return v / (_a(e, dist, tau, delta, band) * gn)


def _refine(x0, e, pairs, dist, tau, delta, band, lower, upper):
    """SLSQP from x0 maximising the box's worst ratio; the feasible result (or x0)."""
    n = x0.shape[0]

    def f(z):
        return -_worst_ratio(z.reshape(1, n, 2), e, pairs, dist, tau, delta, band, lower, upper)[0]

    def gap(z):
        xx = z.reshape(n, 2)
        rho = np.linalg.norm(xx[e[0]] - xx[e[1]])
        out = [rho - (delta - band), delta - rho]
        out += [delta - np.linalg.norm(xx[p[0]] - xx[p[1]]) for p in pairs]
        return np.array(out)

    res = minimize(f, x0.ravel(), method="SLSQP", constraints=[{"type": "ineq", "fun": gap}],
                   options={"maxiter": 200, "ftol": 1e-12})
    z = res.x.reshape(1, n, 2)
    return z if _feasible(z, e, pairs, delta, band)[0] else x0[None]


def _box(cert):
    gs = cert.gain_set
    lower = {(i - 1, k - 1): v for i, k, v in gs["lower"]}
    upper = {(i - 1, k - 1): v for i, k, v in gs["upper"]}
    return lower, upper, gs["margin"]


def _adversarial_max(model, formation, cert, rng, count=40_000, refine=4):
    """max over edges, sampled configurations (refined) of the box's worst ratio, and per edge the worst point."""
    pairs, dist, tau = _setup(model, formation)
    delta, band = model.sensing.range, model.sensing.band
    lower, upper, _ = _box(cert)
    worst, pts = -np.inf, {}
    for e in pairs:
        x = _samples(rng, model.team.robots, e, pairs, delta, band, count)
        q = _worst_ratio(x, e, pairs, dist, tau, delta, band, lower, upper)
        top = np.argsort(q)[-refine:]
        best = (q.max(), x[int(np.argmax(q))])
        for t in top:
            z = _refine(x[t], e, pairs, dist, tau, delta, band, lower, upper)
            qz = _worst_ratio(z, e, pairs, dist, tau, delta, band, lower, upper)[0]
            if qz > best[0]:
                best = (qz, z[0])
        pts[e] = best[1]
        worst = max(worst, best[0])
    return worst, pts


# -- the band box --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def chain_cert():
    model = hf.load(CHAIN)
    return model, hf.certify(model, formation="chain", level="band", gain_set=True, exact=False, sos=False)


@pytest.fixture(scope="module")
def triangle_cert():
    model = hf.load(TRIANGLE)
    return model, hf.certify(model, formation="triangle", level="band", gain_set=True, exact=False, sos=False)


def test_chain_band_box_holds_at_adversarial_positions_and_is_tight(chain_cert):
    model, cert = chain_cert
    assert cert.certified and cert.gain_set is not None and cert.gain_set["kind"] == "box"
    m = cert.gain_set["margin"]
    assert m > 0.4 * cert.margin  # half the point margin (KEEP), not a vacuous set
    worst, _ = _adversarial_max(model, "chain", cert, np.random.default_rng(1))
    # claim: dW_e/dt <= -m a_e |g_e| for every gain in the box; evaluation error of the
    # ratio ~1e-13 relative, so 1e-9 absolute on values of order 1 is far above it
    assert worst <= -m + 1e-9
    # the chain is a tree: the closed-form bounds are exact there, so the worst case over the box
    # and the band is attained (at the band's lower end, neighbour at the bound's maximiser):
    # the sampled + refined maximum comes within 2 % of -m (the set is as large as the claim allows)
    assert worst >= -m - 0.02 * m


def test_chain_band_box_every_corner_and_interior_gains(chain_cert):
    model, cert = chain_cert
    pairs, dist, tau = _setup(model, "chain")
    delta, band = model.sensing.range, model.sensing.band
    lower, upper, m = _box(cert)
    keys = sorted(lower)
    rng = np.random.default_rng(2)
    corners = [dict(zip(keys, c)) for c in itertools.product(*[(lower[k], upper[k]) for k in keys])]
    assert len(corners) == 2 ** 4
    interior = [{k: rng.uniform(lower[k], upper[k]) for k in keys} for _ in range(10)]
    for e in pairs:
        x = _samples(rng, 3, e, pairs, delta, band, 20_000)
        for gains in corners + interior:
            q = _worst_ratio(x, e, pairs, dist, tau, delta, band, lower, upper, gains=gains)
            assert q.max() <= -m + 1e-9  # as above


def test_triangle_band_box_every_corner_at_adversarial_positions(triangle_cert):
    model, cert = triangle_cert
    pairs, dist, tau = _setup(model, "triangle")
    delta, band = model.sensing.range, model.sensing.band
    assert cert.certified and cert.gain_set is not None
    lower, upper, m = _box(cert)
    worst, pts = _adversarial_max(model, "triangle", cert, np.random.default_rng(3))
    assert worst <= -m + 1e-9  # tolerance as in the chain test
    keys = sorted(lower)
    corners = [dict(zip(keys, c)) for c in itertools.product(*[(lower[k], upper[k]) for k in keys])]
    assert len(corners) == 2 ** 6
    rng = np.random.default_rng(4)
    for e in pairs:
        x = np.concatenate([_samples(rng, 3, e, pairs, delta, band, 5_000), pts[e][None]])
        for gains in corners:
            assert _worst_ratio(x, e, pairs, dist, tau, delta, band, lower, upper, gains=gains).max() <= -m + 1e-9


def test_laman_strip_band_box_at_adversarial_positions():
    """A 6-robot triangulated strip (Laman: 9 = 2·6 − 3 edges, 18 directed gains)."""
    model = hf.load(STRIP6)
    cert = hf.certify(model, formation="f", level="band", gain_set=True, exact=False, sos=False)
    assert cert.certified and cert.gain_set is not None
    m = cert.gain_set["margin"]
    worst, _ = _adversarial_max(model, "f", cert, np.random.default_rng(5), count=20_000, refine=2)
    assert worst <= -m + 1e-9  # tolerance as in the chain test


def test_box_wider_than_the_proof_is_refused_after_a_reseal(chain_cert, tmp_path):
    model, cert = chain_cert
    data = cert.to_json()
    assert hf.verify_certificate(model, copy.deepcopy(data)).certified
    wide = copy.deepcopy(data)
    for lo, hi in zip(wide["gain_set"]["lower"], wide["gain_set"]["upper"]):
        g = next(x["gamma"] for x in data["gains"] if (x["robot"], x["neighbor"]) == (lo[0], lo[1]))
        lo[2], hi[2] = g - 2.0 * (g - lo[2]), g + 2.0 * (hi[2] - g)  # radius doubled, margin kept
    wide["digest"] = _schema.sha256({k: v for k, v in wide.items() if k != "digest"})
    v = hf.verify_certificate(model, wide)
    assert not v.certified and not v.agrees
    assert any(d.startswith("gain_set: the re-check does not certify the file's box") for d in v.differences), \
        v.differences
    raised = copy.deepcopy(data)
    raised["gain_set"]["margin"] *= 1.5
    raised["digest"] = _schema.sha256({k: v for k, v in raised.items() if k != "digest"})
    v = hf.verify_certificate(model, raised)
    assert not v.certified and any(d.startswith("gain_set") for d in v.differences)


@pytest.mark.parametrize("margin", [0.0, -0.5])
def test_set_margin_at_or_below_the_floor_is_refused_by_the_reader(chain_cert, margin):
    _, cert = chain_cert
    data = cert.to_json()
    data["gain_set"]["margin"] = margin
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    with pytest.raises(CertificationError, match="gain_set.margin"):
        _schema.read(data)


def test_a_set_needs_a_certified_point_and_no_set_below_the_floor(chain_cert):
    model, cert = chain_cert
    data = cert.to_json()
    data["certified"] = False
    with pytest.raises(CertificationError, match="gain_set"):
        _schema.read(data)
    # a box whose worst-case margin is positive but at or below the floor is not certified
    from hybridform.certification import _gain_set
    from hybridform.certification._certifier import _context
    ctx, _ = _context(model, "chain", "band", cert.gains, 0)
    gvec, _ = ctx.graph.gain_vector(cert.gains)
    _, R = _gain_set._band_rows(ctx)
    P, N = R.maximum(0) @ gvec, -(R.minimum(0) @ gvec)
    fl = _gain_set._floor(2 * gvec)
    r = float(np.min((P - N - 0.5 * fl) / (P + N)))  # margin over the box = fl / 2 on the binding edge
    lo, hi = _gain_set.relative_box(gvec, r)
    cf = float(_gain_set._closed_form(R, lo, hi).min())
    assert 0 < cf <= _gain_set._floor(hi)  # the construction: positive, not above the floor
    assert _gain_set.band_box_margin(ctx, lo, hi)[0] is None
    assert _gain_set.band_box_margin(ctx, lo, hi, claim=cf)[0] is None


def test_old_files_without_gain_set_still_read(chain_cert):
    _, cert = chain_cert
    data = cert.to_json()
    del data["gain_set"]
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    assert _schema.read(data).get("gain_set") is None


# -- the pointwise polyhedron ------------------------------------------------------------------
def test_pointwise_polyhedron_is_exactly_the_certifying_set():
    model = hf.load(CHAIN)
    cert = hf.certify(model, formation="chain", level="pointwise", gain_set=True)
    assert cert.certified and cert.gain_set["kind"] == "polyhedron"
    gs, m = cert.gain_set, cert.gain_set["margin"]
    pairs, dist, tau = _setup(model, "chain")
    x = np.array(cert.configuration)[None]
    keys = [(i, k) for i, k, _ in cert.gains]
    g0 = {(i, k): v for i, k, v in cert.gains}
    A = np.array([[sum(c for i, k, c in q["coefficients"] if (i - 1, k - 1) == key) for key in keys]
                  for q in gs["inequalities"]])
    b = np.array([q["bound"] for q in gs["inequalities"]])
    rng = np.random.default_rng(6)
    gam = rng.uniform(0, 2, (4000, len(keys))) * np.array([g0[k] for k in keys])
    # also points on both sides of the boundary: scale draws towards the point gains
    t = rng.uniform(0, 1, (4000, 1))
    gam = np.concatenate([gam, t * gam[:4000] + (1 - t) * np.array([g0[k] for k in keys])])
    inside = np.all(gam @ A.T <= b + 1e-12, axis=1)
    holds = np.ones(len(gam), bool)
    for e in pairs:
        c, gn = _coefficients(x, e, pairs, dist, tau, model.sensing.range)
        val = sum(c[key][0] * gam[:, n] for n, key in enumerate(keys) if key in c)
        holds &= val <= -m * gn[0] ** 2 * (1 - 1e-12)
    holds &= np.all(gam <= 2 * np.array([g0[k] for k in keys]) + 1e-15, axis=1)
    assert inside.sum() > 100 and (~inside).sum() > 100  # both sides sampled
    # membership in the polyhedron and the claim agree except within rounding of the boundary
    assert np.mean(inside == holds) > 0.999


# -- global on a tree, refused on cycles -----------------------------------------------------
def test_global_box_on_the_chain_every_corner():
    model = hf.load(CHAIN)
    cert = hf.certify(model, formation="chain", level="global", gain_set=True)
    assert cert.certified and cert.gain_set is not None
    lower, upper, m = _box(cert)
    pairs, dist, tau = _setup(model, "chain")
    keys = sorted(lower)
    rng = np.random.default_rng(7)
    x = rng.uniform(-1.0, 2.5, (20_000, 3, 2))
    x = x[np.all([np.linalg.norm(x[:, p] - x[:, q], axis=1) <= model.sensing.range for p, q in pairs], axis=0)]
    for corner in itertools.product(*[(lower[k], upper[k]) for k in keys]):
        gam = dict(zip(keys, corner))
        xdot = np.zeros_like(x)
        grad = np.zeros_like(x)
        for p, q in pairs:
            hp, hq = _h(x, p, q, dist, tau), _h(x, q, p, dist, tau)
            xdot[:, p] -= gam[(p, q)] * hp
            xdot[:, q] -= gam[(q, p)] * hq
            grad[:, p] += hp
            grad[:, q] += hq
        dwdt = np.sum(grad * xdot, axis=(1, 2))
        n2 = np.sum(grad * grad, axis=(1, 2))
        # claim: dW_tot/dt <= -m |grad W_tot|^2 at every state with the edges in range
        assert np.all(dwdt <= -m * n2 * (1 - 1e-9) + 1e-12)


def _on_face_samples(cert, rng, count):
    """Gain vectors of the certified face box: free gains uniform in their box, the determined
    ones from the face equations sym Q(gamma) Z = 0, solved here from the definition (numpy
    least squares on the cycle condition, not the certifier's exact RREF)."""
    gs = cert.gain_set
    free = [(i - 1, k - 1) for i, k, _ in gs["lower"]]
    det = [(i - 1, k - 1) for i, k in gs["determined"]]
    lo = np.array([v for *_, v in gs["lower"]])
    hi = np.array([v for *_, v in gs["upper"]])
    return free, det, lo, hi, rng.uniform(lo, hi, (count, len(free)))


def _sym_q(pairs, gam, n):
    """sym Q(gamma) from dW_f/dt = -sum_e Q_fe <g_f, g_e>, Q = B^T C: Q_fe = sum_r B_rf gamma_r,e B_re."""
    E = len(pairs)
    B = np.zeros((n, E))
    for e, (i, k) in enumerate(pairs):
        B[i, e], B[k, e] = 1.0, -1.0
    C = np.zeros((n, E))
    for e, (i, k) in enumerate(pairs):
        C[i, e] = gam[(i, k)] * B[i, e]
        C[k, e] = gam[(k, i)] * B[k, e]
    Q = B.T @ C
    return 0.5 * (Q + Q.T), B


def test_global_face_box_on_the_triangle_from_first_principles():
    """Triangle (one cycle): the certified set lies in the face sym Q(gamma) Z = 0; every gain
    vector of it (free gains anywhere in the box, the others from the face equations) has
    sym Q(gamma) >= m B^T B, checked by dense generalized eigenvalues on range(B^T), and then
    dW_tot/dt <= -m |grad W_tot|^2 at random in-range states (the flow from its definition)."""
    model = hf.load(TRIANGLE)
    cert = hf.certify(model, formation="triangle", level="global", gain_set=True)
    assert cert.certified and cert.gain_set is not None and cert.gain_set["kind"] == "face_box"
    m = cert.gain_set["margin"]
    pairs, dist, tau = _setup(model, "triangle")
    free, det, lo, hi, ys = _on_face_samples(cert, np.random.default_rng(8), 300)
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    z = np.array([1.0, -1.0, 1.0])  # the triangle's cycle: edges (1,2), (1,3), (2,3): B z = 0
    rng = np.random.default_rng(9)
    x = rng.uniform(-1.0, 2.0, (5000, 3, 2))
    x = x[np.all([np.linalg.norm(x[:, p] - x[:, q], axis=1) <= model.sensing.range for p, q in pairs], axis=0)]
    for y in np.concatenate([corners, ys]):
        gam = dict(zip(free, y))
        # determined gains: sym Q(gamma) z = 0 is linear in them; solve from the definition
        base = {**gam, **{d: 0.0 for d in det}}
        M0, B = _sym_q(pairs, base, 3)
        cols = []
        for d in det:
            Md, _ = _sym_q(pairs, {**{k: 0.0 for k in base}, d: 1.0}, 3)
            cols.append(Md @ z)
        sol = np.linalg.lstsq(np.array(cols).T, -(M0 @ z), rcond=None)[0]
        gam.update(dict(zip(det, sol)))
        M, B = _sym_q(pairs, gam, 3)
        assert np.linalg.norm(M @ z) <= 1e-12  # on the face
        U = np.linalg.svd(B.T)[0][:, :2]  # orthonormal range(B^T) (rank 2)
        lam = np.linalg.eigvals(np.linalg.solve(U.T @ B.T @ B @ U, U.T @ M @ U)).real.min()
        assert lam >= m * (1 - 1e-9)  # eigenvalue error ~1e-15 relative
        xdot = np.zeros_like(x)
        grad = np.zeros_like(x)
        for p, q in pairs:
            hp, hq = _h(x, p, q, dist, tau), _h(x, q, p, dist, tau)
            xdot[:, p] -= gam[(p, q)] * hp
            xdot[:, q] -= gam[(q, p)] * hq
            grad[:, p] += hp
            grad[:, q] += hq
        dwdt = np.sum(grad * xdot, axis=(1, 2))
        n2 = np.sum(grad * grad, axis=(1, 2))
        assert np.all(dwdt <= -m * n2 * (1 - 1e-9) + 1e-12)  # as in the chain's global test
    # and the file: verified; widened and re-sealed, refused
    data = cert.to_json()
    assert hf.verify_certificate(model, copy.deepcopy(data)).certified
    for t in data["gain_set"]["upper"]:
        t[2] *= 1.5
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    v = hf.verify_certificate(model, data)
    assert not v.certified and any(d.startswith("gain_set") for d in v.differences)


# -- the command line -------------------------------------------------------------------------
def test_cli_gain_set_writes_the_set_and_verify_re_decides_it(tmp_path, capsys):
    import json

    from hybridform.cli import main

    out = tmp_path / "c.json"
    assert main(["certify", str(CHAIN), "--level", "band", "--gain-set", "--no-sos", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "gain set (box)" in text and "gain_box" in text
    data = json.loads(out.read_text())
    gs = data["gain_set"]
    assert gs["kind"] == "box" and gs["margin"] > 0 and len(gs["lower"]) == len(data["gains"]) == 4
    assert main(["certify", "--verify", str(out), str(CHAIN)]) == 0
    # widened past its proof and re-sealed: refused, the reason named
    for t in gs["lower"]:
        t[2] *= 0.5
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    out.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["certify", "--verify", str(out), str(CHAIN)]) != 0
    # (by its stored exact proof, whose identities are for the original corners, or by the float re-check)
    assert "wider than its proof covers" in capsys.readouterr().out
    # without --gain-set the file carries gain_set null
    assert main(["certify", str(CHAIN), "--level", "band", "--no-sos", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["gain_set"] is None


def test_k4_band_box_on_the_interval_route_at_adversarial_positions():
    """K4 at delta = 1.19 D: the closed-form bounds fail on this graph, the interval bounds with
    interval gains decide the box alone; checked as the chain's box (per-configuration worst
    corner of all 2^12, dense samples refined by SLSQP)."""
    import json

    base = ROOT / "reports" / "certify" / "band_certificates"
    model = hf.load(base / "K4_1.19.toml")
    stored = json.loads((base / "K4_1.19.json").read_text())
    gains = [(g["robot"] - 1, g["neighbor"] - 1, g["gamma"]) for g in stored["gains"]]
    cert = hf.certify(model, formation="f", level="band", gains=gains, gain_set=True, exact=False, sos=False)
    chk = cert.check("gain_box")
    assert cert.certified and cert.gain_set is not None and "interval branch-and-bound" in chk.detail
    assert "closed-form bounds fail" in chk.detail  # the route this test is about
    m = cert.gain_set["margin"]
    worst, _ = _adversarial_max(model, "f", cert, np.random.default_rng(10), count=10_000, refine=2)
    assert worst <= -m + 1e-9  # tolerance as in the chain test
    assert hf.verify_certificate(model, cert.to_json()).certified


def test_pointwise_polyhedron_verifies_and_an_edited_inequality_is_refused():
    model = hf.load(CHAIN)
    cert = hf.certify(model, formation="chain", level="pointwise", gain_set=True)
    data = cert.to_json()
    assert hf.verify_certificate(model, copy.deepcopy(data)).certified

    def reseal(d):
        d["digest"] = _schema.sha256({k: v for k, v in d.items() if k != "digest"})
        return d

    loose = copy.deepcopy(data)
    loose["gain_set"]["inequalities"][0]["bound"] += 0.5  # a larger set than the claim's
    v = hf.verify_certificate(model, reseal(loose))
    assert not v.certified and any("polyhedron is not the set" in d for d in v.differences), v.differences
    raised = copy.deepcopy(data)
    raised["gain_set"]["margin"] = 2.0 * cert.margin  # the certificate's own gains are then outside it
    v = hf.verify_certificate(model, reseal(raised))
    assert not v.certified and any(d.startswith("gain_set") for d in v.differences)


@pytest.mark.parametrize("path,formation", [(CHAIN, "chain"), (TRIANGLE, "triangle")])
def test_band_box_exact_proof_holds_and_tampering_is_refused(path, formation):
    """With the point's exact proof (default on small formations), the box is proven exactly:
    per edge one Putinar identity at every corner of its neighbour gains. Checked from first
    principles as the float boxes; a Gram entry edited or the box widened (proof kept), re-sealed,
    is refused."""
    model = hf.load(path)
    cert = hf.certify(model, formation=formation, level="band", gain_set=True, sos=False)
    gs = cert.gain_set
    assert cert.exact_proof is not None and gs is not None and gs.get("exact_proof") is not None
    assert "proven exactly" in cert.check("gain_box").detail
    worst, _ = _adversarial_max(model, formation, cert, np.random.default_rng(11), count=20_000, refine=2)
    assert worst <= -gs["margin"] + 1e-9  # as in the chain test
    data = cert.to_json()
    assert hf.verify_certificate(model, copy.deepcopy(data)).certified

    def reseal(d):
        d["digest"] = _schema.sha256({k: v for k, v in d.items() if k != "digest"})
        return d

    bad = copy.deepcopy(data)
    blk = bad["gain_set"]["exact_proof"]["edges"][0]["corners"][0]["blocks"][0]
    blk[0] = -abs(blk[0]) - 1  # the first diagonal entry of a Gram matrix negative: not PSD
    v = hf.verify_certificate(model, reseal(bad))
    assert not v.certified and any("stored exact proof fails" in d for d in v.differences), v.differences
    wide = copy.deepcopy(data)
    for t in wide["gain_set"]["upper"]:
        t[2] *= 1.3
    v = hf.verify_certificate(model, reseal(wide))
    assert not v.certified and any(d.startswith("gain_set") for d in v.differences), v.differences


def test_gain_set_argument_must_be_a_bool_and_local_says_why_not(capsys):
    from hybridform.cli import main

    model = hf.load(CHAIN)
    with pytest.raises(CertificationError, match="gain_set: expected True or False"):
        hf.certify(model, formation="chain", level="band", gain_set={"kind": "box"})
    cert = hf.certify(model, formation="chain", level="local", gain_set=True)
    assert cert.gain_set is None and cert.check("gain_box") is not None
    main(["certify", str(TRIANGLE), "--level", "local", "--gain-set"])
    assert "gain set: none certified" in capsys.readouterr().out
