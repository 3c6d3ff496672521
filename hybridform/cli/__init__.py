"""Stage 5: the ``hybridform`` command line — the only code that prints and picks exit codes.

``_program`` (parser, ``check``, error handling, :class:`ExitCode`) and one module per verb
(``_simulate_verb``, ``_certify_verb``, ``_report_verb``); shared helpers in ``_common``.
"""

from hybridform.cli._program import ExitCode, main

__all__ = ["main", "ExitCode"]
