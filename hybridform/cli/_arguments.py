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
    _sweep(sub)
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
    p.add_argument("--study", default=None, metavar="FILE",
                   help="with --run: the study (a [sweep] table; default: the model's own) whose run to replay")
    p.add_argument("--run", type=int, default=None, metavar="ID",
                   help="replay run ID of a sweep's study: simulate the model that run drew")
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
    p.add_argument("model", nargs="?", default=None, help="model file (TOML); omit it with --sweep")
    p.add_argument("--out", required=True, metavar="DIR", help="report directory")
    p.add_argument("--sweep", default=None, metavar="SWEEPDIR",
                   help="write the page of a sweep's results (the directory `hybridform sweep --out` wrote) instead")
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
                       description="Run a robustness study of MODEL — the [sweep] table of --study FILE or of the "
                                   "model, or --runs N default perturbations — and write one Parquet row per run "
                                   "into DIR, chunk by chunk; --resume finishes an interrupted sweep.")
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
