"""``hybridform simulate MODEL [--t-final T] [--json OUT]`` (registered by :mod:`hybridform.cli`).

Prints a summary (termination, switches) on stdout and, for runs longer than a second of
wall time, a progress line on stderr. ``--json OUT`` writes :meth:`Trajectory.to_json`
atomically (a temporary file in the same directory, then ``os.replace``). Invalid input
raises :class:`~hybridform.errors.HybridformError` subclasses, which the CLI maps to exit 2
(:class:`hybridform.cli.ExitCode`).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time

from .errors import SimulationError

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate a model (event-exact formation switching)")
    p.add_argument("model", help="model file (TOML)")
    p.add_argument("--t-final", type=float, default=None, metavar="T",
                   help="horizon [s] (default: simulation.t_final of the model)")
    p.add_argument("--json", default=None, metavar="OUT", help="write the trajectory as JSON to OUT")
    p.add_argument("--no-samples", action="store_true", help="JSON without the sampled states (events only)")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="also write the run's report to DIR (as `hybridform report MODEL --out DIR`)")
    p.set_defaults(func=_cmd_simulate)


class _Progress:
    """A progress line on stderr once the integration has taken more than ``after``
    seconds (timed from the first chunk, so a first-run compilation does not count)."""

    def __init__(self, after: float = 1.0):
        self.t0 = None
        self.after = after
        self.shown = False

    def __call__(self, t: float, tf: float) -> None:
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        el = now - self.t0
        if el >= self.after:
            self.shown = True
            print(f"\rsimulating: t = {t:7.2f} / {tf:g} s ({100 * t / tf:5.1f} %), {el:.1f} s elapsed",
                  end="", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.shown:
            print(file=sys.stderr)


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


def _cmd_simulate(args) -> int:
    from .cli import ExitCode
    from .modelfile import load
    from .simulate import simulate

    model = load(args.model)
    if args.t_final is not None and not (math.isfinite(args.t_final) and args.t_final > 0):
        raise SimulationError(f"--t-final {args.t_final!r}: must be a positive number of seconds, e.g. --t-final 30")
    if args.json:
        _check_json_target(args.json)  # before simulating: a bad path fails at once
    if args.report:
        from pathlib import Path

        from .report import check_target

        check_target(Path(args.report))
    prog = _Progress()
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
        from ._cli_report import progress_printer
        from .report import write_report

        index = write_report(model, traj, args.report, progress=progress_printer())
        print(f"  wrote {index}")
    return ExitCode.OK
