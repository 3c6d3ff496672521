"""The certificate file: what it is bound to, its digests, and the strict reader.

Contract
--------
A certificate file (schema :data:`SCHEMA_VERSION`) names what it certifies by content:

* ``binding`` — the certificate-relevant part of the model: its name, robots, dynamics and input law
  (the certified flow is that of the output points), the formation's pairs, distances and
  weights, the sensing range and band, and, when gains were searched, the gain bounds.
  Everything else in the model (initial state, goal, obstacles, other formations, gains of
  other formations) can change without invalidating the certificate.
* ``model_digest`` — SHA-256 of the canonical JSON of ``binding``.
* ``digest`` — SHA-256 of the canonical JSON of the whole file without ``digest``: any
  edit is evident. It is not a signature (anyone can recompute it); ``--verify`` re-decides
  every claim from the model anyway, and the digest only says whether the file is the one
  the certifier wrote.

Canonical JSON: keys sorted, no whitespace, floats as Python's shortest round-trip repr,
NaN and infinities refused. :func:`read` checks a parsed file field by field (required
fields, types, finite margins, integer robot indices, no duplicate or self gains, no
unknown fields, bounded sizes: at most :data:`MAX_DEPTH` levels of nesting, strings of at most
:data:`MAX_STRING` characters, gains at most :data:`GAIN_MAX`, coordinates at most
:data:`POSITION_MAX` in magnitude, Gram entries below ``2^(bits + 64)``) and raises
:class:`~hybridform.errors.CertificationError` naming the first bad field. :func:`load` reads a
file of at most :data:`MAX_FILE_BYTES` and refuses duplicate keys (``"certified": false,
"certified": true`` would otherwise read as either, depending on the reader), NaN and
infinities, before :func:`read` sees it.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

from hybridform.errors import CertificationError
from hybridform.model import _jsonfile  # the strict JSON-file reader (light: no certifier)
from hybridform.model.spec import Dynamics, Model

# the file reader and its limits (re-exported)
GAIN_MAX, MAX_DEPTH, MAX_FILE_BYTES = _jsonfile.GAIN_MAX, _jsonfile.MAX_DEPTH, _jsonfile.MAX_FILE_BYTES
MAX_STRING, POSITION_MAX = _jsonfile.MAX_STRING, _jsonfile.POSITION_MAX
load, parse = _jsonfile.load, _jsonfile.parse
_FIX, _walk = _jsonfile.FIX, _jsonfile.walk

__all__ = ["SCHEMA_VERSION", "binding", "canonical", "sha256", "read", "load", "parse", "first_difference",
           "MAX_FILE_BYTES", "MAX_STRING", "MAX_DEPTH", "GAIN_MAX", "POSITION_MAX"]

SCHEMA_VERSION = 3  # 3: exact_proof (band level's rational SOS proof)

_LEVELS = ("pointwise", "global", "band", "local")


def canonical(obj: Any) -> str:
    """Canonical JSON text (sorted keys, compact, finite numbers only)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=False)


def sha256(obj: Any) -> str:
    return "sha256:" + hashlib.sha256(canonical(obj).encode("utf-8")).hexdigest()


def binding(model: Model, formation: str, *, searched: bool, robot_gain_max=None) -> dict:
    """The certificate-relevant part of ``model`` for one formation (robots 1-based)."""
    f = model.formation(formation)
    team = model.team
    out = {
        "model": model.name,
        "robots": int(team.robots),
        "dynamics": team.dynamics.value,
        "law": None if team.dynamics is Dynamics.SINGLE_INTEGRATOR else team.law.value,
        "offset": None if team.dynamics is Dynamics.SINGLE_INTEGRATOR else float(team.offset),
        "formation": {
            "name": f.name,
            "pairs": [[int(i) + 1, int(k) + 1] for i, k in f.pairs],
            "distances": [float(d) for d in f.distances],
            "weights": [float(w) for w in f.weights],
        },
        "sensing": None if model.sensing is None else {"range": float(model.sensing.range),
                                                        "band": float(model.sensing.band)},
        "gain_bounds": [float(x) for x in model.certify.gain_bounds] if searched else None,
        "robot_gain_max": (None if not searched or robot_gain_max is None
                           else [float(x) for x in robot_gain_max]),
    }
    return out


