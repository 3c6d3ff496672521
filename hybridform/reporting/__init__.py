"""Stage 4: reports of runs — read results, never recompute them.

:func:`write_report` writes ``index.html`` (self-contained), ``report.md``,
``events.json``, figures and ``manifest.json`` atomically; :func:`check_target` checks an
output directory before any work; :func:`write_sweep_report` the page of a sweep's results. Provenance (:func:`collect`) records versions, the
commit, the model and how its library was built.

Contract: imports the simulation and certification stages' result types, never their
solvers; prints nothing (the CLI does).
"""

from hybridform.reporting._certificate_figures import read_sweep
from hybridform.reporting._provenance import Provenance, collect
from hybridform.reporting._sweep_page import write_sweep_report
from hybridform.reporting._writer import GENERATOR, check_target, report_events, write_report

__all__ = ["write_report", "write_sweep_report", "check_target", "read_sweep", "report_events", "GENERATOR", "Provenance", "collect"]
