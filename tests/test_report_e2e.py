"""End to end: the bundled Fig. 5 model through the real simulator into a report.

Checks the report against the Trajectory it was given (events, counts, termination) and
the statistics against their definitions; the simulator's own accuracy is tested in
tests/test_simulate.py, not here.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hybridform
from hybridform.cli._program import main

MODEL = Path(__file__).resolve().parent.parent / "models" / "fig5_line_triangle.toml"
COMMITTED = MODEL.parent.parent / "reports" / "fig5" / "events.json"


def _recorded_environment(path: Path) -> dict[str, str]:
    """The environment the committed report was generated under, from its own provenance
    block (the golden's record lives beside its values), in the keys of tests/conftest.py."""
    prov = json.loads(path.read_text(encoding="utf-8"))["provenance"]
    plat = prov["platform"]
    arch = next((a for a in ("x86_64", "aarch64", "arm64", "ppc64le", "s390x") if a in plat), plat)
    pk = prov["packages"]
    return {"python": prov["python"], "numpy": pk["numpy"], "scipy": pk["scipy"], "casadi": pk["casadi"],
            "machine": f"{plat.split('-')[0]}-{arch}", "compiler": prov["build"]["compiler_version"]}


@pytest.fixture(scope="module")
def fig5(tmp_path_factory):
    model = hybridform.load(MODEL)
    traj = hybridform.simulate(model)
    out = tmp_path_factory.mktemp("fig5") / "report"
    hybridform.write_report(model, traj, out, figure_formats=("svg",))
    return model, traj, out


def test_fig5_report_matches_the_trajectory(fig5):
    model, traj, out = fig5
    data = json.loads((out / "events.json").read_text())
    assert [(e["t"], e["from"], e["to"]) for e in data["events"]] == [(e.t, e.source, e.target) for e in traj.events]
    assert data["termination"] == traj.termination.key
    html = (out / "index.html").read_text()
    assert html.count('<tr class="event-row"') == len(traj.events)
    for ev in traj.events:
        if ev.cause:
            assert ev.cause.split(" (")[0] in html
    stats = data["statistics"]
    assert stats["switches"] == len(traj.events)
    assert stats["t_end"] == pytest.approx(float(traj.t[-1]), abs=0)
    if traj.termination is not hybridform.Termination.COLLISION:
        assert stats["min_obstacle_clearance"]["value"] > 0
    if traj.termination is hybridform.simulation._trajectory.Termination.GOAL_REACHED:
        # the goal is located as an event and the run ends there, on a stored sample
        assert stats["time_to_goal"] == pytest.approx(float(traj.t[-1]), abs=1e-9)
    dwell = sum(d["duration"] for d in stats["dwells"])
    assert dwell == pytest.approx(float(traj.t[-1] - traj.t[0]), rel=1e-12)
    assert np.isfinite(traj.costs).all()


def test_fig5_cli(tmp_path, capsys):
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "r"), "--no-png"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert Path(captured.out.strip().splitlines()[-1]) == tmp_path / "r" / "index.html"


@pytest.mark.golden(recorded=_recorded_environment(COMMITTED))
def test_committed_fig5_report_is_current(fig5):
    """reports/fig5 (shown in the README) must be the report of today's model and simulator.
    Switch times compared to 1e-9 s: the simulator locates them to ≈1e-12 s, so only a
    changed model or engine moves them. Regenerate with the command in the message."""
    import hashlib

    model, traj, _ = fig5
    committed = json.loads(COMMITTED.read_text())
    fix = ("regenerate: python analysis/report_screenshot.py models/fig5_line_triangle.toml "
           "--out reports/fig5 --png reports/fig5_report.png")
    assert committed["model_sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest(), fix
    assert [(e["from"], e["to"]) for e in committed["events"]] == [(e.source, e.target) for e in traj.events], fix
    assert [e["t"] for e in committed["events"]] == pytest.approx([e.t for e in traj.events], abs=1e-9), fix
    assert committed["termination"] == traj.termination.key, fix


def test_report_with_the_real_certifier(tmp_path, capsys):
    """`--certify band` runs hybridform.certify on every formation and the report shows it."""
    model_file = MODEL.parent / "triangle_limited_range.toml"
    rc = main(["report", str(model_file), "--out", str(tmp_path / "r"), "--certify", "band", "--no-png", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    cert = json.loads((tmp_path / "r" / "certificate.json").read_text())
    assert [(c["formation"], c["level"]) for c in cert] == [("triangle", "band")]
    html = (tmp_path / "r" / "index.html").read_text()
    verdict = "certified" if cert[0]["certified"] else "not certified"
    assert f'id="cert-verdict-1">{verdict}<' in html and "<h3>triangle — band</h3>" in html
