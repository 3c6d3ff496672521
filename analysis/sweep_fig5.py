"""The committed robustness study of Fig. 5: triangle gain × avoidance gain, jittered starts.

Runs ``hybridform sweep models/fig5_line_triangle.toml --study reports/sweep/fig5_gains.toml``
into a fresh directory, writes its page with ``hybridform report --sweep``, and swaps both in
under ``--out`` (default ``reports/sweep``: ``fig5_gains/`` the Parquet dataset,
``fig5_gains_page/`` the page). An existing dataset is replaced only when the new one is
complete.

Usage::

    .venv/bin/python analysis/sweep_fig5.py [--out reports/sweep] [--workers 2] [--quiet]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = "models/fig5_line_triangle.toml"
STUDY = "reports/sweep/fig5_gains.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="reports/sweep", help="directory of fig5_gains/ and fig5_gains_page/")
    ap.add_argument("--workers", type=int, default=None, help="local workers (default: the machine's cores)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    from hybridform.cli import main as cli

    os.chdir(ROOT)  # the rows and the page name the model and study by their repository paths
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data, page = out / "fig5_gains", out / "fig5_gains_page"
    tmp = Path(tempfile.mkdtemp(prefix=".fig5_gains-", dir=out))
    try:
        new = tmp / "fig5_gains"
        argv = ["sweep", MODEL, "--study", STUDY, "--out", str(new)]
        argv += ["--workers", str(args.workers)] if args.workers is not None else []
        argv += ["--quiet"] if args.quiet else []
        code = cli(argv)
        if code != 0:
            return int(code)
        if data.exists():
            shutil.rmtree(data)
        os.rename(new, data)
        # the _study.toml in the dataset names the dataset's final path in its replay comment
        text = (data / "_study.toml").read_text().replace(str(new), str(data))
        (data / "_study.toml").write_text(text)
        return int(cli(["report", "--sweep", str(data), "--out", str(page)]))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
