"""Robustness studies: the ``[sweep]`` table, its checks, and the model of run i.

Contract
--------
A study names what varies, by field path of the model file, and how many runs it makes.
It is read from a ``[sweep]`` table — in the model file itself or in a separate TOML file
(``--study FILE``) — and checked completely before any work starts: every problem is a
:class:`~hybridform.errors.Problem` naming the file, the field, the value and the fix
(raised together as a :class:`~hybridform.errors.ModelError`).

::

    [sweep]
    seed = 1                 # study seed (default 0)
    runs = 20                # random runs per grid cell (default 1 with a grid, else required)
    sampler = "random"       # or "sobol", "lhs": quantiles of the random parts (scipy.stats.qmc)
    jitter = { position = 0.05, heading = 0.05 }   # team.initial: N(0, σ²) per coordinate [m], [rad]

    [[sweep.vary]]           # a grid: values = [...] or linspace = [a, b, n]
    field = "formations.triangle.gain"
    linspace = [0.05, 0.3, 6]

    [[sweep.vary]]           # a random part: uniform / normal / log_uniform
    field = "obstacles[5].center"
    normal = [0.0, 0.1]      # [mean, sd]: scalars or vectors of the field's length
    mode = "shift"           # "absolute" (default), "shift" (base + draw) or "scale" (base × draw)

Run ``i`` (0-based) lies in grid cell ``i mod cells`` (cells in C order of the declared
grids) and draws only from ``numpy.random.SeedSequence([seed, i])`` (its seed is the
``seed`` column) — or, with ``sampler = "sobol"``, from point ``i`` of the scrambled
Sobol' sequence of the study seed — so the first rows of a longer study are the rows of a
shorter one, whichever worker runs them. ``sampler = "lhs"`` stratifies over all the
study's runs: its run ``i`` depends on (seed, i, number of runs).

Without a ``[sweep]`` table the study is the default :class:`~hybridform.simulation.Perturbation`
(``perturbation = "default"``): initial positions ± N(0, 0.05² m²), every behaviour gain
× U(0.8, 1.2), seeded per run as above.

A run's model is the model file's table with the drawn values written in, read again by
the same reader and rules as the file (so a perturbed model that breaks a rule is an
``error`` row naming the rule, never a crash), and its structure
(:func:`~hybridform.simulation._dynamics.structure`, what the compiled library depends on)
must equal the model's: a study never needs a second library. Grid values and the bounds
of each random part are checked this way before work starts.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from hybridform.errors import ModelError, Problem
from hybridform.model import _reader as reader
from hybridform.model.spec import Model
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation._ensemble import Perturbation, perturb

__all__ = ["Study", "Varied", "RunSpec", "read_study", "default_study", "study_toml"]

GRID_KINDS = ("values", "linspace")
RANDOM_KINDS = ("uniform", "normal", "log_uniform")
SAMPLERS = ("random", "sobol", "lhs")
MODES = ("absolute", "shift", "scale")
_SWEEP_KEYS = ("seed", "runs", "sampler", "jitter", "vary", "perturbation")
_VARY_KEYS = ("field", "mode", *GRID_KINDS, *RANDOM_KINDS)
_JITTER_KEYS = ("position", "heading")
# integers that count things: a new value is a new model structure, never a run-time number
_COUNTS = ("robots", "sensors", "chatter_count", "max_steps", "max_events")
_PAIR_TABLES = ("distances", "weights", "pair_gains", "edges")
# Bounds, checked before anything is allocated: each grid value is checked by reading a model
# (≈ 1 ms), a study's chunks are listed in memory, an LHS design holds runs × dimensions numbers.
MAX_AXIS = 1_000           # values of one grid axis (each checked by reading a model: ≈ 2.5 s)
MAX_CELLS = 1_000_000      # grid cells (the product of the axes)
MAX_RUNS = 10_000_000      # runs of one study (cells × runs): ≈ 1 day at 100 runs/s
MAX_LHS = 20_000_000       # runs × random dimensions of an LHS design (160 MB of float64)


@dataclass(frozen=True)
class Varied:
    """One varied field: ``path`` as written, ``steps`` the resolved keys and 0-based
    indices, ``kind`` (grid: values/linspace; random: uniform/normal/log_uniform),
    ``points`` the grid values or ``(a, b)`` of the distribution (each a float, or a tuple
    for a vector field of ``width`` entries), ``mode`` how a draw meets the ``base`` value."""

    path: str
    steps: tuple
    kind: str
    points: tuple
    mode: str
    width: int  # 0: a number; else the length of the vector
    base: object
    where: str = ""  # the entry in the study, e.g. sweep.vary[2]

    @property
    def columns(self) -> tuple[str, ...]:
        """Dataset column names (1-based component index for vectors)."""
        return (self.path,) if self.width == 0 else tuple(f"{self.path}[{c + 1}]" for c in range(self.width))

    @property
    def dims(self) -> int:
        return max(1, self.width)


@dataclass(frozen=True)
class RunSpec:
    """Run ``run_id`` of a study: its seed, grid cell, the varied values by column, and its
    model (or ``error``: why it could not be built)."""

    run_id: int
    seed: int
    cell: int
    params: dict
    model: Model | None
    error: str = ""


@dataclass(frozen=True)
class Study:
    """A checked study (module docstring). ``raw`` is the model file's table, ``base`` the
    model read from it; ``source`` names the study's file in messages."""

    base: Model
    raw: dict = field(repr=False, compare=False)
    source: str = "<study>"
    seed: int = 0
    runs: int = 1
    sampler: str = "random"
    grid: tuple[Varied, ...] = ()
    random: tuple[Varied, ...] = ()
    jitter: tuple[float, float] = (0.0, 0.0)
    default: bool = False

    @property
    def cells(self) -> int:
        return int(np.prod([len(v.points) for v in self.grid])) if self.grid else 1

    @property
    def total(self) -> int:
        return self.cells * self.runs

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return tuple(len(v.points) for v in self.grid)

    @property
    def columns(self) -> tuple[str, ...]:
        """Varied-parameter columns, in declaration order (grid, random, initial jitter)."""
        cols = [c for v in (*self.grid, *self.random) for c in v.columns]
        if self.default:
            b = self.base
            cols += [f"formations.{f.name}.gain" for f in b.formations]
            cols += ["goal.gain"] if b.goal is not None else []
            cols += ["avoidance.gain"] if b.avoidance is not None else []
            cols += ["team.heading_gain"] if b.team.dynamics.value == "unicycle" else []
        if self.default or any(self.jitter):
            w = len(self.base.team.initial[0]) if self.base.team.initial else 2
            cols += [f"team.initial[{i + 1}][{c + 1}]" for i in range(self.base.team.robots) for c in range(w)]
        return tuple(cols)

    def definition(self) -> dict:
        """The study as plain data (what ``study.toml`` holds; its digest identifies the study)."""
        d: dict = {"seed": self.seed, "runs": self.runs, "sampler": self.sampler}
        if self.default:
            d["perturbation"] = "default"
        if any(self.jitter):
            d["jitter"] = {"position": self.jitter[0], "heading": self.jitter[1]}
        vary = []
        for v in (*self.grid, *self.random):
            e: dict = {"field": v.path}
            if v.kind in GRID_KINDS:  # a linspace is written out as its values
                e["values"] = [list(p) if isinstance(p, tuple) else p for p in v.points]
            else:
                e[v.kind] = [list(p) if isinstance(p, tuple) else p for p in v.points]
            if v.mode != "absolute":
                e["mode"] = v.mode
            vary.append(e)
        if vary:
            d["vary"] = vary
        return d

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.definition(), sort_keys=True).encode()).hexdigest()

    def cell_values(self, cell: int) -> dict:
        """The grid values of ``cell`` by column."""
        out = {}
        if not self.grid:
            return out
        idx = np.unravel_index(cell, self.grid_shape)
        for v, k in zip(self.grid, idx):
            out.update(_as_columns(v, v.points[int(k)]))
        return out

    def run(self, run_id: int) -> RunSpec:
        """Run ``run_id``'s seed, values and model (``model`` None and ``error`` set when the
        drawn values break a model rule or change the structure)."""
        if not 0 <= run_id < self.total:
            raise IndexError(f"run {run_id} is not in this study (runs 0..{self.total - 1})")
        seed = run_seed(self.seed, run_id)
        cell = run_id % self.cells
        if self.default:
            return self._default_run(run_id, seed, cell)
        u = self._quantiles(run_id, seed)
        raw = copy.deepcopy(self.raw)
        raw.pop("sweep", None)
        params = {}
        gidx = np.unravel_index(cell, self.grid_shape) if self.grid else ()
        for v, k in zip(self.grid, gidx):
            val = _apply(v, v.points[int(k)])
            _set(raw, v.steps, val)
            params.update(_as_columns(v, val))
        pos = 0
        for v in self.random:
            draw = _transform(v, u[pos:pos + v.dims])
            pos += v.dims
            val = _apply(v, draw)
            _set(raw, v.steps, val)
            params.update(_as_columns(v, val))
        if any(self.jitter):
            rows = [list(map(float, r)) for r in raw["team"]["initial"]]
            z = _normal(u[pos:])
            n = 0
            for i, r in enumerate(rows):
                for c in range(len(r)):
                    sd = self.jitter[0] if c < 2 else self.jitter[1]
                    r[c] = r[c] + sd * float(z[n])
                    n += 1
                    params[f"team.initial[{i + 1}][{c + 1}]"] = r[c]
            raw["team"]["initial"] = rows
        try:
            model = reader.from_dict(raw, source=self.base.source)
        except ModelError as exc:
            return RunSpec(run_id, seed, cell, params, None, "; ".join(str(p) for p in exc.problems))
        if dynamics.structure(model) != dynamics.structure(self.base):
            return RunSpec(run_id, seed, cell, params, None,
                           "the drawn values change the model's structure (a second compiled library)")
        return RunSpec(run_id, seed, cell, params, model)

    def _default_run(self, run_id: int, seed: int, cell: int) -> RunSpec:
        m = perturb(self.base, seed, Perturbation())
        params = {f"formations.{f.name}.gain": f.gain for f in m.formations}
        if m.goal is not None:
            params["goal.gain"] = m.goal.gain
        if m.avoidance is not None:
            params["avoidance.gain"] = m.avoidance.gain
        if m.team.dynamics.value == "unicycle":
            params["team.heading_gain"] = m.team.heading_gain
        for i, r in enumerate(m.team.initial):
            for c, x in enumerate(r):
                params[f"team.initial[{i + 1}][{c + 1}]"] = float(x)
        return RunSpec(run_id, seed, cell, params, m)

    def _dims(self) -> int:
        d = sum(v.dims for v in self.random)
        if any(self.jitter):
            d += sum(len(r) for r in self.raw["team"]["initial"])
        return d

    def _quantiles(self, run_id: int, seed: int) -> np.ndarray:
        d = self._dims()
        if d == 0:
            return np.zeros(0)
        if self.sampler == "random":
            return np.random.default_rng(seed).random(d)
        if self.sampler == "sobol":
            return _sobol_point(d, self.seed, run_id)
        return _lhs_design(d, self.seed, self.total)[run_id].copy()


