"""The exception hierarchy, in one place.

Every error a user can cause carries enough to fix it without reading code: the file,
the field path, the offending value, what was expected and what to do. Validation
collects *all* problems of a model before raising (:class:`ModelError`), so a user
fixes a file in one pass.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["HybridformError", "Problem", "ModelError", "SimulationError", "CertificationError", "ReportError"]


class HybridformError(Exception):
    """Base class of every error hybridform raises on purpose."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a model.

    Attributes
    ----------
    field : str
        Dotted path in the model file, e.g. ``formations.triangle.distances[2]``.
    message : str
        What is wrong, including the offending value.
    fix : str
        What to do about it.
    file : str or None
        The model file, when the model came from one.
    line : int or None
        Line in the file, when known (TOML syntax errors).
    """

    field: str
    message: str
    fix: str = ""
    file: str | None = None
    line: int | None = None

    def __str__(self) -> str:
        where = self.file or "<model>"
        if self.line is not None:
            where += f":{self.line}"
        text = f"{where}: {self.field}: {self.message}"
        if self.fix:
            text += f"; fix: {self.fix}"
        return text


class ModelError(HybridformError):
    """A model is invalid. ``problems`` lists every problem found, in file order."""

    def __init__(self, problems: list[Problem] | tuple[Problem, ...]):
        self.problems = tuple(problems)
        n = len(self.problems)
        head = str(self.problems[0]) if n else "invalid model"
        more = f" (and {n - 1} more problem{'s' if n > 2 else ''})" if n > 1 else ""
        super().__init__(head + more)

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.problems) or "invalid model"


class SimulationError(HybridformError):
    """A simulation could not be set up (not: a run that ended early; see Termination)."""


class CertificationError(HybridformError):
    """A certification request is invalid (not: a verdict of 'not certified')."""


class ReportError(HybridformError):
    """A report cannot be written where asked (not a bug in a result: those are reported)."""
