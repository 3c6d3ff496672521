"""The one way the CLI writes to stderr: progress lines, notes and warnings.

Every line goes through :func:`emit`, which never lets a gone reader cost the work: when
stderr is a closed pipe (``2>&1 | head -1``), a full disk or a closed file, the first
failing write points that stream at ``/dev/null`` and every later line is dropped, so a
report, a JSON file or a certificate is still written. Progress is not the output; losing
it is not an error.

Printers: :func:`progress_printer` (``[ 40%] message``), :class:`StagePrinter` (the same
with a heartbeat, for reports), :class:`SimulationProgress` (the simulator's
``progress(t, t_final)``) and :class:`StageProgress` (the certifier's ``progress(stage,
done, total)``).
"""

from __future__ import annotations

import os
import sys
import threading
import time

__all__ = ["emit", "TERMINAL_CONTROLS", "progress_printer", "StagePrinter", "SimulationProgress", "StageProgress", "REPORT_HEARTBEAT_S"]

_SILENCED: set[int] = set()  # id() of streams whose reader is gone


def _silence(stream) -> None:
    _SILENCED.add(id(stream))
    try:  # the interpreter's final flush must not fail on it again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, stream.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


# control characters a terminal acts on (ESC starts colour and cursor sequences, CR
# overwrites the line, NUL and BEL): written escaped (\x1b), never raw; \n and \t stay
TERMINAL_CONTROLS = {c: f"\\x{c:02x}" for c in (*range(0x00, 0x09), 0x0b, 0x0c, *range(0x0d, 0x20), 0x7f)}


def emit(line: str, stream=None) -> None:
    """Write ``line`` and a newline to ``stream`` (default: the current ``sys.stderr``) and
    flush, with terminal control characters escaped (a value quoted from a file cannot
    colour or rewrite the terminal); a stream whose reader is gone (broken pipe, full
    disk, closed file) is silenced instead of raising (see the module docstring)."""
    stream = stream if stream is not None else sys.stderr
    if id(stream) in _SILENCED:
        return
    try:
        stream.write(line.translate(TERMINAL_CONTROLS) + "\n")
        stream.flush()
    except (OSError, ValueError):
        _silence(stream)


def progress_printer(stream=None):
    """A ``progress(fraction, message)`` callback printing ``[ 40%] message`` lines."""
    def show(fraction: float, message: str) -> None:
        emit(f"[{100 * fraction:3.0f}%] {message}", stream)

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
        emit(line, self.stream)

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
        emit(f"simulating: t = {t:7.2f} / {t_final:g} s ({100 * t / t_final:5.1f} %), {elapsed:.1f} s elapsed",
             self.stream)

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
                emit(f"certify: {stage} still running, {self.clock() - self.t0:.0f} s elapsed", self.stream)
                self.last = self.clock()
            self._schedule()

    def _show(self) -> None:
        if self.current == self.shown:
            return
        stage, done, total = self.current
        count = "" if done is None else f" ({done}/{total if total is not None else '?'} edges)"
        emit(f"certify: {stage}{count}, {self.clock() - self.t0:.1f} s elapsed", self.stream)
        self.shown = self.current
        self.last = self.clock()

    def done(self) -> None:
        """Stop the timer (no line is printed after this)."""
        with self.lock:
            self.current = self.shown  # nothing pending
            self.after = float("inf")
            self.timer.cancel()
