"""The ``hybridform`` command line. Only this module prints and chooses exit codes.

Exit codes: 0 success (``certify``: certified), 1 a negative verdict (``certify``: not
certified), 2 invalid input — always a short message naming the file, the field and the
fix, never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from .errors import HybridformError, ModelError

__all__ = ["main"]

EXIT_OK, EXIT_VERDICT, EXIT_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors exit 2 with one line (argparse's own code is 2 too)."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def _load(path: str):
    from .modelfile import load

    return load(path)


def _cmd_check(args) -> int:
    from .checks import summarise

    model = _load(args.model)
    print(summarise(model).text())
    return EXIT_OK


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


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except HybridformError as exc:
        _print_error(exc)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
