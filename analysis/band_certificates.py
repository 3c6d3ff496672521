"""Band certificates on graphs with cycles, written as files a reader can verify.

For each case ``NAME:FACTOR`` (graphs of ``analysis/band_cycles.py``: band = 0.1·δ, gain
bounds [0.05, 1], δ = FACTOR·Δ) it writes the model file ``OUT/<case>.toml``, certifies the
band level in-process (``certify(level="band")``: LP, joint SOS gain search where the LP
fails, exact rational SOS proof) and writes the certificate ``OUT/<case>.json``. Then it runs
the command a reader would run, ``python -m hybridform certify --verify <case>.json
<case>.toml`` (no solver: digests, binding, every check, and the stored exact proof decided
again over the rationals), and records its exit code, first line and wall time, with the
in-process times of certifying and of the exact re-check alone, in ``OUT/README.txt``.

Usage::

    .venv/bin/python analysis/band_certificates.py [--cases triangle:1.5,K4:1.19,...] [--out reports/certify/band_certificates]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = "triangle:1.5,right triangle:1.2,K4:1.19,strip6:1.5,ladder6:1.2,strip7:1.5"


def toml_text(name: str, pos, pairs, factor: float) -> str:
    import numpy as np

    pos = np.asarray(pos, float)
    dist = [float(np.linalg.norm(pos[i] - pos[k])) for i, k in pairs]
    delta = factor * max(dist)
    init = "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in pos.tolist()) + "]"
    ds = "[" + ", ".join(f"[{i + 1}, {k + 1}, {d!r}]" for (i, k), d in zip(pairs, dist)) + "]"
    return (f"# {name} at range {factor:g} x the longest desired distance, band 0.1 x range (analysis/band_certificates.py)\n"
            f'name = "band-{name.replace(" ", "-")}-{factor:g}"\n\n[team]\nrobots = {len(pos)}\n'
            f'dynamics = "single_integrator"\nradius = 0.05\ninitial = {init}\n\n[formations.f]\ndistances = {ds}\n\n'
            f"[sensing]\nrange = {delta!r}\nband = {0.1 * delta!r}\n\n[certify]\ngain_bounds = [0.05, 1.0]\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default=DEFAULT, help="comma-separated NAME:FACTOR")
    p.add_argument("--out", default=str(ROOT / "reports/certify/band_certificates"))
    args = p.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import band_cycles

    import hybridform
    from hybridform.certification import certify

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    gs = band_cycles.graphs()
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    lines = ["Band certificates on graphs with cycles; verify any of them with",
             "    python -m hybridform certify --verify <case>.json <case>.toml",
             "certify = in-process certify(level='band') [s]; exact = the exact re-check alone from the file [s]; "
             "verify = wall time of the command above [s] (including Python start-up and imports)", "",
             f"{'case':<22}{'verdict':<10}{'margin':>9}  {'proof':<6}{'mutual':>7}{'kB':>7}{'certify':>9}{'exact':>8}"
             f"{'verify':>8}  exit  first line of --verify"]
    for case in args.cases.split(","):
        name, fac = case.rsplit(":", 1)
        fac = float(fac)
        slug = f"{name.replace(' ', '_')}_{fac:g}"
        pos, pairs = gs[name]
        mpath, cpath = out / f"{slug}.toml", out / f"{slug}.json"
        mpath.write_text(toml_text(name, pos, pairs, fac))
        model = hybridform.load(mpath)
        t0 = time.perf_counter()
        cert = certify(model, formation="f", level="band")
        t_cert = time.perf_counter() - t0
        cert.write_json(cpath)
        t_exact = band_cycles.exact_timing(model, cert)["check_s"] if cert.certified else None
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "hybridform", "certify", "--verify", cpath.name, mpath.name],
                           env=env, cwd=out, capture_output=True, text=True, check=False)
        t_ver = time.perf_counter() - t0
        first = (r.stdout.strip().splitlines() or [""])[0]
        mut = sum(e["mutual"] for e in cert.exact_proof["edges"]) if cert.exact_proof else 0
        kb = cpath.stat().st_size / 1024
        lines.append(f"{slug:<22}{'certified' if cert.certified else 'not':<10}"
                     f"{cert.margin if cert.margin is not None else float('nan'):9.4f}  {cert.proof.split(':')[0]:<6}"
                     f"{mut:>7}{kb:7.0f}{t_cert:9.2f}{t_exact if t_exact is not None else float('nan'):8.3f}"
                     f"{t_ver:8.2f}  {r.returncode:>4}  {first[:110]}")
        print(lines[-1], flush=True)
    (out / "README.txt").write_text("\n".join(lines) + "\n" + json.dumps(band_cycles.provenance()) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
