"""Test configuration: the helper-module path and the ``golden`` marker's environment gate.

Golden tests assert values recorded from the code itself (switch times pinned at 1e-9 s,
committed report files, byte-identical pages): they lock a refactoring, they do not check
correctness. Each carries the environment its values were recorded (or last verified)
under, as ``@pytest.mark.golden(recorded={...})`` with the keys of
:func:`golden_environment`; where the current environment differs in any key the test is
skipped with a reason naming the differences — a different compiler or library may move a
sensitive switch time by more than the pin without anything being wrong. Correctness of
the same behaviour is checked elsewhere against independent references.
"""

import os
import platform
import shutil
import subprocess
import sys
from functools import cache
from importlib import metadata
from pathlib import Path

import pytest

# tests/synthetic.py is a helper module of the tests, not part of the package
sys.path.insert(0, str(Path(__file__).parent))

GOLDEN_KEYS = ("python", "numpy", "scipy", "casadi", "machine", "compiler")


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def _compiler_line() -> str:
    """First line of ``$CC --version`` (default gcc, else cc): the compiler the simulator's
    library is built with (its choice is documented in hybridform.simulation._engine)."""
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if not cc:
        return "none"
    cc = os.path.realpath(cc)  # as the simulator records it (gcc → x86_64-linux-gnu-gcc-12)
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    lines = (proc.stdout or proc.stderr).splitlines()
    flags = " ".join(os.environ.get(v, "") for v in ("HF_EXTRA_CFLAGS", "HF_OPT_STEPPER")).strip()
    return (lines[0].strip() if lines else "unknown") + (f" [{flags}]" if flags else "")


@cache
def golden_environment() -> dict[str, str]:
    """What a recorded value may depend on: Python, numpy, scipy, CasADi, the machine
    architecture and OS, and the C compiler (with any flags set through the environment)."""
    return {
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "casadi": _version("casadi"),
        "machine": f"{platform.system()}-{platform.machine()}",
        "compiler": _compiler_line(),
    }


def golden_differences(recorded: dict[str, str]) -> list[str]:
    """Keys where the current environment differs from ``recorded`` ("key: recorded → now")."""
    now = golden_environment()
    missing = [k for k in GOLDEN_KEYS if k not in recorded]
    if missing:
        raise ValueError(f"a golden environment must give {', '.join(GOLDEN_KEYS)}; missing: {', '.join(missing)}")
    return [f"{k}: {recorded[k]} → {now[k]}" for k in GOLDEN_KEYS if str(recorded[k]) != now[k]]


def pytest_runtest_setup(item):
    marker = item.get_closest_marker("golden")
    if marker is None:
        return
    recorded = marker.kwargs.get("recorded")
    if not isinstance(recorded, dict):
        raise pytest.UsageError(f"{item.nodeid}: @pytest.mark.golden needs recorded={{...}} (the environment "
                                f"its values were recorded under, keys {', '.join(GOLDEN_KEYS)})")
    diff = golden_differences(recorded)
    if diff:
        pytest.skip("golden values recorded under another environment (" + "; ".join(diff) + "); "
                    "correctness is checked by the independent-reference tests")
