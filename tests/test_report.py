"""Content tests of ``hybridform report`` on a synthetic run (tests/synthetic.py).

No simulator is involved: the trajectory is built in the test helper, so these tests pin
the report's contract — it reads a Trajectory and never recomputes dynamics.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import synthetic
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridform.errors import ReportError
from hybridform.model import Team
from hybridform.reporting import _plots as plots
from hybridform.reporting._html import animation_data
from hybridform.reporting._writer import GENERATOR, write_report
from hybridform.simulation._runstats import run_stats
from hybridform.simulation._trajectory import Event, Trajectory

HOSTILE = "<script>alert(1)</script>"
SVG = ("svg",)  # PNG rendering doubles the time and is covered once, by the `report` fixture


@pytest.fixture
def stub_figures(monkeypatch):
    """Skip matplotlib's rendering (~1 s a report) in tests about files, atomicity and
    certificates; the figures themselves are exercised by the `report` and `hostile`
    fixtures and the browser tests."""
    monkeypatch.setattr(plots, "render", lambda fig, fmt, **kw: b"<svg/>" if fmt == "svg" else b"\x89PNG\r\n\x1a\n")


@pytest.fixture(scope="module")
def run():
    return synthetic.run()


@pytest.fixture(scope="module")
def report(run, tmp_path_factory):
    model, traj = run
    out = tmp_path_factory.mktemp("rep") / "report"
    index = write_report(model, traj, out)  # default formats: SVG and PNG
    return out, index


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    import dataclasses

    model = synthetic.model(triangle_name=HOSTILE, line_name="li|ne & *co_l*", name='<img src=x onerror="alert(2)">')
    team = dataclasses.replace(model.team, names=("<b>r1</b>", "r2'\"", "</script><script>alert(3)</script>"))
    model = dataclasses.replace(model, team=team)
    model, traj = synthetic.run(model)
    out = tmp_path_factory.mktemp("hostile") / "report"
    cert = {"certified": False, "reason": HOSTILE, "margins": [1e-3, float("nan")]}
    write_report(model, traj, out, certificate=cert, figure_formats=SVG)
    return model, traj, out


class _Rows(HTMLParser):
    """Counts <tr> inside the <tbody> of the table with id="events"; collects src/href values."""

    def __init__(self):
        super().__init__()
        self.in_events = self.in_body = False
        self.rows = 0
        self.refs: list[tuple[str, str, str]] = []
        self.scripts = 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and a.get("id") == "events":
            self.in_events = True
        if self.in_events and tag == "tbody":
            self.in_body = True
        if self.in_body and tag == "tr":
            self.rows += 1
        if tag == "script":
            self.scripts += 1
        for k, v in attrs:
            if k in ("src", "href", "action", "poster", "data") and v is not None:
                self.refs.append((tag, k, v))

    def handle_endtag(self, tag):
        if tag == "tbody":
            self.in_body = False
        if tag == "table":
            self.in_events = False


def _parse(index: Path) -> _Rows:
    p = _Rows()
    p.feed(index.read_text(encoding="utf-8"))
    return p


def test_files_and_manifest(report):
    out, index = report
    assert index == out / "index.html"
    for name in ("index.html", "report.md", "events.json", "manifest.json"):
        assert (out / name).is_file()
    for stem in ("shapes", "trajectory", "costs", "timeline"):
        assert (out / "figures" / f"{stem}.svg").stat().st_size > 1000
        assert (out / "figures" / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["generator"] == GENERATOR
    for rel, digest in manifest["files"].items():
        assert hashlib.sha256((out / rel).read_bytes()).hexdigest() == digest
    assert not list(out.parent.glob(".report.*")), "temporary directories left behind"


def test_events_json_matches_trajectory(run, report):
    _, traj = run
    data = json.loads((report[0] / "events.json").read_text())
    assert len(traj.events) == 2
    got = [(e["t"], e["from"], e["to"]) for e in data["events"]]
    assert got == [(ev.t, ev.source, ev.target) for ev in traj.events]
    assert [e["number"] for e in data["events"]] == [1, 2]
    assert data["termination"] == traj.termination.key
    assert data["statistics"]["switches"] == 2
    assert data["provenance"]["packages"]["numpy"] == np.__version__


def test_one_table_row_per_event(report):
    out, index = report
    events = json.loads((out / "events.json").read_text())["events"]
    assert _parse(index).rows == len(events)
    md = (out / "report.md").read_text()
    sec = md.split("## Switching events")[1].split("## ")[0]
    assert len([ln for ln in sec.splitlines() if re.match(r"^\| \d+ \|", ln)]) == len(events)


def test_self_contained(report):
    _, index = report
    text = index.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text
    assert not re.search(r"""(src|href)\s*=\s*["']?//""", text)
    assert not re.search(r"@import|url\(\s*['\"]?(?!data:)", text)
    for tag, attr, value in _parse(index).refs:
        assert value.startswith(("data:", "#")), f"<{tag} {attr}={value[:40]!r}> points outside the page"
    assert "default-src 'none'" in text  # the CSP makes any leftover reference fail in the browser


