"""The ``hybridform`` command line. Only this module (and the verb modules it registers)
prints and chooses exit codes, all of them from :class:`ExitCode`.

Exit codes: 0 success (``certify``: certified), 1 a negative verdict (``certify``: not
certified), 2 invalid input — a short message naming the file, the field and the fix —,
3 an internal error (a bug: one line naming the exception; set ``HYBRIDFORM_DEBUG=1`` to
get the traceback instead), 130 interrupted. Never a traceback unless asked for.
"""

from __future__ import annotations

import argparse
import enum
import os
import sys

from .errors import HybridformError, ModelError

__all__ = ["ExitCode", "main"]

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
    INTERRUPTED = 130
    """Interrupted (Ctrl-C), as shells report SIGINT."""


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors exit 2 with one line (argparse's own code is 2 too)."""

    def error(self, message):
        self.exit(ExitCode.INVALID_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def _load(path: str):
    from .modelfile import load

    return load(path)


def _cmd_check(args) -> int:
    from .checks import summarise

    model = _load(args.model)
    print(summarise(model).text())
    return ExitCode.OK


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="hybridform", description="Model, simulate and certify switching robot formations.")
    p.add_argument("--version", action="version", version=f"hybridform {__version__}")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=_Parser)

    c = sub.add_parser("check", help="validate a model file and summarise it")
    c.add_argument("model", help="model file (TOML)")
    c.set_defaults(func=_cmd_check)

    _add_more_verbs(sub)
    return p


def _add_more_verbs(sub) -> None:
    """The verbs with their own modules (imported lazily by their handlers)."""
    from . import _cli_certify, _cli_report, _cli_simulate

    for mod in (_cli_simulate, _cli_certify, _cli_report):
        mod.add_parser(sub)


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
        args = _parser().parse_args(argv)
        return ExitCode(args.func(args))
    except HybridformError as exc:
        _print_error(exc)
        return ExitCode.INVALID_INPUT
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
