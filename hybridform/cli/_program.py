"""The ``hybridform`` command line. Only the CLI package prints and chooses exit codes, all of
them from :class:`ExitCode`.

Exit codes: 0 success (``certify``: certified), 1 a negative verdict (``certify``: not
certified), 2 invalid input — a short message naming the file, the field and the fix — or
a problem of the environment (a full disk, a failing standard output, a missing
permission: an ``OSError`` outside hybridform's control, one line naming what failed and
why), 3 an internal error (a bug: one line naming the exception; set ``HYBRIDFORM_DEBUG=1``
to get the traceback instead), 130 interrupted, 141 the reader of standard output went
away (``| head``), after every file asked for was written. Never a traceback unless asked
for. Standard output is flushed before the exit code is chosen, so a failure to write it
(``> /dev/full``) is reported like any other, not by the interpreter at exit.
"""

from __future__ import annotations

import errno
import importlib
import os
import re
import sys

from hybridform.cli._arguments import parser, refuse_idle_options
from hybridform.cli._common import DEBUG_ENV, ExitCode, emit, load_model
from hybridform.cli._progress import TERMINAL_CONTROLS
from hybridform.errors import HybridformError, ModelError
from hybridform.model import summarise

__all__ = ["ExitCode", "main"]


def _check(args) -> ExitCode:
    """``hybridform check``: validate and summarise (model stage only: no CasADi); a model file
    with a ``[sweep]`` table gets it checked too (the study reader, imported only then)."""
    model = load_model(args.model)
    with open(args.model, "rb") as fh:  # a [sweep] table (or a sweep key) at the start of a line
        has_sweep = re.search(rb"(?m)^[ \t]*(\[+[ \t]*sweep\b|sweep[ \t]*[.=])", fh.read()) is not None
    if has_sweep:
        importlib.import_module("hybridform.simulation").check_sweep(args.model, model)
    print(summarise(model).text())
    return ExitCode.OK


def _run(args) -> ExitCode:
    if args.verb_module is None:
        return _check(args)
    # the verb's stage (CasADi, cvxpy, matplotlib) is imported only when that verb runs
    return importlib.import_module(args.verb_module).run(args)


def _print_error(exc: Exception) -> None:
    if isinstance(exc, ModelError):
        probs = exc.problems
        for p in probs[:20]:
            emit(f"error: {p}")
        if len(probs) > 20:
            emit(f"error: ... and {len(probs) - 20} more problems")
    else:
        emit(f"error: {exc}")


class _Watched:
    """Standard output, remembering whether a write to it failed (so a full or closed stdout
    is named as such, whichever line or flush met it)."""

    def __init__(self, stream):
        self._stream = stream
        self.failed = False
        try:  # on a terminal, control characters are written escaped (they would act)
            self._escape = bool(stream.isatty())
        except (AttributeError, ValueError, OSError):
            self._escape = False

    def write(self, text):
        if self._escape:
            text = text.translate(TERMINAL_CONTROLS)
        try:
            return self._stream.write(text)
        except OSError:
            self.failed = True
            raise

    def flush(self):
        try:
            return self._stream.flush()
        except OSError:
            self.failed = True
            raise

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _silence_stdout() -> None:
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _environment_error(exc: OSError, stdout_failed: bool) -> str:
    """One line for an ``OSError`` that reached the top: what failed and why."""
    why = exc.strerror or str(exc)
    if stdout_failed:
        where = "writing to standard output"
    elif exc.filename is not None:
        where = str(exc.filename)
    else:
        where = "an operating-system call"
    return (f"error: {where}: {why} (errno {exc.errno}: a problem of the environment, not of the model or of "
            f"hybridform; fix: free disk space, check permissions, or choose another output)")


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _print_bug(exc: BaseException) -> None:
    """One line for an unexpected exception: its type, its message, and how to see more."""
    message = " ".join(str(exc).split())  # CasADi and friends put newlines in their messages
    if len(message) > 500:
        message = message[:500] + " ..."
    kind = type(exc).__qualname__
    emit(f"error: internal error: {kind}{': ' + message if message else ''}; this is a bug in hybridform, "
         f"please report it (rerun with {DEBUG_ENV}=1 for the traceback)")


def main(argv: list[str] | None = None) -> ExitCode:
    """Run the CLI; returns the exit code (an :class:`ExitCode`)."""
    real = sys.stdout
    watched = sys.stdout = _Watched(real)
    try:
        return _main(argv, watched)
    finally:
        if sys.stdout is watched:
            sys.stdout = real


def _main(argv, watched: _Watched) -> ExitCode:
    try:
        args = parser().parse_args(argv)
        refuse_idle_options(args)
        code = ExitCode(_run(args))
        sys.stdout.flush()  # here, not at exit: a full or closed stdout is reported like any error
        return code
    except HybridformError as exc:
        _print_error(exc)
        return ExitCode.INVALID_INPUT
    except BrokenPipeError:
        # the reader (e.g. `| head`) is gone: stop quietly (every file was written before
        # the summary); point stdout at /dev/null so the interpreter's final flush does not
        # raise again
        _silence_stdout()
        return ExitCode.BROKEN_PIPE
    except OSError as exc:
        if watched.failed:
            _silence_stdout()
        if exc.errno == errno.EPIPE:
            return ExitCode.BROKEN_PIPE
        if _debug():
            raise
        emit(_environment_error(exc, watched.failed))
        return ExitCode.INVALID_INPUT
    except KeyboardInterrupt:
        if _debug():
            raise
        emit("error: interrupted")
        return ExitCode.INTERRUPTED
    except Exception as exc:  # anything else is a bug: say so in one line, never as a verdict
        if _debug():
            raise
        _print_bug(exc)
        return ExitCode.INTERNAL_ERROR