def first_difference(stored: Any, current: Any, path: str = "binding") -> str | None:
    """The first field where two bindings differ, as ``path: stored X, model Y``."""
    if isinstance(stored, dict) and isinstance(current, dict):
        for key in sorted(set(stored) | set(current)):
            if key not in stored or key not in current:
                return f"{path}.{key}: present in {'the model' if key in current else 'the certificate'} only"
            d = first_difference(stored[key], current[key], f"{path}.{key}")
            if d:
                return d
        return None
    if isinstance(stored, list) and isinstance(current, list):
        if len(stored) != len(current):
            return f"{path}: {len(stored)} entries in the certificate, {len(current)} in the model"
        for n, (a, b) in enumerate(zip(stored, current)):
            d = first_difference(a, b, f"{path}[{n + 1}]")
            if d:
                return d
        return None
    if stored != current or type(stored) is not type(current) and not (_num(stored) and _num(current)):
        return f"{path}: certificate {stored!r}, model {current!r}"
    return None


def _num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _finite(x, limit: float = math.inf) -> bool:
    """A finite number (not bool) of magnitude at most ``limit``; huge integers are not finite floats."""
    if not _num(x):
        return False
    try:
        v = float(x)
    except OverflowError:
        return False
    return math.isfinite(v) and abs(v) <= limit


def _positions(data, key: str) -> None:
    p = data[key]
    if p is None:
        return
    if set(p) != {"positions"} or not isinstance(p["positions"], list) or not p["positions"]:
        raise _bad(key, p, 'null or an object {"positions": [[x, y], ...]}')
    for n, row in enumerate(p["positions"], start=1):
        if not isinstance(row, list) or len(row) != 2:
            raise _bad(f"{key}.positions[{n}]", row, "[x, y]")
        for c, v in zip("xy", row):
            if not _finite(v, POSITION_MAX):
                raise _bad(f"{key}.positions[{n}].{c}", v, f"a finite coordinate of magnitude at most {POSITION_MAX:g} m")


# -- the strict reader ----------------------------------------------------------------
_FIELDS = {
    "hybridform_certificate": int, "model": str, "model_digest": str, "binding": dict, "formation": str,
    "level": str, "claim": str, "certified": bool, "margin": (float, type(None)), "reason": str, "gains": list,
    "gains_source": str, "counterexample": (dict, type(None)), "configuration": (dict, type(None)),
    "solver": dict, "checks": list, "sensing": dict, "gain_bounds": (list, type(None)), "conventions": dict,
    "proof": str, "exact_proof": (dict, type(None)), "digest": str, "gain_set": (dict, type(None)),
}
_OPTIONAL = frozenset({"gain_set"})  # absent (files written before gain sets) = null


def _bad(field: str, got, want: str) -> CertificationError:
    shown = repr(got)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return CertificationError(f"certificate: {field}: expected {want}, got {shown}; fix: use the file exactly as "
                              "`hybridform certify --json` wrote it (re-run certify to get a new one)")


def _is(value, kind) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    for k in kinds:
        if k is float and _num(value):
            return True
        if k is int and isinstance(value, int) and not isinstance(value, bool):
            return True
        if k not in (float, int) and isinstance(value, k) and not (k is not bool and isinstance(value, bool)):
            return True
    return False