def test_escaping(hostile):
    model, traj, out = hostile
    text = (out / "index.html").read_text(encoding="utf-8")
    assert HOSTILE not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "alert(3)</script>" not in text and 'onerror="alert(2)"' not in text and "<b>r1</b>" not in text
    p = _parse(out / "index.html")
    assert p.scripts == 2  # the JSON island and our animation script, nothing injected
    island = text.split('id="hf-data">')[1].split("</script>")[0]
    assert "<" not in island and json.loads(island)["modes"][0]["name"] == HOSTILE
    assert p.rows == len(traj.events)
    md = (out / "report.md").read_text()
    md = re.sub(r"```json.*?```", "", md, flags=re.S)  # the certificate as a code block is inert
    # inert by CommonMark backslash escapes (a raw "<" before a letter would start HTML)
    assert not re.search(r"(?<!\\)<(script|b)>", md) and "\\<script>" in md and "li\\|ne" in md
    assert json.loads((out / "events.json").read_text())["formations"][0] == HOSTILE
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["margins"] == [1e-3, None]  # strict JSON: NaN becomes null
    assert 'id="cert-verdict-1">not certified' in text


def test_stats_against_independent_reduction(run):
    """Reference: plain-Python loops over the same samples. Tolerance 1e-12: the same floats
    reduced in a different order (norms, subtractions) agree to a few ulps."""
    model, traj = run
    s = run_stats(model, traj)
    bodies = traj.states[..., :2]
    best = math.inf
    for k in range(len(traj.t)):
        for i in range(3):
            for o in model.obstacles:
                d = math.dist(bodies[k, i], o.center) - o.radius - model.team.radius
                best = min(best, d)
    assert s.clearance.value == pytest.approx(best, abs=1e-12)
    sep = min(math.dist(bodies[k, i], bodies[k, j])
              for k in range(len(traj.t)) for i in range(3) for j in range(i + 1, 3))
    assert s.separation.value == pytest.approx(sep, abs=1e-12)
    assert s.body_gap == pytest.approx(sep - 2 * model.team.radius, abs=1e-12)
    g = model.goal
    first = next(traj.t[k] for k in range(len(traj.t))
                 if all(math.dist(traj.points[k, i], g.position) <= g.stop_radius for i in range(3)))
    assert s.time_to_goal == first
    e1, e2 = (e.t for e in traj.events)
    assert [d.mode for d in s.dwells] == ["triangle", "line", "triangle"]
    assert [d.duration for d in s.dwells] == pytest.approx([e1 - traj.t[0], e2 - e1, traj.t[-1] - e2], abs=1e-12)
    assert s.min_dwell == pytest.approx(min(e1, e2 - e1), abs=1e-12)
    assert s.switches == 2 and not s.chattering
    length = [sum(math.dist(traj.points[k, i], traj.points[k + 1, i]) for k in range(len(traj.t) - 1))
              for i in range(3)]
    assert s.path_lengths == pytest.approx(length, rel=1e-12)


def _with_events(traj: Trajectory, times: list[float], rates=None, names=("triangle", "line")) -> Trajectory:
    """The synthetic samples with a made-up event list (flags only look at events)."""
    evs, cur = [], 0
    for k, t in enumerate(times):
        evs.append(Event(t=t, source=names[cur], target=names[1 - cur], source_index=cur, target_index=1 - cur,
                         costs=(1.0, 1.0), guard_rate=-1.0 if rates is None else rates[k]))
        cur = 1 - cur
    import dataclasses

    return dataclasses.replace(traj, events=tuple(evs))


