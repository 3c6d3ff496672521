"""Model files (TOML) → :class:`~hybridform.model.spec.Model`, with validation that lists
every problem at once.

Reading and rules are two steps. The reader here turns TOML into a spec and keeps only
what needs the file: TOML syntax (with the line), unknown keys (with "did you mean"),
missing keys, TOML types, file-only spellings (named shapes, sonar presets,
``rate = "continuous"``, θ omitted from an initial row) and the mapping of file rows onto
the spec. Every value rule lives in :mod:`hybridform.model._rules` and runs on what was read;
:func:`validate` runs the same rules on a :class:`Model` built in Python, so both routes
give the same messages. Every problem names the source, the field path (1-based robot
indices, as in the file), the offending value, what was expected and how to fix it.
"""

from __future__ import annotations

import math
import os
import stat
import tomllib
from typing import Any

import numpy as np

from hybridform.errors import ModelError, Problem
from hybridform.model import _rules as rules
from hybridform.model import geometry
from hybridform.model._validate import LIMITS, did_you_mean, field_lines, hint, toml_message
from hybridform.model._validate import show as _show
from hybridform.model.spec import (
    Avoidance,
    CertifyOptions,
    Dynamics,
    Formation,
    Goal,
    GoalTarget,
    InputLaw,
    LocalCost,
    Model,
    Obstacle,
    Scope,
    Sensing,
    Simulation,
    Sliding,
    Switching,
    Team,
)

__all__ = ["load", "loads", "validate", "SONAR_PRESETS"]

#: Beam angles [deg, relative to the heading] of common sonar rings.
SONAR_PRESETS: dict[str, tuple[float, ...]] = {
    "ring8": tuple(45.0 * m for m in range(8)),
    "ring16": tuple(22.5 * m for m in range(16)),
    # Pioneer-style arrays: 8 front transducers, and front plus rear for 16.
    "pioneer8": (90.0, 50.0, 30.0, 10.0, -10.0, -30.0, -50.0, -90.0),
    "pioneer16": (90.0, 50.0, 30.0, 10.0, -10.0, -30.0, -50.0, -90.0,
                  -90.0, -130.0, -150.0, -170.0, 170.0, 150.0, 130.0, 90.0),
}

_TOP = ("name", "description", "team", "formations", "switching", "goal", "avoidance",
        "obstacles", "sensing", "simulation", "certify", "sweep")  # sweep: a robustness study, read by the sweep
_TEAM = ("robots", "dynamics", "law", "offset", "speed", "heading_gain", "radius", "paper_epsilon", "control",
         "initial", "names")
_FORMATION = ("distances", "shape", "edges", "spacing", "weights", "gain", "cost_scale",
              "cost_offset", "pair_gains")
_SWITCHING = ("hysteresis", "min_dwell", "chatter_window", "chatter_count", "sliding", "scope", "local_cost")
_GOAL = ("position", "gain", "stop_radius", "smoothing", "target")
_AVOIDANCE = ("gain", "safety_distance", "sensors", "angles_deg", "rate")
_OBSTACLE = ("center", "radius")
_SENSING = ("range", "band", "rate")
_SIMULATION = ("t_final", "rtol", "atol", "max_steps", "max_events")
_CERTIFY = ("gain_bounds", "robot_gain_max")

_MISSING = object()