def read(data: Any) -> dict:
    """Check a parsed certificate file strictly; return it (unchanged) or raise naming the field."""
    if not isinstance(data, dict):
        raise _bad("<file>", type(data).__name__, "a JSON object")
    _walk(data)
    version = data.get("hybridform_certificate")
    if version != SCHEMA_VERSION:
        raise CertificationError(f"certificate: hybridform_certificate: expected schema {SCHEMA_VERSION}, got "
                                 f"{version!r}; fix: re-run `hybridform certify --json` with this version "
                                 "(older schemas are not read: schema 1 was not bound to a model, schema 2 had no exact proofs)")
    for key in data:
        if key not in _FIELDS:
            raise CertificationError(f"certificate: {key}: unknown field; fix: remove it (the file must be exactly "
                                     "as `hybridform certify --json` wrote it)")
    for key, kind in _FIELDS.items():
        if key not in data:
            if key in _OPTIONAL:
                continue
            raise CertificationError(f"certificate: {key}: missing; fix: use the file exactly as "
                                     "`hybridform certify --json` wrote it")
        if not _is(data[key], kind):
            want = {bool: "true or false", str: "a string", list: "a list", dict: "an object", int: "an integer",
                    (float, type(None)): "a finite number or null", (dict, type(None)): "an object or null",
                    (list, type(None)): "a list or null"}.get(kind, str(kind))
            raise _bad(key, data[key], want)
    m = data["margin"]
    if m is not None and not _finite(m):
        raise _bad("margin", m, "a finite number or null")
    if data["certified"] and m is None:
        raise _bad("margin", m, "a finite number (a certified claim has a margin)")
    if data["certified"] and _num(m) and m <= 0:
        raise CertificationError(f"certificate: margin: a certified claim needs a margin above the floor (> 0), got "
                                 f"{m!r}: at or below it the claim says nothing; fix: use the file exactly as "
                                 "`hybridform certify --json` wrote it (re-run certify to get a new one)")
    if data["level"] not in _LEVELS:
        raise _bad("level", data["level"], "one of " + ", ".join(_LEVELS))
    seen = set()
    for n, g in enumerate(data["gains"], start=1):
        where = f"gains[{n}]"
        if not isinstance(g, dict) or set(g) != {"robot", "neighbor", "gamma"}:
            raise _bad(where, g, 'an object {"robot", "neighbor", "gamma"}')
        for key in ("robot", "neighbor"):
            if not _is(g[key], int) or g[key] < 1:
                raise _bad(f"{where}.{key}", g[key], "a robot number (an integer from 1)")
        if not _finite(g["gamma"], GAIN_MAX) or g["gamma"] < 0:
            raise _bad(f"{where}.gamma", g["gamma"], f"a finite gain in [0, {GAIN_MAX:g}]")
        if g["robot"] == g["neighbor"]:
            raise _bad(f"{where}", f"robot {g['robot']} on itself", "a gain of a robot on another robot")
        pair = (g["robot"], g["neighbor"])
        if pair in seen:
            raise _bad(f"{where}", f"gamma_{pair[0]}{pair[1]} given twice", "each directed gain once")
        seen.add(pair)
    for n, c in enumerate(data["checks"], start=1):
        if not isinstance(c, dict) or set(c) != {"name", "passed", "value", "detail"}:
            raise _bad(f"checks[{n}]", c, 'an object {"name", "passed", "value", "detail"}')
        if not _is(c["passed"], (bool, type(None))):
            raise _bad(f"checks[{n}].passed", c["passed"], "true, false or null")
        if c["value"] is not None and not _finite(c["value"]):
            raise _bad(f"checks[{n}].value", c["value"], "a finite number or null")
    for key in ("configuration", "counterexample"):
        _positions(data, key)
    sen = data["sensing"]
    if set(sen) != {"range", "band"} or not all(_finite(sen[k], POSITION_MAX) for k in ("range", "band")):
        raise _bad("sensing", sen, 'an object {"range", "band"} of finite numbers')
    gb = data["gain_bounds"]
    if gb is not None and not (len(gb) == 2 and all(_finite(v, GAIN_MAX) for v in gb)):
        raise _bad("gain_bounds", gb, "null or two finite numbers [low, high]")
    if not all(isinstance(v, str) for v in data["conventions"].values()):
        raise _bad("conventions", data["conventions"], "an object of strings")
    sol = data["solver"]
    if set(sol) != {"name", "status", "time_s", "options"} or not _finite(sol["time_s"]):
        raise _bad("solver", sol, 'an object {"name", "status", "time_s", "options"}')
    _read_exact_proof(data["exact_proof"])
    _restated(data)
    _read_gain_set(data.get("gain_set"), data["certified"])
    try:
        canonical(data)
    except ValueError:
        raise CertificationError("certificate: a number is NaN or infinite (the certifier never writes one); fix: "
                                 "use the file exactly as `hybridform certify --json` wrote it") from None
    return data


