"""The report page in a real headless Chromium (Debian's ``chromium`` package).

Driven by playwright with ``executable_path`` pointing at the system browser —
playwright's own browser download is never used. The browser is looked up as
``$HYBRIDFORM_CHROMIUM`` (which must then exist), then ``chromium`` / ``chromium-browser``
on PATH, then ``/usr/bin/chromium``; the tests skip (with that reason) only when none
exists. A browser that is found but fails to start is a failure.
A missing playwright package is a failure, not a skip: it is a test dependency
(``pip install -e .[test]``).

Set ``HYBRIDFORM_SCREENSHOT=path.png`` to keep a full-page screenshot of the report.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
import synthetic
from cases import _chromium  # recurring test models and oracles (tests/cases.py)

from hybridform.reporting._writer import write_report

pytestmark = pytest.mark.browser

FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser_context(tmp_path_factory):
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found ($HYBRIDFORM_CHROMIUM, chromium on PATH, /usr/bin/chromium); "
                    "install it with: apt-get update && apt-get install -y chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:  # a test dependency, not an environment limitation: fail loudly
        pytest.fail(f"playwright is not installed ({exc}); pip install -e '.[test]'")
    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(str(tmp_path_factory.mktemp("chromium-profile")),
                                                    executable_path=exe, headless=True, args=FLAGS,
                                                    viewport={"width": 1280, "height": 900})
        try:
            yield ctx
        finally:
            ctx.close()


class _Page:
    """A loaded page plus everything it logged or requested."""

    def __init__(self, ctx, index: Path):
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.dialogs: list[str] = []
        self.page = ctx.new_page()
        self.page.on("console", lambda m: self.errors.append(f"console.{m.type}: {m.text}")
                     if m.type in ("error", "warning") else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("dialog", lambda d: (self.dialogs.append(d.message), d.dismiss()))
        self.page.goto(index.as_uri(), wait_until="load")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    model, traj = synthetic.run()
    out = tmp_path_factory.mktemp("browser") / "report"
    return model, traj, write_report(model, traj, out, figure_formats=("svg",))


def test_page_loads_clean_and_animation_plays(browser_context, report):
    model, traj, index = report
    p = _Page(browser_context, index)
    page = p.page
    events = json.loads((index.parent / "events.json").read_text())["events"]
    assert page.locator("#events tbody tr").count() == len(events) == 2
    assert page.locator("#anim-mode").text_content() == model.formations[0].name

    t_before = float(page.get_attribute("#anim-time", "data-t"))
    page.click("#anim-play")
    # a function, not a string: the page's CSP forbids eval, and a string predicate is eval'd
    page.wait_for_function("t0 => parseFloat(document.getElementById('anim-time').dataset.t) > t0 + 0.05",
                           arg=t_before, timeout=10_000)
    assert page.get_attribute("#anim-play", "aria-pressed") == "true"
    page.click("#anim-play")  # pause: time stops advancing
    t_paused = float(page.get_attribute("#anim-time", "data-t"))
    page.wait_for_timeout(300)
    assert float(page.get_attribute("#anim-time", "data-t")) == t_paused > t_before

    # the slider's last frame shows the final mode; clicking event 1 jumps to its time and new mode
    page.eval_on_selector("#anim-slider", "el => { el.value = el.max; el.dispatchEvent(new Event('input')); }")
    assert float(page.get_attribute("#anim-time", "data-t")) == pytest.approx(traj.t[-1], abs=1e-5)
    page.click("#events tbody tr:nth-child(1)")
    assert float(page.get_attribute("#anim-time", "data-t")) == pytest.approx(traj.events[0].t, abs=1e-5)
    assert page.locator("#anim-mode").text_content() == traj.events[0].target
    shown = page.locator("#anim-costs").text_content()
    assert shown.startswith(f"G[{model.formations[0].name}] = ") and shown.count("G[") == len(model.formations)

    shot = os.environ.get("HYBRIDFORM_SCREENSHOT")
    if shot:
        page.screenshot(path=shot, full_page=True)
    assert p.errors == []
    assert [u for u in p.requests if not u.startswith(("file:", "data:"))] == []
    page.close()


def test_hostile_names_stay_text(browser_context, tmp_path):
    hostile = "<script>alert(1)</script>"
    model, traj = synthetic.run(synthetic.model(triangle_name=hostile, name='<img src=x onerror="alert(2)">'))
    index = write_report(model, traj, tmp_path / "r", figure_formats=("svg",),
                         certificate={"certified": True, "note": "<script>alert(4)</script>"})
    p = _Page(browser_context, index)
    body = p.page.inner_text("body")
    assert hostile in body and '<img src=x onerror="alert(2)">' in body
    assert p.page.locator("#anim-mode").text_content() == hostile
    assert p.page.locator("#cert-verdict-1").text_content() == "certified"
    assert p.dialogs == [] and p.errors == []
    p.page.close()


def test_failed_run_page_has_no_script_errors(browser_context, tmp_path):
    """A run that failed with a non-finite last row: the page must still load and play
    cleanly (with the sensing-links overlay on)."""
    import dataclasses

    import numpy as np

    from hybridform.model import Sensing
    from hybridform.simulation._trajectory import Termination

    model, traj = synthetic.run(t_final=2.0)
    model = dataclasses.replace(model, sensing=Sensing(range=1.2))  # and the sensing-links overlay
    states, points = traj.states.copy(), traj.points.copy()
    states[-1] = points[-1] = np.nan
    failed = dataclasses.replace(traj, states=states, points=points, termination=Termination.INTEGRATION_FAILURE)
    p = _Page(browser_context, write_report(model, failed, tmp_path / "r", figure_formats=("svg",)))
    assert p.page.locator("#termination").text_content() == Termination.INTEGRATION_FAILURE.value
    p.page.check("#anim-sensing")
    p.page.select_option("#anim-speed", "4")  # play to the end in 0.5 s of wall time
    p.page.click("#anim-play")
    p.page.wait_for_function("() => document.getElementById('anim-play').textContent === 'Play'", timeout=10_000)
    assert float(p.page.get_attribute("#anim-time", "data-t")) == pytest.approx(traj.t[-2], abs=1e-5)
    assert p.errors == []
    p.page.close()


def _reference_graph(points, delta):
    """The sensing graph at one sample by plain loops (math.hypot), and whether it is
    connected (a flood fill from robot 0): independent of the report's code."""
    import math

    n = len(points)
    pairs = [(i, k) for i in range(n) for k in range(i + 1, n)
             if math.hypot(points[i][0] - points[k][0], points[i][1] - points[k][1]) <= delta]
    seen, front = {0}, [0]
    while front:
        v = front.pop()
        for a, b in pairs:
            for u, w in ((a, b), (b, a)):
                if u == v and w not in seen:
                    seen.add(w)
                    front.append(w)
    return pairs, len(seen) == n


