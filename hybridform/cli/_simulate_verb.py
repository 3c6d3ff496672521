"""``hybridform simulate MODEL [--t-final T] [--json OUT]`` (parser in :mod:`hybridform.cli._arguments`).

Prints a summary (termination, switches) on stdout (on stderr with ``--json -``, which
puts the JSON on stdout) and, for runs longer than a second of wall time, a progress line
on stderr. ``--json OUT`` writes :meth:`Trajectory.to_json` through
:func:`hybridform.cli._output.write_output_file` (checked before simulating; atomic), and
``--report DIR`` the run's report, both *before* the summary is printed: a reader that
goes away early (``| head -1``) never costs a file.
Exit 0 when the run ended as the model intends (goal reached, final time, converged);
collision 4, chattering 5, integration failure 6, step or event limit 7
(:data:`hybridform.cli._common.TERMINATION_EXIT`). Invalid input raises
:class:`~hybridform.errors.HybridformError` subclasses, which the CLI maps to exit 2.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
from pathlib import Path

from hybridform.cli._common import (
    TERMINATION_EXIT,
    ExitCode,
    SimulationProgress,
    check_t_final,
    compile_announced,
    emit,
    load_model,
    progress_printer,
)
from hybridform.cli._output import STDOUT, check_cache, check_compiler, check_output_file, write_output_file
from hybridform.model import model_warnings
from hybridform.simulation import simulate

__all__ = ["run"]


def run(args) -> ExitCode:
    """``hybridform simulate``: simulate, write the JSON and the report asked for, print the switches."""
    model = load_model(args.model)
    if getattr(args, "run", None) is not None or getattr(args, "study", None) is not None:
        # the sweep verb (and the reporting stage it imports) loads only for a replay
        model = importlib.import_module("hybridform.cli._sweep_verb").replay_model(args)
    check_t_final(args.t_final)
    if args.json is not None:
        check_output_file(args.json)  # before simulating: a bad path fails at once
    if args.report:  # matplotlib and the report templates load only when a report is asked for
        importlib.import_module("hybridform.reporting").check_target(Path(args.report))
    check_cache()
    check_compiler()
    for w in model_warnings(model):
        if not w.startswith("one formation only"):  # a note for check, not a hazard of the run
            emit(f"warning: {w}")
    stdout = sys.stdout
    with contextlib.redirect_stdout(sys.stderr) if args.json == STDOUT else contextlib.nullcontext():
        return _simulate(args, model, stdout)


def _simulate(args, model, stdout) -> ExitCode:
    compile_announced(model)
    prog = SimulationProgress()
    try:
        traj = simulate(model, t_final=args.t_final, progress=prog)
    finally:
        prog.done()
    # the outputs first: the summary below may meet a closed stdout
    wrote = []
    if args.json is not None:
        write_output_file(args.json, traj.to_json(samples=not args.no_samples), stdout=stdout)
        if args.json != STDOUT:
            wrote.append(args.json)
    if args.report:
        wrote.append(importlib.import_module("hybridform.reporting").write_report(model, traj, args.report,
                                                                                  progress=progress_printer()))
    st = traj.stats
    print(f"{model.name}: {traj.termination.value}" + (f" ({traj.detail})" if traj.detail else ""))
    print(f"  law {st.get('law')}, sonar {st.get('sonar')}; {st.get('steps')} steps, "
          f"{st.get('rhs_evaluations')} rhs evaluations, {1e3 * st.get('integrate_seconds', 0):.1f} ms")
    print(f"  {len(traj.events)} switch{'es' if len(traj.events) != 1 else ''}")
    for e in traj.events:
        who = "" if e.robot is None else f"robot {model.team.robot_name(e.robot)}: "
        print(f"    t = {e.t:.9f} s  {who}{e.source} -> {e.target}" + (f"  [{e.cause}]" if e.cause else ""))
    for sl in traj.slides:  # Filippov sliding intervals: pair, start, end, exit, alpha range
        print(f"    {sl.summary()}")
    if traj.scope != "team":
        print(f"  robots disagree in {len(traj.disagreements)} interval{'s' if len(traj.disagreements) != 1 else ''}"
              f", {traj.disagreement_time:.3f} s in all")
    for r in traj.range_events:
        print(f"    t = {r.t:.9f} s  robots {model.team.robot_name(r.i)}, {model.team.robot_name(r.k)} "
              f"{'enter' if r.entered else 'leave'} sensing range")
    for path in wrote:
        print(f"  wrote {path}")
    code = TERMINATION_EXIT.get(traj.termination.key, ExitCode.OK)
    if code != ExitCode.OK:
        emit(f"  exit {int(code)}: the run ended by {traj.termination.key}, not as the model intends "
             "(goal or final time)")
    return code
