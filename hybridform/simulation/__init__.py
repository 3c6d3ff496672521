"""Stage 3: the hybrid automaton and its event-exact simulation.

``symbolic → automaton → simulate``. :mod:`~hybridform.simulation._dynamics` adds the
behaviours (approach-target, sonar obstacle avoidance, formation keeping) and the input
laws to the formation functions, with the model's numbers as run-time data;
:mod:`~hybridform.simulation._engine` generates C for them, compiles it once per model
*structure* together with the C stepper (``csrc/``) and caches the library;
:func:`simulate` runs the hybrid loop there and returns a :class:`Trajectory`.
:func:`sweep`/:func:`run_sample` run perturbed copies of a model without recompiling;
:func:`run_stats` reduces a trajectory's samples to the statistics reports show.
:func:`load_study` reads a robustness study (a ``[sweep]`` table) and :func:`run_study` runs it
in chunks — here, on a process pool or on a Dask cluster — into a Parquet dataset
(:func:`read_results`) that an interrupted sweep resumes from.

Contract: knows nothing of certificates or reports; imports the symbolic and model stages.
"""

import importlib

# name → the module that defines it; imported on first access (PEP 562), so a single run
# (``simulate``) does not import the sweep machinery (studies, chunked campaigns, shipping)
_LAZY = {
    "simulate": "_simulator",
    "Trajectory": "_trajectory", "Event": "_trajectory", "Termination": "_trajectory",
    "sweep": "_ensemble", "run_sample": "_ensemble", "perturb": "_ensemble", "summarize": "_ensemble",
    "Perturbation": "_ensemble", "Summary": "_ensemble",
    "RunStats": "_runstats", "run_stats": "_runstats",
    "Study": "_study", "load_study": "_study_reader", "study": "_study_reader", "summaries_table": "_ensemble",
    "run_study": "_campaign", "read_results": "_campaign", "read_manifest": "_campaign",
    "library_path": "_engine", "compile_model": "_engine",
    "check_sweep": "_study_reader", "WorkersLost": "_campaign", "worker_cap": "_campaign",
}

__all__ = ["simulate", "Trajectory", "Event", "Termination", "sweep", "run_sample", "perturb", "summarize",
           "Perturbation", "Summary", "RunStats", "run_stats", "Study", "load_study", "study", "summaries_table",
           "run_study", "read_results", "read_manifest", "library_path", "compile_model",
           "check_sweep", "WorkersLost", "worker_cap"]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'hybridform.simulation' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"hybridform.simulation.{_LAZY[name]}"), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
