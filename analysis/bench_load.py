"""Load and check times of large formations, this checkout against a baseline commit.

Cases (each a model file written to a temporary directory, two formations unless said):

* distance-list strips of N = 100, 1,000, 10,000 robots (``analysis/strip_model.py``:
  every triangle equilateral, 2N − 3 distances per formation);
* named shapes ``circle``, ``wedge``, ``grid`` of 1,000 robots with each sparse edge rule
  (``delaunay``, ``knn:4``, ``rigid``; the baseline has no ``rigid``);
* 10,000-robot trees given as distance lists: a chain and a binary tree (one formation).

For each case and each code version, a fresh Python process imports ``hybridform`` (not
timed), then times ``hybridform.load`` (read + every validation rule) and
``hybridform.model.summarise(model).text()`` (what ``hybridform check`` computes and
prints), ``--repeats`` times, and reports the medians with the rigidity verdict of the
first formation. A run that does not finish within ``--timeout`` seconds is printed as
``> T s (timeout)``. The baseline is the package at ``--baseline`` (a commit of this
repository, exported with ``git archive``), run the same way in the same session.

Run: ``.venv/bin/python analysis/bench_load.py [--baseline 411fbc2] [--timeout 60]
[--repeats 3] [--out FILE.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from strip_model import strip_text  # noqa: E402

MEASURE = r"""
import json, os, statistics, sys, time
base = os.environ.get("HF_BENCH_SOURCE")
if base:
    # this venv installs the checkout in editable mode (a meta-path finder that wins over
    # sys.path): drop it, so `import hybridform` finds the exported baseline
    sys.meta_path = [f for f in sys.meta_path if "editable" not in type(f).__module__.lower()
                     and "editable" not in getattr(f, "__name__", "").lower()]
    sys.path.insert(0, base)
import hybridform as hf
from hybridform.errors import ModelError
from hybridform.model import summarise
path, repeats = sys.argv[1], int(sys.argv[2])
loads, checks, out = [], [], {"file": hf.__file__}
from hybridform.model import geometry
caches = [getattr(geometry, k) for k in dir(geometry) if hasattr(getattr(geometry, k), "cache_clear")]
for _ in range(repeats):
    for c in caches:  # every repeat from cold caches: a new process would have them empty
        c.cache_clear()
    t0 = time.perf_counter()
    try:
        model = hf.load(path)
    except ModelError as exc:
        first = exc.problems[0]
        out.update(refused=f"{first.field}: {first.message}"[:160], load_s=time.perf_counter() - t0)
        break
    t1 = time.perf_counter()
    s = summarise(model)
    s.text()
    t2 = time.perf_counter()
    loads.append(t1 - t0)
    checks.append(t2 - t1)
if loads:
    f = s.formations[0]
    out.update(load_s=statistics.median(loads), check_s=statistics.median(checks), pairs=len(f.pairs),
               rigid=bool(f.rigidity.rigid), how=f.realisation_method)
