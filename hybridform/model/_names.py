"""What a name may be: the model's, a formation's, a robot's.

Names are shown as written — in terminals, pages, figures and file names — so a name must
be non-empty, at most :data:`MAX_NAME_LENGTH` characters, and free of control characters
(a newline would split a summary line, ``ESC[31m`` would colour the terminal, a NUL is
printed raw). Any other character, CJK and emoji included, is fine.
"""

from __future__ import annotations

import unicodedata

__all__ = ["MAX_NAME_LENGTH", "name_problem", "printable"]

MAX_NAME_LENGTH = 100
"""Longest name [characters]: a 5,000-character name made a report page 92,275 px wide."""

_LINE_BREAKS = {"\u2028", "\u2029", "\u0085"}


def _control(ch: str) -> bool:
    return unicodedata.category(ch) == "Cc" or ch in _LINE_BREAKS


def name_problem(name) -> str | None:
    """Why ``name`` (a string) cannot be a name, or None; the message names the value."""
    if not name.strip():
        return f"an empty name ({name!r})"
    if len(name) > MAX_NAME_LENGTH:
        return f"{len(name):,} characters long, more than {MAX_NAME_LENGTH} ({name[:20]!r}...)"
    bad = next((ch for ch in name if _control(ch)), None)
    if bad is not None:
        return f"contains the control character {bad!r} ({printable(name)!r})"
    return None


def printable(text: str) -> str:
    """``text`` with control characters escaped (``\\n``, ``\\x1b``): safe on a terminal."""
    if not any(_control(ch) for ch in text):
        return text
    return "".join(ch.encode("unicode_escape").decode("ascii") if _control(ch) else ch for ch in text)