class _Reader:
    """Collects problems while reading one file; every accessor returns a usable value
    (or None) so reading goes on after a problem."""

    def __init__(self, file: str | None):
        self.file = file
        self.problems: list[Problem] = []

    def add(self, field: str, message: str, fix: str = "", line: int | None = None):
        self.problems.append(Problem(field, message, fix, self.file, line))

    # -- structure ---------------------------------------------------------------
    def keys(self, table: dict, allowed, path: str):
        """Report unknown keys. A misspelling of a key the table lacks (``robts`` for
        ``robots``) is also read as that key, so it is reported once and the rest of the
        table is still checked (instead of "robots: missing" and nothing else)."""
        for key in list(table):
            if key not in allowed:
                close = did_you_mean(str(key), allowed)
                self.add(f"{path}{'.' if path else ''}{key}", "unknown key",
                         hint(str(key), allowed, other=f"allowed keys: {', '.join(allowed)}"))
                if close and close not in table:
                    table[close] = table[key]  # read on as the key meant (the problem above stands)

    def table(self, parent: dict, key: str, path: str, required=False) -> dict | None:
        v = parent.get(key, _MISSING)
        full = f"{path}{'.' if path else ''}{key}"
        if v is _MISSING:
            if required:
                self.add(full, "missing table", f"add a [{full}] table")
            return None
        if not isinstance(v, dict):
            self.add(full, f"expected a table, got {_show(v)}", f"write it as [{full}]")
            return None
        return v

    # -- scalars -----------------------------------------------------------------
    def number(self, t: dict, key: str, path: str, default=_MISSING, *, positive=False,
               nonneg=False, integer=False, allow=()) -> Any:
        full = f"{path}.{key}"
        v = t.get(key, _MISSING)
        if v is _MISSING:
            if default is _MISSING:
                self.add(full, "missing", f"add `{key} = <{'integer' if integer else 'number'}>` to [{path}]")
                return None
            return default
        if v in allow and not isinstance(v, bool | int | float):
            return v
        if integer:
            if isinstance(v, bool) or not isinstance(v, int):
                self.add(full, f"expected an integer, got {_show(v)}", f"write e.g. `{key} = 3`")
                return None
        elif isinstance(v, bool) or not isinstance(v, int | float):
            extra = f" or one of {', '.join(map(repr, allow))}" if allow else ""
            self.add(full, f"expected a number{extra}, got {_show(v)}", f"write e.g. `{key} = 1.0`")
            return None
        if (positive or nonneg) and not math.isfinite(v):
            self.add(full, f"{v!r} is not a finite number", "give a finite value")
            return None
        if positive and v <= 0:
            self.add(full, f"must be > 0, got {v!r}", "give a positive value")
            return None
        if nonneg and v < 0:
            self.add(full, f"must be ≥ 0, got {v!r}", "give a non-negative value")
            return None
        return int(v) if integer else float(v)

    def string(self, t: dict, key: str, path: str, default=_MISSING, choices=None) -> Any:
        full = f"{path}{'.' if path else ''}{key}"
        v = t.get(key, _MISSING)
        if v is _MISSING:
            if default is _MISSING:
                self.add(full, "missing", f"add `{key} = \"...\"`")
                return None
            return default
        if not isinstance(v, str):
            self.add(full, f"expected a string, got {_show(v)}", f"write `{key} = \"...\"`")
            return None
        if choices is not None and v not in choices:
            self.add(full, f"unknown value {_show(v)}", hint(v, choices))
            return None
        return v

    def vector(self, v, full: str, length=None, *, what="number") -> tuple | None:
        """A list of numbers (of a given length or set of lengths, when the reader needs
        it); finiteness is a rule (:mod:`hybridform.model._rules`)."""
        if not isinstance(v, list):
            self.add(full, f"expected a list of numbers, got {_show(v)}", "write e.g. `[0.0, 1.0]`")
            return None
        lengths = (length,) if isinstance(length, int) else length
        if lengths is not None and len(v) not in lengths:
            want = " or ".join(map(str, lengths))
            self.add(full, f"expected {want} {what}s, got {len(v)}: {_show(v)}", f"give exactly {want} values")
            return None
        out = []
        for m, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int | float):
                self.add(f"{full}[{m}]", f"expected a number, got {_show(x)}", "write a number")
                return None
            out.append(float(x))
        return tuple(out)

    def rows(self, t: dict, key: str, path: str) -> list | None:
        full = f"{path}.{key}"
        v = t.get(key, _MISSING)
        if v is _MISSING:
            return None
        if not isinstance(v, list) or not all(isinstance(r, list) for r in v):
            self.add(full, f"expected a list of lists, got {_show(v)}", f"write e.g. `{key} = [[1, 2, 1.0]]`")
            return None
        return v

    def robot(self, x, full: str, n: int | None) -> int | None:
        """A 1-based robot index → 0-based; ``n=None`` leaves the range to the rules."""
        if isinstance(x, bool) or not isinstance(x, int | float) or float(x) != int(x):
            self.add(full, f"expected a robot index (integer), got {_show(x)}", "robots are numbered 1..N")
            return None
        i = int(x)
        if n is not None and not 1 <= i <= n:
            self.add(full, f"robot {i} is out of range", f"robots are numbered 1..{n} (team.robots = {n})")
            return None
        return i - 1


# ---------------------------------------------------------------------------------
MAX_MODEL_BYTES = 256 * 2**20
"""The largest model file read [bytes]: a 100,000-row TOML file is ≈ 10 MB."""


