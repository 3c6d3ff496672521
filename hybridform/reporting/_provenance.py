"""Where a result came from: versions, git commit, model file hash, every parameter.

Contract: :func:`collect` returns a frozen :class:`Provenance` (plain strings and tuples)
for a :class:`~hybridform.model.spec.Model`; nothing here imports the solvers — versions are
read from installed package metadata, so collecting provenance is cheap and cannot fail
because a solver is broken. The git commit is that of the checkout hybridform is
imported from, when it is one (``git`` on PATH), with ``+dirty`` when the tree has
uncommitted changes; otherwise it says why it is unavailable. ``build`` is what the
simulator recorded about the compiled library of the run (compiler, flags, library key;
``Trajectory.build``) and ``gains`` the formation gains the run used (``Trajectory.gains``),
both passed through, not recomputed.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import enum
import hashlib
import json
import math
import platform
import re
import subprocess
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from hybridform._version import __version__
from hybridform.model.geometry import goal_slots
from hybridform.model.spec import GoalTarget, Model

__all__ = ["Provenance", "collect", "parameters", "PACKAGES"]

#: Distributions whose versions a report records (the numerical stack).
PACKAGES = ("casadi", "cvxpy", "clarabel", "numpy", "scipy", "matplotlib")


@dataclass(frozen=True)
class Provenance:
    """Attributes are display-ready strings; ``parameters`` is ``((dotted.name, value), ...)``."""

    hybridform: str
    git_commit: str
    python: str
    platform: str
    packages: tuple[tuple[str, str], ...]
    model_file: str
    model_sha256: str
    model_digest: str
    generated_utc: str
    parameters: tuple[tuple[str, str], ...]
    build: tuple[tuple[str, str], ...] = ()
    gains: tuple[tuple[str, str], ...] = ()

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["packages"] = dict(self.packages)
        d["parameters"] = dict(self.parameters)
        d["build"] = dict(self.build)
        d["gains"] = dict(self.gains)
        return d


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def _git_commit() -> str:
    pkg = Path(__file__).resolve().parent.parent  # hybridform/ (this file is hybridform/reporting/...)
    root = pkg.parent
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD", "--show-toplevel"], capture_output=True,
                              text=True, timeout=5)
    except (OSError, subprocess.SubprocessError) as exc:
        return f"unavailable (git could not run: {type(exc).__name__})"
    lines = head.stdout.split()
    # an installed copy inside some other repository (a project's .venv) must not report
    # that repository's commit: the checkout must be the one hybridform is imported from
    if head.returncode != 0 or len(lines) != 2 or Path(lines[1]).resolve() != root:
        return "unavailable (not imported from a git checkout)"
    commit = lines[0]
    try:
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=5)
        if st.returncode == 0 and st.stdout.strip():
            commit += "+dirty"
    except (OSError, subprocess.SubprocessError):
        pass
    return commit


def _plain(v):
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    return v


def parameters(model: Model) -> tuple[tuple[str, str], ...]:
    """Every field of the model as ``(dotted.path, value)``, in declaration order.

    In the model file's syntax: formations as ``formations.<name>.<field>`` (a name that
    is not a bare TOML key is quoted), obstacles as ``obstacles[<k>]`` (1-based), and robots
    numbered from 1 as in files and messages (``pairs`` ``[[1, 2], ...]``, ``pair_gains``
    ``[[1, 2, γ], ...]``), not the 0-based indices of :mod:`hybridform.model.spec`; the
    beam angles as ``avoidance.angles_deg`` in degrees (12 significant digits: the
    radians' last bits are not what anyone wrote).
    """
    out: list[tuple[str, str]] = []
    one_based = {"pairs": lambda v: [[i + 1, k + 1] for i, k in v],
                 "pair_gains": lambda v: [[i + 1, k + 1, g] for i, k, g in v]}

    def walk(prefix: str, obj, name: str = ""):
        if dataclasses.is_dataclass(obj):
            for f in dataclasses.fields(obj):
                walk(f"{prefix}.{f.name}" if prefix else f.name, getattr(obj, f.name), f.name)
        elif isinstance(obj, tuple) and obj and dataclasses.is_dataclass(obj[0]):
            for k, item in enumerate(obj):
                key = getattr(item, "name", None)
                if isinstance(key, str):
                    walk(f"{prefix}.{key}" if re.fullmatch(r"[A-Za-z0-9_-]+", key) else f"{prefix}.{json.dumps(key)}",
                         item)
                else:
                    walk(f"{prefix}[{k + 1}]", item)
        elif prefix == "avoidance.angles":  # in degrees, as a model file gives them (`angles_deg`)
            out.append(("avoidance.angles_deg", json.dumps([float(f"{math.degrees(a):.12g}") for a in obj])))
        else:
            value = _plain(obj)
            if name in one_based and prefix.startswith("formations."):
                value = one_based[name](value)
            out.append((prefix, json.dumps(value, ensure_ascii=False)))

    for f in dataclasses.fields(model):
        if f.name != "source":
            walk(f.name, getattr(model, f.name))
    if model.goal is not None and model.goal.target is GoalTarget.SLOTS:
        # derived, not declared: the slots the run was pulled to (goal + offset, per robot)
        g = model.goal.position
        for form, off in zip(model.formations, goal_slots(model), strict=True):
            out.append((f"goal.slots[{form.name}]",
                        json.dumps([[float(g[0] + a), float(g[1] + b)] for a, b in off])))
    return tuple(out)


def _file_hash(path: str | None) -> tuple[str, str]:
    if not path:
        return "none (model built in Python)", "none"
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        return path, f"unavailable ({exc.strerror or type(exc).__name__})"
    return path, hashlib.sha256(data).hexdigest()


def collect(model: Model, *, build: tuple[tuple[str, str], ...] = (), gains: tuple[tuple[str, str], ...] = (),
            now: _dt.datetime | None = None) -> Provenance:
    """Provenance of a report about ``model``; ``build`` and ``gains`` are the run's
    ``Trajectory.build`` and ``Trajectory.gains`` (``now`` fixes the timestamp, for tests)."""

    params = parameters(model)
    digest = hashlib.sha256("\n".join(f"{k}={v}" for k, v in params).encode()).hexdigest()
    file, sha = _file_hash(model.source)
    now = now or _dt.datetime.now(_dt.UTC)
    return Provenance(
        hybridform=__version__,
        git_commit=_git_commit(),
        python=sys.version.split()[0],
        platform=platform.platform(),
        packages=tuple((p, _version(p)) for p in PACKAGES),
        model_file=file,
        model_sha256=sha,
        model_digest=digest,
        generated_utc=now.strftime("%Y-%m-%dT%H:%M:%SZ"),
        parameters=params,
        build=tuple((str(k), str(v)) for k, v in build),
        gains=tuple((str(k), str(v)) for k, v in gains),
    )