def test_chattering_flags(run):
    model, traj = run  # chatter_window 0.1 s, chatter_count 6
    s = run_stats(model, _with_events(traj, [1.0, 1.05, 3.0]))
    assert [f.words() for f in s.event_flags] == [(), ("rapid", "reversal"), ()]
    assert s.chattering
    s = run_stats(model, _with_events(traj, [2.0 + 0.01 * k for k in range(6)], rates=[-1.0] * 5 + [1e-9]))
    assert all(f.burst for f in s.event_flags)
    assert [f.grazing for f in s.event_flags] == [False] * 5 + [True]
    assert not run_stats(model, _with_events(traj, [1.0, 3.0])).chattering


def _tree(path: Path) -> dict[str, bytes]:
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_failure_leaves_previous_report_intact(run, stub_figures, tmp_path, monkeypatch):
    model, traj = run
    out = tmp_path / "rep"
    write_report(model, traj, out, figure_formats=SVG)
    before = _tree(out)

    def interrupt(fraction, message):
        if message == "index.html":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_report(model, traj, out, progress=interrupt, figure_formats=SVG)
    assert _tree(out) == before

    def broken(*args, **kwargs):
        raise RuntimeError("figure exploded")

    monkeypatch.setattr(plots, "cost_plot", broken)
    with pytest.raises(RuntimeError, match="figure exploded"):
        write_report(model, traj, out, figure_formats=SVG)
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"], "temporary directories left behind"


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2-exchange", "two-renames"])
def test_replaces_previous_report_but_not_foreign_directories(run, stub_figures, tmp_path, monkeypatch, exchange):
    import sys

    import hybridform.reporting._writer as rep

    if exchange and not sys.platform.startswith("linux"):
        pytest.skip("renameat2 is Linux-only; the fallback is the other case")
    used = []
    real = rep._exchange
    monkeypatch.setattr(rep, "_exchange", lambda a, b: used.append(1) or (real(a, b) if exchange else False))
    model, traj = run
    out = tmp_path / "rep"
    write_report(model, traj, out, figure_formats=SVG)
    (out / "stale.txt").write_text("from an older report")
    with pytest.raises(ReportError, match=r"files it did not write \(stale.txt\)"):  # never deleted silently
        write_report(model, traj, out, figure_formats=SVG)
    assert (out / "stale.txt").read_text() == "from an older report" and used == []
    (out / "stale.txt").unlink()
    write_report(model, traj, out, figure_formats=SVG)
    assert used == [1] and (out / "index.html").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]

    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    with pytest.raises(ReportError, match="not a hybridform report"):
        write_report(model, traj, foreign, figure_formats=SVG)
    assert (foreign / "thesis.tex").read_text() == "precious"
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(ReportError, match="not a directory"):
        write_report(model, traj, afile, figure_formats=SVG)
    with pytest.raises(ReportError, match="cannot create the parent directory"):
        write_report(model, traj, afile / "sub", figure_formats=SVG)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert write_report(model, traj, empty, figure_formats=SVG).is_file()


def test_progress_is_monotone_and_finishes(run, stub_figures, tmp_path):
    model, traj = run
    seen = []
    write_report(model, traj, tmp_path / "r", progress=lambda f, m: seen.append((f, m)), figure_formats=SVG)
    fr = [f for f, _ in seen]
    assert fr == sorted(fr) and fr[0] == 0.0 and seen[-1] == (1.0, "done") and len(seen) >= 8


def test_run_without_switches(run, tmp_path):
    import dataclasses

    model, traj = run
    k = int(np.searchsorted(traj.t, 0.9))
    short = dataclasses.replace(traj, t=traj.t[:k], states=traj.states[:k], points=traj.points[:k],
                                modes=traj.modes[:k], costs=traj.costs[:k], events=())
    out = tmp_path / "r"
    write_report(model, short, out, figure_formats=SVG)
    text = (out / "index.html").read_text()
    assert 'id="no-events"' in text and _parse(out / "index.html").rows == 0
    assert json.loads((out / "events.json").read_text())["events"] == []