def file_problem(st: os.stat_result) -> tuple[str, str] | None:
    """``(what, fix)`` when a file with status ``st`` is not read as a model file — a
    directory, a device, FIFO or socket (``/dev/zero`` would be read to exhaustion), or more
    than :data:`MAX_MODEL_BYTES` — else None. Decided before anything is read."""
    if stat.S_ISDIR(st.st_mode):
        return "is a directory", "give a model file (TOML) inside it, e.g. models/fig5_line_triangle.toml"
    if not stat.S_ISREG(st.st_mode):
        kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode) or \
            stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file"
        return f"is {kind}, not a regular file", "give a model file (TOML)"
    if st.st_size > MAX_MODEL_BYTES:
        return (f"is {st.st_size / 2**20:,.0f} MB, more than the {MAX_MODEL_BYTES // 2**20} MB a model file may have",
                "give a model file (TOML text)")
    return None


def load(path: str | os.PathLike) -> Model:
    """Read and validate a model file.

    Raises
    ------
    ModelError
        With every problem found (missing file, TOML syntax with line number, unknown
        keys, wrong types or values, unrealisable distance sets, overlaps, ...).
    """
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            bad = file_problem(os.fstat(fh.fileno()))  # before reading: a device is never read
            if bad is not None:
                raise ModelError([Problem("<file>", bad[0], bad[1], p)])
            data = fh.read(MAX_MODEL_BYTES + 1)  # bounded even if the file grows while it is read
        if len(data) > MAX_MODEL_BYTES:
            raise ModelError([Problem("<file>", f"is more than the {MAX_MODEL_BYTES // 2**20} MB a model file may have",
                                      "give a model file (TOML text)", p)])
    except FileNotFoundError:
        raise ModelError([Problem("<file>", "no such file", "check the path (model files live in models/)", p)]) from None
    except IsADirectoryError:
        raise ModelError([Problem("<file>", "is a directory, not a model file", "pass a .toml file", p)]) from None
    except OSError as exc:
        raise ModelError([Problem("<file>", f"cannot be read ({exc.strerror})", "check permissions", p)]) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelError([Problem("<file>", f"is not UTF-8 text (byte {exc.start})", "save the file as UTF-8", p)]) from None
    return loads(text, source=p)


def _bom(text: str, source: str | None) -> None:
    if text.startswith("\ufeff"):
        raise ModelError([Problem("<file>", "starts with a UTF-8 byte-order mark (BOM, bytes EF BB BF), which TOML "
                                  "does not allow", "save the file as UTF-8 without BOM (e.g. `sed -i '1s/^\\xEF\\xBB"
                                  "\\xBF//' FILE`, or your editor's \"UTF-8\" rather than \"UTF-8 with BOM\")",
                                  source, 1)])


def loads(text: str, *, source: str | None = None) -> Model:
    """Parse and validate a model from TOML text (``source`` names it in messages)."""
    _bom(text, source)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        line = None
        if "(at line " in msg:
            try:
                line = int(msg.split("(at line ")[1].split(",")[0])
            except ValueError:
                line = None
            msg = msg.split(" (at line ")[0]
        msg = toml_message(msg)
        raise ModelError([Problem("<toml>", f"TOML syntax error: {msg}", "fix the syntax at that line", source, line)]) from None
    try:
        return from_dict(raw, source=source)
    except ModelError as exc:
        # the semantic problems get the line of their field where the text shows it
        lines = field_lines(text, [p.field for p in exc.problems if p.line is None])
        if not lines:
            raise
        raise ModelError([p if p.line is not None or p.field not in lines else
                          Problem(p.field, p.message, p.fix, p.file, lines[p.field]) for p in exc.problems]) from None


def from_dict(raw: dict, *, source: str | None = None) -> Model:
    """Build and validate a model from the parsed TOML dictionary."""
    r = _Reader(source)
    raw = _copy_tables(raw)  # the reader may add keys (read a misspelt key as meant): never in the caller's dict
    r.keys(raw, _TOP, "")
    name = r.string(raw, "name", "", default=None)
    if name is None and "name" not in raw:
        name = os.path.splitext(os.path.basename(source))[0] if source else "model"
    team = _read_team(r, raw)
    n = _robot_count(raw)
    formations, complete = _read_formations(r, raw)
    switching = _read_switching(r, raw)
    goal = _read_goal(r, raw)
    avoidance = _read_avoidance(r, raw)
    obstacles, obstacles_complete = _read_obstacles(r, raw)
    sensing = _read_sensing(r, raw)
    simulation = _read_simulation(r, raw)
    certify = _read_certify(r, raw)
    # The rules run on whatever could be read, so one pass reports every problem.
    found = rules.check_parts(name=name, team=team, formations=tuple(formations), goal=goal,
                              avoidance=avoidance, obstacles=tuple(obstacles) if obstacles_complete else (),
                              sensing=sensing, switching=switching, simulation=simulation,
                              certify=certify, robots=n, source=source, partial=not complete)
    problems = _in_file_order(r.problems + found)
    if problems or team is None or name is None:
        raise ModelError(problems or [Problem("", "invalid model", "", source)])
    return Model(name=name, team=team, formations=tuple(formations), goal=goal,
                 avoidance=avoidance, obstacles=tuple(obstacles), sensing=sensing,
                 switching=switching, simulation=simulation, certify=certify, source=source)


