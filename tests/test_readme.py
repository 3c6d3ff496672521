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


def _shell_commands() -> list[str]:
    """Every `hybridform` command line the README shows in a code block (``$ `` prompts
    and ``bash`` blocks), comments cut off."""
    out, fence = [], None
    for line in (ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fence = None if fence is not None else line[3:].strip()
            continue
        if fence in ("", "bash"):
            line = line.removeprefix("$ ").split("  #")[0].strip()
            if re.match(r"(\S*/)?hybridform ", line):
                out.append(line)
    return out


def test_readme_commands_name_the_venv_and_parse():
    """Each command runs as shown from a fresh clone after `.ci/setup`: it names the venv's
    executable, and the parser (with the idle-option rules) accepts its verb and options."""
    import shlex

    from hybridform.cli._arguments import parser, refuse_idle_options

    commands = _shell_commands()
    assert len(commands) >= 8
    for cmd in commands:
        argv = shlex.split(cmd)
        assert argv[0] == ".venv/bin/hybridform", cmd
        args = parser().parse_args(argv[1:])
        refuse_idle_options(args)


def test_readme_certify_sample_is_what_certify_prints(tmp_path):
    """The first three lines of the README's certify transcript are the command's output."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("$ .venv/bin/hybridform certify models/chain3_limited_range.toml --level band --json cert.json\n",
                       1)[1]
    shown = block.splitlines()[:3]
    proc = subprocess.run([sys.executable, "-m", "hybridform", "certify", "models/chain3_limited_range.toml",
                           "--level", "band", "--json", str(tmp_path / "cert.json")], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[:3] == shown


def test_simulate_certify_and_report_run_without_the_sweeps_dependencies(tmp_path):
    """The README's minimal install: dask, distributed, pyarrow (and pandas) absent —
    blocked in sys.modules, so any import of them fails — and check, simulate, certify and
    report still run."""
    script = ("import sys\n"
              "for m in ('dask', 'distributed', 'pyarrow', 'pandas'):\n"
              "    sys.modules[m] = None\n"
              "from hybridform.cli import main\n"
              "codes = [main(['check', 'models/fig5_line_triangle.toml']),\n"
              f"         main(['simulate', 'models/fig5_line_triangle.toml', '--json', {str(tmp_path / 'r.json')!r}]),\n"
              "         main(['certify', 'models/chain3_limited_range.toml', '--level', 'pointwise']),\n"
              f"         main(['report', 'models/fig1_triangle.toml', '--out', {str(tmp_path / 'rep')!r}, '--no-png',\n"
              "               '--quiet'])]\n"
              "print('CODES', [int(c) for c in codes])\n")
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env=env)
    assert "CODES [0, 0, 0, 0]" in proc.stdout, proc.stderr[-2000:]
