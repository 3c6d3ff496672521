"""hybridform — modelling and verification of autonomously switching robot formations.

The package reads like its pipeline; each stage is a subpackage and imports only the
stages before it::

    model  →  symbolic  →  simulation | certification  →  reporting  →  cli
    (TOML → spec, rules,   (CasADi      (automaton,         (certified    (pages,      (prints,
     geometry; plain data)  functions)   compiled C)         gains)        provenance)  exit codes)

The public API is re-exported here, every name loaded on first use (PEP 562), so
``import hybridform`` (and ``hybridform --version``) imports nothing but the errors, and
``hybridform check`` only the model stage: :func:`load`, :func:`validate` and the model
types are plain Python and numpy.

Stable names: :func:`load`, :func:`loads`, :func:`validate`, :func:`simulate` →
:class:`Trajectory`, :func:`sweep`, :func:`run_sample`, :func:`perturb`, :func:`certify` →
:class:`Certificate`, :func:`verify_certificate`, :func:`write_report`, the model types and
the errors; ``from hybridform import symbolic`` for the symbolic layer.
"""

from __future__ import annotations

import functools
import importlib

from hybridform._version import __version__
from hybridform.errors import (
    CertificationError,
    HybridformError,
    ModelError,
    Problem,
    ReportError,
    SimulationError,
)

# name → the stage that defines it; imported on first access (PEP 562)
_MODEL_NAMES = ("Avoidance", "CertifyOptions", "Dynamics", "Formation", "Goal", "GoalTarget", "InputLaw", "Model", "Obstacle",
                "Sensing", "Simulation", "Switching", "Team", "load", "loads", "validate")
_LAZY = {
    **dict.fromkeys(_MODEL_NAMES, "hybridform.model"),
    "simulate": "hybridform.simulation",
    "sweep": "hybridform.simulation",
    "run_sample": "hybridform.simulation",
    "perturb": "hybridform.simulation",
    "Perturbation": "hybridform.simulation",
    "Summary": "hybridform.simulation",
    "Trajectory": "hybridform.simulation",
    "Event": "hybridform.simulation",
    "Termination": "hybridform.simulation",
    "certify": "hybridform.certification",
    "verify_certificate": "hybridform.certification",
    "Certificate": "hybridform.certification",
    "Level": "hybridform.certification",
    "write_report": "hybridform.reporting",
}
_SUBPACKAGES = ("model", "symbolic", "simulation", "certification", "reporting", "cli")

__all__ = [
    "__version__",
    "load", "loads", "validate",
    "simulate", "sweep", "run_sample", "perturb", "Perturbation", "Summary",
    "write_report",
    "HybridformError", "ModelError", "Problem", "SimulationError", "CertificationError", "ReportError",
    "certify", "verify_certificate", "Certificate", "Level",
    "Model", "Team", "Formation", "Goal", "GoalTarget", "Avoidance", "Obstacle", "Sensing", "Switching", "Simulation",
    "CertifyOptions", "Dynamics", "InputLaw",
    "Trajectory", "Event", "Termination",
]


# the entry points that run a model check it first, once per model object
# (hybridform.model.ensure_valid): a model built in Python or changed with
# dataclasses.replace gets the rules a model file gets, before any work
_AT_THE_DOOR = ("simulate", "sweep", "certify")


def _checked(real):
    ensure_valid = importlib.import_module("hybridform.model").ensure_valid

    @functools.wraps(real)
    def door(model, *args, **kwargs):
        return real(ensure_valid(model), *args, **kwargs)

    # pickled by reference as hybridform.<name> (process pools, dask), which is this object
    door.__module__, door.__qualname__ = __name__, real.__name__
    return door


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        if name in _AT_THE_DOOR:
            value = _checked(value)
    elif name in _SUBPACKAGES:
        value = importlib.import_module(f"hybridform.{name}")
    else:
        raise AttributeError(f"module 'hybridform' has no attribute {name!r}")
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBPACKAGES))
