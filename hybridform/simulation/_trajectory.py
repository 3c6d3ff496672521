"""Simulation results: hybrid time, events and why a run stopped (plain data).

A :class:`Trajectory` is what :func:`hybridform.simulate` returns and what reports
read; reports never recompute dynamics. It carries *hybrid* time: the sample times
``t``, the mode (formation index) active at each sample, and the list of switching
:class:`Event` s with their exact times. At an event the sample time appears twice —
once with the mode before, once with the mode after — so plots show jumps honestly.

JSON (``to_json``) holds at least the fields the CLI documents:
``{"events": [{"t", "from", "to", ...}], "termination": str}``.
"""

from __future__ import annotations

import enum
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np

from hybridform.model.spec import Scope

__all__ = ["Termination", "Event", "SlidingInterval", "RangeEvent", "Disagreement", "SimulationStats", "Trajectory"]


class Termination(enum.Enum):
    """Why a run stopped; the value is the message shown to users."""

    FINAL_TIME = "final time reached"
    GOAL_REACHED = "goal reached"
    CHATTERING = "chattering: a burst of switches within the chatter window"
    COLLISION = "collision: a body overlaps an obstacle or another robot"
    INTEGRATION_FAILURE = "integration failure"
    STEP_LIMIT = "step or event limit reached"
    CONVERGED = "converged: at rest within tolerance, no event ahead"

    @property
    def key(self) -> str:
        """Short machine-readable name, e.g. ``"goal_reached"``."""
        return self.name.lower()


@dataclass(frozen=True)
class Event:
    """One discrete transition of the formation automaton.

    Attributes
    ----------
    t : float
        Switch time [s], located on the integrator's dense output.
    source, target : str
        Formation names before and after.
    source_index, target_index : int
        Their 0-based declaration indices.
    costs : tuple of float
        Every formation's ``G_j`` at the event (declaration order).
    guard_rate : float
        Time derivative of the crossed guard ``h_{source,target}`` at the event (< 0 for a
        transversal crossing; ≈ 0 flags a grazing or sliding crossing).
    positions : tuple of (float, float)
        Output points ``x_i`` of every robot at the event.
    cause : str
        Best identifiable driver (e.g. the nearest obstacle or robot), or "".
    robot : int or None
        Robot scope: the robot that switched (0-based; JSON numbers it from 1), whose
        costs ``G_j(V_j^i)`` are ``costs``. ``None`` for a team switch.
    """

    t: float
    source: str
    target: str
    source_index: int = -1
    target_index: int = -1
    costs: tuple[float, ...] = ()
    guard_rate: float = float("nan")
    positions: tuple[tuple[float, float], ...] = ()
    cause: str = ""
    robot: int | None = None

    def to_dict(self) -> dict:
        out = {
            "t": float(self.t),
            "from": self.source,
            "to": self.target,
            "costs": [float(c) for c in self.costs],
            "guard_rate": _num(self.guard_rate),
            "positions": [[float(a), float(b)] for a, b in self.positions],
            "cause": self.cause,
        }
        if self.robot is not None:
            out["robot"] = int(self.robot) + 1
        return out


@dataclass(frozen=True)
class RangeEvent:
    """A pair entering or leaving sensing range (``[sensing] rate = "continuous"``), located
    where ‖x_i − x_k‖ = range.

    Attributes
    ----------
    t : float
    i, k : int
        The pair, 0-based, ``i < k`` (JSON numbers them from 1).
    entered : bool
        True when the pair came into range, False when it left.
    """

    t: float
    i: int
    k: int
    entered: bool

    def to_dict(self) -> dict:
        return {"t": float(self.t), "pair": [self.i + 1, self.k + 1], "entered": bool(self.entered)}


@dataclass(frozen=True)
class Disagreement:
    """An interval in which the robots (robot scope) are not all in one formation.

    Attributes
    ----------
    start, end : float
        [s]; ``end`` is the end of the run when it never closed (``open``).
    robots : tuple of int
        0-based robots that were, at some time inside the interval, outside the formation
        most robots held then (ties: the earlier declared).
    modes : tuple of tuple of str
        The formation of every robot at the start and after every switch inside it.
    open : bool
        True when the run ended with the robots still disagreeing.
    """

    start: float
    end: float
    robots: tuple[int, ...]
    modes: tuple[tuple[str, ...], ...]
    open: bool = False

    @property
    def duration(self) -> float:
        return self.end - self.start

    def to_dict(self) -> dict:
        return {"start": float(self.start), "end": float(self.end), "duration": float(self.duration),
                "robots": [r + 1 for r in self.robots], "modes": [list(m) for m in self.modes],
                "open": bool(self.open)}