def _copy_tables(v):
    """Copies of every table (dict) of ``v``, arrays of tables included; other values shared."""
    if isinstance(v, dict):
        return {k: _copy_tables(x) for k, x in v.items()}
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return [_copy_tables(x) for x in v]
    return v


def _in_file_order(problems: list[Problem]) -> list[Problem]:
    """Reader and rule problems merged by top-level table (stable within a table)."""
    def table(p: Problem) -> int:
        head = p.field.split(".")[0].split("[")[0]
        return _TOP.index(head) if head in _TOP else -1
    return sorted(problems, key=table)


def _robot_count(raw: dict) -> int | None:
    """N when it is readable even though the team table has other problems."""
    t = raw.get("team")
    n = t.get("robots") if isinstance(t, dict) else None
    ok = isinstance(n, int) and not isinstance(n, bool) and 0 < n <= LIMITS["robots"].value
    return n if ok else None  # None: nothing is built from an unreadable or unbounded count


def _read_team(r: _Reader, raw: dict) -> Team | None:
    t = r.table(raw, "team", "", required=True)
    if t is None:
        return None
    r.keys(t, _TEAM, "team")
    before = len(r.problems)
    n = r.number(t, "robots", "team", integer=True)
    dyn = r.string(t, "dynamics", "team", default="unicycle", choices=[d.value for d in Dynamics])
    law = r.string(t, "law", "team", default="offset", choices=[x.value for x in InputLaw])
    offset = r.number(t, "offset", "team", 0.1)
    speed = r.number(t, "speed", "team", 1.0 if dyn == "unicycle" else None)
    heading = r.number(t, "heading_gain", "team", 3.0)
    radius = r.number(t, "radius", "team", 0.1)
    peps = r.number(t, "paper_epsilon", "team", Team.paper_epsilon)
    control = r.string(t, "control", "team", default=None)
    if dyn == "single_integrator" and "law" in t:
        # About the key being written at all, so it needs the file.
        r.add("team.law", f"{t['law']!r} applies to unicycles only; team.dynamics is \"single_integrator\"",
              "remove `law` or set dynamics = \"unicycle\"")
    names = ()
    if "names" in t:
        v = t["names"]
        if not isinstance(v, list) or not all(isinstance(s, str) and s for s in v):
            r.add("team.names", f"expected a list of non-empty strings, got {_show(v)}", "write e.g. names = [\"a\", \"b\"]")
        else:
            names = tuple(v)
    init = t.get("initial", _MISSING)
    rows = []
    if init is _MISSING:
        r.add("team.initial", "missing", "add `initial = [[x, y, θ], ...]`, one row per robot")
    elif not isinstance(init, list):
        r.add("team.initial", f"expected a list of [x, y(, θ)] rows, got {_show(init)}", "write `initial = [[0.0, 0.0, 0.0], ...]`")
    else:
        # θ may be omitted in a file (it defaults to 0), so the row length is the reader's.
        # (an unknown dynamics is reported once: rows are then read with either length)
        lengths = (2, 3) if dyn in ("unicycle", None) else (2,)
        for m, row in enumerate(init):
            vec = r.vector(row, f"team.initial[{m + 1}]", lengths)
            if vec is not None:
                rows.append(vec if len(vec) == 3 or dyn != "unicycle" else vec + (0.0,))
    if len(r.problems) > before or dyn is None or law is None:
        return None
    return Team(robots=n, initial=tuple(rows), dynamics=Dynamics(dyn), law=InputLaw(law),
                offset=offset, speed=speed, heading_gain=heading, radius=radius, paper_epsilon=peps,
                control=control, names=names)


