"""The argument parser of every verb, in one place and free of heavy imports.

Each verb's parser names the module that runs it (``verb_module``); :mod:`._program`
imports that module only when the verb runs, so ``hybridform check`` and ``--help`` never
load CasADi, cvxpy or matplotlib.
"""

from __future__ import annotations

import argparse
import textwrap

from hybridform._version import __version__
from hybridform.cli._common import ExitCode
from hybridform.errors import HybridformError

__all__ = ["parser", "LEVELS", "refuse_idle_options"]

LEVELS = ("pointwise", "global", "band", "local")


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors exit 2 with one line (argparse's own code is 2 too)."""

    def error(self, message):
        self.exit(ExitCode.INVALID_INPUT, f"{self.prog}: error: {message} (see --help)\n")


class _Once(argparse.Action):
    """An option that may be given once: a second value would silently replace the first."""

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, self.dest, None) is not None:
            parser.error(f"{option_string} given twice ({getattr(namespace, self.dest)!r} and {values!r}); give it "
                         f"once")
        setattr(namespace, self.dest, values)


class IdleOptionError(HybridformError):
    """An option given where it does nothing (exit 2 with the fix, before any work)."""


def refuse_idle_options(args) -> None:
    """Raise :class:`IdleOptionError` for an option that would be accepted and ignored."""
    verb = getattr(args, "verb", None)
    if verb == "simulate" and args.no_samples and args.json is None:
        raise IdleOptionError("--no-samples: leaves the sampled states out of the JSON, and no --json was given; "
                              "fix: add --json OUT, or drop --no-samples")
    if verb != "certify":
        return
    if args.verify is not None:
        given = [opt for opt, on in (("--level", args.level is not None), ("--formation", args.formation is not None),
                                     ("--at", args.at is not None), ("--json", args.json is not None),
                                     ("--no-sos", args.no_sos), ("--no-sos-search", args.no_sos_search)) if on]
        if given:
            raise IdleOptionError(f"--verify: re-checks the saved certificate's own formation and level, so "
                                  f"{', '.join(given)} would do nothing; fix: drop {', '.join(given)}")
        return
    if args.at is not None and args.level not in (None, "pointwise"):
        raise IdleOptionError(f"--at: positions of the pointwise level, not of --level {args.level}; fix: use "
                              f"--level pointwise with --at, or drop --at")
    for opt, on in (("--no-sos", args.no_sos), ("--no-sos-search", args.no_sos_search)):
        if on and args.level not in (None, "band"):
            raise IdleOptionError(f"{opt}: applies to --level band only, not to --level {args.level}; fix: drop "
                                  f"{opt}")


_FORMAT = argparse.RawDescriptionHelpFormatter

_COMMON_CODES = ("2 invalid input (a model, option or path; one line naming it and the fix), 3 internal error "
                 "(a bug; HYBRIDFORM_DEBUG=1 shows the traceback), 130 interrupted")

_TOP = """\
Model, simulate and certify switching robot formations.

Run `hybridform VERB --help` for a verb's options, exit codes and examples; README.md
describes the model file, the Python API and every output.

environment:
  HYBRIDFORM_CACHE   directory of compiled simulator libraries (default ~/.cache/hybridform);
                     the first run of a model structure compiles one (seconds), later runs reuse it
  HYBRIDFORM_DEBUG   set to 1 for the traceback of an internal error

exit codes:
""" + textwrap.fill(f"0 success, 1 not certified (certify), 8 a certificate file that does not agree (certify --verify), 4-7 a simulation that did not end as the model intends "
                   f"(simulate), {_COMMON_CODES}", 88, initial_indent="  ", subsequent_indent="  ")


def _fill(text: str) -> str:
    return textwrap.fill(text, 88)


