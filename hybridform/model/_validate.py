"""The validation toolkit shared by the model-file reader and the value rules.

One place for what every validator needs: showing a value the way the user wrote it (no
Python reprs: ``true`` not ``True``, ``[a, b]`` not ``('a', 'b')``, ``1979-05-27`` not
``datetime.date(1979, 5, 27)``), "did you mean" hints, typed checks of numbers, and the
bounds every count and magnitude of a model must respect — checked before anything is
allocated from them, each with the reason users read in the message.
"""

from __future__ import annotations

import datetime
import difflib
import math
import numbers
import re

__all__ = ["show", "did_you_mean", "hint", "is_int", "is_num", "Limit", "LIMITS", "toml_message", "field_lines"]


def show(v, width: int = 60) -> str:
    """``v`` as a model file would spell it, cut to ``width`` characters."""
    s = _spell(v)
    return s if len(s) <= width else s[: width - 3] + "..."


def _spell(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "nothing"
    if isinstance(v, str):  # a TOML literal string (basic, with escapes, when it holds a ')
        return f"'{v}'" if "'" not in v and "\n" not in v else '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, datetime.datetime | datetime.date | datetime.time):
        return v.isoformat() + " (a TOML date/time)"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return repr(float(v))
    if isinstance(v, dict):
        return "a table {" + ", ".join(f"{k} = {_spell(x)}" for k, x in list(v.items())[:4]) + (
            ", ..." if len(v) > 4 else "") + "}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_spell(x) for x in list(v)[:8]) + (", ..." if len(v) > 8 else "") + "]"
    if hasattr(v, "tolist"):
        return _spell(v.tolist())
    return type(v).__name__


def did_you_mean(value: str, choices) -> str | None:
    """The closest of ``choices`` to ``value`` (difflib's ratio ≥ 0.6), or None."""
    close = difflib.get_close_matches(str(value), list(choices), n=1)
    return close[0] if close else None


def hint(value: str, choices, *, other: str | None = None) -> str:
    """"did you mean 'x'?" or, with no close match, ``other`` or "use one of a, b, c"."""
    close = did_you_mean(value, choices)
    if close is not None:
        return f"did you mean {close!r}?"
    return other or "use one of " + ", ".join(map(repr, choices))


def is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def is_num(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


class Limit:
    """An upper bound on a count or a magnitude, with the reason given to users."""

    __slots__ = ("value", "why")

    def __init__(self, value: float, why: str):
        self.value = value
        self.why = why

    def exceeded(self, v) -> bool:
        return is_num(v) and (not math.isfinite(float(v)) or abs(float(v)) > self.value)

    def message(self, v, what: str) -> str:
        shown = f"{v:,}" if is_int(v) else show(v)
        return f"{what} {shown} is beyond the limit of {self.value:,g}: {self.why}"


#: The bounds, by what they limit (the rules name the field).
LIMITS = {
    "robots": Limit(100_000, "the checks and the simulator are sized for up to 100,000 robots (30,000 simulate "
                    "in seconds); a larger team costs gigabytes before the first step"),
    "sensors": Limit(360, "each beam is one ray cast per robot and obstacle at every sample; 360 beams are 1 degree "
                     "apart, finer than any sonar ring resolves"),
    "obstacles": Limit(100_000, "every robot's sonar tests every obstacle at each sample; beyond 100,000 the "
                       "avoidance alone takes minutes per second simulated"),
    "formations": Limit(100, "the automaton has one mode per formation and a guard for every ordered pair "
                        "(100 formations: 9,900 guards); more is no longer a formation-switching model"),
    "coordinate": Limit(1e150, "positions and distances are metres, and the squared distances every formation "
                        "cost is built from overflow double precision (1.8e308) beyond about 1.3e154 m"),
    "gain": Limit(1e6, "a gain sets how fast the flow moves: 1e6 on metre-scale distances makes the dynamics "
                  "that much stiffer and forces the integrator to steps of microseconds"),
}


_TOML_KEYS = re.compile(r"\(((?:'[^']*'(?:, )?)+),?\)")


def toml_message(msg: str) -> str:
    """tomllib's message with its key tuples spelt as TOML tables: ``Cannot declare
    ('team',) twice`` → ``Cannot declare [team] twice``."""
    def table(m):
        keys = re.findall(r"'([^']*)'", m.group(1))
        return "[" + ".".join(keys) + "]"

    return _TOML_KEYS.sub(table, msg)


_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(?:#.*)?$")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")
_PART = re.compile(r"^([^\[]+)((?:\[\d+\])*)$")


def field_lines(text: str, fields) -> dict[str, int]:
    """The line (1-based) of each field path (``formations.tri.gain``,
    ``team.initial[2][1]``, ``obstacles[3].radius``) in TOML ``text``: the line of its key
    in its table, else of the table's header; fields not found are left out.

    A plain scan of ``[table]`` / ``[[array]]`` headers and ``key =`` lines, which is how
    model files are written; keys inside inline tables or dotted keys are not located.
    """
    tables: dict[str, int] = {}
    keys: dict[tuple[str, str], int] = {}
    counts: dict[str, int] = {}
    current = ""
    for no, line in enumerate(text.splitlines(), start=1):
        h = _HEADER.match(line)
        if h:
            name = ".".join(p.strip().strip('"').strip("'") for p in h.group(2).split("."))
            if h.group(1) == "[[":
                counts[name] = counts.get(name, 0) + 1
                name = f"{name}[{counts[name]}]"
            current = name
            tables.setdefault(name, no)
            continue
        k = _KEY.match(line)
        if k:
            keys.setdefault((current, k.group(1)), no)
    out = {}
    for field in fields:
        parts = []
        for seg in field.split("."):
            m = _PART.match(seg)
            if not m:
                break
            parts.append((m.group(1), m.group(2)))
        # the longest prefix that is a table, then the next segment as its key
        for cut in range(len(parts), -1, -1):
            table = ".".join(a + (b.split("]")[0] + "]" if a == "obstacles" and b else "")
                             for a, b in parts[:cut])
            if cut and table not in tables:
                continue
            if cut < len(parts) and (table, parts[cut][0]) in keys:
                out[field] = keys[(table, parts[cut][0])]
            elif cut and table in tables:
                out[field] = tables[table]
            if field in out or cut == 0:
                break
    return out
