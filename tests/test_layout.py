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
    assert hybridform.certify is certification.certify and hybridform.simulate is simulation.simulate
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
    assert flat == ["__init__.py", "__main__.py", "errors.py"]