def test_animation_shows_the_sensing_graph_of_each_frame(browser_context, tmp_path):
    """Under [sensing] the page draws each frame's in-range pairs (on by default) and reads
    out their count and whether the graph is connected; checked at every 25th frame and the
    first disconnected one against the pairs computed here from the run's positions."""
    import dataclasses

    from hybridform.model import Sensing

    model, traj = synthetic.run()
    delta = 1.2  # the synthetic run's pair distances cross 1.2 m: the graph changes, and disconnects
    model = dataclasses.replace(model, sensing=Sensing(range=delta))
    p = _Page(browser_context, write_report(model, traj, tmp_path / "r", figure_formats=("svg",)))
    assert p.page.is_checked("#anim-sensing")
    assert int(p.page.get_attribute("#anim-slider", "max")) == len(traj.t) - 1  # one frame per sample
    states = set()
    ref = [_reference_graph(pts, delta) for pts in traj.points]
    frames = sorted(set(range(0, len(traj.t), 25)) | {next(k for k, (_, c) in enumerate(ref) if not c)})
    for k in frames:
        p.page.eval_on_selector("#anim-slider", "(el, k) => { el.value = String(k); el.dispatchEvent(new Event('input')); }",
                                k)
        pairs, conn = ref[k]
        assert int(p.page.get_attribute("#anim-graph", "data-links")) == len(pairs), k
        assert p.page.get_attribute("#anim-graph", "data-connected") == ("true" if conn else "false"), k
        states.add((len(pairs), conn))
    assert len(states) >= 2 and any(not c for _, c in states)  # both kinds of frames were checked
    assert p.errors == []
    p.page.close()


def test_decentralised_page_shows_per_robot_statistics(browser_context, tmp_path):
    """The Fig. 5 decentralised report in Chromium: the scenario states robot scope and the
    local cost, the statistics are per robot (its dwell table has one row per robot stay,
    recounted here from the events), the team view is labelled, and nothing errs."""
    import hybridform as hf

    model = hf.load("models/fig5_decentralised.toml")
    traj = hf.simulate(model)
    p = _Page(browser_context, write_report(model, traj, tmp_path / "r", figure_formats=("svg",)))
    scope = p.page.locator("#scope").inner_text()
    assert scope.startswith("robot (decentralised)") and 'local_cost = "incident"' in scope
    stays = sum(1 + sum(e.robot == i for e in traj.events) for i in range(model.team.robots))
    assert p.page.locator("#robot-dwells tbody tr").count() == stays
    assert p.page.locator("h3", has_text="Team view").count() == 1
    stats = p.page.locator("#stats").inner_text()
    assert "chattering (per robot: a robot's own switches)\tno" in stats
    shot = os.environ.get("HYBRIDFORM_SCREENSHOT")
    if shot:
        p.page.screenshot(path=shot, full_page=True)
    assert p.errors == []
    p.page.close()


def test_animation_has_axes_a_scale_bar_and_labelled_obstacles(browser_context, report):
    """The canvas records what it drew: the obstacles' labels O1, O2 (as in the figures'
    caption and the obstacle table), coordinate ticks, and a scale bar of 1, 2 or 5 × 10^k m
    whose length in pixels is that many metres at the canvas's own pixels per metre."""
    import re

    model, _traj, index = report
    p = _Page(browser_context, index)
    data = p.page.eval_on_selector("#anim-canvas", "el => Object.assign({}, el.dataset)")
    assert data["obstacles"] == " ".join(f"O{k + 1}" for k in range(len(model.obstacles)))
    m = re.fullmatch(r"([0-9.]+) m", data["scaleBar"])
    assert m, data
    bar = float(m.group(1))
    mantissa = bar / 10 ** math.floor(math.log10(bar))
    assert any(abs(mantissa - c) < 1e-9 for c in (1, 2, 5))
    assert float(data["scalePx"]) == pytest.approx(bar * float(data["pxPerM"]), rel=1e-12)
    xs = [float(v) for v in data["xTicks"].split()]
    assert len(xs) >= 3 and all(b > a for a, b in zip(xs, xs[1:], strict=False))
    assert p.errors == []
    p.page.close()
