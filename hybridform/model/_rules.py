"""The value rules of a model: spec → every problem, at once.

Contract: :func:`check` takes a :class:`~hybridform.model.spec.Model` however it was built (read
from a file or constructed in Python) and returns every problem it finds as a list of
:class:`~hybridform.errors.Problem`; it never raises for bad input, whatever the types,
lengths or indices inside the model. :func:`check_parts` is the same check over the parts of
a model, any of which may be missing (``None``) because the file reader could not build it;
rules that need a missing part are skipped.

Both routes name problems the same way: the field path is the model-file path with 1-based
robot and row indices (``formations.triangle.distances[2][2]``), the message names the
offending value and the expectation, the fix says what to do. ``Problem.file`` is
``model.source``: the file path for a model read from a file, ``None`` (shown as
``<model>``) for a model built in Python unless its ``source`` is set.

Only what genuinely needs the TOML text stays in :mod:`hybridform.model._reader`: unknown keys,
TOML types, missing keys, spellings that exist only in files (named shapes, sonar presets,
``rate = "continuous"``, θ omitted from an initial row) and the mapping of file rows onto
the spec (weights on pairs without a distance).
"""

from __future__ import annotations

import math

import numpy as np

from hybridform.errors import Problem
from hybridform.model import geometry
from hybridform.model._names import name_problem
from hybridform.model._rigidity import henneberg_certificate
from hybridform.model._validate import LIMITS, hint
from hybridform.model._validate import is_int as _is_int
from hybridform.model._validate import is_num as _is_num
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

__all__ = ["check", "check_parts", "CONTROL_MODES"]

#: Spellings of ``Team.control`` besides ``None`` (the law's default).
CONTROL_MODES = ("continuous", "sampled")


def _seq(v) -> bool:
    return isinstance(v, tuple | list)


class _Checker:
    def __init__(self, source: str | None):
        self.source = source
        self.problems: list[Problem] = []

    def add(self, field: str, message: str, fix: str = "") -> None:
        self.problems.append(Problem(field, message, fix, self.source))

    def number(self, v, field: str, *, positive=False, nonneg=False, integer=False,
               optional=False, limit: str | None = None) -> bool:
        """A finite number (integer if asked) with the given sign, within ``LIMITS[limit]``
        when a limit is named; True when it is one."""
        if v is None and optional:
            return True
        if integer:
            if not _is_int(v):
                self.add(field, f"expected an integer, got {_show(v)}", "give an integer")
                return False
            v = int(v)
        else:
            if not _is_num(v):
                self.add(field, f"expected a number, got {_show(v)}", "give a number")
                return False
            v = float(v)
            if not math.isfinite(v):
                self.add(field, f"{v!r} is not a finite number", "give a finite value")
                return False
        if positive and v <= 0:
            self.add(field, f"must be > 0, got {v!r}", "give a positive value")
            return False
        if nonneg and v < 0:
            self.add(field, f"must be ≥ 0, got {v!r}", "give a non-negative value")
            return False
        if limit is not None and LIMITS[limit].exceeded(v):
            self.add(field, LIMITS[limit].message(v, "the value"), f"give a {limit} within ±{LIMITS[limit].value:g}")
            return False
        return True

    def vector(self, v, field: str, length: int | None = None, *, what="number", limit: str | None = None) -> bool:
        """A sequence of finite numbers (of a given length); True when it is one."""
        if not _seq(v):
            self.add(field, f"expected a sequence of {what}s, got {_show(v)}", "give e.g. (0.0, 1.0)")
            return False
        if length is not None and len(v) != length:
            self.add(field, f"expected {length} {what}s, got {len(v)}: {_show(v)}", f"give exactly {length} values")
            return False
        ok = True
        for m, x in enumerate(v):
            ok = self.number(x, f"{field}[{m + 1}]", limit=limit) and ok
        return ok

    def choice(self, v, field: str, choices) -> bool:
        if v in choices:
            return True
        if isinstance(v, str):
            self.add(field, f"unknown value {_show(v)}", hint(v, choices))
        else:
            self.add(field, f"expected one of {', '.join(map(repr, choices))}, got {_show(v)}",
                     f"use one of {', '.join(map(repr, choices))}")
        return False

    def robot(self, x, field: str, n: int | None) -> bool:
        """A 0-based robot index, shown 1-based."""
        if not _is_int(x):
            self.add(field, f"expected a robot index (integer), got {_show(x)}", "robots are numbered 1..N")
            return False
        if n is not None and not 0 <= int(x) < n:
            self.add(field, f"robot {int(x) + 1} is out of range", f"robots are numbered 1..{n} (team.robots = {n})")
            return False
        return True


