"""The README's Python snippets run as written (in order, as one session, from the repository root).

Reference: the README itself; a snippet that raises is a broken promise to a newcomer.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_python_snippets_run(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)
    assert blocks, "the README shows no Python snippet"
    script = tmp_path / "readme_snippets.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    env = dict(os.environ, HYBRIDFORM_CACHE=os.environ.get("HYBRIDFORM_CACHE", str(tmp_path / "cache")))
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