def run_seed(study_seed: int, run_id: int) -> int:
    """The seed of run ``run_id`` (a non-negative 63-bit integer), from (study seed, run) only."""
    a, b = np.random.SeedSequence([int(study_seed), int(run_id)]).generate_state(2, np.uint32)
    return int(((int(a) << 32) | int(b)) & ((1 << 63) - 1))


SOBOL_BLOCK = 1024  # Sobol' points computed (and cached, read-only) together


@lru_cache(maxsize=64)
def _sobol_block(d: int, seed: int, block: int) -> np.ndarray:
    """Points ``block·SOBOL_BLOCK ..`` of the scrambled Sobol' sequence of ``seed``: a fresh
    engine per call (a ``qmc.Sobol`` engine is stateful and must never be shared between
    threads), its result immutable — so the cache is safe to read from any thread."""
    import warnings

    from scipy.stats import qmc

    eng = qmc.Sobol(d, scramble=True, seed=seed)
    if block:  # scipy cannot fast-forward by 0
        eng.fast_forward(block * SOBOL_BLOCK)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # balance warnings concern prefixes of 2^m points
        pts = eng.random(SOBOL_BLOCK)
    pts.setflags(write=False)
    return pts


def _sobol_point(d: int, seed: int, i: int) -> np.ndarray:
    """Point ``i`` of the scrambled Sobol' sequence of ``seed`` (a pure function of its arguments)."""
    return _sobol_block(d, seed, i // SOBOL_BLOCK)[i % SOBOL_BLOCK].copy()


@lru_cache(maxsize=4)
def _lhs_design(d: int, seed: int, n: int) -> np.ndarray:
    """The study's Latin hypercube: a pure function of (d, seed, n), computed by a fresh engine,
    returned read-only (shared by every thread that reads the cache)."""
    from scipy.stats import qmc

    design = qmc.LatinHypercube(d, seed=seed).random(n)
    design.setflags(write=False)
    return design


def _normal(u: np.ndarray) -> np.ndarray:
    from scipy.special import ndtri

    return ndtri(np.clip(u, 1e-15, 1 - 1e-15))


def _transform(v: Varied, u: np.ndarray):
    a = np.asarray(v.points[0], dtype=float)
    b = np.asarray(v.points[1], dtype=float)
    if v.kind == "uniform":
        x = a + u * (b - a)
    elif v.kind == "log_uniform":
        x = np.exp(np.log(a) + u * (np.log(b) - np.log(a)))
    else:
        x = a + b * _normal(u)
    return float(x[0]) if v.width == 0 else tuple(float(c) for c in np.broadcast_to(x, (v.width,)))


def _apply(v: Varied, draw):
    if v.mode == "absolute":
        return draw
    base = np.asarray(v.base, dtype=float)
    x = base + np.asarray(draw) if v.mode == "shift" else base * np.asarray(draw)
    return float(x) if v.width == 0 else tuple(float(c) for c in x)


def _as_columns(v: Varied, val) -> dict:
    if v.width == 0:
        return {v.path: float(val)}
    return dict(zip(v.columns, (float(c) for c in val)))


def _set(raw: dict, steps: tuple, val) -> None:
    node = raw
    for s in steps[:-1]:
        node = node[s]
    node[steps[-1]] = list(val) if isinstance(val, tuple) else val


# ---------------------------------------------------------------------------------------
# reading


_TOKEN = re.compile(r'\.?(?:"([^"]*)"|([^.\[\]"]+))|\[(\d+)\]')


def _parse_path(path: str) -> list | None:
    out, pos = [], 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if not m or m.end() == pos or (pos == 0 and path.startswith(".")):
            return None
        out.append(int(m.group(3)) if m.group(3) is not None else (m.group(1) if m.group(1) is not None
                                                                      else m.group(2).strip()))
        pos = m.end()
    return out or None


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _show(v) -> str:
    return reader._show(v)


class _Checker:
    def __init__(self, source: str):
        self.source = source
        self.problems: list[Problem] = []

    def add(self, fld: str, message: str, fix: str = "") -> None:
        self.problems.append(Problem(fld, message, fix, self.source))

    def keys(self, table: dict, allowed, where: str) -> None:
        for k in table:
            if k not in allowed:
                close = difflib.get_close_matches(k, allowed, n=1)
                fix = f"did you mean '{close[0]}'?" if close else f"allowed keys: {', '.join(allowed)}"
                self.add(f"{where}.{k}", "unknown key", fix)


def _resolve(ck: _Checker, raw: dict, path: str, where: str):
    """Steps (keys, 0-based indices) and the current value of ``path`` in the model table."""
    parts = _parse_path(path) if isinstance(path, str) else None
    if not parts or not isinstance(parts[0], str):
        ck.add(f"{where}.field", f"{_show(path)} is not a field path",
               'write it as in the model file, e.g. "formations.triangle.gain" or "obstacles[3].center"')
        return None
    if parts[0] == "sweep":
        ck.add(f"{where}.field", f"{_show(path)}: the study cannot vary itself", "name a field of the model")
        return None
    node, steps, seen = raw, [], ""
    for p in parts:
        if isinstance(p, int):
            if not isinstance(node, list):
                ck.add(f"{where}.field", f"{path}: {seen or 'the model'} is not a list, it has no entry [{p}]",
                       f"drop the index after {seen}")
                return None
            if not 1 <= p <= len(node):
                ck.add(f"{where}.field", f"{path}: index [{p}] out of range ({seen} has {len(node)} entries, "
                       f"numbered from 1)", f"use an index in 1..{len(node)}")
                return None
            steps.append(p - 1)
            node = node[p - 1]
            seen += f"[{p}]"
        else:
            if not isinstance(node, dict):
                ck.add(f"{where}.field", f"{path}: {seen} is a value, not a table", f"stop the path at {seen}")
                return None
            if p not in node:
                close = difflib.get_close_matches(p, list(node), n=1)
                has = ", ".join(map(str, node)) if node else "nothing"
                fix = (f"did you mean '{close[0]}'?" if close else
                       f"{seen or 'the model'} has {has}; a field the model file does not set has no reference "
                       "value: write it into the model file first")
                ck.add(f"{where}.field", f"{path}: no field '{p}' in {seen or 'the model file'}", fix)
                return None
            steps.append(p)
            node = node[p]
            seen += ("." if seen else "") + p
    last_name = next((p for p in reversed(parts) if isinstance(p, str)), "")
    if last_name in _COUNTS:
        ck.add(f"{where}.field", f"{path} = {_show(node)} is a count: another value is another model structure",
               "make one model file per value instead of sweeping it")
        return None
    if parts == ["team", "initial"]:
        ck.add(f"{where}.field", "team.initial: the initial state is varied by jitter, not as one field",
               "use [sweep] jitter = { position = 0.05, heading = 0.05 }, or vary one robot's row, "
               "e.g. team.initial[1]")
        return None
    if last_name in _PAIR_TABLES and isinstance(parts[-1], int) and len(parts) >= 2 and isinstance(parts[-2], int) \
            and parts[-1] <= 2:
        ck.add(f"{where}.field", f"{path} is a robot number, not a parameter", "vary the distance or gain column (3)")
        return None
    if _is_num(node):
        return tuple(steps), node, 0
    if isinstance(node, list) and node and all(_is_num(x) for x in node):
        return tuple(steps), tuple(node), len(node)
    ck.add(f"{where}.field", f"{path} = {_show(node)} is not numeric (a number or a list of numbers)",
           "vary a numeric field, e.g. formations.<name>.gain or goal.position")
    return None


def _shaped(x, width: int):
    """``x`` as a float (width 0) or a tuple of ``width`` floats (a scalar broadcasts), or None."""
    if width == 0:
        return float(x) if _is_num(x) else None
    if _is_num(x):
        return (float(x),) * width
    if isinstance(x, list) and len(x) == width and all(_is_num(c) for c in x):
        return tuple(float(c) for c in x)
    return None


def _read_vary(ck: _Checker, raw: dict, e, where: str) -> Varied | None:
    if not isinstance(e, dict):
        ck.add(where, f"expected a table, got {_show(e)}", 'write [[sweep.vary]] field = "..." values = [...]')
        return None
    ck.keys(e, _VARY_KEYS, where)
    if "field" not in e:
        ck.add(f"{where}.field", "missing", 'add field = "formations.<name>.gain" (a path of the model file)')
        return None
    got = _resolve(ck, raw, e["field"], where)
    if got is None:
        return None
    steps, base, width = got
    path = e["field"]
    kinds = [k for k in (*GRID_KINDS, *RANDOM_KINDS) if k in e]
    if len(kinds) != 1:
        ck.add(where, f"{path}: {'no' if not kinds else 'more than one'} way to vary it"
               + (f" ({', '.join(kinds)})" if kinds else ""),
               "give exactly one of values = [...], linspace = [a, b, n], uniform = [low, high], "
               "normal = [mean, sd], log_uniform = [low, high]")
        return None
    kind = kinds[0]
    val = e[kind]
    fld = f"{where}.{kind}"
    mode = e.get("mode", "absolute")
    if mode not in MODES:
        ck.add(f"{where}.mode", f"{_show(mode)} is not a mode", f"use one of {', '.join(MODES)}")
        return None
    shape_word = "a number" if width == 0 else f"a list of {width} numbers (or one number for all)"
    if kind == "values":
        if not isinstance(val, list) or not val:
            ck.add(fld, f"{path}: {_show(val)} is not a non-empty list", "write values = [v1, v2, ...]")
            return None
        if len(val) > MAX_AXIS:
            ck.add(fld, f"{path}: {len(val)} values; at most {MAX_AXIS} per grid axis",
                   "list fewer values, or vary it at random (uniform = [a, b]) with runs = N")
            return None
        pts = [_shaped(x, width) for x in val]
        bad = [x for x, p in zip(val, pts) if p is None]
        if bad:
            ck.add(fld, f"{path}: {_show(bad[0])} is not {shape_word}", f"each value must be {shape_word}")
            return None
        if len(set(pts)) != len(pts):
            ck.add(fld, f"{path}: repeated value in {_show(val)}", "list each grid value once")
            return None
        points = tuple(pts)
    elif kind == "linspace":
        if width:
            ck.add(fld, f"{path} is a vector of {width}: linspace spans one number",
                   "list the vectors with values = [[...], [...]] or vary one component, e.g. " + f"{path}[1]")
            return None
        if not (isinstance(val, list) and len(val) == 3 and all(_is_num(x) for x in val)
                and isinstance(val[2], int) and not isinstance(val[2], bool)):
            ck.add(fld, f"{path}: {_show(val)} is not [a, b, n] with numbers a, b and an integer n",
                   "write linspace = [0.05, 0.3, 6]")
            return None
        a, b, n = val
        if n > MAX_AXIS:
            ck.add(fld, f"{path}: {n} points; at most {MAX_AXIS} per grid axis",
                   "use fewer points, or vary it at random (uniform = [a, b]) with runs = N")
            return None
        if n < 2:
            ck.add(fld, f"{path}: {n} points", "give n ≥ 2 (or a single value with values = [v])")
            return None
        if not a < b:
            ck.add(fld, f"{path}: {'empty' if a == b else 'reversed'} range [{a}, {b}]",
                   "give a < b" + (f", e.g. linspace = [{b}, {a}, {n}]" if a > b else ""))
            return None
        points = tuple(float(x) for x in np.linspace(a, b, n))
    else:
        if not (isinstance(val, list) and len(val) == 2):
            names = "[mean, sd]" if kind == "normal" else "[low, high]"
            ck.add(fld, f"{path}: {_show(val)} is not {names}", f"write {kind} = {names}")
            return None
        p, q = _shaped(val[0], width), _shaped(val[1], width)
        if p is None or q is None:
            ck.add(fld, f"{path}: {_show(val)}: each bound must be {shape_word}", f"give two of {shape_word}")
            return None
        pa, qa = np.atleast_1d(p), np.atleast_1d(q)
        if kind == "normal":
            if not np.all(qa > 0):
                ck.add(fld, f"{path}: standard deviation {_show(val[1])} is not positive", "give sd > 0")
                return None
        else:
            if not np.all(pa < qa):
                word = "empty" if np.any(pa == qa) else "reversed"
                ck.add(fld, f"{path}: {word} range {_show(val)}", "give low < high")
                return None
            if kind == "log_uniform" and not np.all(pa > 0):
                ck.add(fld, f"{path}: log_uniform needs positive bounds, got {_show(val)}", "give 0 < low < high")
                return None
        points = (p, q)
    return Varied(path=path, steps=steps, kind=kind, points=points, mode=mode, width=width, base=base, where=where)


def _probe_points(v: Varied) -> list:
    """Values that must give a valid model of the same structure before work starts: every grid
    value, the bounds of a bounded distribution, mean ± 3 sd of a normal one."""
    if v.kind in GRID_KINDS:
        return [_apply(v, p) for p in v.points]
    if v.kind == "normal":
        m, s = np.asarray(v.points[0]), np.asarray(v.points[1])
        pts = [m - 3 * s, m + 3 * s]
    else:
        pts = [np.asarray(v.points[0]), np.asarray(v.points[1])]
    pts = [float(p) if v.width == 0 else tuple(float(c) for c in np.broadcast_to(p, (v.width,))) for p in pts]
    return [_apply(v, p) for p in pts]


def read_study(model: Model, raw: dict, table, *, source: str, runs: int | None = None,
               seed: int | None = None) -> Study:
    """Check a ``[sweep]`` table (``table``, as parsed) against ``model`` (read from ``raw``).

    ``runs`` and ``seed`` override the table's (the CLI's ``--runs`` and ``--seed``).

    Raises
    ------
    ModelError
        Every problem of the study, each naming ``source``, the field and the fix.
    """
    ck = _Checker(source)
    if not isinstance(table, dict):
        raise ModelError([Problem("sweep", f"expected a table, got {_show(table)}", "write [sweep] ...", source)])
    ck.keys(table, _SWEEP_KEYS, "sweep")
    s_seed = table.get("seed", 0) if seed is None else seed
    if not (isinstance(s_seed, int) and not isinstance(s_seed, bool) and s_seed >= 0):
        ck.add("sweep.seed", f"{_show(s_seed)} is not a non-negative integer", "write seed = 0")
    sampler = table.get("sampler", "random")
    if sampler not in SAMPLERS:
        ck.add("sweep.sampler", f"{_show(sampler)} is not a sampler", f"use one of {', '.join(SAMPLERS)}")
    default = False
    if "perturbation" in table:
        if table["perturbation"] != "default":
            ck.add("sweep.perturbation", f"{_show(table['perturbation'])} is not a perturbation",
                   'write perturbation = "default" (positions ± 0.05 m, gains ± 20 %) or list the fields in [[sweep.vary]]')
        elif "vary" in table or "jitter" in table:
            ck.add("sweep.perturbation", "the default perturbation cannot be combined with vary or jitter",
                   "drop perturbation, or drop vary and jitter")
        else:
            default = True
    jitter = (0.0, 0.0)
    j = table.get("jitter")
    if j is not None:
        if not isinstance(j, dict):
            ck.add("sweep.jitter", f"expected a table, got {_show(j)}", "write jitter = { position = 0.05, heading = 0.05 }")
        else:
            ck.keys(j, _JITTER_KEYS, "sweep.jitter")
            vals = []
            for k in _JITTER_KEYS:
                x = j.get(k, 0.0)
                if not (_is_num(x) and x >= 0):
                    ck.add(f"sweep.jitter.{k}", f"{_show(x)} is not a non-negative number", f"write {k} = 0.05")
                    x = 0.0
                vals.append(float(x))
            jitter = (vals[0], vals[1])
            if jitter[1] > 0 and model.team.dynamics.value != "unicycle":
                ck.add("sweep.jitter.heading", f"{jitter[1]}: single integrators have no heading", "drop heading")
            if not any(jitter):
                ck.add("sweep.jitter", "both standard deviations are 0", "give position or heading > 0, or drop jitter")
    vary = table.get("vary", [])
    grid, rand = [], []
    if not isinstance(vary, list):
        ck.add("sweep.vary", f"expected [[sweep.vary]] tables, got {_show(vary)}",
               'write [[sweep.vary]] field = "..." values = [...]')
        vary = []
    seen = set()
    for n, e in enumerate(vary):
        v = _read_vary(ck, raw, e, f"sweep.vary[{n + 1}]")
        if v is None:
            continue
        if v.path in seen or any(c in seen for c in v.columns):
            ck.add(f"sweep.vary[{n + 1}].field", f"{v.path} is varied twice", "merge the two entries")
            continue
        seen.update((v.path, *v.columns))
        (grid if v.kind in GRID_KINDS else rand).append(v)
    if any(jitter) and any(p.startswith("team.initial") for p in seen):
        ck.add("sweep.jitter", "team.initial is both jittered and varied", "use one of the two")
    n_runs = table.get("runs", None) if runs is None else runs
    if n_runs is None:
        if grid and not rand and not any(jitter):
            n_runs = 1
        elif not ck.problems:
            ck.add("sweep.runs", "missing", "add runs = 100 (random runs per grid cell), or pass --runs N")
    elif not (isinstance(n_runs, int) and not isinstance(n_runs, bool) and n_runs >= 1):
        ck.add("sweep.runs" if runs is None else "--runs", f"{_show(n_runs)} is not a positive integer",
               "give runs = 100")
    cells = math.prod(len(v.points) for v in grid)
    if cells > MAX_CELLS:
        ck.add("sweep.vary", f"the grid has {cells} cells ({' × '.join(str(len(v.points)) for v in grid)}); at "
               f"most {MAX_CELLS}", "use fewer values per axis, or vary some fields at random")
    elif isinstance(n_runs, int) and not isinstance(n_runs, bool) and n_runs >= 1:
        if cells * n_runs > MAX_RUNS:
            fld = "sweep.runs" if runs is None else "--runs"
            ck.add(fld, f"{n_runs} runs × {cells} cell{'s' if cells != 1 else ''} = {cells * n_runs} runs; at most "
                   f"{MAX_RUNS} in one study", f"give runs ≤ {max(1, MAX_RUNS // cells)}, or split the study "
                   "(runs of a longer study begin with those of a shorter one)")
        elif sampler == "lhs":
            dims = sum(max(1, v.width) for v in rand) + (sum(len(r) for r in raw["team"]["initial"])
                                                         if any(jitter) else 0)
            if cells * n_runs * dims > MAX_LHS:
                ck.add("sweep.sampler", f"lhs over {cells * n_runs} runs × {dims} dimensions holds "
                       f"{cells * n_runs * dims} numbers in memory; at most {MAX_LHS}",
                       'use sampler = "sobol" (each point computed on its own) or fewer runs')
    if not grid and not rand and not any(jitter) and not default and not ck.problems:
        ck.add("sweep", "nothing varies", 'add [[sweep.vary]] entries or jitter, or perturbation = "default"')
    if ck.problems:
        raise ModelError(ck.problems)
    base_structure = dynamics.structure(model)
    for v in (*grid, *rand):
        for val in _probe_points(v):
            r = copy.deepcopy(raw)
            r.pop("sweep", None)
            _set(r, v.steps, val)
            try:
                m = reader.from_dict(r, source=model.source)
            except ModelError as exc:
                p = exc.problems[0]
                ck.add(f"{v.where}.{v.kind}",
                       f"{v.path} = {_show(list(val) if isinstance(val, tuple) else val)} makes the model invalid "
                       f"({p.field}: {p.message})", "keep the values within what the model allows")
                break
            if dynamics.structure(m) != base_structure:
                ck.add(f"{v.where}.{v.kind}",
                       f"{v.path} = {_show(list(val) if isinstance(val, tuple) else val)} changes the model's "
                       "structure (another compiled library: e.g. a smoothing or ε switched on or off)",
                       "keep the values on one side of 0, or make two studies")
                break
    if ck.problems:
        raise ModelError(ck.problems)
    return Study(base=model, raw=raw, source=source, seed=int(s_seed), runs=int(n_runs), sampler=sampler,
                 grid=tuple(grid), random=tuple(rand), jitter=jitter, default=default)


def default_study(model: Model, raw: dict, *, runs: int, seed: int = 0, source: str = "<study>") -> Study:
    """The default perturbation (:class:`~hybridform.simulation.Perturbation`) as a study."""
    return read_study(model, raw, {"perturbation": "default"}, source=source, runs=runs, seed=seed)


def load_study(model_path: str | Path, study_path: str | Path | None = None, *, runs: int | None = None,
               seed: int | None = None) -> Study:
    """The model file's study: ``study_path``'s ``[sweep]`` table if given, else the model
    file's own ``[sweep]``, else the default perturbation (``runs`` then required).

    Raises
    ------
    ModelError
        An invalid model, study file or study (every problem, before any work).
    """
    model = reader.load(model_path)
    raw = _read_toml(model_path)
    if study_path is not None:
        traw = _read_toml(study_path)
        extra = [k for k in traw if k != "sweep"]
        if "sweep" not in traw or extra:
            raise ModelError([Problem(extra[0] if extra else "sweep",
                                      "unknown table in a study file" if extra else "missing",
                                      "a study file holds one [sweep] table (see the README)", str(study_path))])
        return read_study(model, raw, traw["sweep"], source=str(study_path), runs=runs, seed=seed)
    if "sweep" in raw:
        return read_study(model, raw, raw["sweep"], source=str(model_path), runs=runs, seed=seed)
    if runs is None:
        raise ModelError([Problem("sweep", "the model has no [sweep] table and no study was given",
                                  "pass --study FILE, add a [sweep] table, or pass --runs N for N default "
                                  "perturbations", str(model_path))])
    return default_study(model, raw, runs=runs, seed=0 if seed is None else seed, source=str(model_path))


def _read_toml(path) -> dict:
    p = str(path)
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ModelError([Problem("<file>", "no such file", "check the path", p)]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError([Problem("<file>", f"cannot be read ({exc})", "check the file", p)]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError([Problem("<toml>", f"TOML syntax error: {exc}", "fix the syntax", p)]) from None


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def study_toml(study: Study, comment: str = "") -> str:
    """The study as a ``[sweep]`` TOML table (``--study`` reads it back to the same study)."""
    d = study.definition()
    lines = [f"# {c}" for c in comment.splitlines()] + ["[sweep]"]
    for k, v in d.items():
        if k != "vary":
            lines.append(f"{k} = {_toml_value(v)}")
    for e in d.get("vary", []):
        lines += ["", "[[sweep.vary]]"] + [f"{k} = {_toml_value(v)}" for k, v in e.items()]
    return "\n".join(lines) + "\n"