# ---------------------------------------------------------------------------------
def check(model: Model) -> list[Problem]:
    """Every problem of ``model``, in model-file order; empty when it is valid."""
    if not isinstance(model, Model):
        return [Problem("<model>", f"expected a hybridform.Model, got {type(model).__name__}",
                        "build one with hybridform.Model(...) or read one with hybridform.load")]
    if not isinstance(model.team, Team):
        # check_parts reads None as "not read", so a model without a team is said here.
        return [Problem("team", f"expected a hybridform.Team, got {type(model.team).__name__}",
                        "build it with hybridform.Team(...)", model.source)]
    return check_parts(name=model.name, team=model.team, formations=model.formations, goal=model.goal,
                       avoidance=model.avoidance, obstacles=model.obstacles, sensing=model.sensing,
                       switching=model.switching, simulation=model.simulation, certify=model.certify,
                       source=model.source)


def check_parts(*, name=None, team=None, formations=(), goal=None, avoidance=None, obstacles=(),
                sensing=None, switching=None, simulation=None, certify=None, robots=None,
                source: str | None = None, partial: bool = False) -> list[Problem]:
    """The rules of :func:`check` over the parts of a model; ``None`` parts are skipped.

    ``robots`` is N when ``team`` is missing but the count is known (the file reader's
    case), so robot indices are still checked. ``partial=True`` says that parts the reader
    could not build were left out (so an empty ``formations`` is not itself a problem).
    """
    c = _Checker(source)
    if name is not None and not isinstance(name, str):
        c.add("name", f"expected a string, got {_show(name)}", "give the model a name")
    elif name is not None and name_problem(name):
        c.add("name", name_problem(name), "give the model a short printable name, e.g. name = \"fig5\"")
    n = robots
    team_ok = False
    if team is not None:
        if isinstance(team, Team):
            n = team.robots if _is_int(team.robots) and team.robots > 0 else None
            team_ok = _team(c, team)
        else:
            c.add("team", f"expected a hybridform.Team, got {type(team).__name__}", "build it with hybridform.Team(...)")
    if not _seq(formations):
        c.add("formations", f"expected a tuple of Formation, got {_show(formations)}", "give formations=(Formation(...), ...)")
        formations = ()
    if not formations and not partial:
        c.add("formations", "no formation declared", "add at least one [formations.NAME] table")
    if LIMITS["formations"].exceeded(len(formations)):
        c.add("formations", LIMITS["formations"].message(len(formations), "the number of formations"),
              "keep the formations the team switches between")
        formations = ()
    seen = set()
    for f in formations:
        if not isinstance(f, Formation):
            c.add("formations", f"expected a hybridform.Formation, got {type(f).__name__}",
                  "build it with hybridform.Formation(...)")
            continue
        path = f"formations.{f.name}"
        if not isinstance(f.name, str) or not f.name:
            c.add(path, f"expected a non-empty string as the formation's name, got {_show(f.name)}",
                  "name the formation: [formations.triangle] in a file, Formation(\"triangle\", ...) in Python")
        elif name_problem(f.name):
            c.add(path, name_problem(f.name), "give the formation a short printable name, e.g. triangle")
        elif f.name in seen:
            c.add(path, "declared twice", "give each formation its own name")
        else:
            seen.add(f.name)
        _formation(c, f, path, n, team.initial if team_ok else None)
    if switching is not None:
        _typed(c, switching, Switching, "switching") and _switching(c, switching)
    if goal is not None:
        _typed(c, goal, Goal, "goal") and _goal(c, goal, formations, n)
    if avoidance is not None:
        _typed(c, avoidance, Avoidance, "avoidance") and _avoidance(c, avoidance)
    obstacles_ok = _seq(obstacles)
    if not obstacles_ok:
        c.add("obstacles", f"expected a tuple of Obstacle, got {_show(obstacles)}", "give obstacles=(Obstacle(...), ...)")
        obstacles = ()
    elif LIMITS["obstacles"].exceeded(len(obstacles)):
        c.add("obstacles", LIMITS["obstacles"].message(len(obstacles), "the number of obstacles"),
              "merge near obstacles into larger circles")
        obstacles, obstacles_ok = (), False
    for m, ob in enumerate(obstacles):
        path = f"obstacles[{m + 1}]"
        if _typed(c, ob, Obstacle, path):
            ok = c.vector(ob.center, f"{path}.center", 2, limit="coordinate")
            obstacles_ok = c.number(ob.radius, f"{path}.radius", positive=True) and ok and obstacles_ok
        else:
            obstacles_ok = False
    if sensing is not None:
        _typed(c, sensing, Sensing, "sensing") and _sensing(c, sensing)
    _scope_rules(c, switching, sensing, avoidance)
    if simulation is not None:
        _typed(c, simulation, Simulation, "simulation") and _simulation(c, simulation)
    if certify is not None:
        _typed(c, certify, CertifyOptions, "certify") and _certify(c, certify, n)
    if team_ok and obstacles_ok:
        _overlaps(c, team, obstacles)
    return c.problems