def _read_formations(r: _Reader, raw: dict) -> tuple[list[Formation], bool]:
    """The formations that could be read, and whether that is all of them."""
    fs = r.table(raw, "formations", "", required=True)
    if fs is None:
        return [], False
    if not fs:
        r.add("formations", "no formation declared", "add at least one [formations.NAME] table")
        return [], False
    if LIMITS["formations"].exceeded(len(fs)):
        r.add("formations", LIMITS["formations"].message(len(fs), "the number of formations"),
              "keep the formations the team switches between; study variants one model at a time (hybridform sweep)")
        return [], False
    n = _robot_count(raw)
    out, complete = [], True
    for fname, t in fs.items():
        path = f"formations.{fname}"
        if not isinstance(t, dict):
            r.add(path, f"expected a table, got {_show(t)}", f"write it as [{path}]")
            complete = False
            continue
        r.keys(t, _FORMATION, path)
        f = _read_formation(r, fname, t, path, n)
        if f is None:
            complete = False
        else:
            out.append(f)
    return out, complete


def _read_pairs(r: _Reader, rows, full: str, n, width: int, what: str, *, check: bool):
    """Rows ``[i, k(, value)]`` → list of ((i, k) 0-based, value).

    ``check=False`` (distances, edges): the rows become the spec's pairs one for one and the
    rules check ranges, self-pairs and duplicates. ``check=True`` (weights): rows are mapped
    onto the pairs here, so the reader checks them itself.
    """
    out, seen = [], {}
    for m, row in enumerate(rows):
        loc = f"{full}[{m + 1}]"
        if len(row) != width:
            form = "[i, k, value]" if width == 3 else "[i, k]"
            r.add(loc, f"expected {form}, got {_show(row)}", f"write each {what} as {form} with 1-based robots")
            continue
        i = r.robot(row[0], f"{loc}[1]", n if check else None)
        k = r.robot(row[1], f"{loc}[2]", n if check else None)
        val = None
        if width == 3:
            val = r.vector(row[2:], loc + "[3]", 1)
            val = None if val is None else val[0]
            if val is None:
                continue
        if i is None or k is None:
            continue
        if not check:
            in_range = n is None or (0 <= i < n and 0 <= k < n)
            # Out-of-range rows keep their order so the rules name the position the file used.
            out.append(((min(i, k), max(i, k)) if in_range else (i, k), val))
            continue
        if i == k:
            r.add(loc, f"robot {i + 1} paired with itself", "a pair needs two different robots")
            continue
        key = (min(i, k), max(i, k))
        if key in seen:
            r.add(loc, f"pair ({key[0] + 1}, {key[1] + 1}) given twice (first at {full}[{seen[key]}])",
                  "keep one entry per pair")
            continue
        seen[key] = m + 1
        out.append((key, val))
    return out


