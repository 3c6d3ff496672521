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
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Termination", "Event", "SlidingInterval", "Trajectory"]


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

    def to_dict(self) -> dict:
        return {
            "t": float(self.t),
            "from": self.source,
            "to": self.target,
            "costs": [float(c) for c in self.costs],
            "guard_rate": _num(self.guard_rate),
            "positions": [[float(a), float(b)] for a, b in self.positions],
            "cause": self.cause,
        }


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

    def to_dict(self) -> dict:
        return {"start": float(self.start), "end": float(self.end), "from": self.source, "to": self.target,
                "exit": self.exit, "t_alpha": [float(v) for v in self.t_alpha],
                "alpha": [_num(v) for v in self.alpha]}


def _num(v: float):
    v = float(v)
    return v if np.isfinite(v) else None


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
    stats : dict
        Counters: steps, right-hand-side evaluations, wall time, law used, ...
    build : tuple of (str, str)
        How the compiled library that ran this was built: compiler path and version, flags,
        CasADi version, library key (``Engine.provenance`` of :mod:`hybridform.simulation._engine`).
    gains : tuple of (str, str)
        ``(formation name, gains that ran)`` per formation, from the run-time constants the
        simulator passed: ``"declared pair_gains γ_12 = 1, γ_21 = 0.1"`` or
        ``"uniform gain γ = 0.5"`` (``_dynamics.gains_run``); empty when not recorded.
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
    stats: dict = field(default_factory=dict)
    build: tuple[tuple[str, str], ...] = ()
    gains: tuple[tuple[str, str], ...] = ()
    slides: tuple[SlidingInterval, ...] = ()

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
        if samples:
            out["samples"] = {
                "t": self.t.tolist(),
                "mode": self.modes.astype(int).tolist(),
                "states": self.states.tolist(),
                "points": self.points.tolist(),
                "costs": self.costs.tolist(),
            }
        return out

    def to_json(self, *, samples: bool = True, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(samples=samples), indent=indent, allow_nan=False)