def test_single_integrator_and_single_robot_team(tmp_path):
    import dataclasses

    from hybridform.model import Dynamics

    model, traj = synthetic.run()
    si = dataclasses.replace(model, team=dataclasses.replace(model.team, dynamics=Dynamics.SINGLE_INTEGRATOR,
                                                             speed=None))
    si_traj = dataclasses.replace(traj, states=traj.points.copy())
    write_report(si, si_traj, tmp_path / "si", figure_formats=SVG)
    assert json.loads((tmp_path / "si" / "events.json").read_text())["statistics"]["min_robot_separation"]


def test_animation_decimation_keeps_every_switch(run):
    model, traj = run
    data, decimated = animation_data(model, traj, max_frames=50)
    assert decimated and 50 <= len(data["t"]) <= 54
    for ev in traj.events:  # both samples of each switch: mode before and after
        at = [m for t, m in zip(data["t"], data["mode"], strict=True) if abs(t - round(ev.t, 5)) < 1e-9]
        assert at == [ev.source_index, ev.target_index]
    assert data["t"] == sorted(data["t"])


def _pairs_within(points, delta):
    """Reference for the sensing graph: every pair (i, k), i < k, with ‖x_i − x_k‖ ≤ δ, by
    plain loops over the robots (math.hypot, not the report's vectorised squared distances)."""
    n = len(points)
    return [(i, k) for i in range(n) for k in range(i + 1, n)
            if math.hypot(points[i][0] - points[k][0], points[i][1] - points[k][1]) <= delta]


@pytest.mark.parametrize("max_frames", [2000, 50])
def test_animation_carries_the_sensing_graph_of_every_frame(run, max_frames):
    import dataclasses

    from hybridform.model import Sensing

    model, traj = run
    delta = 1.2  # the synthetic triangle/line run spans pair distances across 1.2 m
    sensed = dataclasses.replace(model, sensing=Sensing(range=delta))
    data, _ = animation_data(sensed, traj, max_frames=max_frames)
    assert len(data["sensed"]) == len(data["t"])
    rows = [int(np.flatnonzero(np.abs(np.round(traj.t, 5) - t) < 1e-9)[-1]) for t in data["t"]]
    seen = set()
    for k, row in enumerate(rows):
        flat = data["sensed"][k]
        got = list(zip(flat[0::2], flat[1::2], strict=True))
        # the rows of one time (a switch) share their positions: any of them is the frame's
        assert got == _pairs_within(traj.points[row], delta), (k, data["t"][k])
        seen.add(tuple(got))
    assert len(seen) >= 3  # the graph changes along the run (the check is not of a constant)
    assert animation_data(model, traj)[0]["sensed"] is None  # no [sensing]: no graph