def _epilog(codes: str, *examples: str) -> str:
    lines = ["exit codes:", *textwrap.wrap(f"{codes}, {_COMMON_CODES}", 88, initial_indent="  ",
                                           subsequent_indent="  "), "", "examples:"]
    return "\n".join(lines + [f"  {e}" for e in examples])


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hybridform", description=_TOP, formatter_class=_FORMAT)
    p.add_argument("-V", "--version", action="version", version=f"hybridform {__version__}")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=_Parser, metavar="VERB")
    c = sub.add_parser("check", help="validate a model file and summarise it", formatter_class=_FORMAT,
                       description=_fill("Validate MODEL (every problem at once, with the file, the field and the fix) and "
                                   "summarise it: formations, realisability, rigidity, guards, warnings. Fast: no "
                                   "simulation, no compiler."),
                       epilog=_epilog("0 valid (warnings do not change it)",
                                      "hybridform check models/fig5_line_triangle.toml"))
    c.add_argument("model", help="model file (TOML)")
    c.set_defaults(verb_module=None)
    _simulate(sub)
    _certify(sub)
    _report(sub)
    _sweep(sub)
    return p


def _simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a model (event-exact formation switching)", formatter_class=_FORMAT,
                       description=_fill("Simulate MODEL with every formation switch located exactly; print the "
                                   "termination and the switches. The first run of a model structure compiles "
                                   "its simulator (seconds, announced on stderr, cached in $HYBRIDFORM_CACHE)."),
                       epilog=_epilog("0 the run ended as the model intends (goal reached, final time, at rest), "
                                      "4 collision, 5 chattering, 6 integration_failure, 7 step_limit (the termination keys of the JSON) "
                                      "(the JSON is written in every case)",
                                      "hybridform simulate models/fig5_line_triangle.toml --json out.json",
                                      "hybridform simulate models/fig1_triangle.toml --t-final 5 --json - | jq "
                                      ".termination"))
    p.add_argument("model", help="model file (TOML)")
    p.add_argument("--t-final", type=float, default=None, metavar="T",
                   help="horizon [s] (default: simulation.t_final of the model)")
    p.add_argument("--json", default=None, metavar="OUT",
                   help="write the trajectory as JSON to OUT (atomically; - for stdout, the summary then goes to "
                        "stderr)")
    p.add_argument("--no-samples", action="store_true", help="JSON without the sampled states (events only)")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="also write the run's report to DIR (as `hybridform report MODEL --out DIR`)")
    p.add_argument("--study", default=None, metavar="FILE",
                   help="with --run: the study (a [sweep] table; default: the model's own) whose run to replay")
    p.add_argument("--run", type=int, default=None, metavar="ID",
                   help="replay run ID of a sweep's study: simulate the model that run drew")
    p.set_defaults(verb_module="hybridform.cli._simulate_verb")


def _certify(sub) -> None:
    c = sub.add_parser("certify", help="certify directed gains under limited sensing (Sec. 5)",
                       formatter_class=_FORMAT,
                       usage="hybridform certify [-h] MODEL --level {" + ",".join(LEVELS) + "} [--formation NAME] "
                             "[--json OUT] [options]\n       hybridform certify [-h] MODEL --verify CERT",
                       description=_fill("Certify, or refute with a counterexample, the directed gains of one formation "
                                   "under limited sensing; or (--verify) re-check a saved certificate against "
                                   "MODEL without a solver, printing the verdict first."),
                       epilog=_epilog("0 certified (--verify: the certificate re-checks as certified), 1 not "
                                      "certified (--verify: an untampered certificate of MODEL whose negative verdict "
                                      "re-checks), 8 (--verify only) the file does not agree: edited after it was "
                                      "written, not MODEL's certificate, or a claim that does not re-check (a "
                                      "malformed, oversize or self-contradictory file is invalid input)",
                                      "hybridform certify models/chain3_limited_range.toml --level band --json "
                                      "cert.json",
                                      "hybridform certify models/chain3_limited_range.toml --verify cert.json"))
    c.add_argument("model", metavar="MODEL", help="model file (TOML)")
    c.add_argument("--formation", metavar="NAME", action=_Once, help="formation name (default: the only one, if the model has one)")
    c.add_argument("--level", choices=LEVELS,
                   help="which inequality to certify (required, unless --verify)")
    c.add_argument("--json", metavar="OUT", help="write the certificate as JSON (atomically; - for stdout)")
    c.add_argument("--at", nargs="+", type=float, metavar="X",
                   help="pointwise level: positions x1 y1 x2 y2 ... (default: the model's initial positions)")
    c.add_argument("--no-sos", action="store_true", help="band level: skip the SOS re-check")
    c.add_argument("--no-sos-search", action="store_true",
                   help="band level: where the closed-form bounds fail, do not search gains by the joint SOS program "
                        "(default: search when the formation has at most 30 pairs)")
    c.add_argument("--gain-set", action="store_true",
                   help="also certify a set of gains around the certified ones: band and global a box of one "
                        "relative radius r (every gain in [(1-r) g, (1+r) g]; global on cycles inside the face sym Q Z = 0) "
                        "keeping half the margin; pointwise the "
                        "exact polyhedron of gains (within [0, 2 g]) keeping half the margin; written as gain_set")
    c.add_argument("--seed", type=int, default=0, help="seed of the counterexample searches (default 0)")
    c.add_argument("--verify", metavar="CERT", help="re-check a saved certificate against MODEL without a solver")
    c.set_defaults(verb_module="hybridform.cli._certify_verb")


