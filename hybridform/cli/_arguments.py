"""The argument parser of every verb, in one place and free of heavy imports.

Each verb's parser names the module that runs it (``verb_module``); :mod:`._program`
imports that module only when the verb runs, so ``hybridform check`` and ``--help`` never
load CasADi, cvxpy or matplotlib.
"""

from __future__ import annotations

import argparse

from hybridform import __version__
from hybridform.cli._common import ExitCode

__all__ = ["parser", "LEVELS"]

LEVELS = ("pointwise", "global", "band", "local")


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors exit 2 with one line (argparse's own code is 2 too)."""

    def error(self, message):
        self.exit(ExitCode.INVALID_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hybridform", description="Model, simulate and certify switching robot formations.")
    p.add_argument("--version", action="version", version=f"hybridform {__version__}")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=_Parser)
    c = sub.add_parser("check", help="validate a model file and summarise it")
    c.add_argument("model", help="model file (TOML)")
    c.set_defaults(verb_module=None)
    _simulate(sub)
    _certify(sub)
    _report(sub)
    return p


def _simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a model (event-exact formation switching)")
    p.add_argument("model", help="model file (TOML)")
    p.add_argument("--t-final", type=float, default=None, metavar="T",
                   help="horizon [s] (default: simulation.t_final of the model)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the trajectory as JSON to OUT")
    p.add_argument("--no-samples", action="store_true", help="JSON without the sampled states (events only)")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="also write the run's report to DIR (as `hybridform report MODEL --out DIR`)")
    p.set_defaults(verb_module="hybridform.cli._simulate_verb")


def _certify(sub) -> None:
    c = sub.add_parser("certify", help="certify directed gains under limited sensing (Sec. 5)",
                       description="Certify, or refute with a counterexample, the directed gains of one formation "
                                   "under limited sensing. Exit 0 certified, 1 not certified, 2 invalid input.")
    c.add_argument("model", help="model file (TOML)")
    c.add_argument("--formation", help="formation name (default: the only one, if the model has one)")
    c.add_argument("--level", choices=LEVELS, help="which inequality to certify")
    c.add_argument("--json", metavar="OUT", help="write the certificate as JSON (atomically)")
    c.add_argument("--at", nargs="+", type=float, metavar="X",
                   help="pointwise level: positions x1 y1 x2 y2 ... (default: the model's initial positions)")
    c.add_argument("--no-sos", action="store_true", help="band level: skip the SOS re-check")
    c.add_argument("--no-sos-search", action="store_true",
                   help="band level: where the closed-form bounds fail, do not search gains by the joint SOS program "
                        "(default: search when the formation has at most 30 pairs)")
    c.add_argument("--seed", type=int, default=0, help="seed of the counterexample searches (default 0)")
    c.add_argument("--verify", metavar="CERT", help="re-check a saved certificate against MODEL without a solver")
    c.set_defaults(verb_module="hybridform.cli._certify_verb")


def _report(sub) -> None:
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
    p.set_defaults(verb_module="hybridform.cli._report_verb")