def test_markdown_tables_read_as_written(run, stub_figures, tmp_path):
    """No HTML entities in report.md: a "<" that starts no tag stays "<" (the line
    formation's rigidity note reads "rank 2 < 2N-3"), and a provenance note says how robots
    and angles are written."""
    model, traj = run
    write_report(model, traj, tmp_path / "r", figure_formats=SVG)
    md = (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
    assert not re.search(r"&(lt|gt|amp|quot);", md)
    assert "Robots numbered from 1 and beam angles in degrees, as in a model file." in md


def test_team_names_reach_the_page(run, stub_figures, tmp_path):
    import dataclasses

    model, traj = run
    named = dataclasses.replace(model, team=dataclasses.replace(model.team, names=("alpha", "beta", "gamma")))
    assert isinstance(named.team, Team)
    write_report(named, traj, tmp_path / "r", figure_formats=SVG)
    text = (tmp_path / "r" / "index.html").read_text()
    names = ["alpha", "beta", "gamma"]
    # the initial-state table: one row per robot, its name first, in robot order
    initial = text.split("<h3>Initial states</h3>", 1)[1].split("</table>", 1)[0]
    assert re.findall(r"<tr><td>([^<]*)</td>", initial) == names
    # the animation's robots, from the JSON island, in robot order
    island = json.loads(re.search(r'<script type="application/json" id="hf-data">(.*?)</script>', text,
                                  re.S).group(1))
    assert [r["name"] for r in island["robots"]] == names
    # the statistics name robots by name: path lengths, and the closest pair of the separation row
    stats = (tmp_path / "r" / "report.md").read_text()
    path_row = next(line for line in stats.splitlines() if line.startswith("| path length per robot"))
    assert [p.split(":")[0].strip() for p in path_row.split("|")[2].split(",")] == names
    assert "robots 1 and" not in stats and "robot 1 to" not in stats


def test_degenerate_runs(run, tmp_path):
    """A run stopped at its first sample, and a failed run whose last row is NaN."""
    import dataclasses

    from hybridform.simulation._trajectory import Termination

    model, traj = run
    one = dataclasses.replace(traj, t=traj.t[:1], states=traj.states[:1], points=traj.points[:1],
                              modes=traj.modes[:1], costs=traj.costs[:1], events=(),
                              termination=Termination.COLLISION, detail="bodies overlap at t = 0")
    write_report(model, one, tmp_path / "one", figure_formats=SVG)
    assert "collision" in (tmp_path / "one" / "index.html").read_text()
    states, points, costs = traj.states.copy(), traj.points.copy(), traj.costs.copy()
    states[-1] = points[-1] = np.nan
    costs[-1] = np.nan
    failed = dataclasses.replace(traj, states=states, points=points, costs=costs,
                                 termination=Termination.INTEGRATION_FAILURE, detail="step size underflow")
    s = run_stats(model, failed)
    assert np.isfinite(s.clearance.value) and s.clearance.value == run_stats(model, traj).clearance.value
    write_report(model, failed, tmp_path / "failed", figure_formats=SVG)
    data = json.loads((tmp_path / "failed" / "events.json").read_text())
    assert data["statistics"]["final_costs"] == [None, None]
    text = (tmp_path / "failed" / "index.html").read_text()
    island = text.split('id="hf-data">')[1].split("</script>")[0]

    def no_nan(c):
        raise AssertionError(f"{c} in the animation JSON: JSON.parse would fail")

    anim = json.loads(island, parse_constant=no_nan)
    assert len(anim["t"]) == len(traj.t) - 1


@settings(max_examples=200, deadline=None)
@given(st.text())
def test_markdown_cells_are_inert(s):
    """Any user string becomes one Markdown table cell: no raw '|', newline or markup, and
    no '<' or '&' that could start HTML, an autolink or an entity in CommonMark (a '<'
    before a letter, '/', '!' or '?'; an '&' before a letter or '#') unless escaped."""
    from hybridform.reporting._writer import _md

    out = _md(s)
    assert "\n" not in out and "\r" not in out
    cleaned = out.replace("\\\\", "")
    assert not re.search(r"(?<!\\)[|*_`\[\]]", cleaned)
    assert not re.search(r"(?<!\\)<(?=[A-Za-z/!?])", cleaned) and not re.search(r"(?<!\\)&(?=[A-Za-z#])", cleaned)


def test_several_certificates_and_certificate_objects(run, stub_figures, tmp_path):
    """A list of certificates (one per formation and level), one given as an object with
    ``to_json()`` like hybridform.certify's Certificate; gains render as a table."""
    model, traj = run

    class Cert:
        def to_json(self):
            return {"formation": "line", "level": "band", "certified": False, "margin": None,
                    "reason": "edge 1-2 grows at the band", "gains": []}

    first = {"formation": "triangle", "level": "global", "certified": True, "margin": 0.02,
             "gains": [{"robot": 1, "neighbor": 2, "gamma": 0.1}, {"robot": 2, "neighbor": 1, "gamma": 0.3}]}
    write_report(model, traj, tmp_path / "r", certificate=[first, Cert()], figure_formats=SVG)
    text = (tmp_path / "r" / "index.html").read_text()
    assert "<h3>triangle — global</h3>" in text and "<h3>line — band</h3>" in text
    assert 'id="cert-verdict-1">certified' in text and 'id="cert-verdict-2">not certified' in text
    assert "<th>robot</th><th>neighbor</th><th>gamma</th>" in text
    saved = json.loads((tmp_path / "r" / "certificate.json").read_text())
    assert [c["level"] for c in saved] == ["global", "band"]
    md = (tmp_path / "r" / "report.md").read_text()
    assert "### triangle — global" in md and "Verdict: **not certified**." in md
    with pytest.raises(TypeError, match="to_json"):
        write_report(model, traj, tmp_path / "bad", certificate=[object()], figure_formats=SVG)
    assert not (tmp_path / "bad").exists()


def test_many_switches_stay_legible(run, tmp_path):
    """300 made-up switches (a chattering run): one table row each, and the run is flagged
    as chattering. (No wall-time bound: timing belongs to benchmarks, not to assertions.)"""
    model, traj = run
    many = _with_events(traj, list(np.linspace(1.0, 3.0, 300)))
    write_report(model, many, tmp_path / "r", figure_formats=SVG)
    assert _parse(tmp_path / "r" / "index.html").rows == 300
    assert run_stats(model, many).chattering


def test_disk_errors_become_report_errors(run, stub_figures, tmp_path, monkeypatch):
    """An OSError while writing (e.g. a full disk) is a ReportError naming DIR; DIR is untouched."""
    model, traj = run
    out = tmp_path / "rep"
    write_report(model, traj, out, figure_formats=SVG)
    before = _tree(out)
    real = Path.write_text

    def full(self, *args, **kwargs):
        if self.name == "report.md":
            raise OSError(28, "No space left on device")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(ReportError, match="No space left on device"):
        write_report(model, traj, out, figure_formats=SVG)
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_provenance(tmp_path):
    import dataclasses
    import shutil
    import subprocess

    from hybridform.reporting._provenance import collect

    src = Path(__file__).resolve().parent.parent / "models" / "fig5_line_triangle.toml"
    import hybridform

    model = hybridform.load(src)
    prov = collect(model)
    assert prov.model_sha256 == hashlib.sha256(src.read_bytes()).hexdigest()
    params = dict(prov.parameters)
    assert params["formations.triangle.gain"] == json.dumps(model.formation("triangle").gain)
    assert params["team.robots"] == "3"
    assert params["team.law"] == '"offset"' and "obstacles[5].center" in params
    assert dict(prov.packages)["numpy"] == np.__version__
    if shutil.which("git"):
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=src.parent, capture_output=True, text=True)
        if head.returncode == 0:
            assert prov.git_commit.removesuffix("+dirty") == head.stdout.strip()
    other = dataclasses.replace(model, formations=(dataclasses.replace(model.formations[0], gain=0.2),
                                                   *model.formations[1:]))
    assert collect(other).model_digest != prov.model_digest
    built = dataclasses.replace(model, source=None)
    assert collect(built).model_sha256 == "none" and collect(built).model_digest == prov.model_digest