def _read_formation(r: _Reader, fname: str, t: dict, path: str, n: int | None) -> Formation | None:
    """One formation, or None when the file does not say enough to build it."""
    before = len(r.problems)
    gain = r.number(t, "gain", path, 0.1)
    cost_scale = r.number(t, "cost_scale", path, 1.0)
    cost_offset = r.number(t, "cost_offset", path, 0.0)
    has_d, has_s = "distances" in t, "shape" in t
    if has_d == has_s:
        r.add(path, "give exactly one of `distances` or `shape`" + (" (both given)" if has_d else ""),
              "e.g. distances = [[1, 2, 1.0], ...] or shape = \"triangle\"")
        return None
    pairs, dists, shape, rule = [], [], None, None
    if has_d:
        for key in ("edges", "spacing"):
            if key in t:
                r.add(f"{path}.{key}", f"{key} = {_show(t[key])} is only used with `shape`",
                      f"remove `{key}`, or give the formation as `shape = \"grid\"` (or a list of [x, y])")
        rows = r.rows(t, "distances", path)
        if rows is None:
            return None
        for (i, k), d in _read_pairs(r, rows, f"{path}.distances", n, 3, "distance", check=False):
            pairs.append((i, k))
            dists.append(d)
        if not rows:
            r.add(f"{path}.distances", "empty", "list at least one pair [i, k, Δ]")
    else:
        s = t["shape"]
        spacing = r.number(t, "spacing", path, 1.0, positive=True)
        if isinstance(s, str):
            if s not in geometry.NAMED_SHAPES:
                r.add(f"{path}.shape", f"unknown named shape {_show(s)}",
                      hint(s, geometry.NAMED_SHAPES, other="use one of " + ", ".join(geometry.NAMED_SHAPES)))
                return None
            if n is None or spacing is None:
                return None
            pts = geometry.named_shape(s, n, spacing)
        else:
            if "spacing" in t:
                r.add(f"{path}.spacing", "only used with a named shape", "remove `spacing` or scale the coordinates")
            if not isinstance(s, list):
                r.add(f"{path}.shape", f"expected a shape name or a list of [x, y], got {_show(s)}",
                      "write shape = \"line\" or shape = [[0, 0], [1, 0], ...]")
                return None
            if n is not None and len(s) != n:
                r.add(f"{path}.shape", f"{len(s)} points for {n} robots", f"give one [x, y] per robot ({n})")
                return None
            vecs = [r.vector(row, f"{path}.shape[{m + 1}]", 2) for m, row in enumerate(s)]
            if any(v is None for v in vecs):
                return None
            pts = np.array(vecs, dtype=float).reshape(-1, 2)
        bad = [m for m, pt in enumerate(pts) if not np.all(np.isfinite(pt))]
        for m in bad:
            r.add(f"{path}.shape[{m + 1}]", f"{tuple(pts[m])} is not a finite point", "give finite coordinates")
        if bad:
            return None
        shape = tuple((float(x), float(y)) for x, y in pts)
        e = t.get("edges", "all")
        if isinstance(e, str):
            try:
                geometry.parse_edge_rule(e)
            except ValueError as exc:
                r.add(f"{path}.edges", str(exc),
                      'write edges = "all", "delaunay", "rigid", "rigid:K" (K from 1 to 4) or "knn:K" with an '
                      "integer K ≥ 1 (or a list of [i, k] pairs)")
                return None
            rule = e
            if geometry.parse_edge_rule(e)[0] == "all" and not _size_ok(r, f"{path}.edges", len(pts), e, "edges" in t):
                return None
            # The rule's K ≤ N − 1 is the rules' to say; all pairs stand in meanwhile.
            kind, kk = geometry.parse_edge_rule(e)
            if kind == "knn" and kk > len(pts) - 1:
                e = "all"
            pairs = [(int(i), int(k)) for i, k in geometry.shape_edges(pts, e).tolist()]
        else:
            rows = r.rows(t, "edges", path)
            if rows is None:
                return None
            pairs = [p for p, _ in _read_pairs(r, rows, f"{path}.edges", n, 2, "edge", check=False)]
        idx = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        inside = np.all((idx >= 0) & (idx < len(pts)), axis=1)
        safe = np.where(inside[:, None], idx, 0)
        # An edge naming a robot outside the shape has no distance; the rules report the index.
        dd = np.sqrt(np.sum((pts[safe[:, 0]] - pts[safe[:, 1]]) ** 2, axis=1))
        dists = np.where(inside, dd, math.nan).tolist()
    weights = [1.0] * len(pairs)
    if "weights" in t:
        rows = r.rows(t, "weights", path)
        where = {p: m for m, p in enumerate(pairs)}
        for (i, k), w in _read_pairs(r, rows or [], f"{path}.weights", n, 3, "weight", check=True):
            if (i, k) not in where:
                r.add(f"{path}.weights", f"pair ({i + 1}, {k + 1}) has no desired distance",
                      "weight only pairs listed in `distances` (or `edges`)")
            else:
                weights[where[(i, k)]] = w
    pair_gains = []
    if "pair_gains" in t:
        for m, row in enumerate(r.rows(t, "pair_gains", path) or []):
            loc = f"{path}.pair_gains[{m + 1}]"
            if len(row) != 3:
                r.add(loc, f"expected [i, k, γ_ik], got {_show(row)}", "robot i's gain on neighbour k, 1-based")
                continue
            i, k = r.robot(row[0], loc + "[1]", None), r.robot(row[1], loc + "[2]", None)
            g = r.vector(row[2:], loc + "[3]", 1)
            if i is not None and k is not None and g is not None:
                pair_gains.append((i, k, g[0]))
    if len(r.problems) > before or not pairs:
        return None
    return Formation(name=fname, pairs=tuple(pairs), distances=tuple(dists), weights=tuple(weights),
                     gain=gain, cost_scale=cost_scale, cost_offset=cost_offset, shape=shape,
                     pair_gains=tuple(pair_gains), edges=rule)


