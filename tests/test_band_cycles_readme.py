"""The band-cycles numbers in reports/certify/README.md are the script's, not hand-copied.

Reference: ``analysis/band_cycles.py``'s own ``readme_block`` applied to the rows of the
committed ``band_cycles.json`` (the run's output), and the committed ``band_cycles.txt``.
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REPORTS = ROOT / "reports" / "certify"


def _script():
    spec = importlib.util.spec_from_file_location("band_cycles", ROOT / "analysis" / "band_cycles.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_readme_block_is_generated_from_the_json():
    bc = _script()
    rows = json.loads((REPORTS / "band_cycles.json").read_text())["rows"]
    readme = (REPORTS / "README.md").read_text(encoding="utf-8")
    assert bc.readme_block(rows) in readme


def test_the_totals_agree_with_the_table():
    text = (REPORTS / "band_cycles.txt").read_text(encoding="utf-8")
    # the verdict column follows the verify[s] column (a number or "-")
    verdicts = re.findall(r"^(?!graph)\S.*\s(?:-|\d+\.\d+)\s+(LP|SOS|exact|neither)(?:\s|$)", text, flags=re.M)
    rows = json.loads((REPORTS / "band_cycles.json").read_text())["rows"]
    assert len(verdicts) == len(rows)  # one table row per search
    readme = (REPORTS / "README.md").read_text(encoding="utf-8")
    m = re.search(r"Totals over the (\d+) searches: (\d+) LP", readme)
    assert m and int(m.group(1)) == len(rows) and int(m.group(2)) == verdicts.count("LP")
