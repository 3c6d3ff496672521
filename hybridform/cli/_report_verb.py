"""``hybridform report MODEL --out DIR``: simulate a model and write its report.

With ``--certificate CERT --sweep SWEEPDIR`` the sweep's outcomes are drawn on the certificate's
gain-set slices (the sweep must be of MODEL); ``--sweep`` alone writes the sweep's own page.

Parser in :mod:`hybridform.cli._arguments`; only the CLI prints.
Progress goes to stderr (through :func:`hybridform.cli._progress.emit`: a closed stderr
drops the lines, never the report), one line per stage, and a "still running" line every
:data:`~hybridform.cli._progress.REPORT_HEARTBEAT_S` seconds of a slow stage; the last line
on stdout, printed once the report is written, is the path of ``index.html``, so scripts
can open it.
"""

from __future__ import annotations

from pathlib import Path

import hybridform
from hybridform.cli._arguments import LEVELS
from hybridform.cli._common import (
    ExitCode,
    SimulationProgress,
    StagePrinter,
    check_t_final,
    compile_announced,
    emit,
    load_model,
)
from hybridform.cli._output import check_cache, check_compiler
from hybridform.cli._sweep_verb import report_sweep
from hybridform.errors import HybridformError, ReportError
from hybridform.model import _jsonfile
from hybridform.reporting import check_target, read_sweep, write_report
from hybridform.simulation import simulate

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


def _levels(option: str) -> list[str]:
    """The levels of ``--certify LEVELS``, each checked before any work."""
    levels = [x.strip() for x in option.split(",")]
    if not any(levels):
        raise HybridformError(f"--certify {option!r}: no level given; fix: --certify band (or a comma-separated "
                              f"list of {', '.join(LEVELS)}; --certify alone means band)")
    bad = [x for x in levels if x not in LEVELS]
    if bad:
        raise HybridformError(f"--certify {option!r}: unknown level {bad[0]!r}; fix: use {', '.join(LEVELS)} "
                              f"(comma-separated)")
    return list(dict.fromkeys(levels))


def _certify(model, levels: list[str]) -> list:
    """One certificate per formation and level, from :func:`hybridform.certify` (through the
    facade, which imports the certification stage only when a certificate is asked for)."""
    if model.sensing is None:
        raise HybridformError(f"--certify: model {model.name!r} has no [sensing] section, and certificates are "
                              f"about limited sensing (range δ); add [sensing] range = ... or drop --certify")
    return [hybridform.certify(model, formation=f.name, level=level) for f in model.formations for level in levels]


def run(args) -> ExitCode:
    """``hybridform report``: simulate and write the report (then print its path)."""
    overlay = getattr(args, "sweep", None) is not None and bool(args.certificate)
    if getattr(args, "sweep", None) is not None and not overlay:
        if args.model is not None:
            raise HybridformError(f"report --sweep {args.sweep}: MODEL {args.model} is not used for a sweep's page "
                                  f"(the sweep directory records its model); fix: drop MODEL, add --certificate CERT "
                                  f"to draw the sweep on the certificate's gain set in MODEL's report, or drop --sweep "
                                  f"to report one run of MODEL")
        return report_sweep(args)
    if args.model is None:
        raise HybridformError("report: give MODEL (or --sweep DIR for a sweep's page)" if not overlay else
                              f"report --sweep {args.sweep} --certificate: give MODEL, the model the certificate and "
                              "the sweep are about")
    check_t_final(args.t_final)
    if args.certificate and args.certify is not None:
        raise HybridformError("--certify and --certificate: give one of them (--certify computes certificates, "
                              "--certificate embeds saved ones)")
    levels = _levels(args.certify) if args.certify is not None else None
    model = load_model(args.model)
    certificate = None
    if args.certificate:
        read = [_read_certificate(path) for path in args.certificate]
        for path, r in zip(args.certificate, read):
            _recheck(model, path, r)
        certificate = read[0] if len(read) == 1 else [c for r in read for c in (r if isinstance(r, list) else [r])]
    sweep = None
    if overlay:
        read_sweep(args.sweep, model)  # before any work: a bad sweep fails at once (write_report reads it again)
        sweep = args.sweep
    check_target(Path(args.out))  # before any work: a bad --out fails at once
    check_cache()
    check_compiler()
    quiet = args.quiet
    if levels is not None:
        if not quiet:
            emit(f"certifying {model.name} ...")
        certificate = _certify(model, levels)
    compile_announced(model, announce=not quiet)
    if not quiet:
        emit(f"simulating {model.name} ...")
    traj = simulate(model, t_final=args.t_final, progress=None if quiet else SimulationProgress())
    if not quiet:
        emit(f"{len(traj.events)} switches; {traj.termination.value} at t = {float(traj.t[-1]):.4g} s")
    printer = None if quiet else StagePrinter()
    try:
        index = write_report(model, traj, args.out, certificate=certificate, progress=printer,
                             figure_formats=("svg",) if args.no_png else ("svg", "png"), sweep=sweep)
    finally:
        if printer is not None:
            printer.done()
    print(index)
    return ExitCode.OK


