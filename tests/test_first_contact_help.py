"""Help and docs: every verb explains itself, the docs point only at things that exist.

Each verb's ``--help`` has a description, its exit codes and examples; the top-level help
names the cache variable and the README; ``-V`` prints the version; ``certify`` shows that
``--level`` is required unless ``--verify``. No product text points to internal files or
issue numbers; the README's commands use ``.venv/bin/python`` and the Quick start's two
commands are the ones ``.ci/run`` runs; a second ``.ci/setup`` installs nothing.
"""

from __future__ import annotations

import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from hybridform import __version__
from hybridform.cli._program import main

ROOT = Path(__file__).resolve().parents[1]
VERBS = ("check", "simulate", "certify", "report")


def _help(*argv: str) -> str:
    proc = subprocess.run([sys.executable, "-m", "hybridform", *argv, "--help"], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_help_has_a_description_exit_codes_and_examples(verb):
    text = _help(verb)
    usage, _, rest = text.partition("\n\n")
    assert rest and not rest.startswith(("positional", "options")), "no description after the usage line"
    assert "exit codes:" in text and "examples:" in text
    codes = " ".join(text.split("exit codes:")[1].split("examples:")[0].split())
    assert re.search(r"\b0 ", codes) and "2 invalid input" in codes and "130 interrupted" in codes
    examples = [line.strip() for line in text.split("examples:")[1].splitlines() if line.strip()]
    assert examples and all(e.startswith(f"hybridform {verb} ") for e in examples)
    for e in examples:  # the examples name files that exist
        for word in e.split():
            if word.startswith("models/"):
                assert (ROOT / word).is_file(), word


def test_top_level_help_names_the_cache_and_the_readme():
    text = _help()
    assert "HYBRIDFORM_CACHE" in text and "README.md" in text and "HYBRIDFORM_DEBUG" in text
    for verb in VERBS:
        assert verb in text


def test_dash_capital_v_prints_the_version():
    proc = subprocess.run([sys.executable, "-m", "hybridform", "-V"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == f"hybridform {__version__}"


def test_certify_shows_level_as_required_unless_verify(capsys):
    usage = _help("certify").split("\n\n")[0]
    assert "MODEL --level {" in usage and "--verify CERT" in usage
    assert "[--level" not in usage
    code = main(["certify", str(ROOT / "models" / "chain3_limited_range.toml")])
    assert code == 2 and "--level is required" in capsys.readouterr().err


def _product_files():
    for path in sorted((ROOT / "hybridform").rglob("*")):
        if path.is_file() and path.suffix in (".py", ".c", ".h", ".j2", ".js", ".css"):
            yield path
    yield from sorted((ROOT / "models").glob("*.toml"))
    yield from _readmes()


def _readmes():
    """README.md and the hand-written notes its measurements and method detail moved to
    (the generated reports/paper and reports/decentralised pages are their scripts' output)."""
    yield ROOT / "README.md"
    for name in ("simulate/README.md", "certify/README.md", "certify/gain_sets/NOTES.md", "sweep/NOTES.md"):
        yield ROOT / "reports" / name


DANGLING = re.compile(r"DESIGN\.md|STYLE\.md|/work/shared|once issue|issue #\d|issue \d+\b", re.I)


def test_no_product_text_points_at_internal_files_or_issue_numbers():
    hits = []
    for path in _product_files():
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if DANGLING.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert hits == []


@pytest.mark.parametrize("path", list(_readmes()), ids=lambda p: str(p.relative_to(ROOT)))
def test_readme_commands_use_the_venv_python(path):
    text = path.read_text(encoding="utf-8")
    bare = [m.group(0) for m in re.finditer(r"(?<![/\w.])python3? (-m |analysis/)\S*", text)]
    assert bare == []
    for script in set(re.findall(r"\.venv/bin/python (analysis/\w+\.py)", text)):
        assert (ROOT / script).is_file(), script


def test_quick_start_is_two_commands_and_ci_runs_the_second():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## Quick start", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    assert block.strip().splitlines() == [
        "bash .ci/setup && .venv/bin/hybridform report models/fig5_line_triangle.toml --out out/fig5",
        "bash .ci/setup && .venv/bin/python -m pytest",
    ]
    assert "bash .ci/setup && .venv/bin/python -m pytest" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


def test_a_second_ci_setup_installs_nothing(tmp_path):
    """.ci/setup in a copy of the checkout whose .venv is already set up (a stamp of this
    pyproject.toml and checkout, hybridform importable from it): the fake python logs its
    arguments; a pip call would show there."""
    clone = tmp_path / "clone"
    (clone / ".ci").mkdir(parents=True)
    (clone / ".ci" / "setup").write_bytes((ROOT / ".ci" / "setup").read_bytes())
    (clone / "pyproject.toml").write_bytes((ROOT / "pyproject.toml").read_bytes())
    (clone / ".ci" / "constraints.txt").write_bytes((ROOT / ".ci" / "constraints.txt").read_bytes())
    (clone / "hybridform").mkdir()
    (clone / "hybridform" / "__init__.py").write_text("", encoding="utf-8")
    log = tmp_path / "calls.log"
    fake = clone / ".venv" / "bin" / "python"
    fake.parent.mkdir(parents=True)
    # the fake never runs pip or venv: if the check failed, a real install would put this
    # throw-away clone into the interpreter that runs the tests
    fake.write_text(f'#!/bin/sh\necho "$@" >> {log}\ncase "$*" in *pip*|*venv*) exit 97;; esac\n'
                    f'cd {clone} && exec {sys.executable} "$@"\n', encoding="utf-8")
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    digests = subprocess.run(["sha256sum", "pyproject.toml", ".ci/constraints.txt"], cwd=clone, capture_output=True,
                             text=True, check=True).stdout.split()[::2]
    (clone / ".venv" / ".hybridform-setup").write_text(f"{digests[0]} {digests[1]} pinned {clone}\n",
                                                       encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(["bash", ".ci/setup"], cwd=clone, capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == "", proc.stderr
    calls = log.read_text(encoding="utf-8")
    assert "import os, hybridform" in calls and "pip" not in calls


def test_tests_and_analysis_carry_their_derivations_not_pointers_to_internal_notes():
    # a derivation a test relies on is written next to it (docstring or comment), not cited
    # from a design note users do not have
    pointer = re.compile(r"DESIGN(\.md)? ?§|DESIGN\.md|STYLE\.md|/work/shared")
    hits = [f"{p.relative_to(ROOT)}:{n}"
            for p in sorted((ROOT / "tests").glob("*.py")) + sorted((ROOT / "analysis").glob("*.py"))
            for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1)
            if pointer.search(line) and "re.compile" not in line]
    assert hits == []


def test_ci_installs_the_pinned_versions():
    """.ci/setup installs from .ci/constraints.txt (exact versions of every dependency,
    hybridform itself excluded), and the set-up venv holds exactly those versions."""
    from importlib import metadata

    text = (ROOT / ".ci" / "setup").read_text(encoding="utf-8")
    assert '"${pins[@]}" -e ".[test]"' in text and "pins=(-c .ci/constraints.txt)" in text
    pins = dict(line.split("==") for line in (ROOT / ".ci" / "constraints.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert "hybridform" not in pins and {"casadi", "numpy", "cvxpy", "matplotlib", "pytest"} <= set(pins)
    if os.environ.get("HYBRIDFORM_UNPINNED") != "1":
        for name in ("casadi", "numpy", "scipy", "cvxpy", "clarabel", "matplotlib"):
            assert metadata.version(name) == pins[name], name
