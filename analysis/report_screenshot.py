"""Simulate a model, write its report, and screenshot the page in headless Chromium.

Regenerates the README's report screenshot (``reports/fig5_report.png``) and the committed
report it shows (``reports/fig5/``). The browser is Debian's ``chromium`` driven by
playwright (``executable_path``; playwright's own browser download is never used). The
screenshot is the top of the page down to the event table (``--full`` for all of it).

Run::

    .venv/bin/python analysis/report_screenshot.py models/fig5_line_triangle.toml \\
        --out reports/fig5 --png reports/fig5_report.png
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile

FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


def screenshot(index, png: str, *, width: int = 1280, full: bool = False, chromium: str | None = None) -> str:
    """Screenshot ``index`` (a path to index.html) into ``png``; returns the browser version."""
    from pathlib import Path

    from playwright.sync_api import sync_playwright

    exe = chromium or shutil.which("chromium") or "/usr/bin/chromium"
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(profile, executable_path=exe, headless=True, args=FLAGS,
                                                    viewport={"width": width, "height": 900})
        try:
            page = ctx.new_page()
            page.goto(Path(index).resolve().as_uri(), wait_until="load")
            if full:
                page.screenshot(path=png, full_page=True)
            else:
                # from the top down to the end of the event table
                bottom = page.evaluate("() => { const e = document.getElementById('events-section');"
                                       " return e.getBoundingClientRect().bottom + window.scrollY; }")
                page.set_viewport_size({"width": width, "height": int(bottom) + 16})
                page.screenshot(path=png)
            version = ctx.browser.version if ctx.browser else "unknown"
        finally:
            ctx.close()
    return version


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model", help="model file (TOML)")
    p.add_argument("--out", required=True, help="report directory")
    p.add_argument("--png", required=True, help="screenshot file (PNG)")
    p.add_argument("--width", type=int, default=1280, help="viewport width [px]")
    p.add_argument("--full", action="store_true", help="the whole page, not just down to the event table")
    p.add_argument("--chromium", default=None, help="browser executable (default: chromium on PATH)")
    args = p.parse_args(argv)

    import hybridform

    model = hybridform.load(args.model)
    traj = hybridform.simulate(model)
    index = hybridform.write_report(model, traj, args.out)
    version = screenshot(index, args.png, width=args.width, full=args.full, chromium=args.chromium)
    print(f"{model.name}: {len(traj.events)} switches, {traj.termination.value}; report {index}; "
          f"screenshot {args.png} (Chromium {version})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