def _report(sub) -> None:
    p = sub.add_parser("report", help="simulate a model and write an HTML/Markdown/JSON report",
                       formatter_class=_FORMAT,
                       description=_fill("Simulate MODEL and write DIR/index.html (self-contained), DIR/report.md, "
                                   "DIR/events.json and DIR/figures/. DIR is replaced atomically, and only if it "
                                   "is empty or an earlier report holding only its own files. With --sweep DIR, the "
                                   "page of a sweep's results instead (no MODEL). Progress on stderr "
                                   "names each stage; the last line on stdout is the path of index.html."),
                       epilog=_epilog("0 the report was written (whatever the run's termination, which the report "
                                      "shows)",
                                      "hybridform report models/fig5_line_triangle.toml --out out/fig5",
                                      "hybridform report models/chain3_limited_range.toml --out out/chain --certify "
                                      "band",
                                      "hybridform report --sweep out/sweep --out out/sweep-page"))
    p.add_argument("model", nargs="?", default=None, help="model file (TOML); omit it with --sweep")
    p.add_argument("--out", required=True, metavar="DIR", help="report directory")
    p.add_argument("--sweep", default=None, metavar="SWEEPDIR",
                   help="write the page of a sweep's results (the directory `hybridform sweep --out` wrote) instead; "
                        "with MODEL and --certificate: draw the sweep's outcomes on the certificate's gain-set slices")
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
    p.set_defaults(verb_module="hybridform.cli._report_verb")


def _sweep(sub) -> None:
    p = sub.add_parser("sweep", help="robustness study: many perturbed runs, a Parquet dataset (restartable)",
                       formatter_class=_FORMAT,
                       description=_fill("Run a robustness study of MODEL — the [sweep] table of --study FILE or of "
                                         "the model, or --runs N default perturbations — and write one Parquet row "
                                         "per run into DIR, chunk by chunk; --resume finishes an interrupted sweep. "
                                         "A run that fails is a row with termination 'error', never the end of the "
                                         "sweep. Progress on stderr, a summary table on stdout."),
                       epilog=_epilog("0 the sweep finished (whatever its runs' terminations, which the dataset "
                                      "records)",
                                      "hybridform sweep models/fig5_line_triangle.toml --runs 200 --out out/sweep",
                                      "hybridform sweep models/fig5_line_triangle.toml --study reports/sweep/"
                                      "fig5_gains.toml --out out/gains --workers 2",
                                      "hybridform report --sweep out/gains --out out/gains-page"))
    p.add_argument("model", help="model file (TOML)")
    p.add_argument("--study", default=None, metavar="FILE", help="study file holding a [sweep] table "
                   "(default: the model's [sweep] table)")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help="runs per grid cell (overrides the study's runs; without a study: N default perturbations)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="study seed (overrides the study's; default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="directory of the dataset")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="K",
                       help="local worker processes (default: the machine's cores; 0 = in this process)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--pool", choices=("process", "dask"), default=None,
                   help="local workers: a process pool or a Dask LocalCluster (default: process, measured faster here)")
    p.add_argument("--chunk-size", type=int, default=None, metavar="C", help="runs per task (default: up to 50)")
    p.add_argument("--resume", action="store_true", help="continue the sweep in DIR: run only the missing runs")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(verb_module="hybridform.cli._sweep_verb")
