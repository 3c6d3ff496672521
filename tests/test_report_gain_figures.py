"""Certificate pictures in a report: gain-set slices, a sweep on their axes, the local level's pole map.

References: the chain's band margin in closed form from first principles (a tree: per edge
``S_e − α γ_nb / a_e`` with Cauchy–Schwarz bounds written out here, not the certifier's
matrices); the certificate file's own bounds; numpy's eigenvalues of the StateSpace's A.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import hybridform
from hybridform.certification import certify, linearisation
from hybridform.cli._program import ExitCode, main
from hybridform.reporting import _gain_figures as gf
from hybridform.reporting._certificate_figures import figures
from hybridform.reporting._writer import write_report

ROOT = Path(__file__).resolve().parent.parent
CHAIN = ROOT / "models" / "chain3_limited_range.toml"
TRIANGLE = ROOT / "models" / "triangle_limited_range.toml"


@pytest.fixture(scope="module")
def chain():
    return hybridform.load(CHAIN)


@pytest.fixture(scope="module")
def chain_band(chain):
    c = certify(chain, formation="chain", level="band", gain_set=True, exact=False)
    assert c.certified and c.gain_set is not None and c.gain_set["kind"] == "box"
    return json.loads(json.dumps(c.to_json()))


def _chain_margin(g12, g21, g23, g32, *, delta=1.5, band=0.1, dist=1.0, tau=1.0):
    """The chain 1-2-3's band margin from first principles: on edge e = (1, 2) with ρ_e in
    [δ − ε, δ], ‖g_e‖ ≥ a = 8τ(ρ_lo² − Δ²)ρ_lo, and the neighbour term of robot 2's gain on 3 is
    at most γ_23 · 8τ max_{r in [0, δ]} |r² − Δ²| r (Cauchy–Schwarz; attained at r = δ or Δ/√3):
    margin_12 = γ_12 + γ_21 − α γ_23 / a, and symmetrically on (2, 3) with γ_21."""
    lo = delta - band
    a = 8 * tau * (lo * lo - dist * dist) * lo
    alpha = 8 * tau * max((delta * delta - dist * dist) * delta, (dist * dist - dist * dist / 3) * dist / math.sqrt(3))
    return np.minimum(g12 + g21 - alpha * g23 / a, g23 + g32 - alpha * g21 / a)


def test_slice_shading_is_the_chains_closed_form(chain, chain_band):
    sls = gf.slices(chain, chain_band, grid=31)
    assert len(sls) == 2  # four gains: two disjoint pairs
    gains = {(g["robot"] - 1, g["neighbor"] - 1): g["gamma"] for g in chain_band["gains"]}
    order = [(0, 1), (1, 0), (1, 2), (2, 1)]
    names = {gf._name(v): v for v in order}
    signs = []
    for sl in sls:
        u, w = names[sl.names[0]], names[sl.names[1]]
        X, Y = np.meshgrid(sl.xs, sl.ys)
        g = {v: np.full(X.shape, gains[v]) for v in order}
        g[u], g[w] = X, Y
        ref = _chain_margin(*(g[v] for v in order))
        # the same closed form in another order of operations: rounding only (|margin| <= 4)
        assert np.max(np.abs(sl.margin - ref)) < 1e-12
        signs.append(ref.min() < 0 < ref.max())
    assert signs[0]  # the most constraining pair's slice shows where the claim fails, not a uniform colour


def test_drawn_box_is_the_certificates_bounds(chain, chain_band):
    from matplotlib.patches import Rectangle

    lo = {(i, k): v for i, k, v in chain_band["gain_set"]["lower"]}
    hi = {(i, k): v for i, k, v in chain_band["gain_set"]["upper"]}
    for sl in gf.slices(chain, chain_band, grid=11):
        (a, b) = [tuple(int(x) for x in n[2:].split(",")) for n in sl.names]
        fig = gf.slice_figure(sl, title="t")
        boxes = [p for p in fig.axes[0].patches if isinstance(p, Rectangle)]
        assert len(boxes) == 1
        r = boxes[0]
        x0, y0 = r.get_xy()
        # exactly the file's numbers (a sum and a difference of them: one rounding each)
        assert x0 == lo[a] and y0 == lo[b]
        assert math.isclose(x0 + r.get_width(), hi[a], rel_tol=1e-15)
        assert math.isclose(y0 + r.get_height(), hi[b], rel_tol=1e-15)


def test_polyhedron_slice_is_where_every_inequality_holds(chain):
    c = json.loads(json.dumps(certify(chain, formation="chain", level="pointwise", gain_set=True).to_json()))
    assert c["gain_set"]["kind"] == "polyhedron"
    sl = gf.slices(chain, c, grid=41)[0]
    poly = sl.polygon
    assert len(poly) >= 3
    # reference: the file's inequalities evaluated directly at grid points (the others at their gains)
    gains = {(g["robot"], g["neighbor"]): g["gamma"] for g in c["gains"]}
    a, b = [tuple(int(x) + 0 for x in n[2:].split(",")) for n in sl.names]
    from matplotlib.path import Path as MPath

    inside = MPath(poly)
    for x in sl.xs[1:-1:3]:
        for y in sl.ys[1:-1:3]:
            g = dict(gains)
            g[a], g[b] = x, y
            ok = all(sum(cf * g[(i, k)] for i, k, cf in q["coefficients"]) <= q["bound"]
                     for q in c["gain_set"]["inequalities"])
            near = min(abs(sum(cf * g[(i, k)] for i, k, cf in q["coefficients"]) - q["bound"])
                       for q in c["gain_set"]["inequalities"])
            if near > 1e-9:  # away from the boundary the polygon's membership is the inequalities'
                assert inside.contains_point((x, y)) == ok


def test_pole_map_is_written_by_the_report_deterministically(tmp_path):
    tri = hybridform.load(TRIANGLE)
    c = json.loads(json.dumps(certify(tri, formation="triangle", level="local").to_json()))
    traj = hybridform.simulate(tri, t_final=0.3)
    runs = [write_report(tri, traj, tmp_path / f"r{n}", certificate=c, figure_formats=("svg", "png")).parent
            for n in (1, 2)]
    for ext in ("svg", "png"):
        a, b = [(r / "figures" / f"cert1_poles.{ext}").read_bytes() for r in runs]
        assert a == b and len(a) > 1000  # byte for byte: no date, fixed ids
    assert "(figures/cert1_poles.png)" in (runs[0] / "report.md").read_text(encoding="utf-8")


def test_pole_map_poles_are_numpy_eigenvalues_of_the_state_space():
    tri = hybridform.load(TRIANGLE)
    c = certify(tri, formation="triangle", level="local")
    lin = linearisation(tri, c.to_json())
    ev = np.linalg.eigvals(np.asarray(lin.state_space.A))
    assert np.allclose(np.sort_complex(lin.poles), np.sort_complex(ev), rtol=1e-12, atol=1e-12 * np.abs(ev).max())
    rate = next(k.value for k in c.checks if k.name == "convergence_rate")
    assert math.isclose(lin.rate, rate, rel_tol=1e-12)  # the figure's rate is the certificate's
    fig = gf.pole_figure(lin, title="t")
    line = next(ln for ln in fig.axes[0].lines if ln.get_marker() == "x")
    drawn = np.asarray(line.get_xdata()) + 1j * np.asarray(line.get_ydata())
    assert np.allclose(np.sort_complex(drawn), np.sort_complex(ev), rtol=1e-12, atol=1e-12 * np.abs(ev).max())
    figs, notes = figures(tri, c.to_json(), 1, "t")
    assert [f.stem for f in figs] == ["cert1_poles"] and not notes
    assert f"time constant {1 / rate:.4g} s" in figs[0].caption


def _sweep(model_path: Path, out: Path, study: str) -> Path:
    s = out.parent / (out.name + ".toml")
    s.write_text(study, encoding="utf-8")
    assert main(["sweep", str(model_path), "--study", str(s), "--out", str(out), "--workers", "1"]) == ExitCode.OK
    return out


GAIN_STUDY = """[sweep]
seed = 1
runs = 1
[[sweep.vary]]
field = "formations.chain.pair_gains[1][3]"
values = [0.5, 1.5]
[[sweep.vary]]
field = "formations.chain.pair_gains[4][3]"
values = [0.0, 2.0]
"""
OTHER_STUDY = """[sweep]
seed = 1
runs = 1
[[sweep.vary]]
field = "sensing.band"
values = [0.05, 0.1]
"""


def test_sweep_of_two_gains_is_drawn_on_their_slice(chain, chain_band, tmp_path):
    sw = _sweep(CHAIN, tmp_path / "sw", GAIN_STUDY)
    traj = hybridform.simulate(chain, t_final=0.5)
    index = write_report(chain, traj, tmp_path / "rep", certificate=chain_band, figure_formats=("svg",), sweep=sw)
    md = (index.parent / "report.md").read_text(encoding="utf-8")
    assert "(figures/cert1_slice1.svg)" in md and "can refute a claim but never prove it" in md
    sl = gf.slices(chain, chain_band, first=(0, 3), grid=5)[0]
    assert sl.names == ("γ_1,2", "γ_3,2")  # pair_gains[1] is robot 1 on 2, pair_gains[4] robot 3 on 2
    from hybridform.reporting._certificate_figures import read_sweep
    from hybridform.reporting._sweep_page import outcome_label

    s = read_sweep(sw, chain)
    pts = gf.sweep_points(list(s.rows), ("formations.chain.pair_gains[1][3]", "formations.chain.pair_gains[4][3]"),
                          outcome_label)
    assert sorted((x, y) for x, y, *_ in pts.points) == [(0.5, 0.0), (0.5, 2.0), (1.5, 0.0), (1.5, 2.0)]
    assert pts.runs == 4


def test_sweep_of_no_gain_says_so_without_an_empty_figure(chain, chain_band, tmp_path):
    sw = _sweep(CHAIN, tmp_path / "sw", OTHER_STUDY)
    traj = hybridform.simulate(chain, t_final=0.5)
    index = write_report(chain, traj, tmp_path / "rep", certificate=chain_band, figure_formats=("svg",), sweep=sw)
    md = (index.parent / "report.md").read_text(encoding="utf-8")
    assert "varies sensing.band; none of it is a directed gain" in md
    assert "simulated" not in md.split("## Certificate", 1)[1]  # no sweep drawn, no empty sweep figure
    figs = sorted(p.name for p in (index.parent / "figures").glob("cert*"))
    assert figs == ["cert1_slice1.svg", "cert1_slice2.svg"]


def _one_line_exit2(capsys, argv):
    rc = main(argv)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == ExitCode.INVALID_INPUT
    assert len(err) == 1 and "Traceback" not in err[0]
    return err


def test_bad_inputs_are_one_line_errors(chain_band, tmp_path, capsys):
    cert = tmp_path / "chain_band.json"
    cert.write_text(json.dumps(chain_band), encoding="utf-8")
    err = _one_line_exit2(capsys, ["report", str(TRIANGLE), "--certificate", str(cert), "--out",
                                   str(tmp_path / "r1"), "--quiet"])
    assert "chain_band.json" in err[0] and "not this model's certificate" in err[0]
    err = _one_line_exit2(capsys, ["report", str(CHAIN), "--certificate", str(cert), "--sweep",
                                   str(tmp_path / "nowhere"), "--out", str(tmp_path / "r2"), "--quiet"])
    assert "nowhere" in err[0] and "no such directory" in err[0]
    assert not (tmp_path / "r2").exists()


def test_cli_report_with_certificate_and_sweep(chain_band, tmp_path, capsys):
    sw = _sweep(CHAIN, tmp_path / "sw", GAIN_STUDY)
    cert = tmp_path / "chain_band.json"
    cert.write_text(json.dumps(chain_band), encoding="utf-8")
    out = tmp_path / "rep"
    capsys.readouterr()
    rc = main(["report", str(CHAIN), "--certificate", str(cert), "--sweep", str(sw), "--out", str(out), "--no-png",
               "--quiet", "--t-final", "0.5"])
    assert rc == ExitCode.OK and capsys.readouterr().out.strip() == str(out / "index.html")
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "Markers: the sweep" in md and "formations.chain.pair\\_gains\\[1\\]\\[3\\]" in md
    assert "(figures/cert1_slice1.svg)" in md and (out / "figures" / "cert1_slice1.svg").stat().st_size > 10_000
