"""``hybridform report MODEL --out DIR``: simulate a model and write its report.

Parser in :mod:`hybridform.cli._arguments`; only the CLI prints.
Progress goes to stderr, one line per stage, and a "still running" line every
:data:`~hybridform.cli._common.REPORT_HEARTBEAT_S` seconds of a slow stage; the last line
on stdout is the path of ``index.html``, so scripts can open it.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import hybridform
from hybridform.cli._common import ExitCode, SimulationProgress, StagePrinter, compile_announced, load_model
from hybridform.cli._output import check_cache
from hybridform.cli._sweep_verb import report_sweep
from hybridform.errors import HybridformError, ReportError
from hybridform.model import _jsonfile
from hybridform.reporting import check_target, write_report
from hybridform.simulation import simulate as _REAL_SIMULATE

__all__ = ["run"]


def _read_certificate(path: str) -> dict | list:
    try:
        cert = _jsonfile.load(path)  # the certificate reader: duplicate keys, sizes, exotic numbers
    except FileNotFoundError:
        raise ReportError(f"{path}: no such certificate file; pass the JSON written by `hybridform certify "
                          f"--json`") from None
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: not a readable JSON certificate ({exc}); pass the JSON written by "
                          f"`hybridform certify --json`") from None
    if not (isinstance(cert, dict) or (isinstance(cert, list) and all(isinstance(c, dict) for c in cert))):
        raise ReportError(f"{path}: a certificate must be a JSON object or a list of objects, got "
                          f"{type(cert).__name__}; pass the JSON written by `hybridform certify --json`")
    return cert


def _recheck(model, path: str, cert) -> None:
    """A report never vouches for what it did not check: every certificate given with
    --certificate is re-checked against this model (digests, binding, every claim) first."""
    for n, data in enumerate(cert if isinstance(cert, list) else [cert], start=1):
        where = f"{path}" + (f" (certificate {n})" if isinstance(cert, list) else "")
        try:
            v = hybridform.verify_certificate(model, data)
        except HybridformError as exc:
            raise ReportError(f"{where}: not embedded: {exc}") from None
        if not v.agrees:
            raise ReportError(f"{where}: not embedded: {v.differences[0]}; fix: pass a certificate made for "
                              f"{model.name!r} by `hybridform certify --json` (or use --certify)")


def _certify(model, levels: list[str]) -> list:
    """One certificate per formation and level, from :func:`hybridform.certify` (looked up on
    the package at call time, so tests can stand a fake certifier in for it)."""
    if model.sensing is None:
        raise HybridformError(f"--certify: model {model.name!r} has no [sensing] section, and certificates are "
                              f"about limited sensing (range δ); add [sensing] range = ... or drop --certify")
    return [hybridform.certify(model, formation=f.name, level=level) for f in model.formations for level in levels]


def run(args) -> ExitCode:
    """``hybridform report``: simulate (through :func:`hybridform.simulate`, looked up at call
    time so tests can stand a fake simulator in for it) and write the report."""
    if getattr(args, "sweep", None) is not None:
        return report_sweep(args)
    if args.model is None:
        raise HybridformError("report: give MODEL (or --sweep DIR for a sweep's page)")
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        print(f"error: --t-final: must be a finite number of seconds > 0, got {args.t_final:g}; e.g. --t-final 30",
              file=sys.stderr)
        return ExitCode.INVALID_INPUT
    model = load_model(args.model)
    if args.certificate and args.certify:
        print("error: --certify and --certificate: give one of them", file=sys.stderr)
        return ExitCode.INVALID_INPUT
    certificate = None
    if args.certificate:
        read = [_read_certificate(path) for path in args.certificate]
        for path, r in zip(args.certificate, read):
            _recheck(model, path, r)
        certificate = read[0] if len(read) == 1 else [c for r in read for c in (r if isinstance(r, list) else [r])]
    check_target(Path(args.out))  # before any work: a bad --out fails at once
    check_cache()
    if args.certify:
        if not args.quiet:
            print(f"certifying {model.name} ...", file=sys.stderr, flush=True)
        certificate = _certify(model, [x.strip() for x in args.certify.split(",") if x.strip()])
    quiet = args.quiet
    if not quiet and hybridform.simulate is _REAL_SIMULATE:  # (a fake simulator in tests needs no library)
        compile_announced(model)
    if not quiet:
        print(f"simulating {model.name} ...", file=sys.stderr, flush=True)
    traj = hybridform.simulate(model, t_final=args.t_final, progress=None if quiet else SimulationProgress())
    if not quiet:
        print(f"{len(traj.events)} switches; {traj.termination.value} at t = {float(traj.t[-1]):.4g} s",
              file=sys.stderr, flush=True)
    printer = None if quiet else StagePrinter()
    try:
        index = write_report(model, traj, args.out, certificate=certificate, progress=printer,
                             figure_formats=("svg",) if args.no_png else ("svg", "png"))
    finally:
        if printer is not None:
            printer.done()
    print(index)
    return ExitCode.OK


