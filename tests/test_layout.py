"""The tree is the architecture: layers, light imports, no shadowed modules.

References: import-linter's contracts in pyproject.toml (the layers cli > reporting >
simulation | certification > symbolic > model, and a model stage free of CasADi, cvxpy and
Clarabel), Python's own import system (``sys.modules`` after a fresh interpreter runs
``hybridform check``) and the AST of every package module.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "hybridform"


def test_import_linter_contracts_are_kept():
    exe = shutil.which("lint-imports", path=os.path.dirname(sys.executable))
    assert exe, "lint-imports (import-linter, a test dependency) is not installed beside this python"
    proc = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout


def test_check_loads_neither_casadi_nor_scipy_optimize():
    script = ("import sys\n"
              "from hybridform.cli import main\n"
              "code = main(['check', 'models/fig5_line_triangle.toml'])\n"
              "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('casadi', 'cvxpy', 'clarabel', 'matplotlib')"
              " or m.startswith('scipy.optimize'))\n"
              "print('HEAVY', heavy)\n"
              "sys.exit(code)\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "HEAVY []" in proc.stdout, proc.stdout[-500:]


def test_public_functions_do_not_shadow_modules():
    import hybridform
    from hybridform import certification, simulation

    assert callable(hybridform.simulate) and callable(hybridform.certify) and callable(hybridform.sweep)
    # the facade's entry points validate the model first (once per object), then call the stage's
    assert hybridform.certify.__wrapped__ is certification.certify
    assert hybridform.simulate.__wrapped__ is simulation.simulate
    assert hybridform.Level is certification.Level
    assert certification.Level("band").claim
    for name in hybridform.__all__:
        assert getattr(hybridform, name) is not None
    from hybridform import symbolic

    assert callable(symbolic.build)


def _function_local_imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for sub in ast.walk(node):
                if isinstance(sub, ast.ImportFrom) and (sub.level > 0 or (sub.module or "").startswith("hybridform")):
                    out.append((sub.lineno, sub.module))
                elif isinstance(sub, ast.Import) and any(a.name.startswith("hybridform") for a in sub.names):
                    out.append((sub.lineno, sub.names[0].name))
    return out


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_no_function_local_imports_of_package_modules(path):
    # a function-local import of a package module hides a dependency (or an import cycle)
    # from the reader and from import-linter; heavy third-party imports may stay local
    assert _function_local_imports(path) == []


def test_stages_are_packages_and_no_flat_modules_remain():
    stages = {"model", "symbolic", "simulation", "certification", "reporting", "cli"}
    assert stages <= {p.name for p in PKG.iterdir() if (p / "__init__.py").exists()}
    flat = sorted(p.name for p in PKG.glob("*.py"))
    assert flat == ["__init__.py", "__main__.py", "_files.py", "_version.py", "errors.py"]


@pytest.mark.parametrize("leaf", ["_files.py", "_version.py", "errors.py"])
def test_leaf_modules_import_nothing_of_the_package(leaf):
    # every stage may import these (the version, the atomic writer, the errors), so they must
    # import no stage back: that would be a cycle import-linter's layers do not cover
    tree = ast.parse((PKG / leaf).read_text(encoding="utf-8"))
    mods = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert [m for m in mods if m.startswith("hybridform")] == []


def test_no_module_imports_the_version_from_the_facade():
    # `from hybridform import __version__` inside the package runs the facade from a stage
    offenders = [str(p.relative_to(PKG)) for p in PKG.rglob("*.py") if p.name != "__init__.py" or p.parent != PKG
                 if "from hybridform import __version__" in p.read_text(encoding="utf-8")]
    assert offenders == []


def _string_imports(path: Path) -> list[str]:
    """The module names passed as string literals to ``importlib.import_module`` (and the
    ``verb_module`` defaults the CLI imports by name)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module" and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            out.append(node.args[0].value)
        if isinstance(node, ast.keyword) and node.arg == "verb_module" and isinstance(node.value, ast.Constant) \
                and isinstance(node.value.value, str):
            out.append(node.value.value)
    return out


LAYER = {"model": 0, "symbolic": 1, "simulation": 2, "certification": 2, "reporting": 3, "cli": 4}


@pytest.mark.parametrize("path", sorted(PKG.rglob("*.py")), ids=lambda p: str(p.relative_to(PKG)))
def test_string_imports_keep_the_layers(path):
    """A lazy ``import_module("hybridform.x")`` escapes import-linter: the same rules, here.
    A module may import by name its own stage or an earlier one — another stage only through
    that stage's package (its public names), never a private module of it."""
    rel = path.relative_to(PKG).parts
    own = rel[0] if len(rel) > 1 else None
    for name in _string_imports(path):
        parts = name.split(".")
        if parts[0] != "hybridform" or len(parts) == 1:
            continue
        stage = parts[1]
        assert own is None or LAYER.get(stage, -1) <= LAYER[own], f"{path}: {name} is a later stage"
        if stage != own:
            assert len(parts) == 2 or not parts[2].startswith("_"), f"{path}: {name} is private to {stage}"


# imports of another stage's private module still to be moved to that stage's public names
# (their modules are owned with those stages); nothing may be added to this list
_PRIVATE_PENDING = {("reporting/_sweep_page.py", "hybridform.simulation._campaign"),
                    ("simulation/_dynamics.py", "hybridform.symbolic._formation")}


def test_stages_use_each_others_public_names():
    """A stage imports another stage through its package (``hybridform.simulation``), never
    a private module of it (``hybridform.simulation._runstats``): the package is the contract."""
    found = set()
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG)
        own = rel.parts[0] if len(rel.parts) > 1 else None
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("hybridform."):
                parts = node.module.split(".")
                if len(parts) > 2 and parts[1] != own and parts[2].startswith("_") and parts[1] != "_files":
                    found.add((rel.as_posix(), node.module))
    assert found <= _PRIVATE_PENDING, sorted(found - _PRIVATE_PENDING)


def test_test_modules_share_cases_through_one_module():
    """Recurring test models and oracles live in tests/cases.py (and the oracle modules
    reference/compiled/synthetic); a test module never imports another test module."""
    import re as _re

    here = Path(__file__).resolve().parent
    offenders = [f"{p.name}: {m.group(0)}" for p in sorted(here.glob("test_*.py"))
                 for m in _re.finditer(r"(?m)^\s*(from|import)\s+(tests\.)?test_\w+", p.read_text(encoding="utf-8"))]
    assert offenders == []