def _size_ok(r: _Reader, field: str, n: int, rule: str, written: bool) -> bool:
    """Refuse, in milliseconds, a formation whose every pair is constrained when there are
    too many pairs to check or simulate (the estimate and the fix in the message)."""
    pairs = n * (n - 1) // 2
    if pairs <= geometry.MAX_PAIRS:
        return True
    est = pairs * geometry.BYTES_PER_PAIR
    size = next(f"{est / 2 ** p:.3g} {u}" for p, u in ((40, "TiB"), (30, "GiB"), (20, "MiB"), (0, "B"))
                if est >= 2 ** p)
    given = f"edges = {rule!r}" if written else 'edges = "all" (the default for a shape)'
    r.add(field, f"{given} constrains every pair of the {n:,} robots: {pairs:,} pairs, more than the "
                 f"{geometry.MAX_PAIRS:,} that check and simulate handle in seconds (about {size} of memory, and "
                 f"minutes or hours of work)",
          'use edges = "rigid" (2N - 3 short pairs, rigid), edges = "delaunay" (about 3N pairs, rigid on filled '
          'patches) or edges = "knn:K" (K nearest neighbours)')
    return False


def _read_switching(r: _Reader, raw: dict) -> Switching | None:
    t = r.table(raw, "switching", "")
    if t is None:
        return None if "switching" in raw else Switching()
    r.keys(t, _SWITCHING, "switching")
    d = Switching()
    vals = dict(
        hysteresis=r.number(t, "hysteresis", "switching", d.hysteresis),
        min_dwell=r.number(t, "min_dwell", "switching", d.min_dwell),
        chatter_window=r.number(t, "chatter_window", "switching", d.chatter_window),
        chatter_count=r.number(t, "chatter_count", "switching", d.chatter_count, integer=True),
    )
    sliding = r.string(t, "sliding", "switching", default=d.sliding.value, choices=[x.value for x in Sliding])
    vals["sliding"] = None if sliding is None else Sliding(sliding)
    scope = r.string(t, "scope", "switching", default=d.scope.value, choices=[x.value for x in Scope])
    vals["scope"] = None if scope is None else Scope(scope)
    local = r.string(t, "local_cost", "switching", default=d.local_cost.value, choices=[x.value for x in LocalCost])
    vals["local_cost"] = None if local is None else LocalCost(local)
    return Switching(**{k: (getattr(d, k) if v is None else v) for k, v in vals.items()})


def _read_goal(r: _Reader, raw: dict) -> Goal | None:
    t = r.table(raw, "goal", "")
    if t is None:
        return None
    r.keys(t, _GOAL, "goal")
    pos = t.get("position", _MISSING)
    if pos is _MISSING:
        r.add("goal.position", "missing", "add `position = [x, y]`")
        pos = None
    else:
        pos = r.vector(pos, "goal.position")
    gain = r.number(t, "gain", "goal", 1.0)
    stop = r.number(t, "stop_radius", "goal", 0.5)
    smooth = r.number(t, "smoothing", "goal", Goal.smoothing)
    target = r.string(t, "target", "goal", default=Goal.target.value, choices=[x.value for x in GoalTarget])
    if pos is None or gain is None or stop is None or smooth is None or target is None:
        return None
    return Goal(position=pos, gain=gain, stop_radius=stop, smoothing=smooth, target=GoalTarget(target))


def _read_avoidance(r: _Reader, raw: dict) -> Avoidance | None:
    t = r.table(raw, "avoidance", "")
    if t is None:
        return None
    r.keys(t, _AVOIDANCE, "avoidance")
    gain = r.number(t, "gain", "avoidance", 1.5)
    dist = r.number(t, "safety_distance", "avoidance", 0.8)
    rate = r.number(t, "rate", "avoidance", 20.0, allow=("continuous",))
    if isinstance(rate, str):
        rate = None
    angles = None
    if "sensors" in t and "angles_deg" in t:
        r.add("avoidance", "give `sensors` or `angles_deg`, not both", "remove one of them")
    elif "angles_deg" in t:
        v = t["angles_deg"]
        if isinstance(v, list) and not v:
            r.add("avoidance.angles_deg", "empty", "list at least one beam angle in degrees")
        else:
            angles = r.vector(v, "avoidance.angles_deg")
    else:
        s = t.get("sensors", 16)
        if isinstance(s, str):
            if s in SONAR_PRESETS:
                angles = SONAR_PRESETS[s]
            else:
                r.add("avoidance.sensors", f"unknown sonar preset {_show(s)}",
                      hint(s, list(SONAR_PRESETS), other="use a number of beams or one of " + ", ".join(SONAR_PRESETS)))
        elif isinstance(s, bool) or not isinstance(s, int) or s < 1:
            r.add("avoidance.sensors", f"expected a positive number of beams or a preset name, got {_show(s)}",
                  "write e.g. sensors = 16 or sensors = \"pioneer8\"")
        elif LIMITS["sensors"].exceeded(s):
            r.add("avoidance.sensors", LIMITS["sensors"].message(s, "sensors ="), "write e.g. sensors = 16")
        else:
            angles = tuple(360.0 * m / s for m in range(s))
    if None in (gain, dist, angles) or ("rate" in t and rate is None and t["rate"] != "continuous"):
        return None
    return Avoidance(gain=gain, safety_distance=dist, angles=tuple(math.radians(a) for a in angles), rate=rate)


