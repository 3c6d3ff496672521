"""Start-up cost of the command line and of ``hf.load``, against baselines of the same run.

    .venv/bin/python analysis/bench_cli.py [--repeat 7] [--tree DIR]

Each command runs in a fresh process ``--repeat`` times (after one warm-up run, so the
simulator's library is cached and the OS file cache is warm); the median wall time is
printed with its ratio to the baseline ``python -c "import numpy"`` measured in the same
run (the machine's load moves both alike). Baselines: an empty interpreter, numpy, numpy +
CasADi (what a simulation must import). ``hf.load`` is timed in one process per model
(``import hybridform`` plus the first load, which imports what loading needs, then the
median of ``--repeat`` more loads), since it is an API call, not a command.

Every process may cache bytecode (``PYTHONDONTWRITEBYTECODE`` is dropped and
``PYTHONPYCACHEPREFIX`` points into a temporary directory, so the trees are not written
to): an installed package has its ``.pyc`` files, and a session that forbids writing them
would time the compilation of every module on every start. ``--no-pyc`` times that case.

``--tree DIR`` times another checkout (e.g. the main branch) with ``PYTHONPATH=DIR``, for a
before/after comparison on the same machine.

Targets: ``hybridform --version`` and ``check`` import no CasADi, cvxpy or scipy.optimize
(tests/test_first_contact_startup.py checks that); ``hf.load`` of a small bundled model
≤ 50 ms; a warm ``simulate models/fig5_line_triangle.toml --json out.json`` ≤ 0.4 s wall.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE = "python -c 'import numpy' (baseline)"

_LOAD = """
import statistics, sys, time
t0 = time.perf_counter()
import hybridform as hf
t_import = time.perf_counter() - t0
path = sys.argv[1]
t0 = time.perf_counter(); hf.load(path); first = time.perf_counter() - t0
ts = []
for _ in range(int(sys.argv[2])):
    t0 = time.perf_counter(); hf.load(path); ts.append(time.perf_counter() - t0)
print(t_import, first, statistics.median(ts), hf.__file__)
"""


def _run(argv: list[str], env: dict) -> float:
    # cwd = the tree: `python -m` and `-c` put the working directory first on sys.path, so
    # from anywhere else they would import that directory's hybridform, not PYTHONPATH's
    t0 = time.perf_counter()
    proc = subprocess.run(argv, cwd=env["PYTHONPATH"], env=env, capture_output=True, check=False, timeout=600)
    dt = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(argv)} exited {proc.returncode}: {proc.stderr.decode()[-500:]}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--tree", action="append", default=None,
                    help="checkout to time (default: this one); repeat to compare trees, run alternately")
    ap.add_argument("--no-pyc", action="store_true",
                    help="forbid bytecode caches (every process compiles every module it imports)")
    args = ap.parse_args()
    trees = [os.path.abspath(t) for t in (args.tree or [str(ROOT)])]
    tmp = tempfile.mkdtemp(prefix="bench-cli-")
    envs = []
    for t in trees:
        env = dict(os.environ, PYTHONPATH=t, MPLBACKEND="Agg")
        if args.no_pyc:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        else:
            env.pop("PYTHONDONTWRITEBYTECODE", None)
            env["PYTHONPYCACHEPREFIX"] = os.path.join(tmp, "pycache")
        envs.append(env)
    py = sys.executable
    out = os.path.join(tmp, "out.json")
    fig5 = "models/fig5_line_triangle.toml"
    print(f"python {sys.version.split()[0]}; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; medians of "
          f"{args.repeat} fresh processes per command and tree (after one warm-up), trees alternating; "
          f"bytecode caches {'forbidden' if args.no_pyc else 'allowed'}:")
    for k, t in enumerate(trees):
        print(f"  [{k}] {t}")
    rows = [
        ("python -c pass", [py, "-c", "pass"]),
        (BASE, [py, "-c", "import numpy"]),
        ("python -c 'import numpy, casadi'", [py, "-c", "import numpy, casadi"]),
        ("hybridform --version", [py, "-m", "hybridform", "--version"]),
        ("hybridform check fig5", [py, "-m", "hybridform", "check", fig5]),
        ("hybridform simulate fig5 --json out.json (warm)", [py, "-m", "hybridform", "simulate", fig5, "--json", out]),
    ]
    times = {(label, k): [] for label, _ in rows for k in range(len(trees))}
    for _label, argv in rows:
        for env in envs:
            _run(argv, env)  # warm-up: caches, the compiled library
    for _ in range(args.repeat):
        for label, argv in rows:
            for k, env in enumerate(envs):
                times[(label, k)].append(_run(argv, env))
    med = {key: statistics.median(v) for key, v in times.items()}
    head = "".join(f" {'[' + str(k) + '] wall':>10s} {'÷ numpy':>8s}" for k in range(len(trees)))
    print(f"{'command':50s}{head}")
    for label, _ in rows:
        cells = ""
        for k in range(len(trees)):
            t = med[(label, k)]
            cells += f" {1e3 * t:7.0f} ms {t / med[(BASE, k)]:8.2f}"
        print(f"{label:50s}{cells}")
    print(f"\n{'import hybridform + first hf.load; then median':47s}" + "".join(
        f" {'[' + str(k) + '] first':>10s} {'median':>9s}" for k in range(len(trees))))
    for model in sorted((ROOT / "models").glob("*.toml")):
        cells = ""
        for env in envs:
            proc = subprocess.run([py, "-c", _LOAD, str(model), str(args.repeat)], cwd=env["PYTHONPATH"], env=env,
                                  capture_output=True, text=True, check=True, timeout=600)
            *nums, where = proc.stdout.split()
            assert where.startswith(env["PYTHONPATH"] + os.sep), (where, env["PYTHONPATH"])  # the tree under test
            t_import, first, m = map(float, nums)
            cells += f" {1e3 * (t_import + first):7.1f} ms {1e3 * m:6.1f} ms"
        print(f"{model.name:47s}{cells}")


if __name__ == "__main__":
    main()
