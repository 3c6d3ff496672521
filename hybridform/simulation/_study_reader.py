"""Reading a study: the ``[sweep]`` table of a model file or a study file, or a study built
from a :class:`~hybridform.Model` object, checked completely before any work starts (the
table's format: :mod:`hybridform.simulation._study`). Also the study as TOML again
(:func:`study_toml`) and the check of a model file's own ``[sweep]`` table (:func:`check_sweep`).
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from hybridform.errors import ModelError, Problem
from hybridform.model import _reader as reader
from hybridform.model.spec import Model
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation._study import (
    _COUNTS,
    _JITTER_KEYS,
    _PAIR_TABLES,
    _SWEEP_KEYS,
    _VARY_KEYS,
    GRID_KINDS,
    MAX_AXIS,
    MAX_CELLS,
    MAX_LHS,
    MAX_RUNS,
    MODES,
    RANDOM_KINDS,
    SAMPLERS,
    Study,
    Varied,
    _write,
)

__all__ = ["read_study", "default_study", "load_study", "study", "study_toml", "check_sweep"]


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
    paths = e["field"]
    if isinstance(paths, list):  # one parameter written to several fields
        if len(paths) < 2 or not all(isinstance(x, str) for x in paths) or len(set(paths)) != len(paths):
            ck.add(f"{where}.field", f"{_show(paths)} is not a list of two or more different field paths",
                   'write field = ["formations.triangle.gain", "formations.line.gain"], or one path')
            return None
    else:
        paths = [paths]
    got = [_resolve(ck, raw, x, where) for x in paths]
    if any(g is None for g in got):
        return None
    steps, base, width = got[0]
    if any(g[2] != width for g in got[1:]):
        ck.add(f"{where}.field", f"{_show(e['field'])}: the fields have different shapes "
               f"({', '.join(f'{x}: ' + ('a number' if g[2] == 0 else f'{g[2]} numbers') for x, g in zip(paths, got))})",
               "vary fields of one shape together")
        return None
    name = e.get("name", "")
    if "name" in e and not (isinstance(name, str) and name.strip() and not name.startswith(("sweep", "team.initial"))
                            and "[" not in name):
        ck.add(f"{where}.name", f"{_show(name)} is not a column name", 'write name = "formation_gain"')
        return None
    path = name or "+".join(paths)
    more = tuple((g[0], g[1]) for g in got[1:])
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
    return Varied(path=path, steps=steps, kind=kind, points=points, mode=mode, width=width, base=base, where=where,
                  fields=tuple(paths) if more else (), more=more, name=name)


def _probe_points(v: Varied) -> list:
    """Values that must give a valid model of the same structure before work starts: every grid
    value, the bounds of a bounded distribution, mean ± 3 sd of a normal one."""
    if v.kind in GRID_KINDS:
        return list(v.points)
    if v.kind == "normal":
        m, s = np.asarray(v.points[0]), np.asarray(v.points[1])
        pts = [m - 3 * s, m + 3 * s]
    else:
        pts = [np.asarray(v.points[0]), np.asarray(v.points[1])]
    return [float(p) if v.width == 0 else tuple(float(c) for c in np.broadcast_to(p, (v.width,))) for p in pts]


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
        names = (v.path, *v.fields, *v.columns)
        twice = next((x for x in names if x in seen), None)
        if twice is not None:
            ck.add(f"sweep.vary[{n + 1}].field", f"{twice} is varied twice", "merge the two entries")
            continue
        seen.update(names)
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
        for draw in _probe_points(v):
            r = copy.deepcopy(raw)
            r.pop("sweep", None)
            val = _write(r, v, draw)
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


def _model_table(model: Model) -> dict | None:
    """The table of ``model``'s file, if ``model.source`` is a file that reads to this very
    model (else None: a model built or changed in Python has no file paths to vary)."""
    src = model.source
    if not src or not Path(src).is_file():
        return None
    try:
        raw = _read_toml(src)
        same = reader.from_dict(raw, source=src) == model
    except ModelError:
        return None
    return raw if same else None


def study(model: Model, sweep: dict | str | Path | None = None, *, runs: int | None = None,
          seed: int | None = None) -> Study:
    """The study of a :class:`~hybridform.Model` object (what :func:`load_study` is for a path).

    Parameters
    ----------
    model : Model
        Checked by every model rule first (:func:`hybridform.validate`).
    sweep : dict, str or Path, optional
        The ``[sweep]`` table as Python data (as ``tomllib`` parses it, e.g.
        ``{"runs": 50, "vary": [{"field": "avoidance.gain", "uniform": [0.5, 1.5]}]}``), or the
        path of a study file; None: the model file's own ``[sweep]`` table if it has one, else
        the default perturbation (``runs`` then required).
    runs, seed : int, optional
        Override the table's (as ``--runs`` and ``--seed``).

    Field paths (``vary``) and ``jitter`` are paths of the model's file, so they need a model
    read from a file (``hf.load``) and not changed since; a model built in Python can run the
    default perturbation (or use :func:`hybridform.sweep` with a :class:`~hybridform.Perturbation`).

    Raises
    ------
    ModelError
        An invalid model or study (every problem, before any work).
    """
    reader.validate(model)
    if isinstance(sweep, (str, Path)):
        if not (model.source and Path(model.source).is_file()):
            raise ModelError([Problem("sweep", "a study file varies fields of a model file, and this model was "
                                      "built in Python", "load the model with hf.load, or pass the table as a dict",
                                      str(sweep))])
        return load_study(model.source, sweep, runs=runs, seed=seed)
    raw = _model_table(model)
    source = model.source or "<model>"
    if sweep is None:
        if raw is not None and "sweep" in raw:
            return read_study(model, raw, raw["sweep"], source=source, runs=runs, seed=seed)
        sweep = {"perturbation": "default"}
        if runs is None:
            raise ModelError([Problem("sweep", "no [sweep] table and no study given", "pass sweep={...} or runs=N "
                                      "for N default perturbations", source)])
    if not isinstance(sweep, dict):
        raise ModelError([Problem("sweep", f"expected a dict (the [sweep] table), got {type(sweep).__name__}",
                                  'pass e.g. {"runs": 50, "jitter": {"position": 0.05}}', source)])
    if raw is None:
        if "vary" in sweep or "jitter" in sweep:
            raise ModelError([Problem("sweep.vary" if "vary" in sweep else "sweep.jitter",
                                      "field paths are paths of a model file, and this model was built or changed "
                                      "in Python", "save it as a model file and hf.load it, or use "
                                      'perturbation = "default" (or hf.sweep with a Perturbation)', source)])
        raw = {}
    raw = {k: v for k, v in raw.items() if k != "sweep"}
    return read_study(model, raw, sweep, source=source, runs=runs, seed=seed)


def check_sweep(model_path: str | Path, model: Model | None = None) -> Study | None:
    """Check the model file's own ``[sweep]`` table, if it has one (``hybridform check``);
    its study, or None without a table.

    Raises
    ------
    ModelError
        Every problem of the table, naming the file and the field.
    """
    raw = _read_toml(model_path)
    if "sweep" not in raw:
        return None
    model = model if model is not None else reader.load(model_path)
    return read_study(model, raw, raw["sweep"], source=str(model_path))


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
