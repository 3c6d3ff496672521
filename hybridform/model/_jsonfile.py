"""Strict reading of certificate files (JSON), light enough for any verb to import.

Contract
--------
:func:`load` reads a file of at most :data:`MAX_FILE_BYTES` (checked on the file system before
reading: a 100 MB file is refused at once); :func:`parse` parses the text with duplicate keys,
NaN, infinities, overflowing floats and integers of more than 4300 digits kept as markers, then
walks the result iteratively and refuses, naming the field's path, a marker, nesting deeper
than :data:`MAX_DEPTH`, a string longer than :data:`MAX_STRING`, or a huge integer. Raises
:class:`~hybridform.errors.CertificationError` (``FileNotFoundError`` / ``OSError`` for a file
that cannot be opened, so callers can word it). Imports nothing heavy (no CasADi, no solver),
which is why it sits with the model files' reader at the bottom layer: the certificate schema
(:mod:`hybridform.certification._schema`) and the ``report`` verb use it.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

from hybridform.errors import CertificationError

__all__ = ["load", "parse", "walk", "MAX_FILE_BYTES", "MAX_STRING", "MAX_DEPTH", "GAIN_MAX", "POSITION_MAX", "FIX"]

#: The largest certificate file read (bytes). The largest proofs written (30 pairs) are a few MB.
MAX_FILE_BYTES = 32 * 2 ** 20
#: The longest string in a certificate (characters); the certifier's longest are a few hundred.
MAX_STRING = 20_000
#: The deepest nesting of objects and lists (the certifier writes 6).
MAX_DEPTH = 16
#: The largest gain a certificate may state (1/s·m⁻⁴); also the largest gain certified.
GAIN_MAX = 1e9
#: The largest coordinate magnitude of a configuration or counterexample (m).
POSITION_MAX = 1e6
FIX = "fix: use the file exactly as `hybridform certify --json` wrote it (re-run certify to get a new one)"


class _Bad:
    """A JSON number no certificate can hold (NaN, an infinity, an overflowing float, an
    integer of more than 4300 digits), kept as text so the walk can name its field."""

    def __init__(self, text: str):
        self.text = text

    def why(self) -> str:
        t = self.text if len(self.text) <= 40 else f"{self.text[:20]}... ({len(self.text)} characters)"
        return f"the number {t} is not a finite number a certificate can hold"


class _Dup(dict):
    """An object in which some key appeared twice (``dup``); the walk names where."""

    dup: str = ""


def _no_duplicates(pairs):
    out = _Dup()
    for k, v in pairs:
        if k in out and not out.dup:
            out.dup = k
        out[k] = v
    return out if out.dup else dict(out)


def _float(text):
    v = float(text)
    return v if math.isfinite(v) else _Bad(text)


def _int(text):
    return int(text) if len(text) <= 4300 else _Bad(text)


def parse(text: str, source: str = "certificate") -> Any:
    """Parse JSON text strictly: duplicate keys, NaN, infinities, overflowing numbers and
    nesting deeper than :data:`MAX_DEPTH` are refused (:class:`CertificationError` naming
    ``source``). Returns any JSON value (a report may hold a list of certificates)."""
    if len(text) > MAX_FILE_BYTES:
        raise CertificationError(f"{source}: {len(text)} characters, more than the {MAX_FILE_BYTES} a certificate "
                                 f"may have; {FIX}")
    try:
        data = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_Bad,
                          parse_float=_float, parse_int=_int)
    except RecursionError:
        raise CertificationError(f"{source}: nested deeper than {MAX_DEPTH} levels; {FIX}") from None
    except json.JSONDecodeError as exc:
        raise CertificationError(f"{source}: not valid JSON ({exc}); fix: pass a certificate written by "
                                 "`hybridform certify --json`") from None
    walk(data, source)
    return data


def load(path) -> Any:
    """Read a certificate file (or a list of them): at most :data:`MAX_FILE_BYTES`, UTF-8,
    parsed by :func:`parse`. Raises :class:`CertificationError` (``FileNotFoundError`` for a
    missing file, so callers can word it)."""
    size = os.stat(path).st_size
    if size > MAX_FILE_BYTES:
        raise CertificationError(f"{path}: {size} bytes, more than the {MAX_FILE_BYTES} a certificate file may have; "
                                 f"{FIX}")
    try:
        with open(path, "rb") as fh:
            text = fh.read(MAX_FILE_BYTES + 1).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CertificationError(f"{path}: not UTF-8 text ({exc}); fix: pass a certificate written by "
                                 "`hybridform certify --json`") from None
    return parse(text, str(path))


def walk(data, source: str = "certificate") -> None:
    """Bounded nesting, bounded strings, finite numbers of bounded size, anywhere in ``data``
    (iterative: a deep structure cannot exhaust the stack). Messages name the field's path."""
    stack = [(data, "", 1)]
    while stack:
        obj, where, depth = stack.pop()
        here = f"{source}: {where or '<file>'}"
        if depth > MAX_DEPTH:
            raise CertificationError(f"{here}: nested deeper than {MAX_DEPTH} levels; {FIX}")
        if isinstance(obj, _Bad):
            raise CertificationError(f"{here}: {obj.why()}; {FIX}")
        if isinstance(obj, dict):
            if isinstance(obj, _Dup):
                key = f"{where}.{obj.dup[:60]}" if where else obj.dup[:60]
                raise CertificationError(f"{source}: {key}: the key appears twice in one object (readers "
                                         f"disagree on which one counts); {FIX}")
            for k, v in obj.items():
                if not isinstance(k, str) or len(k) > 200:
                    raise CertificationError(f"{here}: a key that is not a short string ({str(k)[:40]!r}...); {FIX}")
                stack.append((v, f"{where}.{k}" if where else k, depth + 1))
        elif isinstance(obj, list):
            for n, v in enumerate(obj):
                stack.append((v, f"{where}[{n + 1}]", depth + 1))
        elif isinstance(obj, str):
            if len(obj) > MAX_STRING:
                raise CertificationError(f"{here}: a string of {len(obj)} characters, more than the {MAX_STRING} "
                                         f"a certificate field may have; {FIX}")
        elif isinstance(obj, bool) or obj is None:
            pass
        elif isinstance(obj, int):
            if obj.bit_length() > 14_000:
                raise CertificationError(f"{here}: an integer of {obj.bit_length()} bits; {FIX}")
        elif isinstance(obj, float):
            if not math.isfinite(obj):
                raise CertificationError(f"{here}: {obj!r} (the certifier never writes NaN or infinities); {FIX}")
        else:
            raise CertificationError(f"{here}: a {type(obj).__name__}, not a JSON value; {FIX}")