@dataclass(frozen=True)
class SlidingInterval:
    """A stay on a sliding surface between two formations (``[switching] sliding =
    "filippov"``): the flow is ``(1 − α) f_source + α f_target``, with the equivalent control
    α that keeps the guard ``G_target − G_source`` at zero.

    Attributes
    ----------
    start, end : float
        When the run entered and left the surface [s].
    source, target : str
        The two formations (``source`` is the mode the rows show during the interval).
    source_index, target_index : int
    exit : str
        The formation the run left into (``source`` when α fell to 0, ``target`` when it
        rose to 1, another formation when its guard fired), or "" when the run ended on
        the surface.
    t_alpha, alpha : tuple of float
        α at the start, at every step end on the surface, and at the exit.
    """

    start: float
    end: float
    source: str
    target: str
    source_index: int
    target_index: int
    exit: str
    t_alpha: tuple[float, ...] = ()
    alpha: tuple[float, ...] = ()

    @property
    def duration(self) -> float:
        return self.end - self.start

    @property
    def alpha_range(self) -> tuple[float, float]:
        """The least and the largest α recorded on the interval (NaN, NaN when none was)."""
        finite = [float(a) for a in self.alpha if np.isfinite(a)]
        return (min(finite), max(finite)) if finite else (math.nan, math.nan)

    def summary(self) -> str:
        """One line: the pair, start, end, duration, exit and α range (what ``hybridform
        simulate`` prints per interval)."""
        lo, hi = self.alpha_range
        exit_to = self.exit or "none (the run ended on the surface)"
        return (f"sliding {self.source} | {self.target}: t = {self.start:.9f} .. {self.end:.9f} s "
                f"({self.duration:.3f} s), exit {exit_to}, alpha {lo:.3g} .. {hi:.3g}")

    def to_dict(self) -> dict:
        lo, hi = self.alpha_range
        return {"start": float(self.start), "end": float(self.end), "from": self.source, "to": self.target,
                "exit": self.exit, "alpha_min": _num(lo), "alpha_max": _num(hi),
                "t_alpha": [float(v) for v in self.t_alpha], "alpha": [_num(v) for v in self.alpha]}


def _num(v: float):
    v = float(v)
    return v if np.isfinite(v) else None