def _typed(c: _Checker, v, cls, field: str) -> bool:
    if isinstance(v, cls):
        return True
    c.add(field, f"expected a hybridform.{cls.__name__}, got {type(v).__name__}", f"build it with hybridform.{cls.__name__}(...)")
    return False


# -- team --------------------------------------------------------------------------
def _team(c: _Checker, t: Team) -> bool:
    """Team values; True when the initial state is sound enough for the overlap checks."""
    ok = c.number(t.robots, "team.robots", integer=True, positive=True)
    if ok and LIMITS["robots"].exceeded(t.robots):
        c.add("team.robots", LIMITS["robots"].message(int(t.robots), "robots ="),
              "model a representative sub-team, or split the team into several models")
        ok = False
    n = int(t.robots) if ok else None
    dyn_ok = _enum(c, t.dynamics, Dynamics, "team.dynamics")
    _enum(c, t.law, InputLaw, "team.law")
    c.number(t.offset, "team.offset", positive=True)
    if t.speed is None:
        if t.dynamics is Dynamics.UNICYCLE:
            c.add("team.speed", "None, but unicycles need a speed limit v0", "give speed > 0 [m/s]")
    else:
        c.number(t.speed, "team.speed", positive=True)
    c.number(t.heading_gain, "team.heading_gain", positive=True, limit="gain")
    radius_ok = c.number(t.radius, "team.radius", nonneg=True)  # 0: point robots (no body, no robot-robot collisions)
    c.number(t.paper_epsilon, "team.paper_epsilon", nonneg=True)
    if t.control is not None:
        c.choice(t.control, "team.control", CONTROL_MODES)
    if not _seq(t.names) or not all(isinstance(s, str) and s for s in t.names):
        c.add("team.names", f"expected a list of non-empty strings, got {_show(t.names)}", "give e.g. names = [\"a\", \"b\"]")
    elif t.names and n is not None and len(t.names) != n:
        c.add("team.names", f"{len(t.names)} names for {n} robots", f"give exactly {n} names")
    elif len(set(t.names)) != len(t.names):
        c.add("team.names", f"names repeat: {_show(t.names)}", "give each robot its own name")
    elif any(name_problem(s) for s in t.names):
        k, why = next((k, name_problem(s)) for k, s in enumerate(t.names) if name_problem(s))
        c.add(f"team.names[{k + 1}]", why, "give each robot a short printable name")
    if not _seq(t.initial):
        c.add("team.initial", f"expected a tuple of (x, y(, θ)) rows, got {_show(t.initial)}",
              "give one row per robot, e.g. tuple(map(tuple, array))")
        return False
    init_ok = True
    if n is not None and len(t.initial) != n:
        c.add("team.initial", f"{len(t.initial)} rows for {n} robots", f"give exactly one row per robot ({n} rows)")
        init_ok = False
    if dyn_ok:
        d = 3 if t.dynamics is Dynamics.UNICYCLE else 2
        for m, row in enumerate(t.initial):
            init_ok = c.vector(row, f"team.initial[{m + 1}]", d, limit="coordinate") and init_ok
    return ok and dyn_ok and init_ok and radius_ok


def _enum(c: _Checker, v, cls, field: str) -> bool:
    if isinstance(v, cls):
        return True
    values = [x.value for x in cls]
    if v in values:
        c.add(field, f"expected a hybridform.{cls.__name__}, got the string {v!r}",
              f"use hybridform.{cls.__name__}.{cls(v).name}")
    else:
        c.choice(v, field, values)
    return False


