"""``hybridform report MODEL --out DIR``: simulate a model and write its report.

Registered by :mod:`hybridform.cli` (pluggable verbs). Only this module and ``cli`` print.
Progress goes to stderr, one line per stage; the last line on stdout is the path of
``index.html``, so scripts can open it.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from .errors import HybridformError, ReportError

__all__ = ["add_parser", "progress_printer"]


def progress_printer(stream=None):
    """A ``progress(fraction, message)`` callback printing ``[ 40%] message`` lines."""
    stream = stream if stream is not None else sys.stderr

    def show(fraction: float, message: str) -> None:
        print(f"[{100 * fraction:3.0f}%] {message}", file=stream, flush=True)

    return show


class _SimProgress:
    """``progress(t, t_final)`` for the simulator: a line on stderr at most once per second
    of wall time, and only once a run has taken more than a second."""

    def __init__(self):
        self.t0 = self.last = time.perf_counter()

    def __call__(self, t: float, t_final: float) -> None:
        now = time.perf_counter()
        if now - self.t0 >= 1.0 and now - self.last >= 1.0:
            self.last = now
            print(f"simulating: t = {t:.2f} / {t_final:g} s ({now - self.t0:.0f} s elapsed)", file=sys.stderr,
                  flush=True)


def _read_certificate(path: str) -> dict | list:
    try:
        with open(path, encoding="utf-8") as fh:
            cert = json.load(fh)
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


def _certify(model, levels: list[str]) -> list:
    """One certificate per formation and level, from :func:`hybridform.certify`."""
    import hybridform  # the public API (tests stand a fake certifier in for it)

    if model.sensing is None:
        raise HybridformError(f"--certify: model {model.name!r} has no [sensing] section, and certificates are "
                              f"about limited sensing (range δ); add [sensing] range = ... or drop --certify")
    return [hybridform.certify(model, formation=f.name, level=level) for f in model.formations for level in levels]


def _cmd_report(args) -> int:
    import hybridform  # the public API (tests stand a fake simulator in for it)

    from .cli import ExitCode, _load
    from .report import check_target, write_report

    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        print(f"error: --t-final: must be a finite number of seconds > 0, got {args.t_final:g}; e.g. --t-final 30",
              file=sys.stderr)
        return ExitCode.INVALID_INPUT
    model = _load(args.model)
    if args.certificate and args.certify:
        print("error: --certify and --certificate: give one of them", file=sys.stderr)
        return ExitCode.INVALID_INPUT
    certificate = None
    if args.certificate:
        read = [_read_certificate(path) for path in args.certificate]
        certificate = read[0] if len(read) == 1 else [c for r in read for c in (r if isinstance(r, list) else [r])]
    check_target(Path(args.out))  # before any work: a bad --out fails at once
    if args.certify:
        if not args.quiet:
            print(f"certifying {model.name} ...", file=sys.stderr, flush=True)
        certificate = _certify(model, [x.strip() for x in args.certify.split(",") if x.strip()])
    quiet = args.quiet
    if not quiet:
        print(f"simulating {model.name} ...", file=sys.stderr, flush=True)
    traj = hybridform.simulate(model, t_final=args.t_final, progress=None if quiet else _SimProgress())
    if not quiet:
        print(f"{len(traj.events)} switches; {traj.termination.value} at t = {float(traj.t[-1]):.4g} s",
              file=sys.stderr, flush=True)
    index = write_report(model, traj, args.out, certificate=certificate,
                         progress=None if quiet else progress_printer(),
                         figure_formats=("svg",) if args.no_png else ("svg", "png"))
    print(index)
    return ExitCode.OK


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="simulate a model and write an HTML/Markdown/JSON report",
                       description="Simulate MODEL and write DIR/index.html (self-contained), DIR/report.md, "
                                   "DIR/events.json and DIR/figures/. DIR is replaced atomically, and only if it "
                                   "is empty or an earlier report.")
    p.add_argument("model", help="model file (TOML)")
    p.add_argument("--out", required=True, metavar="DIR", help="report directory")
    p.add_argument("--t-final", type=float, default=None, metavar="T",
                   help="simulation horizon [s] (default: the model's simulation.t_final)")
    p.add_argument("--certificate", metavar="JSON", action="append", default=None,
                   help="include this certificate (JSON from `hybridform certify --json`, an object or a list of "
                        "them); repeat for several")
    p.add_argument("--certify", nargs="?", const="band", default=None, metavar="LEVELS",
                   help="certify every formation at these levels (comma-separated, default: band) and include "
                        "the certificates")
    p.add_argument("--no-png", action="store_true", help="write figures as SVG only (faster)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_report)
