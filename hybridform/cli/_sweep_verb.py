"""``hybridform sweep MODEL [--study FILE] [--runs N] [--seed S] --out DIR [--workers K |
--scheduler ADDRESS] [--resume] [--quiet]`` (parser in :mod:`hybridform.cli._arguments`).

Also the sweep parts of two other verbs: ``simulate --study FILE --run ID`` (replay one
run of a study) and ``report --sweep DIR --out RDIR`` (the page of a sweep's results).

The study is checked completely before any work (exit 2 naming the file and field). A
progress bar on stderr (runs done / total, runs per second, ETA, failures) unless
``--quiet``; the Dask dashboard's address when a cluster is used; a summary table on
stdout at the end. Ctrl-C exits 130 and keeps every chunk written (``--resume`` goes on).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections import Counter

from hybridform.cli._common import ExitCode
from hybridform.errors import SimulationError
from hybridform.reporting import write_sweep_report
from hybridform.simulation import WorkersLost, load_study, read_results, run_study, worker_cap

__all__ = ["run", "replay_model", "report_sweep", "ProgressBar"]

CONNECT_TIMEOUT = 10.0  # [s] to reach a --scheduler before giving up with exit 2


def _positive(name: str, v, *, zero=False):
    if v is not None and (v < 0 or (v == 0 and not zero)):
        raise SimulationError(f"{name} {v}: must be {'≥ 0' if zero else '≥ 1'}, e.g. {name} {2 if zero else 100}")


class ProgressBar:
    """``[#####-----] 1200/3000 runs  85.3 runs/s  ETA 21 s  2 failed`` on stderr: redrawn in place
    on a terminal, else one line at most every ``every`` seconds (and the last)."""

    def __init__(self, stream=None, every: float = 5.0, width: int = 30):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = every
        self.width = width
        self.last = -math.inf
        self.drawn = False

    def __call__(self, p) -> None:
        now = time.perf_counter()
        end = p.done >= p.total
        if not self.tty and not end and now - self.last < self.every and p.session_runs:
            return
        self.last = now
        rate = p.session_runs / p.elapsed if p.elapsed > 0 and p.session_runs else float("nan")
        left = p.total - p.done
        eta = f"ETA {left / rate:.0f} s" if rate == rate and rate > 0 else "ETA --"
        fill = int(self.width * p.done / max(1, p.total))
        bar = "#" * fill + "-" * (self.width - fill)
        rate_s = f"{rate:.1f} runs/s" if rate == rate else "-- runs/s"
        line = f"[{bar}] {p.done}/{p.total} runs  {rate_s}  {eta}  {p.failed} failed"
        if self.tty:
            print("\r" + line, end="\n" if end else "", file=self.stream, flush=True)
        else:
            print(line, file=self.stream, flush=True)
        self.drawn = True

    def close(self) -> None:
        if self.tty and self.drawn:
            print(file=self.stream, flush=True)
            self.drawn = False


def _connect(address: str):
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - a dependency
        raise SimulationError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    if not address.startswith(("tcp://", "tls://", "inproc://", "ucx://", "ws://", "wss://")) and ":" not in address:
        raise SimulationError(f"--scheduler {address}: not an address; give tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786")
    try:
        return Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        raise SimulationError(f"--scheduler {address}: cannot connect ({exc}); start the cluster (`dask scheduler`, "
                              "`dask worker ADDRESS`) or check the address") from None


def _dashboard(client) -> None:
    try:
        info = client.scheduler_info()
        services = info.get("services", {})
    except Exception:  # noqa: BLE001 - informational only
        return
    import importlib.util

    if "dashboard" in services and importlib.util.find_spec("bokeh") is not None:
        print(f"dask dashboard: {client.dashboard_link}", file=sys.stderr, flush=True)
    else:
        print(f"dask cluster: {client.scheduler.address} (no dashboard: install bokeh for one)", file=sys.stderr,
              flush=True)


def run(args) -> ExitCode:
    """``hybridform sweep``: check the study, run what DIR lacks, print the summary."""
    _positive("--runs", args.runs)
    _positive("--workers", args.workers, zero=True)
    _positive("--chunk-size", args.chunk_size)
    if args.seed is not None and args.seed < 0:
        raise SimulationError(f"--seed {args.seed}: must be a non-negative integer, e.g. --seed 0")
    study = load_study(args.model, args.study, runs=args.runs, seed=args.seed)
    workers = args.workers if args.workers is not None else (len(os.sched_getaffinity(0))
                                                             if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
    if workers > 0 and not args.scheduler:
        workers, why = worker_cap(workers)
        if why:
            print(why, file=sys.stderr, flush=True)

    def notice(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    client = _connect(args.scheduler) if args.scheduler else None
    bar = None if args.quiet else ProgressBar()
    grid = " × ".join(f"{len(v.points)} {v.path}" for v in study.grid)
    where = (f"on {args.scheduler}" if client is not None else
             "in this process" if workers == 0 else f"on {workers} local {args.pool or 'process'} worker(s)")
    if not args.quiet:
        print(f"sweep {study.base.name}: {study.total} runs" + (f" = {study.cells} cells ({grid}) × {study.runs}"
                                                                 if study.grid else "") + f", {where}",
              file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    try:
        man = run_study(study, args.out, model_path=args.model, workers=workers, pool=args.pool or "process",
                        client=client, resume=args.resume, chunk_size=args.chunk_size, progress=bar,
                        on_cluster=None if args.quiet else _dashboard, notice=notice)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(f"sweep interrupted: the chunks written are kept; continue with --resume --out {args.out}",
              file=sys.stderr)
        return ExitCode.INTERRUPTED  # said in full above: one line, not a second "interrupted"
    except WorkersLost as exc:  # not invalid input: the same command with --resume goes on
        if bar is not None:
            bar.close()
        print(f"sweep stopped: {exc}", file=sys.stderr)
        return ExitCode.INTERRUPTED
    finally:
        if client is not None:
            client.close()
    if bar is not None:
        bar.close()
    table = read_results(args.out, columns=SUMMARY_COLUMNS)
    print(summary_text(table, man, time.perf_counter() - t0, args.out))
    return ExitCode.OK


#: The columns :func:`summary_text` reads (the rest of a sweep's rows are not read back).
SUMMARY_COLUMNS = ("termination", "chattering", "mode_sequence", "first_switch_time", "min_clearance", "wall_seconds")


def summary_text(table, man: dict, wall: float, out) -> str:
    """The table printed at the end of a sweep (from the rows in DIR)."""
    rows = table.select([c for c in SUMMARY_COLUMNS if c in table.column_names]).to_pylist()
    n = len(rows)
    lines = [f"{man.get('model_name', '')}: {n} of {man['runs']} runs in {out} (library {man['library_key']}), "
             f"{wall:.1f} s this session"]
    terms = Counter(r["termination"] for r in rows)
    seqs = Counter(" → ".join(r["mode_sequence"]) for r in rows if r["termination"] != "error")
    w = min(60, max([28, *(len(s) for s in seqs)]))
    lines.append(f"  {'outcome':<{w}} {'runs':>7} {'share':>7}")
    for t, c in terms.most_common():
        lines.append(f"  {t:<{w}} {c:>7} {100 * c / n:>6.1f}%")
    ch = sum(bool(r["chattering"]) for r in rows)
    lines.append(f"  {'chattering (flagged)':<{w}} {ch:>7} {100 * ch / n:>6.1f}%")
    if seqs:
        lines.append(f"  {'mode sequence':<{w}} {'runs':>7} {'share':>7}")
        for s, c in seqs.most_common(5):
            lines.append(f"  {s[:w]:<{w}} {c:>7} {100 * c / n:>6.1f}%")
    fs = [r["first_switch_time"] for r in rows if r["first_switch_time"] == r["first_switch_time"]]
    cl = [r["min_clearance"] for r in rows if r["min_clearance"] == r["min_clearance"]]
    if fs:
        fs.sort()
        lines.append(f"  first switch [s]: median {fs[len(fs) // 2]:.3f}, range {fs[0]:.3f} .. {fs[-1]:.3f}")
    if cl:
        cl.sort()
        lines.append(f"  min obstacle clearance [m]: worst {cl[0]:.4f}, median {cl[len(cl) // 2]:.4f}")
    return "\n".join(lines)


def replay_model(args):
    """``simulate MODEL [--study FILE] --run ID``: the model of run ID (exits 2 when the run
    could not be built, naming why)."""
    if args.run is None:
        raise SimulationError("--study: give --run ID too (the run of the study to replay)")
    study = load_study(args.model, args.study)
    if not 0 <= args.run < study.total:
        raise SimulationError(f"--run {args.run}: the study has runs 0..{study.total - 1}")
    spec = study.run(args.run)
    if spec.model is None:
        raise SimulationError(f"--run {args.run}: {spec.error}")
    vals = ", ".join(f"{k} = {v:.6g}" for k, v in spec.params.items())
    print(f"run {spec.run_id} of the study (seed {spec.seed}): {vals}")
    return spec.model


def report_sweep(args) -> ExitCode:
    """``report --sweep DIR --out RDIR``: the page of a sweep's results."""
    index = write_sweep_report(args.sweep, args.out)
    print(index)
    return ExitCode.OK