def _overlaps(c: _Checker, team: Team, obstacles) -> None:
    rad = float(team.radius)
    pos = np.array([row[:2] for row in team.initial], dtype=float).reshape(-1, 2)
    for m, ob in enumerate(obstacles):
        gaps = np.sqrt(np.sum((pos - np.asarray(ob.center, dtype=float)) ** 2, axis=1)) - ob.radius - rad
        for i in np.flatnonzero(gaps < 0):
            gap = float(gaps[i])
            c.add(f"team.initial[{i + 1}]",
                  f"robot {i + 1} at {tuple(team.initial[i][:2])} overlaps obstacle {m + 1} (center {ob.center}, "
                  f"radius {ob.radius}) by {-gap:.3g} m",
                  "move the robot or the obstacle")
    for i, k in _close_pairs(pos, 2 * rad):
        gap = float(np.linalg.norm(pos[i] - pos[k])) - 2 * rad
        if gap < 0:
            c.add(f"team.initial[{k + 1}]",
                  f"robots {i + 1} and {k + 1} overlap (centres {np.linalg.norm(pos[i] - pos[k]):.3g} m apart, "
                  f"bodies need {2 * rad:.3g} m)",
                  "move them apart or reduce team.radius")


def _close_pairs(pos: np.ndarray, r: float) -> list[tuple[int, int]]:
    """Pairs ``(i, k)``, ``i < k``, of points within ``r`` (a superset: the caller decides
    with its own exact test), in lexicographic order.

    All pairs for small teams; a KD-tree above 64 robots, so 1,000 robots cost
    milliseconds instead of the half million Python distance evaluations of the double loop.
    """
    n = len(pos)
    if n <= 64 or not np.all(np.isfinite(pos)):
        return [(i, k) for i in range(n) for k in range(i + 1, n)]
    from scipy.spatial import cKDTree

    # 1e-9 relative slack: the tree's distance and the caller's may round differently.
    return sorted(cKDTree(pos).query_pairs(r * (1.0 + 1e-9)))


# -- formations --------------------------------------------------------------------
def _formation(c: _Checker, f: Formation, path: str, n: int | None, initial=None) -> None:
    c.number(f.gain, f"{path}.gain", positive=True, limit="gain")
    c.number(f.cost_scale, f"{path}.cost_scale", positive=True)
    c.number(f.cost_offset, f"{path}.cost_offset")
    # Rows of pairs are `distances` in a file, or `edges` when the formation is given by a shape.
    rows = f"{path}.distances" if f.shape is None else f"{path}.edges"
    if not _seq(f.pairs):
        c.add(rows, f"expected a list of (i, k) pairs, got {_show(f.pairs)}", "give pairs=((0, 1), ...), 0-based")
        return
    if not f.pairs:
        c.add(f"{path}.distances", "empty", "list at least one pair [i, k, Δ]")
        return
    fast = _pairs_sound(f.pairs, n)
    good = list(range(len(f.pairs))) if fast else []  # indices m of pairs that are sound
    seen: dict[tuple[int, int], int] = {}
    for m, p in enumerate(() if fast else f.pairs):
        loc = f"{rows}[{m + 1}]"
        if not _seq(p) or len(p) != 2:
            c.add(loc, f"expected a pair (i, k), got {_show(p)}", "give each pair as (i, k) with 0-based robots")
            continue
        i_ok = c.robot(p[0], f"{loc}[1]", n)
        k_ok = c.robot(p[1], f"{loc}[2]", n)
        if not (i_ok and k_ok):
            continue
        i, k = int(p[0]), int(p[1])
        if i == k:
            c.add(loc, f"robot {i + 1} paired with itself", "a pair needs two different robots")
            continue
        key = (min(i, k), max(i, k))
        if key in seen:
            c.add(loc, f"pair ({key[0] + 1}, {key[1] + 1}) given twice (first at {rows}[{seen[key]}])",
                  "keep one entry per pair")
            continue
        seen[key] = m + 1
        if i > k:
            c.add(loc, f"pair ({i + 1}, {k + 1}) is not in increasing order", f"store it as ({k}, {i}): pairs are (i, k) with i < k")
            continue
        good.append(m)
    lengths_ok = True
    for what, vals in (("distances", f.distances), ("weights", f.weights)):
        if not _seq(vals):
            c.add(f"{path}.{what}", f"expected a sequence of numbers, got {_show(vals)}", f"give one {what[:-1]} per pair")
            lengths_ok = False
        elif len(vals) != len(f.pairs):
            c.add(f"{path}.{what}", f"{len(vals)} {what} for {len(f.pairs)} pairs",
                  f"give one {what[:-1]} per pair, in the order of the pairs")
            lengths_ok = False
    shape_ok = f.shape is not None and _shape(c, f, path, n)
    if f.edges is not None:
        _edge_rule(c, f, path, n, shape_ok and fast)
    values_ok = True
    # The per-pair loop only runs to name the problems; a sound formation skips it.
    for m in good if lengths_ok and not (fast and _values_sound(f)) else ():
        i, k = f.pairs[m]
        d, w = f.distances[m], f.weights[m]
        if f.shape is None:
            if not c.number(d, f"{path}.distances[{m + 1}][3]", limit="coordinate"):
                values_ok = False
            elif d <= 0:
                c.add(f"{path}.distances", f"pair ({i + 1}, {k + 1}) has distance {float(d)!r}",
                      "desired distances must be > 0 (robots have bodies)")
                values_ok = False
        if not _is_num(w) or not math.isfinite(w):
            c.add(f"{path}.weights", f"pair ({i + 1}, {k + 1}) has weight {_show(w)}", "weights τ must be finite and ≥ 0")
        elif w < 0:
            c.add(f"{path}.weights", f"pair ({i + 1}, {k + 1}) has weight {float(w)!r}", "weights τ must be ≥ 0")
    _pair_gains(c, f, path, n, {tuple(f.pairs[m]) for m in good})
    sound = lengths_ok and values_ok and len(good) == len(f.pairs) and n is not None
    if sound and f.shape is None and len(f.pairs) >= 3:
        _realisable(c, f, path, n, initial)