@dataclass(frozen=True)
class SimulationStats(Mapping):
    """What a run counted and how it ran (``Trajectory.stats``): typed attributes, also read
    as a mapping (``stats["steps"]``, ``stats.items()``; only the entries that are set, in
    this order), which is what ``to_dict`` writes.

    Attributes
    ----------
    steps, rejected_steps, rhs_evaluations, switches, samples, root_iterations, event_evaluations, rate_evaluations, neighbour_rebuilds : int
        The compiled loop's counters (``hf_get``).
    wall_seconds, integrate_seconds, engine_build_seconds, compile_seconds : float
        Wall time of the whole call, of the compiled loop, of code generation, of compiling
        or loading the library.
    library_cached : bool
        The library came from the cache (or the in-process memo).
    law, control, sonar, method, integrator : str
        What ran: input law, control mode, sonar, Runge–Kutta pair, integrator summary.
    rtol, atol, paper_epsilon : float
    extra : tuple of (str, object)
        Entries of a saved run this version does not name (kept, in order, after the others).
    """

    steps: int | None = None
    rejected_steps: int | None = None
    rhs_evaluations: int | None = None
    switches: int | None = None
    samples: int | None = None
    root_iterations: int | None = None
    event_evaluations: int | None = None
    rate_evaluations: int | None = None
    neighbour_rebuilds: int | None = None
    wall_seconds: float | None = None
    integrate_seconds: float | None = None
    engine_build_seconds: float | None = None
    compile_seconds: float | None = None
    library_cached: bool | None = None
    law: str | None = None
    rtol: float | None = None
    atol: float | None = None
    control: str | None = None
    sonar: str | None = None
    paper_epsilon: float | None = None
    method: str | None = None
    integrator: str | None = None
    extra: tuple[tuple[str, object], ...] = ()

    @classmethod
    def from_mapping(cls, data: Mapping) -> SimulationStats:
        """The stats of ``data`` (a dict, e.g. read back from JSON): named entries become
        attributes, the others ``extra``."""
        if isinstance(data, SimulationStats):
            return data
        names = {f.name for f in fields(cls)} - {"extra"}
        return cls(**{k: v for k, v in data.items() if k in names},
                   extra=tuple((k, v) for k, v in data.items() if k not in names))

    def _set(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        out = {k: v for k, v in out.items() if v is not None}
        out.update(self.extra)
        return out

    def __getitem__(self, key: str):
        return self._set()[key]

    def __iter__(self):
        return iter(self._set())

    def __len__(self) -> int:
        return len(self._set())


@dataclass(frozen=True)
class Trajectory:
    """A simulated run.

    Attributes
    ----------
    t : ndarray (T,)
        Sample times [s], non-decreasing (an event time appears twice).
    states : ndarray (T, N, 3) or (T, N, 2)
        Unicycle ``(x, y, θ)`` per robot, or single-integrator positions.
    points : ndarray (T, N, 2)
        The controlled output points ``x_i`` (offset points for unicycles).
    modes : ndarray (T,) of int
        Active formation index at each sample.
    mode_names : tuple of str
        Formation names in declaration order.
    costs : ndarray (T, M)
        ``G_j`` of every formation at each sample.
    events : tuple of Event
    termination : Termination
    slides : tuple of SlidingInterval
        Sliding intervals (Filippov sliding; empty unless ``[switching] sliding = "filippov"``).
    detail : str
        Extra words on the termination (failure detail, chattering window, ...).
    stats : SimulationStats
        Counters: steps, right-hand-side evaluations, wall time, law used, ... (a mapping
        given here is converted: :meth:`SimulationStats.from_mapping`).
    build : tuple of (str, str)
        How the compiled library that ran this was built: compiler path and version, flags,
        CasADi version, library key (``Engine.provenance`` of :mod:`hybridform.simulation._engine`).
    gains : tuple of (str, str)
        ``(formation name, gains that ran)`` per formation, from the run-time constants the
        simulator passed: ``"declared pair_gains γ_12 = 1, γ_21 = 0.1"`` or
        ``"uniform gain γ = 0.5"`` (``_dynamics.gains_run``); empty when not recorded.
    scope : Scope
        :attr:`Scope.TEAM` or :attr:`Scope.ROBOT` (``[switching] scope``); a string enum,
        so ``traj.scope == "team"`` holds for a team-scope run (a string given here is
        converted; an unknown one raises ``ValueError``).
    robot_modes : ndarray (T, N) of int or None
        Robot scope: every robot's formation at each sample (at an event time the rows
        before and after each robot's switch). Under robot scope ``modes`` is the formation
        most robots hold (ties: the earlier declared).
    robot_costs : ndarray (T, N, M) or None
        Robot scope: ``G_j(V_j^i)`` of robot i, what its automaton switches on. ``costs``
        stays the team's ``G_j(V_j)``.
    range_events : tuple of RangeEvent
        Pairs entering or leaving range (continuous sensing only).
    disagreements : tuple of Disagreement
        Robot scope: intervals with the robots in different formations (exact: from the
        switch events).
    disconnected : tuple of (float, float)
        Under ``[sensing]``: intervals [s] in which the sensing graph (pairs within range)
        is not connected. Exact under continuous sensing (from the range events); else
        judged at the rows (every sampling instant), an interval running from the first
        disconnected row to the first connected one.
    """

    t: np.ndarray
    states: np.ndarray
    points: np.ndarray
    modes: np.ndarray
    mode_names: tuple[str, ...]
    costs: np.ndarray
    events: tuple[Event, ...]
    termination: Termination
    detail: str = ""
    stats: SimulationStats = field(default_factory=SimulationStats)
    build: tuple[tuple[str, str], ...] = ()
    gains: tuple[tuple[str, str], ...] = ()
    slides: tuple[SlidingInterval, ...] = ()
    scope: Scope = Scope.TEAM
    robot_modes: np.ndarray | None = None
    robot_costs: np.ndarray | None = None
    range_events: tuple[RangeEvent, ...] = ()
    disagreements: tuple[Disagreement, ...] = ()
    disconnected: tuple[tuple[float, float], ...] = ()

    def __post_init__(self):
        if not isinstance(self.stats, SimulationStats):
            object.__setattr__(self, "stats", SimulationStats.from_mapping(self.stats))
        if not isinstance(self.scope, Scope):
            try:
                object.__setattr__(self, "scope", Scope(self.scope))
            except ValueError:
                raise ValueError(f"scope = {self.scope!r}: expected one of "
                                 f"{', '.join(repr(x.value) for x in Scope)}") from None

    @property
    def disagreement_time(self) -> float:
        """Total time [s] the robots spent in different formations (robot scope; 0 else)."""
        return float(sum(d.duration for d in self.disagreements))

    @property
    def mode_sequence(self) -> tuple[str, ...]:
        """Formations visited in order: the initial mode, then each event's target."""
        first = (self.mode_names[int(self.modes[0])],) if len(self.modes) else ()
        return first + tuple(e.target for e in self.events)

    @property
    def jumps(self) -> int:
        """Number of discrete transitions (the hybrid-time jump counter)."""
        return len(self.events)

    def to_dict(self, *, samples: bool = True) -> dict:
        out = {
            "events": [e.to_dict() for e in self.events],
            "termination": self.termination.key,
            "termination_message": self.termination.value,
            "detail": self.detail,
            "t_end": float(self.t[-1]) if len(self.t) else 0.0,
            "modes": list(self.mode_names),
            "stats": {k: (v if isinstance(v, str | int | float | bool) or v is None else str(v))
                      for k, v in self.stats.items()},
            "build": dict(self.build),
            "gains": dict(self.gains),
            "sliding": [sl.to_dict() for sl in self.slides],
        }
        if self.scope != "team":
            out["scope"] = self.scope.value
            out["disagreements"] = [d.to_dict() for d in self.disagreements]
            out["disagreement_time"] = self.disagreement_time
        if self.range_events:
            out["range_events"] = [r.to_dict() for r in self.range_events]
        if self.disconnected:
            out["sensing_disconnected"] = [[float(a), float(b)] for a, b in self.disconnected]
        if samples:
            out["samples"] = {
                "t": self.t.tolist(),
                "mode": self.modes.astype(int).tolist(),
                "states": self.states.tolist(),
                "points": self.points.tolist(),
                "costs": self.costs.tolist(),
            }
            if self.robot_modes is not None:
                out["samples"]["robot_modes"] = self.robot_modes.astype(int).tolist()
            if self.robot_costs is not None:
                out["samples"]["robot_costs"] = self.robot_costs.tolist()
        return out

    def to_json(self, *, samples: bool = True, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(samples=samples), indent=indent, allow_nan=False)


# -- reading a saved run back, and tidy tables ------------------------------------------
def _from_dict(cls, data: dict) -> Trajectory:
    """The inverse of :meth:`Trajectory.to_dict` (which must have kept its samples)."""
    if not isinstance(data, dict) or "termination" not in data or "modes" not in data:
        raise ValueError("not a saved trajectory: expected the JSON object of Trajectory.to_json() "
                         "(keys 'termination', 'modes', 'events', 'samples')")
    if "samples" not in data:
        raise ValueError("this trajectory was saved without its samples (--no-samples / samples=False); "
                         "only a run saved with them can be read back")
    names = tuple(data["modes"])
    s = data["samples"]
    index = {n: i for i, n in enumerate(names)}

    def event(e: dict) -> Event:
        return Event(t=float(e["t"]), source=e["from"], target=e["to"], source_index=index.get(e["from"], -1),
                     target_index=index.get(e["to"], -1), costs=tuple(float(c) for c in e.get("costs", ())),
                     guard_rate=float("nan") if e.get("guard_rate") is None else float(e["guard_rate"]),
                     positions=tuple((float(a), float(b)) for a, b in e.get("positions", ())),
                     cause=e.get("cause", ""), robot=None if e.get("robot") is None else int(e["robot"]) - 1)

    def disagreement(d: dict) -> Disagreement:
        return Disagreement(start=float(d["start"]), end=float(d["end"]), robots=tuple(int(r) - 1 for r in d["robots"]),
                            modes=tuple(tuple(m) for m in d.get("modes", ())), open=bool(d.get("open", False)))

    def range_event(r: dict) -> RangeEvent:
        i, k = r["pair"]
        return RangeEvent(t=float(r["t"]), i=int(i) - 1, k=int(k) - 1, entered=bool(r["entered"]))

    def optional(key: str, dtype) -> np.ndarray | None:
        return np.asarray(s[key], dtype=dtype) if key in s else None

    def slide(d: dict) -> SlidingInterval:
        return SlidingInterval(start=float(d["start"]), end=float(d["end"]), source=d["from"], target=d["to"],
                               source_index=index.get(d["from"], -1), target_index=index.get(d["to"], -1),
                               exit=d.get("exit", ""), t_alpha=tuple(float(v) for v in d.get("t_alpha", ())),
                               alpha=tuple(float("nan") if v is None else float(v) for v in d.get("alpha", ())))

    try:
        termination = Termination[str(data["termination"]).upper()]
    except KeyError:
        raise ValueError(f"unknown termination {data['termination']!r}; expected one of "
                         f"{', '.join(t.key for t in Termination)}") from None
    return cls(t=np.asarray(s["t"], dtype=float), states=np.asarray(s["states"], dtype=float),
               points=np.asarray(s["points"], dtype=float), modes=np.asarray(s["mode"], dtype=int),
               mode_names=names, costs=np.asarray(s["costs"], dtype=float),
               events=tuple(event(e) for e in data.get("events", ())), termination=termination,
               detail=data.get("detail", ""), stats=dict(data.get("stats", {})),
               build=tuple((str(k), str(v)) for k, v in data.get("build", {}).items()),
               gains=tuple((str(k), str(v)) for k, v in data.get("gains", {}).items()),
               slides=tuple(slide(d) for d in data.get("sliding", ())), scope=Scope(str(data.get("scope", "team"))),
               robot_modes=optional("robot_modes", int), robot_costs=optional("robot_costs", float),
               range_events=tuple(range_event(r) for r in data.get("range_events", ())),
               disagreements=tuple(disagreement(d) for d in data.get("disagreements", ())),
               disconnected=tuple((float(a), float(b)) for a, b in data.get("sensing_disconnected", ())))


def _from_json(cls, text: str | bytes | os.PathLike) -> Trajectory:
    """Read a run saved by :meth:`Trajectory.to_json` (``hybridform simulate --json``) back,
    e.g. to write its report again without simulating: ``write_report(model,
    Trajectory.from_json("run.json"), "out/run")``. ``text`` is the JSON text or the path
    of a file holding it. Raises ``ValueError`` for anything else (or a run saved without
    samples)."""
    if isinstance(text, os.PathLike) or (isinstance(text, str) and not text.lstrip().startswith("{")
                                         and os.path.isfile(text)):
        with open(text, encoding="utf-8") as fh:
            text = fh.read()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON ({exc}); pass the text written by Trajectory.to_json (hybridform simulate "
                         f"--json) or the path of that file") from None
    return _from_dict(cls, data)


def _repr(self) -> str:  # the dataclass repr prints every sample (tens of kilobytes)
    t0, t1 = (float(self.t[0]), float(self.t[-1])) if len(self.t) else (0.0, 0.0)
    n = self.states.shape[1] if getattr(self.states, "ndim", 0) == 3 else "?"
    return (f"Trajectory({self.termination.key}, t {t0:g} → {t1:g} s, {len(self.t)} samples, {n} robots, "
            f"{len(self.events)} switches" + ("" if self.scope == "team" else f", scope {self.scope}") + ")")


def _to_records(self) -> list[dict]:
    """A tidy table: one record per sample and robot, ``t``, ``sample`` (its row), ``mode``
    (formation name), ``robot`` (0-based, as everywhere in Python), ``x``, ``y`` (state
    position), ``theta`` (unicycles), ``point_x``, ``point_y`` (the controlled output point).
    """
    unicycle = self.states.ndim == 3 and self.states.shape[2] == 3
    out = []
    for k in range(len(self.t)):
        t, mode = float(self.t[k]), self.mode_names[int(self.modes[k])]
        for i in range(self.states.shape[1]):
            rec = {"t": t, "sample": k, "mode": mode, "robot": i, "x": float(self.states[k, i, 0]),
                   "y": float(self.states[k, i, 1])}
            if unicycle:
                rec["theta"] = float(self.states[k, i, 2])
            rec["point_x"] = float(self.points[k, i, 0])
            rec["point_y"] = float(self.points[k, i, 1])
            out.append(rec)
    return out


def _to_dataframe(self):
    """:meth:`to_records` as a ``pandas.DataFrame`` (pandas is an optional extra:
    ``pip install 'hybridform[dataframe]'``)."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("Trajectory.to_dataframe needs pandas (an optional extra): pip install "
                          "'hybridform[dataframe]' or pip install pandas; Trajectory.to_records() needs nothing") from None
    return pd.DataFrame.from_records(_to_records(self))


Trajectory.from_dict = classmethod(_from_dict)
Trajectory.from_json = classmethod(_from_json)
Trajectory.__repr__ = _repr
Trajectory.to_records = _to_records
Trajectory.to_dataframe = _to_dataframe
