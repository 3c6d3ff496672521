"""The ``hybridform`` command line. Only the CLI package prints and chooses exit codes, all of
them from :class:`ExitCode`.

Exit codes: 0 success (``certify``: certified), 1 a negative verdict (``certify``: not
certified), 2 invalid input — a short message naming the file, the field and the fix —,
3 an internal error (a bug: one line naming the exception; set ``HYBRIDFORM_DEBUG=1`` to
get the traceback instead), 130 interrupted. Never a traceback unless asked for.
"""

from __future__ import annotations

import importlib
import os
import re
import sys

from hybridform.cli._arguments import parser
from hybridform.cli._common import DEBUG_ENV, ExitCode, load_model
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
        importlib.import_module("hybridform.simulation._study_reader").check_sweep(args.model, model)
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
            print(f"error: {p}", file=sys.stderr)
        if len(probs) > 20:
            print(f"error: ... and {len(probs) - 20} more problems", file=sys.stderr)
    else:
        print(f"error: {exc}", file=sys.stderr)


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _print_bug(exc: BaseException) -> None:
    """One line for an unexpected exception: its type, its message, and how to see more."""
    message = " ".join(str(exc).split())  # CasADi and friends put newlines in their messages
    if len(message) > 500:
        message = message[:500] + " ..."
    kind = type(exc).__qualname__
    print(f"error: internal error: {kind}{': ' + message if message else ''}; this is a bug in hybridform, "
          f"please report it (rerun with {DEBUG_ENV}=1 for the traceback)", file=sys.stderr)


def main(argv: list[str] | None = None) -> ExitCode:
    """Run the CLI; returns the exit code (an :class:`ExitCode`)."""
    try:
        args = parser().parse_args(argv)
        return ExitCode(_run(args))
    except HybridformError as exc:
        _print_error(exc)
        return ExitCode.INVALID_INPUT
    except BrokenPipeError:
        # the reader (e.g. `| head`) is gone: stop quietly; point stdout at /dev/null so
        # the interpreter's final flush does not raise again
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except OSError:
            pass
        return ExitCode.BROKEN_PIPE
    except KeyboardInterrupt:
        if _debug():
            raise
        print("error: interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except Exception as exc:  # anything else is a bug: say so in one line, never as a verdict
        if _debug():
            raise
        _print_bug(exc)
        return ExitCode.INTERNAL_ERROR