def test_provenance_lists_beam_angles_in_degrees_as_a_file_does():
    """Reference: a 16-beam ring is 0°, 22.5°, …, 337.5° (what `sensors = 16` means)."""
    import dataclasses

    from hybridform.model import Avoidance
    from hybridform.reporting._provenance import parameters

    model = dataclasses.replace(synthetic.model(), avoidance=Avoidance())
    params = dict(parameters(model))
    assert json.loads(params["avoidance.angles_deg"]) == [22.5 * k for k in range(16)]
    assert "avoidance.angles" not in params


def test_the_body_diameter_warning_does_not_promise_a_collision():
    """A formation closer than the body diameter collides only if the team gets near it (a
    run may reach its goal first): the warning says so, conditionally."""
    import dataclasses

    from hybridform.model import model_warnings

    m = synthetic.model()
    close = dataclasses.replace(m, team=dataclasses.replace(m.team, radius=0.3))  # 2r = 0.6 > the line's 0.5
    (w,) = [w for w in model_warnings(close) if "body diameter" in w]
    assert "a run that comes close to it ends in a collision" in w and "will end in a collision" not in w


def test_regenerated_figures_are_byte_identical_across_processes(tmp_path):
    """Two fresh interpreters (different hash seeds) render the same figures byte for byte:
    SVG ids (clip paths) come from matplotlib's svg.hashsalt, set by render(), not from
    object ids or random state."""
    import os
    import subprocess
    import sys

    script = ("import sys, synthetic\n"
              "from hybridform.reporting import _plots as P\n"
              "from hybridform.model.summary import summarise\n"
              "m, t = synthetic.run(t_final=3.0)\n"
              "s = summarise(m)\n"
              "figs = [P.formation_shapes(m, [f.target for f in s.formations]), P.trajectory_plot(m, t),\n"
              "        P.cost_plot(m, t)]\n"
              "sys.stdout.buffer.write(b'\\0'.join(P.render(f, 'svg') for f in figs))\n")
    outs = []
    for seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=seed, MPLBACKEND="Agg",
                   PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
        outs.append(subprocess.run([sys.executable, "-c", script], capture_output=True, env=env, check=True,
                                   timeout=300).stdout)
    assert outs[0] == outs[1] and b"clip-path" in outs[0]