def _pairs_sound(pairs, n: int | None) -> bool:
    """Whether every pair is ``(i, k)`` of plain ints, ``0 ≤ i < k < n``, none twice.

    O(E) and vectorised: the per-pair checks of :func:`_formation` are only needed to
    name what is wrong, and cost ≈ 10 µs a pair (half a second for 1,000 robots' pairs).
    """
    if n is None or not all(type(p) is tuple and len(p) == 2 and type(p[0]) is int and type(p[1]) is int
                            for p in pairs):
        return False
    a = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    if not (np.all(a[:, 0] >= 0) and np.all(a[:, 0] < a[:, 1]) and np.all(a[:, 1] < n)):
        return False
    key = np.sort(a[:, 0] * n + a[:, 1])  # sorted keys, not np.unique: that imports numpy.ma (≈ 0.1 s) on first use
    return not bool(np.any(key[1:] == key[:-1]))


def _values_sound(f: Formation) -> bool:
    """Whether distances (when they are the formation's own) are finite and > 0 and the
    weights finite and ≥ 0, all plain numbers (vectorised, like :func:`_pairs_sound`)."""
    def plain(vals):
        return all(type(x) is float or type(x) is int for x in vals)

    if not plain(f.weights) or (f.shape is None and not plain(f.distances)):
        return False
    w = np.asarray(f.weights, dtype=float)
    if not (np.all(np.isfinite(w)) and np.all(w >= 0)):
        return False
    d = np.asarray(f.distances, dtype=float)
    return f.shape is not None or bool(np.all(np.isfinite(d)) and np.all(d > 0)
                                       and np.all(d <= LIMITS["coordinate"].value))


