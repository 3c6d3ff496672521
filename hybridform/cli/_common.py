"""What every verb shares: exit codes, the model loader and the progress printers.

Only the CLI prints; these helpers print on stderr (progress) and never choose an exit code
themselves.
"""

from __future__ import annotations

import enum
import importlib
import sys
import threading
import time

from hybridform.model import Model, load

__all__ = ["ExitCode", "TERMINATION_EXIT", "DEBUG_ENV", "load_model", "compile_announced", "progress_printer", "StagePrinter", "SimulationProgress", "StageProgress"]

DEBUG_ENV = "HYBRIDFORM_DEBUG"


class ExitCode(enum.IntEnum):
    """The exit codes of every verb."""

    OK = 0
    """Success; ``certify``: certified."""
    NOT_CERTIFIED = 1
    """A negative verdict: ``certify`` (or ``certify --verify``) did not certify."""
    INVALID_INPUT = 2
    """Invalid input: a model, an option or a file the user gave (a ``HybridformError``)."""
    INTERNAL_ERROR = 3
    """An unexpected exception inside hybridform: a bug, never an answer."""
    COLLISION = 4
    """``simulate``: the run stopped at a collision (a body overlaps an obstacle or a robot)."""
    CHATTERING = 5
    """``simulate``: the run stopped on chattering (a burst of switches within the chatter window)."""
    INTEGRATION_FAILURE = 6
    """``simulate``: the integrator failed (step size underflow, non-finite state)."""
    STEP_LIMIT = 7
    """``simulate``: the step or event limit was reached before the run ended."""
    CERTIFICATE_MISMATCH = 8
    """``certify --verify``: the file does not agree (edited after it was written, not this
    model's certificate, or a claim in it does not re-check); an honest negative verdict is 1."""
    INTERRUPTED = 130
    """Interrupted (Ctrl-C), as shells report SIGINT."""
    BROKEN_PIPE = 141
    """The reader of the output went away (``| head``), as shells report SIGPIPE."""


TERMINATION_EXIT = {"collision": ExitCode.COLLISION, "chattering": ExitCode.CHATTERING,
                    "integration_failure": ExitCode.INTEGRATION_FAILURE, "step_limit": ExitCode.STEP_LIMIT}
"""``simulate``'s exit code by :attr:`Termination.key`; the ends the model intends (``goal_reached``,
``final_time``, ``converged``) exit 0."""


LOAD_HEARTBEAT_S = 3.0
"""Reading a model that takes longer than this says so on stderr (then every 3 s more)."""


def load_model(path: str, heartbeat: float | None = None) -> Model:
    """Read and validate a model file (raises :class:`~hybridform.errors.ModelError`); a
    file that takes more than :data:`LOAD_HEARTBEAT_S` (a 100,000-row TOML file) prints
    "reading ... (N s)" lines on stderr until it is read."""
    every = LOAD_HEARTBEAT_S if heartbeat is None else heartbeat
    t0 = time.perf_counter()
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(every):
            print(f"reading and checking {path} ... ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        return load(path)
    finally:
        stop.set()


def compile_announced(model: Model, stream=None) -> None:
    """Load the model's compiled simulator; when it has to be compiled first (the first run
    of this structure), say so on stderr before, and how long it took after."""
    stream = stream if stream is not None else sys.stderr
    engine = importlib.import_module("hybridform.simulation._engine")
    path = engine.library_path(model)
    if path.exists():
        return
    print(f"compiling the simulator for {model.name!r} (first run of this structure; cached in {path.parent}) ...",
          file=stream, flush=True)
    t0 = time.perf_counter()
    engine.compile_model(model)
    print(f"compiled in {time.perf_counter() - t0:.1f} s", file=stream, flush=True)


def progress_printer(stream=None):
    """A ``progress(fraction, message)`` callback printing ``[ 40%] message`` lines."""
    stream = stream if stream is not None else sys.stderr

    def show(fraction: float, message: str) -> None:
        print(f"[{100 * fraction:3.0f}%] {message}", file=stream, flush=True)

    return show


REPORT_HEARTBEAT_S = 10.0
"""A report stage still running after this long without a new line says so (then again)."""


class StagePrinter:
    """``progress(fraction, message)`` printing ``[ 40%] message`` lines on stderr, with a
    heartbeat: a stage still running ``heartbeat`` seconds after the latest line prints
    ``[ 40%] message still running, N s elapsed`` (and again every ``heartbeat`` seconds),
    so a slow single stage is not silent. :meth:`done` stops the timer; call it when the
    run ends (also on error)."""

    def __init__(self, stream=None, heartbeat: float | None = None, clock=time.perf_counter):
        self.stream = stream
        # read when constructed (default :data:`REPORT_HEARTBEAT_S`), so a test can shorten it
        self.heartbeat = float(REPORT_HEARTBEAT_S if heartbeat is None else heartbeat)
        self.clock = clock
        self.t0 = clock()
        self.current = None  # the latest (fraction, message)
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._beat, daemon=True)
        self.thread.start()

    def _print(self, line: str) -> None:
        print(line, file=self.stream if self.stream is not None else sys.stderr, flush=True)

    def __call__(self, fraction: float, message: str) -> None:
        with self.lock:
            if self.stop.is_set():
                return
            self.current = (fraction, message)
            self.last = self.clock()
            self._print(f"[{100 * fraction:3.0f}%] {message}")

    def _beat(self) -> None:
        while not self.stop.wait(self.heartbeat / 4):
            with self.lock:
                if self.stop.is_set() or self.current is None:
                    continue
                now = self.clock()
                if now - self.last >= self.heartbeat:
                    fraction, message = self.current
                    self._print(f"[{100 * fraction:3.0f}%] {message} still running, {now - self.t0:.0f} s elapsed")
                    self.last = now

    def done(self) -> None:
        """Stop the heartbeat (no line is printed after this)."""
        with self.lock:
            self.stop.set()
        self.thread.join(timeout=1.0)


