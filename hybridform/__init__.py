"""hybridform — modelling and verification of autonomously switching robot formations.

Pipeline (one module per stage, dependencies point one way)::

    model file (modelfile) → spec → symbolic → automaton/simulate → certify → report

Stable names (DESIGN.md §5): :func:`load`, :func:`simulate`, :class:`ModelError`;
:func:`certify` → :class:`Certificate` (issue 5); :func:`write_report` writes the report of a
run (``hybridform report``).
"""

from .certify import Certificate, Level, certify, verify_certificate
from .errors import CertificationError, HybridformError, ModelError, Problem, ReportError, SimulationError
from .modelfile import load, loads, validate
from .report import write_report
from .simulate import simulate
from .spec import (
    Avoidance,
    CertifyOptions,
    Dynamics,
    Formation,
    Goal,
    InputLaw,
    Model,
    Obstacle,
    Sensing,
    Simulation,
    Switching,
    Team,
)
from .sweep import Perturbation, Summary, perturb, run_sample, sweep
from .trajectory import Event, Termination, Trajectory

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "load",
    "loads",
    "simulate",
    "sweep",
    "run_sample",
    "perturb",
    "Perturbation",
    "Summary",
    "validate",
    "write_report",
    "HybridformError",
    "ModelError",
    "Problem",
    "SimulationError",
    "CertificationError",
    "ReportError",
    "certify",
    "verify_certificate",
    "Certificate",
    "Level",
    "Model",
    "Team",
    "Formation",
    "Goal",
    "Avoidance",
    "Obstacle",
    "Sensing",
    "Switching",
    "Simulation",
    "CertifyOptions",
    "Dynamics",
    "InputLaw",
    "Trajectory",
    "Event",
    "Termination",
]