def _restated(data: dict) -> None:
    """Fields that restate the binding must say what it says (a reader of the file may read
    either; a re-sealed edit of one of them would otherwise mislead while the binding verifies)."""
    b = data["binding"]
    if not isinstance(b, dict) or not isinstance(b.get("formation"), dict):
        raise _bad("binding", b, "the object `hybridform certify --json` wrote (model, robots, formation, sensing, ...)")
    pairs = [("model", data["model"], b.get("model")),
             ("formation", data["formation"], b["formation"].get("name")),
             ("gain_bounds", data["gain_bounds"], b.get("gain_bounds"))]
    if b.get("sensing") is not None:
        pairs.append(("sensing", data["sensing"], b["sensing"]))
    for key, mine, bound in pairs:
        if first_difference(mine, bound, key) is not None:
            raise CertificationError(f"certificate: {key}: the file says {_short(mine)} but its binding says "
                                     f"{_short(bound)} (the binding is what is checked against the model); {_FIX}")


def _short(v) -> str:
    r = repr(v)
    return r if len(r) <= 80 else r[:77] + "..."


def _read_exact_proof(ep) -> None:
    """The shape of ``exact_proof`` (null, or the band level's stored Putinar proof); its
    numbers are decided by the re-check, not here."""
    if ep is None:
        return
    if isinstance(ep, dict) and ep.get("method") == "putinar-sos-rational-types":
        return _read_typed_proof(ep)
    if set(ep) != {"method", "bits", "edges"}:
        raise _bad("exact_proof", ep, 'null or an object {"method", "bits", "edges"}')
    if ep["method"] != "putinar-sos-rational":
        raise _bad("exact_proof.method", ep["method"], '"putinar-sos-rational"')
    if not _is(ep["bits"], int) or not 0 <= ep["bits"] <= 200:
        raise _bad("exact_proof.bits", ep["bits"], "an integer in 0..200")
    if not isinstance(ep["edges"], list):
        raise _bad("exact_proof.edges", ep["edges"], "a list (one entry per pair)")
    for n, ent in enumerate(ep["edges"], start=1):
        where = f"exact_proof.edges[{n}]"
        if not isinstance(ent, dict) or set(ent) != {"pair", "mutual", "blocks"}:
            raise _bad(where, ent, 'an object {"pair", "mutual", "blocks"}')
        if not (isinstance(ent["pair"], list) and len(ent["pair"]) == 2 and all(_is(v, int) for v in ent["pair"])):
            raise _bad(f"{where}.pair", ent["pair"], "two robot numbers")
        if not isinstance(ent["mutual"], bool):
            raise _bad(f"{where}.mutual", ent["mutual"], "true or false")
        if not isinstance(ent["blocks"], list):
            raise _bad(f"{where}.blocks", ent["blocks"], "a list of Gram matrices")
        limit = 2 ** (ep["bits"] + 64)
        for b, blk in enumerate(ent["blocks"], start=1):
            if not isinstance(blk, list) or not all(_is(v, int) for v in blk):
                raise _bad(f"{where}.blocks[{b}]", blk, "a list of integers (upper triangle, row by row)")
            for j, v in enumerate(blk, start=1):
                if abs(v) >= limit:
                    raise _bad(f"{where}.blocks[{b}][{j}]", f"an integer of {abs(v).bit_length()} bits",
                               f"a Gram entry below 2^(bits + 64) = 2^{ep['bits'] + 64} (entries of magnitude below 2^64)")


