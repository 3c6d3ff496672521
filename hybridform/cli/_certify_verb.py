"""``hybridform certify``: the certify verb (parser in :mod:`hybridform.cli._arguments`).

``hybridform certify MODEL --formation NAME --level {pointwise,global,band,local}
[--json OUT] [--at X1 Y1 X2 Y2 ...] [--no-sos] [--no-sos-search] [--gain-set] [--seed S]`` and
``hybridform certify --verify CERT.json MODEL``.
``--json OUT`` is written before the verdict is printed: a reader that goes away early
(``| head -5``) never costs the certificate.
Exit 0 certified (or: the saved certificate re-checks as certified), 1 not certified
(a verdict; ``--verify``: an untampered certificate whose negative verdict re-checks), 8
``--verify`` only: the file does not agree (edited, not this model's, a claim that does not
re-check), 2 invalid input (raised as HybridformError; cli.main prints one line: a malformed,
oversize or self-contradictory file, duplicate keys); see :class:`hybridform.cli.ExitCode`.
"""

from __future__ import annotations

import contextlib
import json
import sys

import numpy as np

from hybridform.certification import Verdict, _schema, certify, verify_certificate
from hybridform.cli._arguments import LEVELS
from hybridform.cli._common import ExitCode, StageProgress, load_model
from hybridform.cli._output import STDOUT, check_output_file, write_output_file
from hybridform.errors import CertificationError

__all__ = ["run"]

PROGRESS_AFTER_S = 2.0
"""Progress lines (stderr) start once a run has taken this long; quick runs print none."""


def run(args) -> ExitCode:
    """``hybridform certify``: certify (or refute) one formation's gains, or re-check a saved certificate."""
    if args.json is not None:
        check_output_file(args.json)  # before certifying: a bad path fails at once
    stdout = sys.stdout
    progress = StageProgress(after=PROGRESS_AFTER_S)
    try:
        with contextlib.redirect_stdout(sys.stderr) if args.json == STDOUT else contextlib.nullcontext():
            return _run(args, progress, stdout)
    finally:
        progress.done()


def _run(args, progress, stdout) -> ExitCode:
    model = load_model(args.model)
    if args.verify:
        try:
            data = _schema.load(args.verify)
        except FileNotFoundError:
            raise CertificationError(f"{args.verify}: no such file; fix: pass a certificate written by --json") from None
        except IsADirectoryError:
            raise CertificationError(f"{args.verify}: a directory; fix: pass a certificate written by --json") from None
        except OSError as exc:
            raise CertificationError(f"{args.verify}: cannot be read ({exc.strerror}); fix: pass a readable certificate "
                                     "written by --json") from None
        if not isinstance(data, dict):
            raise CertificationError(f"{args.verify}: expected a JSON object; fix: pass a certificate written by --json")
        v = verify_certificate(model, data, progress=progress)
        progress.done()
        return _report_verification(args.verify, model, data, v)
    if args.level is None:
        raise CertificationError("certify: --level is required; fix: add --level with one of " + ", ".join(LEVELS))
    formation = args.formation
    if formation is None:
        if len(model.formations) != 1:
            raise CertificationError(f"{args.model}: formations: the model has {len(model.formations)} formations; "
                                     f"fix: choose one with --formation ({', '.join(model.formation_names)})")
        formation = model.formations[0].name
    at = None
    if args.at is not None:
        n = model.team.robots
        if len(args.at) != 2 * n:
            raise CertificationError(f"--at: {len(args.at)} numbers for {n} robots; fix: give x1 y1 ... x{n} y{n} "
                                     f"({2 * n} numbers)")
        at = np.array(args.at, dtype=float).reshape(n, 2)
    cert = certify(model, formation=formation, level=args.level, at=at, sos=False if args.no_sos else None,
                   seed=args.seed, sos_search=False if args.no_sos_search else None, progress=progress,
                   gain_set=bool(getattr(args, "gain_set", False)))
    progress.done()
    if args.json is not None:  # the file first: the summary below may meet a closed stdout
        write_output_file(args.json, json.dumps(cert.to_json(), indent=2, allow_nan=False) + "\n", stdout=stdout)
    _print(cert)
    if args.json is not None and args.json != STDOUT:
        print(f"certificate written to {args.json}")
    return ExitCode.OK if cert.certified else ExitCode.NOT_CERTIFIED


