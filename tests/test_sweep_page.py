"""The page of a sweep: outcomes named and coloured in the map itself (no detached numbered
legend), each cell a link to its row of the cell table with the command that replays its runs,
honest axis labels, numbers as written in the study (not 0.15000000000000002). The reference
of every count and command is the sweep's own rows (read_results)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from hybridform.cli import main
from hybridform.reporting._sweep_page import outcome_label
from hybridform.simulation import _campaign as campaign

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

STUDY = """
[sweep]
seed = 3
runs = 2
jitter = { position = 0.05 }
[[sweep.vary]]
field = "formations.triangle.gain"
linspace = [0.05, 0.3, 6]
[[sweep.vary]]
field = "avoidance.gain"
values = [0.5, 1.0]
"""


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("page")
    (tmp / "s.toml").write_text(STUDY)
    out, page = tmp / "out", tmp / "page"
    assert main(["sweep", str(FIG5), "--study", str(tmp / "s.toml"), "--out", str(out), "--workers", "0",
                 "--quiet"]) == 0
    assert main(["report", "--sweep", str(out), "--out", str(page)]) == 0
    return out, page


def _svg_texts(svg: str) -> list[str]:
    """The texts matplotlib drew (it writes each as a comment beside its glyph paths)."""
    return [t.strip() for t in re.findall(r"<!-- (.*?) -->", svg, re.S)]


def test_outcome_map_names_outcomes_in_its_cells(page):
    out, pg = page
    rows = [r for r in campaign.read_results(out).to_pylist() if r["termination"] != "error"]
    svg = (pg / "figures" / "outcome_map.svg").read_text()
    texts = " ".join(_svg_texts(svg))
    summ = json.loads((pg / "summary.json").read_text())
    assert len(summ["outcome_map"]) == 12
    for c in summ["outcome_map"]:
        cell = [r for r in rows if (round(r["formations.triangle.gain"], 12), r["avoidance.gain"]) == tuple(c["cell"])]
        labels = [outcome_label(r) for r in cell]
        assert c["runs"] == len(cell) and c["share"] == labels.count(c["outcome"]) / len(cell)
        share = f"{100 * c['share']:.0f} % of {len(cell)}"
        first_words = c["outcome"].split()[0]
        assert share in texts and first_words in texts
    assert not re.search(r"\b1: ", texts), "a numbered legend is back"


def test_cells_link_to_their_replay_commands(page):
    out, pg = page
    html = (pg / "index.html").read_text()
    rows = {r["run_id"]: r for r in campaign.read_results(out).to_pylist()}
    summ = json.loads((pg / "summary.json").read_text())
    for c in summ["outcome_map"]:
        assert f'<a xlink:href="#{c["id"]}">' in html  # the cell in the inline map is a link ...
        row = re.search(rf'<tr id="{c["id"]}">(.*?)</tr>', html, re.S).group(1)  # ... to its row
        m = re.search(r"hybridform simulate (\S+) --study (\S+) --run (\d+)", row)
        assert m and m.group(2) == f"{out}/_study.toml" and m.group(3) == str(c["run_id"])
        r = rows[c["run_id"]]
        assert outcome_label(r) == c["outcome"] and [round(r["formations.triangle.gain"], 12),
                                                     r["avoidance.gain"]] == c["cell"]
    assert 'target="_blank"' not in html
    for w in summ["worst_by_clearance"]:
        assert f'<tr id="run-{w["run_id"]}">' in html and w["replay"] in html


def test_axis_labels_say_what_they_count(page):
    _, pg = page
    assert "switches" in _svg_texts((pg / "figures" / "switch_times.svg").read_text())
    sep = _svg_texts((pg / "figures" / "separation.svg").read_text())
    assert "smallest distance between two robots' bodies [m]" in sep and "body gap" not in " ".join(sep)
    assert "runs" in _svg_texts((pg / "figures" / "first_switch.svg").read_text())


def test_numbers_are_shown_as_the_study_wrote_them(page):
    _, pg = page
    html = (pg / "index.html").read_text()
    md = (pg / "report.md").read_text()
    assert "0.15000000000000002" not in html and "0.15000000000000002" not in md
    assert "0.15" in html
    assert "0.15" in _svg_texts((pg / "figures" / "outcome_map.svg").read_text())