def _read_typed_proof(ep) -> None:
    """The shape of a per-type band proof (one identity per neighbourhood type, a type per pair)."""
    if set(ep) != {"method", "bits", "types", "edge_types"}:
        raise _bad("exact_proof", ep, 'an object {"method", "bits", "types", "edge_types"}')
    if not _is(ep["bits"], int) or not 0 <= ep["bits"] <= 200:
        raise _bad("exact_proof.bits", ep["bits"], "an integer in 0..200")
    if not isinstance(ep["types"], list) or not ep["types"]:
        raise _bad("exact_proof.types", ep["types"], "a non-empty list (one entry per neighbourhood type)")
    if not isinstance(ep["edge_types"], list) or not all(_is(t, int) and 0 <= t < len(ep["types"])
                                                         for t in ep["edge_types"]):
        raise _bad("exact_proof.edge_types", ep["edge_types"], f"a list of type numbers in 0..{len(ep['types']) - 1}")
    limit = 2 ** (ep["bits"] + 64)
    for n, ent in enumerate(ep["types"], start=1):
        where = f"exact_proof.types[{n}]"
        if not isinstance(ent, dict) or set(ent) != {"first", "count", "mutual", "blocks"}:
            raise _bad(where, ent, 'an object {"first", "count", "mutual", "blocks"}')
        if not (isinstance(ent["first"], list) and len(ent["first"]) == 2 and all(_is(v, int) for v in ent["first"])):
            raise _bad(f"{where}.first", ent["first"], "two robot numbers")
        if not _is(ent["count"], int) or ent["count"] < 1:
            raise _bad(f"{where}.count", ent["count"], "a number of pairs (an integer from 1)")
        if not isinstance(ent["mutual"], bool):
            raise _bad(f"{where}.mutual", ent["mutual"], "true or false")
        if not isinstance(ent["blocks"], list):
            raise _bad(f"{where}.blocks", ent["blocks"], "a list of Gram matrices")
        for b, blk in enumerate(ent["blocks"], start=1):
            if not isinstance(blk, list) or not all(_is(v, int) and abs(v) < limit for v in blk):
                raise _bad(f"{where}.blocks[{b}]", blk, f"a list of integers of magnitude below 2^{ep['bits'] + 64}")


