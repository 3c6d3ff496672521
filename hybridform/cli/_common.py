"""What every verb shares: exit codes, the model loader and the progress printers.

Only the CLI prints; these helpers print on stderr (progress) and never choose an exit code
themselves.
"""

from __future__ import annotations

import enum
import math
import os
import threading
import time

from hybridform import simulation
from hybridform.cli._progress import (
    REPORT_HEARTBEAT_S,
    SimulationProgress,
    StagePrinter,
    StageProgress,
    emit,
    progress_printer,
)
from hybridform.errors import HybridformError, ModelError, Problem
from hybridform.model import Model, file_problem, load

__all__ = ["ExitCode", "TERMINATION_EXIT", "DEBUG_ENV", "load_model", "compile_announced", "check_t_final", "emit",
           "progress_printer",
           "StagePrinter", "SimulationProgress", "StageProgress", "REPORT_HEARTBEAT_S"]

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


def _model_file_problem(path: str) -> str | None:
    """Why ``path`` is not read as a model file (the model stage's own rule, decided from
    the file's status before reading), or None."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None  # the loader names a missing file (and suggests similar names)
    except OSError as exc:
        return f"cannot inspect it ({exc.strerror or exc}); fix: check the path and its permissions"
    bad = file_problem(st)
    return None if bad is None else f"{bad[0]}; fix: {bad[1]}"


def load_model(path: str, heartbeat: float | None = None) -> Model:
    """Read and validate a model file (raises :class:`~hybridform.errors.ModelError`); a
    file that takes more than :data:`LOAD_HEARTBEAT_S` (a 100,000-row TOML file) prints
    "reading ... (N s)" lines on stderr until it is read. Anything but a regular file of at
    most :data:`MAX_MODEL_BYTES` is refused before reading, and a file nested too deeply
    for the TOML parser is a problem of the file, not a crash."""
    problem = _model_file_problem(path)
    if problem is not None:
        raise ModelError([Problem(field="(file)", message=problem, file=path)])
    every = LOAD_HEARTBEAT_S if heartbeat is None else heartbeat
    t0 = time.perf_counter()
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(every):
            emit(f"reading and checking {path} ... ({time.perf_counter() - t0:.0f} s)")

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        return load(path)
    except RecursionError:
        raise ModelError([Problem(field="(file)", message="nested too deeply to read (thousands of levels of "
                                  "arrays or tables)", fix="a model file has a few levels of tables; flatten it",
                                  file=path)]) from None
    finally:
        stop.set()


def check_t_final(value: float | None) -> None:
    """``--t-final`` of every verb that takes it: None (the model's) or finite and > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise HybridformError(f"--t-final: must be a finite number of seconds > 0, got {value:g}; fix: e.g. "
                              f"--t-final 30")


class CacheError(HybridformError):
    """The compiled-library cache cannot take a new library (disk full, permissions): a
    problem of the environment, exit 2 with the directory and the cause."""


def compile_announced(model: Model, stream=None, *, announce: bool = True) -> None:
    """Load the model's compiled simulator; when it has to be compiled first (the first run
    of this structure), say so on stderr before, and how long it took after (unless not
    ``announce``). A file-system failure while compiling (``ENOSPC`` in
    ``$HYBRIDFORM_CACHE``) raises :class:`CacheError` naming the cache directory."""
    path = simulation.library_path(model)  # the simulation stage's engine loads here, not at start-up
    if path.exists():
        return
    if announce:
        emit(f"compiling the simulator for {model.name!r} (first run of this structure; cached in {path.parent}) "
             "...", stream)
    t0 = time.perf_counter()
    try:
        simulation.compile_model(model)
    except OSError as exc:
        raise CacheError(f"{path.parent}: compiling the simulator there failed ({exc.strerror or exc}); fix: free "
                         f"space there, or point HYBRIDFORM_CACHE at another directory") from None
    if announce:
        emit(f"compiled in {time.perf_counter() - t0:.1f} s", stream)


