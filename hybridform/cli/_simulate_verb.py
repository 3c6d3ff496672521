"""``hybridform simulate MODEL [--t-final T] [--json OUT]`` (parser in :mod:`hybridform.cli._arguments`).

Prints a summary (termination, switches) on stdout and, for runs longer than a second of
wall time, a progress line on stderr. ``--json OUT`` writes :meth:`Trajectory.to_json`
atomically (a temporary file in the same directory, then ``os.replace``). Invalid input
raises :class:`~hybridform.errors.HybridformError` subclasses, which the CLI maps to exit 2
(:class:`hybridform.cli.ExitCode`).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from hybridform.cli._common import ExitCode, SimulationProgress, load_model, progress_printer
from hybridform.cli._sweep_verb import replay_model
from hybridform.errors import SimulationError
from hybridform.reporting import check_target, write_report
from hybridform.simulation import simulate

__all__ = ["run"]


def _check_json_target(path: str) -> str:
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise SimulationError(f"--json {path}: directory {d} does not exist; create it or choose another path")
    if os.path.isdir(path):
        raise SimulationError(f"--json {path}: is a directory; give a file name, e.g. {os.path.join(path, 'run.json')}")
    return d


def _write_atomic(path: str, text: str) -> None:
    d = _check_json_target(path)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".hybridform-", suffix=".json.tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def run(args) -> ExitCode:
    """``hybridform simulate``: simulate, print the switches, optionally write JSON and a report."""
    model = load_model(args.model)
    if getattr(args, "run", None) is not None or getattr(args, "study", None) is not None:
        model = replay_model(args)
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise SimulationError(f"--t-final {args.t_final!r}: must be a positive number of seconds, e.g. --t-final 30")
    if args.json:
        _check_json_target(args.json)  # before simulating: a bad path fails at once
    if args.report:
        check_target(Path(args.report))
    prog = SimulationProgress()
    try:
        traj = simulate(model, t_final=args.t_final, progress=prog)
    finally:
        prog.done()
    st = traj.stats
    print(f"{model.name}: {traj.termination.value}" + (f" ({traj.detail})" if traj.detail else ""))
    print(f"  law {st.get('law')}, sonar {st.get('sonar')}; {st.get('steps')} steps, "
          f"{st.get('rhs_evaluations')} rhs evaluations, {1e3 * st.get('integrate_seconds', 0):.1f} ms")
    print(f"  {len(traj.events)} switch{'es' if len(traj.events) != 1 else ''}")
    for e in traj.events:
        print(f"    t = {e.t:.9f} s  {e.source} -> {e.target}" + (f"  [{e.cause}]" if e.cause else ""))
    if args.json:
        _write_atomic(args.json, traj.to_json(samples=not args.no_samples))
        print(f"  wrote {args.json}")
    if args.report:
        index = write_report(model, traj, args.report, progress=progress_printer())
        print(f"  wrote {index}")
    return ExitCode.OK
