"""The certificate section of a report: re-checked on embedding, summarised, raw JSON folded.

The Markdown is checked as text; the page in a real headless Chromium (as in
``test_report_browser``: playwright driving the system's chromium), for its height, the
re-check statement and the gains table.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from cases import _chromium  # recurring test models and oracles (tests/cases.py)

import hybridform
from hybridform.certification import _schema, certify
from hybridform.reporting._writer import write_report

ROOT = Path(__file__).resolve().parent.parent
CHAIN = ROOT / "models" / "chain3_limited_range.toml"
SVG = ("svg",)


@pytest.fixture(scope="module")
def chain_run():
    model = hybridform.load(CHAIN)
    return model, hybridform.simulate(model, t_final=2.0)


@pytest.fixture(scope="module")
def certs(chain_run):
    model, _ = chain_run
    band = certify(model, formation="chain", level="band")
    assert band.certified and band.exact_proof is not None  # the chain's band certificate carries a Gram proof
    glob = certify(model, formation="chain", level="global")
    return [json.loads(json.dumps(c.to_json())) for c in (band, glob)]


@pytest.fixture(scope="module")
def reports(chain_run, certs, tmp_path_factory):
    model, traj = chain_run
    base = tmp_path_factory.mktemp("certrep")
    plain = write_report(model, traj, base / "plain", figure_formats=SVG)
    with_cert = write_report(model, traj, base / "cert", certificate=certs, figure_formats=SVG)
    forged = copy.deepcopy(certs[0])
    forged["margin"] *= 2
    forged["digest"] = _schema.sha256({k: v for k, v in forged.items() if k != "digest"})
    bad = write_report(model, traj, base / "forged", certificate=forged, figure_formats=SVG)
    return plain, with_cert, bad


def _section(md: str) -> str:
    return md.split("## Certificates", 1)[1].split("## Provenance", 1)[0]


def test_markdown_summarises_without_raw_json(reports, certs):
    _, index, _ = reports
    md = (index.parent / "report.md").read_text(encoding="utf-8")
    sec = _section(md)
    assert "```" not in sec and '"hybridform_certificate"' not in sec  # no JSON dump
    # two certificates: verdict, statement, summary, gains, checks; the old dump was 420 lines
    assert len(sec.splitlines()) < 120, len(sec.splitlines())
    assert sec.count("Re-checked on embedding") == 2 and "it agrees (certified)" in sec
    assert "| robot | neighbour | γ |" in sec and "| 1 | 2 | 1 |" in sec and "| 3 | 2 | 1 |" in sec
    assert "Verdict: **certified**." in sec and "band" in sec and "exact (rational numbers" in sec
    saved = json.loads((index.parent / "certificate.json").read_text())
    assert saved == certs  # the whole file is kept next to the report


def test_a_forged_certificate_is_shown_as_not_agreeing(reports):
    *_, bad = reports
    md = (bad.parent / "report.md").read_text(encoding="utf-8")
    assert "Verdict: **does not agree**." in md and "the file does NOT agree" in md


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found; install it with: apt-get update && apt-get install -y chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(str(tmp_path_factory.mktemp("chromium-cert")), executable_path=exe,
                                                    headless=True, args=["--no-sandbox", "--disable-gpu"],
                                                    viewport={"width": 1280, "height": 900})
        try:
            yield ctx
        finally:
            ctx.close()


def _height(ctx, index) -> tuple[int, object]:
    page = ctx.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(index.as_uri(), wait_until="load")
    h = page.evaluate("() => document.documentElement.scrollHeight")
    assert errors == []
    return h, page


@pytest.mark.browser
def test_the_certificate_section_in_chromium(browser, reports):
    plain, index, bad = reports
    h0, p0 = _height(browser, plain)
    p0.close()
    h1, page = _height(browser, index)
    # two certificates add their summaries, gains and checks tables: the old nested-list dump
    # made the whole chain page 13,843 px tall; 4,000 px for both is roughly four screens
    assert h1 - h0 < 4000, (h0, h1)
    statement = page.locator(".cert-recheck").first.inner_text()
    assert statement.startswith("Re-checked on embedding") and "it agrees (certified)" in statement
    assert page.locator("#cert-verdict-1").inner_text() == "certified"
    rows = page.locator(".cert-gains").first.locator("tbody tr")
    assert rows.count() == 4
    assert [rows.nth(0).locator("td").nth(j).inner_text() for j in range(3)] == ["1", "2", "1"]
    raw = page.locator("#certificate details").first
    assert raw.get_attribute("open") is None and not raw.locator("pre").is_visible()  # folded away
    raw.locator("summary").click()
    assert raw.locator("pre").is_visible() and '"exact_proof"' in raw.locator("pre").inner_text()
    page.close()
    _, page = _height(browser, bad)
    assert page.locator("#cert-verdict-1").inner_text() == "does not agree"
    assert "does NOT agree" in page.locator(".cert-recheck").first.inner_text()
    page.close()
