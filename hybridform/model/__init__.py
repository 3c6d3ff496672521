"""Stage 1: the model — plain data, read from TOML and checked by one set of rules.

``model file → spec``. :func:`load`/:func:`loads` read a TOML model file into the frozen
dataclasses of :mod:`hybridform.model.spec`; :func:`validate` applies to any model (read
from a file or built in Python) the same rules, listing every problem at once.
:mod:`~hybridform.model.geometry` decides realisability and rigidity of formations;
:func:`summarise` is what ``hybridform check`` prints; :func:`ensure_valid` is the
check at the door of ``simulate``, ``sweep`` and ``certify`` (once per model object).

Contract: this stage is plain data and numpy/scipy only — it never imports CasADi,
cvxpy or Clarabel (an import-linter contract in ``pyproject.toml`` keeps it so).
"""

from hybridform.model import geometry
from hybridform.model._door import ensure_valid
from hybridform.model._reader import MAX_MODEL_BYTES, SONAR_PRESETS, file_problem, load, loads, validate
from hybridform.model.spec import (
    Avoidance,
    CertifyOptions,
    Dynamics,
    Formation,
    Goal,
    GoalTarget,
    InputLaw,
    LocalCost,
    Model,
    Obstacle,
    Scope,
    Sensing,
    Simulation,
    Sliding,
    Switching,
    Team,
)
from hybridform.model.summary import FormationSummary, ModelSummary, model_warnings, summarise

__all__ = [
    "load", "loads", "validate", "file_problem", "MAX_MODEL_BYTES", "ensure_valid", "SONAR_PRESETS", "geometry", "summarise", "model_warnings", "ModelSummary", "FormationSummary",
    "Model", "Team", "Formation", "Goal", "GoalTarget", "Avoidance", "Obstacle", "Sensing", "Switching", "Simulation",
    "CertifyOptions", "Dynamics", "InputLaw", "Sliding", "Scope", "LocalCost",
]
