"""User names → CasADi / C identifiers, in one place.

A model file may name its formations, robots and itself with any TOML string:
``line-1``, ``"dreieck ä"``, ``线``, ``a__b``. CasADi accepts a ``Function`` name only if it
starts with an ASCII letter and continues with ASCII letters, digits and non-consecutive
underscores (and is not ``null``, ``jac`` or ``hess``); generated C inherits that rule.
Every name built from a user name for CasADi goes through :func:`identifier` (or
:func:`function_name`, which joins such identifiers); messages, JSON and reports keep the
user's own spelling.

Contract
--------
- Valid: the result is always a valid CasADi ``Function`` name, so ``kind + "_" +
  identifier(name)`` is one too (no leading, trailing or doubled underscore).
- Injective: two different user names never map to the same identifier.
- Deterministic: the same name maps to the same identifier in every process and on every
  machine (no hashing with a per-process seed), so anything keyed by generated code stays
  stable.

The mapping: a name made only of ASCII letters and digits, starting with a letter, and not
a CasADi keyword is kept as it is (``triangle`` → ``triangle``). Any other name becomes a
readable part (its runs of ASCII letters and digits joined by ``_``, with an ``n`` in front
when it would not start with a letter) followed by ``_x`` and the hexadecimal UTF-8 bytes
of the whole name: ``line-1`` → ``line_1_x6c696e652d31``, ``line_1`` →
``line_1_x6c696e655f31``. Names kept as they are contain no underscore and every other
result does, and the hex suffix after the last underscore spells the original name, which
is why the mapping is injective.
"""

from __future__ import annotations

import re

__all__ = ["identifier", "function_name"]

_PLAIN = re.compile(r"[A-Za-z][A-Za-z0-9]*")
_RUN = re.compile(r"[A-Za-z0-9]+")
_KEYWORDS = frozenset({"null", "jac", "hess"})  # CasADi reserves these as Function names


def identifier(name: str) -> str:
    """A valid CasADi/C identifier for the user name ``name`` (see the module docstring).

    Parameters
    ----------
    name : str
        Any string, including the empty string.

    Returns
    -------
    str
        ASCII letters, digits and single underscores, starting with a letter.

    Examples
    --------
    >>> identifier("triangle")
    'triangle'
    >>> identifier("line-1")
    'line_1_x6c696e652d31'
    >>> identifier("线")
    'n_xe7babf'
    """
    if not isinstance(name, str):
        raise TypeError(f"a name must be a string, got {type(name).__name__}")
    if _PLAIN.fullmatch(name) and name not in _KEYWORDS:
        return name
    readable = "_".join(_RUN.findall(name))
    if not readable[:1].isalpha():  # empty, or starts with a digit
        readable = "n" + ("_" + readable if readable else "")
    return f"{readable}_x{name.encode('utf-8').hex()}"


def function_name(kind: str, *names: str) -> str:
    """The CasADi ``Function`` name ``kind_<identifier(name)>_...`` for the user names ``names``.

    ``kind`` is a fixed, valid identifier chosen by the code (``"V"``, ``"h"``, ...).

    >>> function_name("h", "line", "tri-angle")
    'h_line_tri_angle_x7472692d616e676c65'
    """
    return "_".join((kind, *map(identifier, names)))
