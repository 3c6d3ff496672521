"""Stage 5: the ``hybridform`` command line — the only code that prints and picks exit codes.

``_program`` (parser, ``check``, error handling, :class:`ExitCode`) and one module per verb
(``_simulate_verb``, ``_certify_verb``, ``_report_verb``); shared helpers in ``_common``,
output files in ``_output``. :func:`main` imports the CLI itself inside its handler, so a
Ctrl-C while Python is still importing prints one line and exits 130 like any other.
"""

from __future__ import annotations

import importlib
import sys

from hybridform._version import __version__

__all__ = ["main", "ExitCode"]

_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code (an :class:`ExitCode`)."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args in (["--version"], ["-V"]):  # answered before numpy and the model stage load
        print(f"hybridform {__version__}")
        return 0
    try:
        run = importlib.import_module("hybridform.cli._program").main
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return _INTERRUPTED
    return run(argv)


def __getattr__(name: str):
    if name == "ExitCode":
        return importlib.import_module("hybridform.cli._common").ExitCode
    raise AttributeError(f"module 'hybridform.cli' has no attribute {name!r}")