print(json.dumps(out))
"""


def _init(n: int) -> str:
    cols = math.ceil(math.sqrt(n))
    return ", ".join(f"[{2.0 * (m % cols):g}, {-2.0 * (m // cols):g}]" for m in range(n))


def shape_text(n: int, shape: str, edges: str) -> str:
    forms = "".join(f'\n[formations.{shape}{m}]\nshape = "{shape}"\nspacing = {s}\nedges = "{edges}"\n'
                    for m, s in enumerate((1.0, 1.5)))
    return (f'name = "bench-{shape}-{n}"\n[team]\nrobots = {n}\ndynamics = "single_integrator"\n'
            f"initial = [{_init(n)}]\n{forms}")


def tree_text(n: int, kind: str) -> str:
    if kind == "chain":
        rows = [f"[{m}, {m + 1}, 1.0]" for m in range(1, n)]
    else:  # binary tree: robot m's parent is m // 2 (1-based)
        rows = [f"[{m // 2}, {m}, 1.0]" for m in range(2, n + 1)]
    return (f'name = "bench-{kind}-{n}"\n[team]\nrobots = {n}\ndynamics = "single_integrator"\n'
            f"initial = [{_init(n)}]\n[formations.{kind}]\ndistances = [{', '.join(rows)}]\n")


def cases():
    for n in (100, 1000, 10000):
        yield f"strip distances N={n}", strip_text(n)
    for shape in ("circle", "wedge", "grid"):
        for rule in ("delaunay", "knn:4", "rigid"):
            yield f"{shape} {rule} N=1000", shape_text(1000, shape, rule)
    for kind in ("chain", "binary tree"):
        yield f"{kind} distances N=10000", tree_text(10000, kind.split()[0])


def run(pythonpath: str, path: str, repeats: int, timeout: float) -> dict:
    env = dict(os.environ, MPLBACKEND="Agg")
    if pythonpath != ROOT:
        env["HF_BENCH_SOURCE"] = pythonpath
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", MEASURE, path, str(repeats)], env=env, capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"timeout": timeout}
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1][:160],
                "wall_s": time.perf_counter() - t0}
    return json.loads(p.stdout.strip().splitlines()[-1])


def cell(r: dict) -> str:
    if "timeout" in r:
        return f"> {r['timeout']:g} s (timeout)"
    if "error" in r:
        return "error: " + r["error"][:40]
    if "refused" in r:
        return "refused: " + ("edges rule unknown" if "unknown edge rule" in r["refused"] else "see note")
    return f"{r['load_s']:.2f} + {r['check_s']:.2f} s"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="411fbc2", help="commit to compare with (git archive of it)")
    ap.add_argument("--this", default=None,
                    help="measure this commit (exported like the baseline) instead of the working tree")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per run before it is called a timeout")
    ap.add_argument("--repeats", type=int, default=3, help="load + check repeats per run; medians are printed")
    ap.add_argument("--only", nargs="*", help="run only cases whose name contains one of these")
    ap.add_argument("--out", help="also write the rows as JSON to this file")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        base = _export(args.baseline, os.path.join(tmp, "baseline"))
        this = ROOT if args.this is None else _export(args.this, os.path.join(tmp, "this"))
        head = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", args.this or "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        print(f"load + check [s] (medians of {args.repeats}; baseline {args.baseline}: one run, timeout "
              f"{args.timeout:g} s); this checkout {head}{' + uncommitted changes' if args.this is None and _dirty() else ''}; "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        print(f"{'case':28} {'pairs':>6} {'this checkout':>18} {'baseline':>22} {'ratio':>7}  verdict (this checkout)")
        for name, text in cases():
            if args.only and not any(s in name for s in args.only):
                continue
            path = os.path.join(tmp, "m.toml")
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
            new = _relative(run(this, path, args.repeats, args.timeout * max(args.repeats, 1)), tmp)
            old = _relative(run(base, path, 1, args.timeout), tmp)
            ratio = ""
            if "load_s" in new and "check_s" in new:
                tn = new["load_s"] + new["check_s"]
                if "timeout" in old:
                    ratio = f"> {old['timeout'] / tn:.0f}x"
                elif "check_s" in old:
                    ratio = f"{(old['load_s'] + old['check_s']) / tn:.0f}x"
            verdict = (("rigid" if new.get("rigid") else "not rigid") + f"; {new.get('how', '')}"[:60]
                       if "rigid" in new else new.get("refused", new.get("error", ""))[:90])
            print(f"{name:28} {new.get('pairs', ''):>6} {cell(new):>18} {cell(old):>22} {ratio:>7}  {verdict}",
                  flush=True)
            rows.append({"case": name, "this": new, "baseline": old})
    if args.out:
        tmp_out = args.out + ".tmp"
        with open(tmp_out, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
        os.replace(tmp_out, args.out)
    return 0


def _relative(result: dict, tmp: str) -> dict:
    """The run's record with this machine's temporary directory written as ``<tmp>`` and the
    checkout as ``.`` (the committed report holds no machine paths)."""
    text = json.dumps(result).replace(json.dumps(tmp)[1:-1], "<tmp>")
    return json.loads(text.replace(json.dumps(str(ROOT))[1:-1], "."))


def _export(commit: str, where: str) -> str:
    """The package at ``commit`` (git archive) under ``where``; returns ``where``."""
    os.makedirs(where)
    arch = subprocess.run(["git", "-C", ROOT, "archive", commit, "hybridform"], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", where], input=arch, check=True)
    return where


def _dirty() -> bool:
    return bool(subprocess.run(["git", "-C", ROOT, "status", "--porcelain", "hybridform"], capture_output=True,
                               text=True).stdout.strip())


if __name__ == "__main__":
    raise SystemExit(main())
