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

    [[sweep.vary]]           # one parameter written to several fields (a gain two formations share)
    field = ["formations.triangle.gain", "formations.line.gain"]
    name = "formation_gain"  # its column (default: the paths joined by "+")
    uniform = [0.8, 1.2]
    mode = "scale"           # each field: its own file value × the same draw

Run ``i`` (0-based) lies in grid cell ``i mod cells`` (cells in C order of the declared
grids) and draws only from ``numpy.random.SeedSequence([seed, i])`` (its seed is the
``seed`` column) — or, with ``sampler = "sobol"``, from point ``i`` of the scrambled
Sobol' sequence of the study seed — so the first rows of a longer study are the rows of a
shorter one, whichever worker runs them. ``sampler = "lhs"`` stratifies over all the
study's runs: its run ``i`` depends on (seed, i, number of runs).

Without a ``[sweep]`` table the study is the default :class:`~hybridform.simulation.Perturbation`
(``perturbation = "default"``): initial positions ± N(0, 0.05² m²), every behaviour gain
× U(0.8, 1.2), seeded per run as above; each perturbed model is checked by the model rules
(:func:`hybridform.validate`), so a draw that breaks one (robots jittered into each other or
into an obstacle) is an ``error`` row naming the rule, the summary ``hf.sweep`` gives that seed.

A run's model is the model file's table with the drawn values written in, read again by
the same reader and rules as the file (so a perturbed model that breaks a rule is an
``error`` row naming the rule, never a crash), and its structure
(:func:`~hybridform.simulation._dynamics.structure`, what the compiled library depends on)
must equal the model's: a study never needs a second library. Grid values and the bounds
of each random part are checked this way before work starts.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from hybridform.errors import ModelError
from hybridform.model import _reader as reader
from hybridform.model import validate
from hybridform.model.spec import Model
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation._ensemble import Perturbation, perturb

__all__ = ["Study", "Varied", "RunSpec", "run_seed"]  # reading a study: _study_reader

GRID_KINDS = ("values", "linspace")
RANDOM_KINDS = ("uniform", "normal", "log_uniform")
SAMPLERS = ("random", "sobol", "lhs")
MODES = ("absolute", "shift", "scale")
_SWEEP_KEYS = ("seed", "runs", "sampler", "jitter", "vary", "perturbation")
_VARY_KEYS = ("field", "name", "mode", *GRID_KINDS, *RANDOM_KINDS)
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
    fields: tuple[str, ...] = ()  # all the paths, when one parameter is written to several fields
    more: tuple = ()  # (steps, base) of each further field
    name: str = ""  # the column name the study gave (else ``path``)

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
            e: dict = {"field": list(v.fields) if v.fields else v.path}
            if v.name:
                e["name"] = v.name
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
            params.update(_as_columns(v, _write(raw, v, v.points[int(k)])))
        pos = 0
        for v in self.random:
            draw = _transform(v, u[pos:pos + v.dims])
            pos += v.dims
            params.update(_as_columns(v, _write(raw, v, draw)))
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
        params = self._default_params(m)
        try:  # the model rules, as for a value drawn into the file's table: a broken rule is an error row
            validate(m)
        except ModelError as exc:  # the message hf.sweep gives the same seed
            return RunSpec(run_id, seed, cell, params, None, "; ".join(str(p) for p in exc.problems))
        return RunSpec(run_id, seed, cell, params, m)

    @staticmethod
    def _default_params(m: Model) -> dict:
        """The columns of a default-perturbation run: the gains and initial state of ``m``."""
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
        return params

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


def _apply(v: Varied, draw, base=None):
    if v.mode == "absolute":
        return draw
    base = np.asarray(v.base if base is None else base, dtype=float)
    x = base + np.asarray(draw) if v.mode == "shift" else base * np.asarray(draw)
    return float(x) if v.width == 0 else tuple(float(c) for c in x)


def _as_columns(v: Varied, val) -> dict:
    if v.width == 0:
        return {v.path: float(val)}
    return dict(zip(v.columns, (float(c) for c in val)))


def _write(raw: dict, v: Varied, draw):
    """Write ``draw`` (a grid value or a random draw) into every field of ``v`` (each with its
    own base under shift and scale); the value of the first field (the column's)."""
    val = _apply(v, draw)
    _set(raw, v.steps, val)
    for steps, base in v.more:
        _set(raw, steps, _apply(v, draw, base))
    return val


def _set(raw: dict, steps: tuple, val) -> None:
    node = raw
    for s in steps[:-1]:
        node = node[s]
    node[steps[-1]] = list(val) if isinstance(val, tuple) else val

