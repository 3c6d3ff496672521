"""Start-up cost of the command line and of ``hf.load``, against baselines of the same run.

    .venv/bin/python analysis/bench_cli.py [--repeat 7] [--tree DIR]

Each command runs in a fresh process ``--repeat`` times (after one warm-up run, so the
simulator's library is cached and the OS file cache is warm); the median wall time is
printed with its ratio to the baseline ``python -c "import numpy"`` measured in the same
run (the machine's load moves both alike). Baselines: an empty interpreter, numpy, numpy +
CasADi (what a simulation must import). ``hf.load`` is timed in one process per model
(median of ``--repeat`` loads after a first one), since it is an API call, not a command.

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
print(t_import, first, statistics.median(ts))
"""


def _wall(argv: list[str], env: dict, repeat: int) -> float:
    subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, check=False, timeout=600)  # warm-up
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, check=False, timeout=600)
        ts.append(time.perf_counter() - t0)
        if proc.returncode not in (0, 1):
            raise SystemExit(f"{' '.join(argv)} exited {proc.returncode}: {proc.stderr.decode()[-500:]}")
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--tree", default=str(ROOT), help="checkout to time (default: this one)")
    args = ap.parse_args()
    tree = os.path.abspath(args.tree)
    env = dict(os.environ, PYTHONPATH=tree, MPLBACKEND="Agg")
    py = sys.executable
    out = os.path.join(tempfile.mkdtemp(prefix="bench-cli-"), "out.json")
    fig5 = "models/fig5_line_triangle.toml"
    print(f"tree {tree}; python {sys.version.split()[0]}; {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}; medians of {args.repeat} fresh processes (after one warm-up)")
    base = _wall([py, "-c", "import numpy"], env, args.repeat)
    rows = [
        ("python -c pass", [py, "-c", "pass"]),
        ("python -c 'import numpy' (baseline)", None),
        ("python -c 'import numpy, casadi'", [py, "-c", "import numpy, casadi"]),
        ("hybridform --version", [py, "-m", "hybridform", "--version"]),
        (f"hybridform check {fig5}", [py, "-m", "hybridform", "check", fig5]),
        (f"hybridform simulate {fig5} --json out.json (warm)", [py, "-m", "hybridform", "simulate", fig5, "--json",
                                                              out]),
    ]
    print(f"{'command':62s} {'wall':>9s} {'÷ numpy':>8s}")
    for label, argv in rows:
        t = base if argv is None else _wall(argv, env, args.repeat)
        print(f"{label:62s} {1e3 * t:7.0f} ms {t / base:8.2f}")
    print(f"\n{'hf.load (in one process)':40s} {'first':>9s} {'median':>9s}")
    for model in sorted((ROOT / "models").glob("*.toml")):
        proc = subprocess.run([py, "-c", _LOAD, str(model), str(args.repeat)], cwd=ROOT, env=env, capture_output=True,
                              text=True, check=True, timeout=600)
        t_import, first, med = map(float, proc.stdout.split())
        print(f"{model.name:40s} {1e3 * first:7.1f} ms {1e3 * med:7.1f} ms")
    print(f"(import hybridform: {1e3 * t_import:.1f} ms)")


if __name__ == "__main__":
    main()
