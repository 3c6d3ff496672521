"""Tamper battery: every kind of certificate-file edit, on nine certificates, through the CLI.

Usage::

    .venv/bin/python analysis/certificate_tamper_battery.py [--out reports/certify/tamper_battery]

Nine certificates: the chain model with its declared gains at band, global and pointwise;
the triangle with searched gains at band, local and global; two shipped exact band
certificates (``reports/certify/band_certificates/strip7_1.5`` and ``K4_1.19``); and an honest
refused certificate (a chain whose declared gains fail the global level). Each tampering kind
is applied to each certificate it makes sense for, twice: with the digest left stale, and
re-sealed (the digest recomputed, as a careful forger would). Every file goes through
``hybridform certify --verify FILE MODEL`` (in process, :func:`hybridform.cli.main`).

A file is *accepted* if the verdict line says VERIFIED (exit 0, or exit 1 "VERIFIED (not
certified)"), *refused* otherwise: exit 2 (invalid input, one line naming the field) or 8
(the file does not agree). Exit 3 (an internal error) or a traceback counts as a failure of
the battery. The untouched files are run first: each must be accepted with its own verdict.
Prints one row per kind (accepted / refused, exit codes seen) and writes ``OUT.txt`` and
``OUT.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import os
import platform
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import hybridform  # noqa: E402
from hybridform.certification import _schema, certify  # noqa: E402
from hybridform.cli import main  # noqa: E402

SHIPPED = ROOT / "reports" / "certify" / "band_certificates"
CHAIN = ROOT / "models" / "chain3_limited_range.toml"
TRIANGLE = ROOT / "models" / "triangle_limited_range.toml"
BAD_CHAIN = """
name = "chain-bad"
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.2, 0.1], [2.1, 0.6]]
[formations.chain]
distances = [[1, 2, 1.0], [2, 3, 1.0]]
pair_gains = [[1, 2, 0.05], [2, 1, 1.0], [2, 3, 0.05], [3, 2, 0.05]]
[sensing]
range = 1.5
band = 0.1
"""


def _reseal(data: dict) -> dict:
    data["digest"] = _schema.sha256({k: v for k, v in data.items() if k != "digest"})
    return data


def _certificates(tmp: Path) -> list[tuple[str, dict, Path]]:
    chain = hybridform.load(CHAIN)
    tri = hybridform.load(TRIANGLE)
    bad = tmp / "chain_bad.toml"
    bad.write_text(BAD_CHAIN)
    out = []
    for lev in ("band", "global", "pointwise"):
        out.append((f"chain declared {lev}", certify(chain, formation="chain", level=lev).to_json(), CHAIN))
    for lev in ("band", "local", "global"):
        out.append((f"triangle searched {lev}", certify(tri, formation="triangle", level=lev).to_json(), TRIANGLE))
    for stem in ("strip7_1.5", "K4_1.19"):
        out.append((f"shipped exact {stem}", json.loads((SHIPPED / f"{stem}.json").read_text()), SHIPPED / f"{stem}.toml"))
    out.append(("chain refused global", certify(hybridform.load(bad), formation="chain", level="global").to_json(), bad))
    return [(n, json.loads(json.dumps(d)), m) for n, d, m in out]


# -- the tampering kinds: (name, edit of the parsed file or None, edit of the text or None) ----
def _d(fn):
    """An edit of the parsed file; returns False when it does not apply to this certificate."""
    return fn


def _scale(key, f):
    def edit(d):
        d[key] = d[key] * f if isinstance(d[key], int | float) else d[key]
        return d[key] is not None
    return edit


def _neg_margin(d):
    if d["margin"] is None:
        return False
    d["margin"] = -abs(d["margin"]) - 1.0
    return True


def _raise_margin(d):
    if d["margin"] is None:
        return False
    d["margin"] = abs(d["margin"]) * 1.5 + 0.01
    return True


def _flip(d):
    d["certified"] = not d["certified"]
    if d["certified"] and d["margin"] is None:
        d["margin"] = 0.5
    return True


def _sensing(key, f):
    def edit(d):
        d["sensing"][key] *= f
        return True
    return edit


def _binding_and_top(d):
    d["binding"]["model"] = d["model"] = "someone-else"
    d["model_digest"] = _schema.sha256(d["binding"])
    return True


def _binding_range(d):
    d["binding"]["sensing"]["range"] *= 1.1
    d["sensing"]["range"] = d["binding"]["sensing"]["range"]
    d["model_digest"] = _schema.sha256(d["binding"])
    return True


def _conventions(d):
    d["conventions"]["robots"] = "0-based in this file"
    return True


def _configuration(d):
    if d["configuration"] is not None:
        d["configuration"]["positions"][-1][1] += 0.5
    else:
        n = d["binding"]["robots"]
        d["configuration"] = {"positions": [[float(i), 0.0] for i in range(n)]}
    return True


def _gain(value):
    def edit(d):
        if not d["gains"]:
            return False
        d["gains"][0]["gamma"] = value
        return True
    return edit


def _scale_gains(f):
    def edit(d):
        for g in d["gains"]:
            g["gamma"] *= f
        return bool(d["gains"])
    return edit


def _non_pair(d):
    n = d["binding"]["robots"]
    pairs = {tuple(sorted(p)) for p in d["binding"]["formation"]["pairs"]}
    for i in range(1, n + 1):
        for k in range(i + 1, n + 1):
            if (i, k) not in pairs:
                d["gains"].append({"robot": i, "neighbor": k, "gamma": 0.5})
                return True
    return False  # a complete graph has no non-pair


def _gram(value):
    def edit(d):
        ep = d["exact_proof"]
        if ep is None:
            return False
        blk = ep["edges"][0]["blocks"][0]
        blk[0] = value(blk[0])
        return True
    return edit


def _drop_proof(d):
    if d["exact_proof"] is None:
        return False
    d["exact_proof"] = None
    return True


def _claim(d):
    d["claim"] = "W_tot decreases, trust me"
    return True


def _checks_fail(d):
    for c in d["checks"]:
        if c["passed"] is not None:
            c["passed"] = not c["passed"]
    return True


def _check_value(d):
    for c in d["checks"]:
        if c["value"] is not None and c["name"] != "connectivity_sublevel":
            c["value"] = c["value"] * 2 + 1
            return True
    return False


def _counterexample(d):
    if d["counterexample"] is not None:
        d["counterexample"] = None
    else:
        n = d["binding"]["robots"]
        d["counterexample"] = {"positions": [[1.3 * i, 0.0] for i in range(n)]}
    return True


def _reason(d):
    d["reason"] = "x" * 100_000
    return True


def _huge_field(d):
    d["reason"] = "x" * (100 * 2 ** 20)
    return True


def _dup_text(text, data):
    v = json.dumps(data["certified"])
    key = f'"certified": {v}'
    if key not in text:
        return None
    return text.replace(key, f'"certified": {json.dumps(not data["certified"])}, {key}', 1)


def _nested_text(text, data):
    return text.replace('"reason": ', '"reason": ' + "[" * 100_000 + "]" * 100_000 + ', "x": ', 1)


def _inf_margin_text(text, data):
    if data["margin"] is None:
        return None
    return text.replace(f'"margin": {json.dumps(data["margin"])}', '"margin": 1e400', 1)


KINDS = [
    ("margin negative (forged, below the floor)", _neg_margin, None),
    ("margin raised", _raise_margin, None),
    ("verdict flipped", _flip, None),
    ("model name (top level)", lambda d: d.update(model="someone-else") or True, None),
    ("sensing.band x3", _sensing("band", 3.0), None),
    ("sensing.range x1.1", _sensing("range", 1.1), None),
    ("gain_bounds -> [0.5, 5]", lambda d: d.update(gain_bounds=[0.5, 5.0]) or True, None),
    ("conventions edited", _conventions, None),
    ("configuration edited or added", _configuration, None),
    ("binding + model name (consistent)", _binding_and_top, None),
    ("binding + sensing.range (consistent)", _binding_range, None),
    ("claim text", _claim, None),
    ("reason replaced", lambda d: d.update(reason="every edge shrinks for every gain in [0, 5]") or True, None),
    ("reason: a sentence appended", lambda d: d.update(reason=d["reason"] + "; also certified for every gain in "
                                                       "[0, 5]") or True, None),
    ("solver name and status", lambda d: d.update(solver=dict(d["solver"], name="MOSEK", status="optimal")) or True,
     None),
    ("checks flipped", _checks_fail, None),
    ("a check's value", _check_value, None),
    ("counterexample added or removed", _counterexample, None),
    ("gains x1.001", _scale_gains(1.001), None),
    ("gain on a non-pair", _non_pair, None),
    ("gain 1e308", _gain(1e308), None),
    ("gain: a 401-digit integer", _gain(10 ** 400 + 7), None),
    ("Gram entry +1 (2^-bits: the proof may stay valid)", _gram(lambda v: v + 1), None),
    ("Gram diagonal entry made negative", _gram(lambda v: -abs(v) - 1), None),
    ("Gram entry 10^4000", _gram(lambda v: 10 ** 4000), None),
    ("exact proof removed", _drop_proof, None),
    ("reason 100,000 characters", _reason, None),
    ("reason 100 MB", _huge_field, None),
    ("duplicate key certified", None, _dup_text),
    ("margin 1e400 in the text", None, _inf_margin_text),
    ("nested 10^5 deep", None, _nested_text),
]


def _run(path: Path, model: Path) -> tuple[int, str, str, float]:
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["certify", "--verify", str(path), str(model)])
    return int(code), out.getvalue(), err.getvalue(), time.perf_counter() - t0


def _accepted(code: int, out: str) -> bool:
    return code in (0, 1) and out.startswith("VERIFIED")


def battery(tmp: Path, log=print) -> dict:
    certs = _certificates(tmp)
    results, failures, baseline = [], [], []
    for name, data, model in certs:
        p = tmp / "orig.json"
        p.write_text(json.dumps(data, indent=2))
        code, out, err, dt = _run(p, model)
        first = (out.splitlines()[0] if out else err.strip()).replace(str(p), "FILE")
        baseline.append({"certificate": name, "exit": code, "verdict": first})
        if not _accepted(code, out) or code != (0 if data["certified"] else 1):
            failures.append(f"untouched {name}: exit {code}: {(out or err).splitlines()[0]}")
    for kind, edit, text_edit in KINDS:
        row = {"kind": kind, "accepted": 0, "refused": 0, "n/a": 0, "codes": Counter(), "accepted_files": []}
        for name, data, model in certs:
            for sealed in (False, True):
                d = copy.deepcopy(data)
                if edit is not None:
                    if not edit(d):
                        row["n/a"] += 1
                        continue
                    if sealed:
                        _reseal(d)
                    text = json.dumps(d, indent=2)
                else:
                    if sealed:
                        continue  # a text-level edit: the digest of the parsed object is the original's
                    text = text_edit(json.dumps(d, indent=2), d)
                    if text is None:
                        row["n/a"] += 1
                        continue
                p = tmp / "edited.json"
                p.write_text(text)
                code, out, err, dt = _run(p, model)
                if code == 3 or "Traceback" in err:
                    failures.append(f"{kind} / {name} / {'re-sealed' if sealed else 'stale'}: exit {code}: "
                                    f"{err.strip()[:200]}")
                if _accepted(code, out):
                    row["accepted"] += 1
                    row["accepted_files"].append(f"{name} ({'re-sealed' if sealed else 'stale'})")
                else:
                    row["refused"] += 1
                row["codes"][code] += 1
        row["codes"] = dict(sorted(row["codes"].items()))
        log(f"{kind:42s} accepted {row['accepted']:3d}  refused {row['refused']:3d}  n/a {row['n/a']:3d}  "
            f"exit codes {row['codes']}")
        results.append(row)
    return {"certificates": [n for n, _, _ in certs], "baseline": baseline, "kinds": results, "failures": failures}


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "reports" / "certify" / "tamper_battery"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        res = battery(Path(d))
    total = time.perf_counter() - t0
    acc = sum(r["accepted"] for r in res["kinds"])
    ref = sum(r["refused"] for r in res["kinds"])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    head = [f"certificate tamper battery: {len(res['certificates'])} certificates x {len(KINDS)} kinds, stale and "
            f"re-sealed digests, through `hybridform certify --verify` (in process)",
            f"hybridform {hybridform.__version__}, python {platform.python_version()}, load average {load:.1f}, "
            f"{total:.0f} s", "",
            "certificates: " + "; ".join(res["certificates"]), "",
            "untouched files (each must verify with its own verdict):"]
    head += [f"  {b['certificate']:32s} exit {b['exit']}  {b['verdict'][:100]}" for b in res["baseline"]]
    head += ["", "accepted = the verdict line says VERIFIED (exit 0 or 1); refused = exit 2 (invalid input, the field "
             "named) or 8 (the file does not agree); n/a = the edit does not apply to that certificate (no margin, no "
             "exact proof, no non-pair in a complete graph; text-level edits have no re-sealed variant: the digest is "
             "over the parsed object)",
             "a Gram entry moved by one unit (2^-bits) can leave a valid proof: the exact check projects the identity's "
             "residual into the Gram blocks and decides positive semidefiniteness, so such a file's claim is still "
             "proven (the proof, not its bits, is what is checked); an entry made negative breaks it", "",
             f"{'kind':42s} {'accepted':>8s} {'refused':>8s} {'n/a':>5s}  exit codes"]
    head += [f"{r['kind']:42s} {r['accepted']:8d} {r['refused']:8d} {r['n/a']:5d}  "
             + ", ".join(f"{c}: {n}" for c, n in r["codes"].items()) for r in res["kinds"]]
    head += ["", f"total: {acc + ref} verify calls on edited files, {acc} accepted, {ref} refused"]
    for r in res["kinds"]:
        if r["accepted_files"]:
            head.append(f"accepted ({r['kind']}): " + "; ".join(r["accepted_files"]))
    head += ["", "failures (exit 3, a traceback, or an untouched file not verifying): "
             + ("none" if not res["failures"] else "")] + [f"  {f}" for f in res["failures"]]
    text = "\n".join(head) + "\n"
    print(text)
    out = Path(args.out)
    out.with_suffix(".txt").write_text(text)
    out.with_suffix(".json").write_text(json.dumps({"load_average": load, "seconds": total, **{
        k: v for k, v in res.items()}}, indent=1) + "\n")
    return 1 if res["failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main_())