def _edge_rule(c: _Checker, f: Formation, path: str, n: int | None, compare: bool) -> None:
    """``Formation.edges``: a known rule, with a shape, K ≤ N − 1 (``knn``) or K rounds that
    fit (``rigid:K``), Delaunay only where it stays local and rigid, and (``compare``) the
    pairs exactly that rule's edges of the shape."""
    fix = ('use edges = "all", "delaunay", "rigid", "rigid:K" (K from 1 to 4) or "knn:K" with an integer '
           "K ≥ 1 (or list the pairs)")
    try:
        kind, kk = geometry.parse_edge_rule(f.edges)
    except ValueError as exc:
        c.add(f"{path}.edges", str(exc), fix)
        return
    if f.shape is None:
        c.add(f"{path}.edges", f"edges = {f.edges!r} is only used with `shape`",
              "give the formation a shape (a named shape or a list of [x, y]), or drop `edges`")
        return
    if kind == "knn" and n is not None and kk > n - 1:
        c.add(f"{path}.edges", f"{f.edges!r}: each robot has only {n - 1} other robots",
              f"use K ≤ {n - 1}, or edges = \"all\"")
        return
    if kind == "rigid" and n is not None and n >= 3 and kk * (2 * n - 3) > n * (n - 1) // 2:
        most = max(1, (n * (n - 1) // 2) // (2 * n - 3))
        c.add(f"{path}.edges", f"{f.edges!r}: {kk} edge-disjoint rigid sets of {2 * n - 3} pairs need more than "
              f"the {n * (n - 1) // 2} pairs {n} robots have", f'use "rigid:{most}" at most, or edges = "all"')
        return
    if not compare:
        return
    shape = np.asarray(f.shape, dtype=float)
    if kind == "delaunay":
        dropped, longest = geometry.delaunay_dropped(shape)
        if dropped:
            if not henneberg_certificate(shape, f.pairs, sin_tol=1e-9)[0]:
                c.add(f"{path}.edges", f'"delaunay" on this shape joins far robots: {dropped:,} triangulation edge(s) '
                      f"longer than {geometry.DELAUNAY_LOCAL:g}x the local spacing (up to {longest:.4g} m), and "
                      "without them the triangulation is not rigid (points that do not fill a patch: a circle, "
                      "a wedge, a hollow outline)",
                      'use edges = "rigid" (the shortest pairs that make the shape rigid) or "knn:K"')
                return
    want = geometry.shape_edges(shape, f.edges)
    have = np.array(f.pairs, dtype=np.int64).reshape(-1, 2)
    if want.shape != have.shape or not np.array_equal(want, have):
        c.add(f"{path}.edges", f"the {len(have)} pairs are not the {len(want)} {f.edges!r} edges of the shape",
              f"build them with hybridform.model.geometry.shape_edges(shape, {f.edges!r}), or set edges=None")


def _shape(c: _Checker, f: Formation, path: str, n: int | None) -> bool:
    s = f.shape
    if not _seq(s):
        c.add(f"{path}.shape", f"expected a list of [x, y], got {_show(s)}", "give one (x, y) per robot")
        return False
    if n is not None and len(s) != n:
        c.add(f"{path}.shape", f"{len(s)} points for {n} robots", f"give one [x, y] per robot ({n})")
        return False
    ok = True
    for m, pt in enumerate(s):
        ok = c.vector(pt, f"{path}.shape[{m + 1}]", 2, limit="coordinate") and ok
    if not ok:
        return False
    # Any two robots on one point, constrained or not: their bodies would overlap in
    # formation, and a sparse edge rule could otherwise hide the pair.
    pts = np.asarray(s, dtype=float).reshape(-1, 2)
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    same = np.all(pts[order[1:]] == pts[order[:-1]], axis=1)
    first = {}
    for j in np.flatnonzero(same):
        a, b = int(order[j]), int(order[j + 1])
        first.setdefault(a, a)
        first[b] = first[a]
    for b in sorted(first):
        a = first[b]
        if a != b:
            i, k = min(a, b), max(a, b)
            c.add(f"{path}.shape", f"robots {i + 1} and {k + 1} share the point {tuple(s[i])}",
                  "give every robot its own point")
            ok = False
    return ok


def _pair_gains(c: _Checker, f: Formation, path: str, n: int | None, pairs) -> None:
    if not _seq(f.pair_gains):
        c.add(f"{path}.pair_gains", f"expected a list of (i, k, γ_ik), got {_show(f.pair_gains)}",
              "give pair_gains=((i, k, γ), ...), 0-based")
        return
    seen = set()
    for m, row in enumerate(f.pair_gains):
        loc = f"{path}.pair_gains[{m + 1}]"
        if not _seq(row) or len(row) != 3:
            c.add(loc, f"expected [i, k, γ_ik], got {_show(row)}", "robot i's gain on neighbour k, 1-based")
            continue
        i_ok = c.robot(row[0], loc + "[1]", n)
        k_ok = c.robot(row[1], loc + "[2]", n)
        g_ok = c.number(row[2], loc + "[3]", limit="gain")
        if not (i_ok and k_ok and g_ok):
            continue
        i, k, g = int(row[0]), int(row[1]), float(row[2])
        if i == k:
            c.add(loc, f"robot {i + 1} given a gain on itself", "γ_ik needs two different robots")
        elif (i, k) in seen:
            c.add(loc, f"directed gain ({i + 1}, {k + 1}) given twice", "keep one entry per directed pair")
        elif (min(i, k), max(i, k)) not in pairs:
            c.add(loc, f"robots {i + 1} and {k + 1} are not a constrained pair of this formation",
                  "give gains only on pairs with a desired distance")
        elif g < 0:
            c.add(loc, f"gain {g!r} is negative", "directed gains must be ≥ 0")
        else:
            seen.add((i, k))


def _realisable(c: _Checker, f: Formation, path: str, n: int, initial=None) -> None:
    """Every distance set realisable in the plane (naming the robots); ``initial`` (the
    team's start rows) guides the placement, as in the summary (so the result is cached)."""
    pairs = [(int(i), int(k)) for i, k in f.pairs]
    dists = [float(d) for d in f.distances]
    init = None if initial is None else [row[:2] for row in initial]
    real = geometry.realise(n, pairs, dists, initial=init)

    def d(a, b):
        return f"{dists[pairs.index((a, b))]:g}"

    for a, b, cc in real.bad_triangles:
        c.add(f"{path}.distances",
              f"robots {a + 1}, {b + 1}, {cc + 1} cannot form a triangle with sides "
              f"{d(a, b)}, {d(a, cc)}, {d(b, cc)} (triangle inequality)",
              "make the longest side at most the sum of the other two")
    if not real.bad_triangles and not real.realisable:
        how = real.method
        c.add(f"{path}.distances",
              f"the distance set cannot be realised in the plane ({how}: best relative "
              f"squared-distance error {real.residual:.2e} > {geometry.REALISE_RTOL:g})",
              "check the distances; for 4 or more robots all given pairwise, they must come from planar points")


# -- the other tables --------------------------------------------------------------
def _switching(c: _Checker, s: Switching) -> None:
    c.number(s.hysteresis, "switching.hysteresis", nonneg=True)
    c.number(s.min_dwell, "switching.min_dwell", nonneg=True)
    c.number(s.chatter_window, "switching.chatter_window", positive=True)
    if c.number(s.chatter_count, "switching.chatter_count", integer=True) and s.chatter_count < 2:
        c.add("switching.chatter_count", f"must be ≥ 2, got {int(s.chatter_count)}", "a burst needs at least 2 switches")
    if not isinstance(s.sliding, Sliding):
        c.add("switching.sliding", f"expected a Sliding, got {s.sliding!r}", 'use "stop" or "filippov"')
    elif s.sliding is Sliding.FILIPPOV and (s.hysteresis != 0 or s.min_dwell != 0):
        c.add("switching.sliding", f'"filippov" with hysteresis = {s.hysteresis!r}, min_dwell = {s.min_dwell!r}',
              'Filippov sliding follows the cost ties themselves: set hysteresis = 0 and min_dwell = 0, '
              'or keep sliding = "stop"')


def _scope_rules(c: _Checker, sw, sensing, avoidance) -> None:
    """What robot scope and continuous range sensing do not combine with."""
    if isinstance(sw, Switching):
        if not isinstance(sw.scope, Scope):
            c.add("switching.scope", f"expected a Scope, got {sw.scope!r}", 'use "team" or "robot"')
        if not isinstance(sw.local_cost, LocalCost):
            c.add("switching.local_cost", f"expected a LocalCost, got {sw.local_cost!r}", 'use "incident" or "sensed"')
        if sw.scope is Scope.ROBOT:
            if sw.sliding is Sliding.FILIPPOV:
                c.add("switching.sliding", '"filippov" with scope = "robot"',
                      'per-robot Filippov sliding is not supported (robot scope has no sliding mode): keep '
                      'sliding = "stop" (chattering stops the run), add hysteresis or min_dwell (both act per '
                      'robot), or use scope = "team" for Filippov sliding')
    if isinstance(sensing, Sensing) and sensing.rate is not None:
        if sensing.rate == "continuous":
            if avoidance is not None:
                c.add("sensing.rate", '"continuous" with an [avoidance] sonar ring',
                      "located range events are not supported together with sonar: give sensing.rate in Hz "
                      "(or leave it out to sample the range with the sonar)")
        elif _is_num(sensing.rate):
            if isinstance(avoidance, Avoidance) and _is_num(avoidance.rate) and sensing.rate != avoidance.rate:
                c.add("sensing.rate", f"{sensing.rate!r} Hz with the sonar sampled at {avoidance.rate!r} Hz",
                      "one sampling clock serves both: leave sensing.rate out or make it equal to avoidance.rate")
        else:
            c.add("sensing.rate", f"expected a rate in Hz or \"continuous\", got {sensing.rate!r}",
                  'give e.g. rate = 20.0 or rate = "continuous"')


def _goal(c: _Checker, g: Goal, formations, n: int | None) -> None:
    c.vector(g.position, "goal.position", 2, limit="coordinate")
    c.number(g.gain, "goal.gain", positive=True, limit="gain")
    c.number(g.stop_radius, "goal.stop_radius", positive=True)
    c.number(g.smoothing, "goal.smoothing", nonneg=True)
    if not isinstance(g.target, GoalTarget):
        c.add("goal.target", f"expected a GoalTarget, got {g.target!r}",
              'use GoalTarget("each"), GoalTarget("centroid") or GoalTarget("slots")')
        return
    if g.target is not GoalTarget.SLOTS or n is None:
        return
    for f in formations:
        if not isinstance(f, Formation) or not isinstance(f.name, str):
            continue
        try:
            shape = geometry.target_shape(f, n)
        except (TypeError, ValueError, IndexError):  # the formation's own problems are reported there
            continue
        if shape is None:
            why = (f"its shape has {len(f.shape)} points for {n} robots" if f.shape is not None else
                   f"it gives {len(set(f.pairs))} of the {n * (n - 1) // 2} pair distances, which do not fix a shape")
            c.add("goal.target", f'"slots" needs a target shape of every formation; formations.{f.name} has none '
                  f"({why})", f"give formations.{f.name} a `shape` (or every pair's distance), or use "
                  'target = "centroid"')


def _avoidance(c: _Checker, a: Avoidance) -> None:
    c.number(a.gain, "avoidance.gain", positive=True, limit="gain")
    c.number(a.safety_distance, "avoidance.safety_distance", positive=True)
    c.number(a.rate, "avoidance.rate", positive=True, optional=True)
    if _seq(a.angles) and not a.angles:
        c.add("avoidance.angles", "empty", "give at least one beam angle")
    elif _seq(a.angles) and LIMITS["sensors"].exceeded(len(a.angles)):
        c.add("avoidance.angles", LIMITS["sensors"].message(len(a.angles), "the number of beams"),
              "give at most 360 beam angles")
    else:
        c.vector(a.angles, "avoidance.angles")


def _sensing(c: _Checker, s: Sensing) -> None:
    ok = c.number(s.range, "sensing.range", positive=True)
    ok = c.number(s.band, "sensing.band", positive=True) and ok
    if ok and s.band >= s.range:
        c.add("sensing.band", f"band {float(s.band)!r} is not below the range {float(s.range)!r}",
              "the band [δ − band, δ] must lie inside (0, δ]")


def _simulation(c: _Checker, s: Simulation) -> None:
    c.number(s.t_final, "simulation.t_final", positive=True)
    if c.number(s.rtol, "simulation.rtol", positive=True) and not 1e-15 <= s.rtol <= 0.1:
        c.add("simulation.rtol", f"must lie in [1e-15, 0.1], got {float(s.rtol)!r}",
              "use e.g. rtol = 1e-12 (the default) or 1e-6 for a quick look")
    c.number(s.atol, "simulation.atol", positive=True)
    c.number(s.max_steps, "simulation.max_steps", integer=True, positive=True)
    c.number(s.max_events, "simulation.max_events", integer=True, positive=True)


def _certify(c: _Checker, o: CertifyOptions, n: int | None) -> None:
    b = o.gain_bounds
    low = None
    if c.vector(b, "certify.gain_bounds", 2):
        if not 0 <= b[0] < b[1]:
            c.add("certify.gain_bounds", f"expected [low, high] with 0 ≤ low < high, got {[float(x) for x in b]}",
                  "e.g. gain_bounds = [0.05, 1.0]")
        else:
            low = float(b[0])
    v = o.robot_gain_max
    if v is None or not c.vector(v, "certify.robot_gain_max", n, what="bound") or low is None:
        return
    below = [m + 1 for m, x in enumerate(v) if x <= low]
    if below:
        c.add("certify.robot_gain_max", f"robot(s) {below} have an upper gain bound at or below the lower bound "
              f"{low:g}", "give every robot a bound above gain_bounds[0]")