def _read_obstacles(r: _Reader, raw: dict) -> tuple[list[Obstacle], bool]:
    """The obstacles that could be read, and whether that is all of them."""
    v = raw.get("obstacles", [])
    if not isinstance(v, list) or not all(isinstance(o, dict) for o in v):
        r.add("obstacles", f"expected [[obstacles]] tables, got {_show(v)}", "write each as [[obstacles]] center = [x, y] radius = r")
        return [], False
    if LIMITS["obstacles"].exceeded(len(v)):
        r.add("obstacles", LIMITS["obstacles"].message(len(v), "the number of [[obstacles]]"),
              "merge near obstacles into larger circles, or model a wall as a few of them")
        return [], False
    out = []
    for m, o in enumerate(v):
        path = f"obstacles[{m + 1}]"
        r.keys(o, _OBSTACLE, path)
        c = o.get("center", _MISSING)
        if c is _MISSING:
            r.add(f"{path}.center", "missing", "add `center = [x, y]`")
            c = None
        else:
            c = r.vector(c, f"{path}.center")
        rad = r.number(o, "radius", path)
        if c is not None and rad is not None:
            out.append(Obstacle(center=c, radius=rad))
    # Obstacle numbers in messages are file positions, so the rules see all or none.
    return out, len(out) == len(v)


def _read_sensing(r: _Reader, raw: dict) -> Sensing | None:
    t = r.table(raw, "sensing", "")
    if t is None:
        return None
    r.keys(t, _SENSING, "sensing")
    rng = r.number(t, "range", "sensing")
    band = r.number(t, "band", "sensing", Sensing.band)
    before = len(r.problems)
    rate = r.number(t, "rate", "sensing", None, positive=True, allow=("continuous",))
    if rng is None or band is None or len(r.problems) > before:
        return None
    return Sensing(range=rng, band=band, rate=rate)


def _read_simulation(r: _Reader, raw: dict) -> Simulation | None:
    t = r.table(raw, "simulation", "")
    if t is None:
        return None if "simulation" in raw else Simulation()
    r.keys(t, _SIMULATION, "simulation")
    d = Simulation()
    vals = dict(
        t_final=r.number(t, "t_final", "simulation", d.t_final),
        rtol=r.number(t, "rtol", "simulation", d.rtol),
        atol=r.number(t, "atol", "simulation", d.atol),
        max_steps=r.number(t, "max_steps", "simulation", d.max_steps, integer=True),
        max_events=r.number(t, "max_events", "simulation", d.max_events, integer=True),
    )
    return Simulation(**{k: (getattr(d, k) if v is None else v) for k, v in vals.items()})


def _read_certify(r: _Reader, raw: dict) -> CertifyOptions | None:
    t = r.table(raw, "certify", "")
    if t is None:
        return None if "certify" in raw else CertifyOptions()
    r.keys(t, _CERTIFY, "certify")
    bounds = CertifyOptions().gain_bounds
    if "gain_bounds" in t:
        bounds = r.vector(t["gain_bounds"], "certify.gain_bounds")
    rmax = None
    if "robot_gain_max" in t:
        rmax = r.vector(t["robot_gain_max"], "certify.robot_gain_max")
    if bounds is None or ("robot_gain_max" in t and rmax is None):
        return None
    return CertifyOptions(gain_bounds=bounds, robot_gain_max=rmax)


# ---------------------------------------------------------------------------------
def validate(model: Model) -> Model:
    """Check a model by every rule a model file gets; return it unchanged.

    The rules are those of :mod:`hybridform.model._rules`: values and signs, lengths and robot
    indices of pairs, gains and initial states, choices such as ``team.control``, and the
    geometry (distance sets that cannot be realised in the plane, robots starting inside
    an obstacle or overlapping each other). A model read from a file gives the same
    messages it gave when it was read.

    Messages name the source as ``model.source``; a model built in Python has none and is
    named ``<model>`` (set ``source=`` on the :class:`Model` to name it otherwise). Field
    paths are those of the model file, with 1-based robot and row indices.

    Raises
    ------
    ModelError
        Listing every problem. No other exception, whatever the model holds.
    """
    problems = rules.check(model)
    if problems:
        raise ModelError(problems)
    return model