def _report_verification(path, model, data, v) -> ExitCode:
    """The verdict first, then what the re-check proves; 0 / 1 / 8 by :attr:`Verification.verdict`."""
    if v.verdict is Verdict.CERTIFIED:
        print(f"VERIFIED: {path} is a certificate of model {model.name!r} and re-checks as certified")
    elif v.verdict is Verdict.NOT_CERTIFIED:
        print(f"VERIFIED (not certified): {path} is a certificate of model {model.name!r}; its negative "
              "verdict re-checks")
    else:
        print(f"NOT VERIFIED: {path}: {v.differences[0]}")
        for d in v.differences[1:]:
            print(f"  also: {d}")
        p = v.proven
        if p is not None:
            said = "certified" if data["certified"] else "not certified"
            fm = "n/a" if data["margin"] is None else f"{data['margin']:.6g}"
            pm = "n/a" if p.margin is None else f"{p.margin:.6g}"
            holds = (f"these gains are certified at the {p.level.value} level with margin {pm}" if p.certified
                     else f"these gains are not certified at the {p.level.value} level ({p.reason})")
            print(f"the file's claim ({said}, margin {fm}) does not hold as written; what the model proves: {holds}")
    if v.recomputed is not None:
        print("re-check (what the model proves for the file's gains" +
              (", with the file's stored proof" if data.get("exact_proof") is not None else "") + "):")
        _print(v.recomputed)
        if v.proven is not None and v.proven is not v.recomputed:
            print("re-check without the file's stored proof:")
            _print(v.proven)
    return {Verdict.CERTIFIED: ExitCode.OK, Verdict.NOT_CERTIFIED: ExitCode.NOT_CERTIFIED,
            Verdict.DISAGREES: ExitCode.CERTIFICATE_MISMATCH}[v.verdict]


def _print(c) -> None:
    verdict = "CERTIFIED" if c.certified else "NOT CERTIFIED"
    margin = "n/a" if c.margin is None else f"{c.margin:.6g}"
    print(f"{verdict}: formation {c.formation!r}, level {c.level.value}, margin {margin}")
    print(f"  claim: {c.level.claim}")
    print(f"  {c.reason}")
    print(f"  solver: {c.solver.name}, status {c.solver.status}, {c.solver.time_s:.3f} s; gains: {c.gains_source}")
    print(f"  proof: {c.proof}")
    if c.gains:
        shown = ", ".join(f"g{i + 1}{k + 1}={g:.4g}" for i, k, g in c.gains[:12])
        print(f"  gains (robot,neighbour): {shown}{' ...' if len(c.gains) > 12 else ''}")
    for ch in c.checks:
        # FAIL only for a failed condition of a negative verdict; in a certified claim a
        # False entry is a diagnostic (e.g. the sublevel test of another level)
        mark = "ok" if ch.passed else "FAIL" if ch.passed is False and not c.certified else "info"
        val = "" if ch.value is None else f" = {ch.value:.6g}"
        print(f"  [{mark}] {ch.name}{val}: {ch.detail}")
    _print_gain_set(c)
    if c.counterexample is not None:
        pos = "; ".join(f"{k + 1}: ({x:.4g}, {y:.4g})" for k, (x, y) in enumerate(c.counterexample))
        print(f"  counterexample positions: {pos}")


def _print_gain_set(c) -> None:
    gs = getattr(c, "gain_set", None)
    if gs is None:
        chk = next((ch for ch in getattr(c, "checks", ()) if ch.name == "gain_box"), None)
        if chk is not None:
            print(f"  gain set: none certified ({chk.detail})")
        return
    if gs["kind"] in ("box", "face_box"):
        shown = ", ".join(f"g{i}{k} in [{lo:.4g}, {hi:.4g}]" for (i, k, lo), (_, _, hi) in zip(gs["lower"][:6], gs["upper"]))
        face = "" if gs["kind"] == "box" else ("; on the face sym Q Z = 0 (gains " + ", ".join(
            f"g{i}{k}" for i, k in gs["determined"][:6]) + f"{' ...' if len(gs['determined']) > 6 else ''} determined by it)")
        print(f"  gain set ({gs['kind']}): {shown}{' ...' if len(gs['lower']) > 6 else ''}{face}; margin over the set "
              f"{gs['margin']:.6g}")
    else:
        print(f"  gain set (polyhedron): {len(gs['inequalities'])} inequalities; margin over the set {gs['margin']:.6g}")