class SimulationProgress:
    """``progress(t, t_final)`` for the simulator: once the integration has taken more than
    ``after`` seconds (timed from the first call, so a first-run compilation does not count),
    one line on stderr at most every ``every`` seconds of wall time; :meth:`done` ends it."""

    def __init__(self, after: float = 1.0, every: float = 1.0, stream=None):
        self.t0 = None
        self.last = None
        self.after = after
        self.every = every
        self.shown = False
        self.stream = stream

    def __call__(self, t: float, t_final: float) -> None:
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        elapsed = now - self.t0
        if elapsed < self.after or (self.last is not None and now - self.last < self.every):
            return
        self.last = now
        self.shown = True
        print(f"simulating: t = {t:7.2f} / {t_final:g} s ({100 * t / t_final:5.1f} %), {elapsed:.1f} s elapsed",
              file=self.stream if self.stream is not None else sys.stderr, flush=True)

    def done(self) -> None:
        """Nothing to finish (every line is complete); kept so callers can always call it."""


class StageProgress:
    """``progress(stage, done, total)`` for the certifier: silent for quick runs.

    Timed from construction. Once the run has taken more than ``after`` seconds, one line on
    stderr per new stage with the elapsed time (within one stage, a new branch-and-bound
    edge count at most every ``every`` seconds, and its last); a stage still
    running at ``after`` seconds is shown then by a timer, so a long first stage is not
    silent until it ends. :meth:`done` stops the timer; call it when the run ends.
    """

    def __init__(self, after: float = 2.0, every: float = 2.0, stream=None, clock=time.perf_counter,
                 heartbeat: float = 10.0):
        self.heartbeat = heartbeat
        self.after = after
        self.every = every
        self.last = -float("inf")
        self.stream = stream
        self.clock = clock
        self.t0 = clock()
        self.current = None  # the latest (stage, done, total), shown or not
        self.shown = None  # the latest line's (stage, done, total)
        self.lock = threading.Lock()
        self.timer = threading.Timer(after, self._tick)
        self.timer.daemon = True
        self.timer.start()

    def __call__(self, stage, done=None, total=None) -> None:
        with self.lock:
            self.current = (stage, done, total)
            now = self.clock()
            same = self.shown is not None and self.shown[0] == stage
            if now - self.t0 > self.after and not (same and done != total and now - self.last < self.every):
                self._show()

    def _tick(self) -> None:
        with self.lock:
            if self.current is not None and self.shown is None:
                self._show()
            self._schedule()

    def _schedule(self) -> None:
        if self.after != float("inf"):
            self.timer = threading.Timer(self.heartbeat, self._beat)
            self.timer.daemon = True
            self.timer.start()

    def _beat(self) -> None:
        """Heartbeat: a stage running ``heartbeat`` seconds without a new line says so."""
        with self.lock:
            if self.after == float("inf") or self.current is None:
                return
            if self.clock() - self.last >= self.heartbeat:
                stage = self.current[0]
                print(f"certify: {stage} still running, {self.clock() - self.t0:.0f} s elapsed",
                      file=self.stream if self.stream is not None else sys.stderr, flush=True)
                self.last = self.clock()
            self._schedule()

    def _show(self) -> None:
        if self.current == self.shown:
            return
        stage, done, total = self.current
        count = "" if done is None else f" ({done}/{total if total is not None else '?'} edges)"
        print(f"certify: {stage}{count}, {self.clock() - self.t0:.1f} s elapsed",
              file=self.stream if self.stream is not None else sys.stderr, flush=True)
        self.shown = self.current
        self.last = self.clock()

    def done(self) -> None:
        """Stop the timer (no line is printed after this)."""
        with self.lock:
            self.current = self.shown  # nothing pending
            self.after = float("inf")
            self.timer.cancel()