def _read_gain_set(gs, certified: bool) -> None:
    """The shape of ``gain_set`` (null, a box or a polyhedron; robots from 1). A set is only
    claimed with a certified point and a margin above the floor (> 0); its numbers are
    re-decided by the re-check, not here."""
    if gs is None:
        return
    kind = gs.get("kind") if isinstance(gs, dict) else None
    keys = {"box": {"kind", "lower", "upper", "margin"}, "polyhedron": {"kind", "inequalities", "margin"},
            "face_box": {"kind", "lower", "upper", "determined", "margin"}}
    if kind not in keys or set(gs) - ({"exact_proof"} if kind == "box" else set()) != keys[kind]:
        raise _bad("gain_set", gs, 'null, {"kind": "box", "lower", "upper", "margin"}, {"kind": "face_box", "lower", '
                   '"upper", "determined", "margin"} or {"kind": "polyhedron", "inequalities", "margin"}')
    if not certified:
        raise _bad("gain_set", "a set", "null (a gain set is only certified with a certified point)")
    m = gs["margin"]
    if not (_finite(m) and m > 0):
        raise _bad("gain_set.margin", m, "a finite margin above the floor (> 0): at or below it the set's claim says "
                   "nothing")

    def triple(where, t, nonneg):
        if not (isinstance(t, list) and len(t) == 3 and _is(t[0], int) and _is(t[1], int) and t[0] >= 1
                and t[1] >= 1 and t[0] != t[1] and _finite(t[2], GAIN_MAX) and (t[2] >= 0 or not nonneg)):
            raise _bad(where, t, "[robot, neighbour, number] with robots from 1" + (" and a gain >= 0" if nonneg else ""))

    if kind == "face_box":
        if not isinstance(gs["determined"], list) or not all(
                isinstance(t, list) and len(t) == 2 and all(_is(v, int) and v >= 1 for v in t) for t in gs["determined"]):
            raise _bad("gain_set.determined", gs["determined"], "a list of [robot, neighbour] (robots from 1)")
    if gs.get("exact_proof") is not None:
        _read_gain_set_proof(gs["exact_proof"])
    if kind in ("box", "face_box"):
        for side in ("lower", "upper"):
            if not isinstance(gs[side], list):
                raise _bad(f"gain_set.{side}", gs[side], "a list of [robot, neighbour, gain]")
            for n, t in enumerate(gs[side], start=1):
                triple(f"gain_set.{side}[{n}]", t, True)
        lo = {(t[0], t[1]): t[2] for t in gs["lower"]}
        for n, t in enumerate(gs["upper"], start=1):
            if (t[0], t[1]) in lo and lo[(t[0], t[1])] > t[2]:
                raise _bad(f"gain_set.upper[{n}]", t, "an upper bound >= the lower bound of the same gain")
        return
    if not isinstance(gs["inequalities"], list):
        raise _bad("gain_set.inequalities", gs["inequalities"], "a list of {coefficients, bound}")
    for n, q in enumerate(gs["inequalities"], start=1):
        where = f"gain_set.inequalities[{n}]"
        if not isinstance(q, dict) or set(q) != {"coefficients", "bound"} or not isinstance(q["coefficients"], list):
            raise _bad(where, q, 'an object {"coefficients": [[robot, neighbour, c], ...], "bound": b}')
        if not _finite(q["bound"]):
            raise _bad(f"{where}.bound", q["bound"], "a finite number")
        for c, t in enumerate(q["coefficients"], start=1):
            triple(f"{where}.coefficients[{c}]", t, False)


def _read_gain_set_proof(ep) -> None:
    """The shape of a band box's exact proof (one entry per pair, Gram blocks per corner of its
    neighbour gains); its numbers are decided by the re-check."""
    if not isinstance(ep, dict) or set(ep) != {"method", "bits", "edges"}:
        raise _bad("gain_set.exact_proof", ep, 'an object {"method", "bits", "edges"}')
    if ep["method"] != "putinar-sos-rational-corners":
        raise _bad("gain_set.exact_proof.method", ep["method"], '"putinar-sos-rational-corners"')
    if not _is(ep["bits"], int) or not 0 <= ep["bits"] <= 200:
        raise _bad("gain_set.exact_proof.bits", ep["bits"], "an integer in 0..200")
    if not isinstance(ep["edges"], list):
        raise _bad("gain_set.exact_proof.edges", ep["edges"], "a list (one entry per pair)")
    for n, ent in enumerate(ep["edges"], start=1):
        where = f"gain_set.exact_proof.edges[{n}]"
        if not isinstance(ent, dict) or set(ent) != {"pair", "corners"} or not isinstance(ent["corners"], list):
            raise _bad(where, ent, 'an object {"pair", "corners"}')
        if not (isinstance(ent["pair"], list) and len(ent["pair"]) == 2 and all(_is(v, int) for v in ent["pair"])):
            raise _bad(f"{where}.pair", ent["pair"], "two robot numbers")
        for c, cor in enumerate(ent["corners"], start=1):
            if not isinstance(cor, dict) or set(cor) != {"mutual", "blocks"} or not isinstance(cor["mutual"], bool) \
                    or not isinstance(cor["blocks"], list) or not all(
                        isinstance(b, list) and all(_is(v, int) for v in b) for b in cor["blocks"]):
                raise _bad(f"{where}.corners[{c}]", cor, 'an object {"mutual": true|false, "blocks": [[integers]]}')
