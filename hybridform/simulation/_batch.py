"""Many runs of one model structure in one call of the compiled loop, summaries only.

Contract
--------
:func:`simulate_batch` runs K models that share one structure
(:func:`hybridform.simulation._dynamics.structure`) and one size (equal run-time data
length: the same numbers of robots, formations, edges, obstacles, beams) — typically
perturbations of one model — in a single call of ``hf_batch`` (``csrc/batch.c``): each run
is the run :func:`hybridform.simulate` makes of that model with the same options (initial
mode, held block, options, the loop itself: same arithmetic, so the same switch times
bit for bit), but no output row is stored and Python is not entered between runs. What
comes back per run is a summary (:class:`BatchSummary`): termination, end time, the
number of switches and the first ``max_switches`` of them, step and evaluation counts.
The checks :func:`hybridform.simulate` makes of the initial state (finite functions) are
not made: a run that fails shows it in its own termination.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hybridform.errors import SimulationError
from hybridform.model.spec import Model
from hybridform.simulation import _dynamics, _engine, _simulator
from hybridform.simulation._abi import BatchColumn, FailKind, Method, Status
from hybridform.simulation._trajectory import Termination

__all__ = ["BatchSummary", "simulate_batch"]

_TERM = {Status.FINAL: Termination.FINAL_TIME, Status.GOAL: Termination.GOAL_REACHED,
         Status.CHATTER: Termination.CHATTERING, Status.COLLISION: Termination.COLLISION,
         Status.FAIL: Termination.INTEGRATION_FAILURE, Status.LIMIT: Termination.STEP_LIMIT,
         Status.CONVERGED: Termination.CONVERGED}


@dataclass(frozen=True)
class BatchSummary:
    """Per-run summaries of :func:`simulate_batch`, run i in row i.

    Attributes
    ----------
    termination : tuple of Termination
    fail_kind : tuple of FailKind
    t_end : ndarray (K,)
        When each run ended [s].
    switches : ndarray (K,) of int
        Switches made (all of them; the arrays below hold the first ``max_switches``).
    switch_times : ndarray (K, S)
        Switch times [s], NaN beyond a run's last.
    sources, targets : ndarray (K, S) of int
        Formation indices before and after each switch (-1 beyond a run's last).
    steps, rejected_steps, rhs_evaluations : ndarray (K,) of int
    """

    termination: tuple[Termination, ...]
    fail_kind: tuple[FailKind, ...]
    t_end: np.ndarray
    switches: np.ndarray
    switch_times: np.ndarray
    sources: np.ndarray
    targets: np.ndarray
    steps: np.ndarray
    rejected_steps: np.ndarray
    rhs_evaluations: np.ndarray

    def __len__(self) -> int:
        return len(self.termination)


def simulate_batch(models: Sequence[Model], *, t_final: float | None = None, rtol: float | None = None,
                   atol: float | None = None, method: str = "dop853", event_subdivisions: int = 4,
                   tie_rtol: float = 1e-12, stop_at_rest: bool = True, max_switches: int = 16) -> BatchSummary:
    """Simulate ``models`` (one structure, one size) in one compiled call; see the module
    docstring. The options are those of :func:`hybridform.simulate` (the first model's
    ``[simulation]`` limits and, when not given, horizon and tolerances, apply to all).

    Raises
    ------
    SimulationError
        No models, models of different structures or sizes (naming the first that differs
        and the fix), invalid options.
    """
    models = list(models)
    if not models:
        raise SimulationError("simulate_batch: no models given; pass at least one")
    first = models[0]
    st = _dynamics.structure(first)
    pars = [_dynamics.parameters(m).values for m in models]
    for i, (m, p) in enumerate(zip(models, pars, strict=True)):
        if _dynamics.structure(m) != st or p.size != pars[0].size:
            raise SimulationError(f"simulate_batch: model {i} ({m.name}) differs from model 0 ({first.name}) in "
                                  "structure or size; batch only perturbations of one model (same dynamics, law, "
                                  "robots, formations, edges, obstacles and sonar), or split the batch")
        sn = m.sensing
        _simulator._check_scope(m, st.sampled_control, sn is not None and sn.continuous)
    sim = first.simulation
    tf = float(sim.t_final if t_final is None else t_final)
    _simulator._check_options(tf, float(sim.rtol if rtol is None else rtol), float(sim.atol if atol is None else atol),
                              sim.max_steps, sim.max_events, event_subdivisions, 20.0, 1, tie_rtol)
    if method not in ("dop853", "dopri5"):
        raise SimulationError(f"method = {method!r}: use one of 'dop853', 'dopri5'")
    eng = _engine.compile_model(first)
    opts = _engine.run_options(first, t_final=tf, rtol=rtol, atol=atol, method=Method[method.upper()],
                               nsub=event_subdivisions, tie_rtol=tie_rtol, converge=stop_at_rest,
                               sampled_control=st.sampled_control)
    lay = _dynamics.param_layout(first)
    z0 = np.array([np.array(m.team.initial, dtype=float)[:, :lay.d].ravel() for m in models])
    out, sw = eng.run_batch(opts, np.array(pars), z0, max_switches)
    col = lambda c: out[:, c]  # noqa: E731
    ints = lambda c: np.nan_to_num(out[:, c], nan=0.0).astype(int)  # noqa: E731 - a run that never started: 0
    src, tgt = (np.nan_to_num(sw[:, :, c], nan=-1.0).astype(int) for c in (1, 2))
    return BatchSummary(termination=tuple(_TERM.get(int(s), Termination.INTEGRATION_FAILURE)
                                          for s in col(BatchColumn.STATUS)),
                        fail_kind=tuple(FailKind(int(f)) for f in np.nan_to_num(col(BatchColumn.FAIL_KIND))),
                        t_end=col(BatchColumn.T_END).copy(), switches=ints(BatchColumn.SWITCHES),
                        switch_times=sw[:, :, 0].copy(), sources=src, targets=tgt,
                        steps=ints(BatchColumn.STEPS), rejected_steps=ints(BatchColumn.REJECTED_STEPS),
                        rhs_evaluations=ints(BatchColumn.RHS_EVALUATIONS))
