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

from hybridform.simulation._campaign import read_manifest, read_results, run_study
from hybridform.simulation._ensemble import Perturbation, Summary, perturb, run_sample, summarize, sweep
from hybridform.simulation._runstats import RunStats, run_stats
from hybridform.simulation._simulator import simulate
from hybridform.simulation._study import Study, load_study
from hybridform.simulation._trajectory import Event, Termination, Trajectory

__all__ = ["simulate", "Trajectory", "Event", "Termination", "sweep", "run_sample", "perturb", "summarize",
           "Perturbation", "Summary", "RunStats", "run_stats", "Study", "load_study", "run_study", "read_results",
           "read_manifest"]
