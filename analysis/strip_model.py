"""Write a model file whose formations are triangulated strips given as distance lists.

Robot m (1-based) of an N-robot strip sits at ``x = (m − 1)·s/2``, ``y = 0`` for odd m and
``y = s·√3/2`` for even m: two rows, every triangle equilateral with side s. Each
formation lists the pairs ``[m, m + 1, s]`` and ``[m, m + 2, s]``, 2N − 3 distances — the
way the formation-control literature writes a formation (desired distances Δ_ik), and the
case a loader must realise without a search. Two formations (s = 1.0 and 1.5) so the
automaton switches; the robots start on a square grid of spacing 2 (single integrators,
no sensing limit).

Run: ``.venv/bin/python analysis/strip_model.py N OUT.toml`` — ``models/strip1000_distances.toml``
is ``N = 1000``.
"""

from __future__ import annotations

import math
import os
import sys


def strip_text(n: int, name: str | None = None) -> str:
    cols = math.ceil(math.sqrt(n))
    init = ",\n  ".join(f"[{2.0 * (m % cols):g}, {-2.0 * (m // cols):g}]" for m in range(n))
    out = [f'name = "{name or f"strip{n}-distances"}"',
           f'description = "{n} robots, two triangulated-strip formations given as distance lists '
           f'(written by analysis/strip_model.py)"',
           "", "[team]", f"robots = {n}", 'dynamics = "single_integrator"', "radius = 0.1",
           f"initial = [\n  {init},\n]"]
    for fname, s in (("strip", 1.0), ("wide", 1.5)):
        rows = [f"[{m}, {m + 1}, {s:g}]" for m in range(1, n)] + [f"[{m}, {m + 2}, {s:g}]" for m in range(1, n - 1)]
        out += ["", f"[formations.{fname}]", "gain = 0.1",
                "distances = [\n  " + ",\n  ".join(rows) + ",\n]"]
    out += ["", "[simulation]", "t_final = 30.0", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[-2], file=sys.stderr)
        return 2
    n, path = int(argv[0]), argv[1]
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(strip_text(n))
    os.replace(tmp, path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
