"""Statistics of a finished run, read from its samples (numpy only, no dynamics).

Contract: :func:`run_stats` takes a :class:`~hybridform.model.spec.Model` and a
:class:`~hybridform.simulation._trajectory.Trajectory` and returns a frozen :class:`RunStats`.
Nothing is re-simulated or re-integrated: every number is a reduction over the stored
samples ``t``, ``states``, ``points``, ``modes``, ``costs`` and the stored events. So
minima (clearance, separation) are minima *over the samples*; between two samples the
true continuous-time value can be smaller. Reports say so next to the number.

Geometry conventions (the README's conventions, hybridform.model.spec):

* Bodies are discs of radius ``team.radius`` centred at the robot's position ``p_i``
  (``states[..., :2]``; for single integrators the state *is* the position).
* Obstacle clearance is the gap between body surface and obstacle surface,
  ``‖p_i − c_o‖ − r_o − radius`` (negative = overlap).
* Robot separation is the centre-to-centre distance ``‖p_i − p_k‖``; the body gap is that
  minus ``2·radius``.
* The goal is reached when the stop rule of ``goal.target`` holds at a sample
  (:func:`goal_distance` ≤ ``goal.stop_radius``): every robot's *output point* ``x_i``
  (``points``, the controlled point) within it of the goal, the team's centroid of the
  output points, or every output point within it of its slot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridform.model.geometry import goal_slots
from hybridform.model.spec import GoalTarget, Model
from hybridform.simulation._trajectory import Trajectory

__all__ = ["Dwell", "EventFlags", "Extremum", "RunStats", "run_stats", "obstacle_clearance", "centre_separation",
           "goal_distance", "GRAZING_RTOL"]

#: An event whose guard rate satisfies ``|dh/dt| ≤ GRAZING_RTOL · max(1, max_j |G_j|)`` is
#: flagged as grazing (tangential crossing, a candidate sliding surface). 1e-6 is far
#: below the rates of transversal crossings seen on formation models (≈1e-3 … 1e1 per
#: second) and far above the ≈1e-10 accuracy with which the guard is located.
GRAZING_RTOL = 1e-6


@dataclass(frozen=True)
class Dwell:
    """One stay in a mode: ``[start, end]`` [s]; ``censored`` when the run ended in it.

    ``robot``: under robot scope, the robot (0-based) whose own stay this is; ``None`` for
    a team-scope stay or for the team view of a robot-scope run (the formation most robots
    hold, ``Trajectory.modes``)."""

    mode: str
    mode_index: int
    start: float
    end: float
    censored: bool
    robot: int | None = None

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class EventFlags:
    """Why an event looks like chattering.

    ``rapid``: it came less than ``switching.chatter_window`` after the previous switch.
    ``reversal``: it undid the previous switch (k → j right after j → k) within the window.
    ``burst``: it belongs to a run of ``chatter_count`` switches inside one window.
    Under robot scope "the previous switch" is the same robot's previous switch and a
    burst counts one robot's switches (the rule the simulator applies per robot): two
    robots switching close together is coordination, not chattering.
    ``grazing``: ``|guard_rate|`` is negligible (see :data:`GRAZING_RTOL`) or unknown.
    """

    rapid: bool = False
    reversal: bool = False
    burst: bool = False
    grazing: bool = False

    def words(self) -> tuple[str, ...]:
        return tuple(n for n in ("rapid", "reversal", "burst", "grazing") if getattr(self, n))


@dataclass(frozen=True)
class Extremum:
    """A minimum over the samples: its value, when, and who (0-based indices)."""

    value: float
    t: float
    robot: int
    other: int  # obstacle index (clearance) or second robot (separation)


@dataclass(frozen=True)
class RunStats:
    """Everything the report states about a run; see the module docstring for definitions.

    Attributes
    ----------
    t_start, t_end : float
        First and last sample time [s].
    samples : int
    switches : int
        Number of events.
    dwells : tuple of Dwell
        Consecutive stays, in time order (the last one is censored). Under robot scope the
        team view: stays of the formation most robots hold (``Trajectory.modes``), with
        consecutive equal formations merged.
    robot_dwells : tuple of Dwell
        Robot scope: every robot's own stays (robot by robot, each in time order, its last
        one censored); empty under team scope.
    scope : str
        ``"team"`` or ``"robot"``.
    event_flags : tuple of EventFlags
        One per event.
    chattering : bool
        Any event flagged rapid, reversal or burst, or the run stopped for chattering.
    clearance : Extremum or None
        Minimum body-to-obstacle gap [m]; None without obstacles. Non-finite samples
        (the last row of a failed run) are ignored here and in ``separation``.
    separation : Extremum or None
        Minimum centre-to-centre robot distance [m]; None for a single robot.
    body_gap : float or None
        ``separation.value − 2·radius`` [m].
    time_to_goal : float or None
        First sample time [s] at which the stop rule of ``goal.target`` holds
        (:func:`goal_distance` within the stop radius); None if never (or no goal).
    final_goal_distance : float or None
        :func:`goal_distance` at the last sample [m] (what the stop rule measures); None
        without a goal.
    final_centroid_distance : float or None
        Distance of the team's centroid (of the output points) to the goal at the last
        sample [m], whatever the target; None without a goal.
    path_lengths : tuple of float
        Polyline length of each robot's output point [m].
    final_mode : str
    final_costs : tuple of float
    termination : str
        The termination message (with detail, if any).
    sliding : tuple of (str, str, float, float, str)
        Filippov sliding intervals (``[switching] sliding = "filippov"``): the two
        formations, start and end [s], and the formation the run left into ("" when it
        ended on the surface). The stored rows show the first formation meanwhile, so
        ``dwells`` count that time as its stay.
    """

    t_start: float
    t_end: float
    samples: int
    switches: int
    dwells: tuple[Dwell, ...]
    event_flags: tuple[EventFlags, ...]
    chattering: bool
    clearance: Extremum | None
    separation: Extremum | None
    body_gap: float | None
    time_to_goal: float | None
    final_goal_distance: float | None
    final_centroid_distance: float | None
    path_lengths: tuple[float, ...]
    final_mode: str
    final_costs: tuple[float, ...]
    termination: str
    sliding: tuple[tuple[str, str, float, float, str], ...] = ()
    robot_dwells: tuple[Dwell, ...] = ()
    scope: str = "team"

    @property
    def sliding_time(self) -> float:
        """Total time on sliding surfaces [s] (0 without Filippov sliding)."""
        return float(sum(end - start for _, _, start, end, _ in self.sliding))

    @property
    def shortest_dwell(self) -> Dwell | None:
        """The shortest *completed* stay (censored last stays excluded): under robot scope a
        robot's own stay (:attr:`robot_dwells`), else a team stay; None without switches."""
        done = [d for d in (self.robot_dwells if self.scope == "robot" else self.dwells) if not d.censored]
        return min(done, key=lambda d: d.duration) if done else None

    @property
    def min_dwell(self) -> float | None:
        """Duration of :attr:`shortest_dwell` [s]; None without switches."""
        d = self.shortest_dwell
        return None if d is None else d.duration

    def dwell_totals(self) -> dict[str, float]:
        """Total time spent in each mode [s] (modes never visited: 0)."""
        out: dict[str, float] = {}
        for d in self.dwells:
            out[d.mode] = out.get(d.mode, 0.0) + d.duration
        return out

    def to_dict(self) -> dict:
        def ext(e):
            return None if e is None else {"value": e.value, "t": e.t, "robot": e.robot + 1, "other": e.other + 1}

        def dwell(d):
            out = {"mode": d.mode, "start": d.start, "end": d.end, "duration": d.duration, "censored": d.censored}
            return out if d.robot is None else {"robot": d.robot + 1, **out}

        extra = {}
        if self.scope == "robot":
            short = self.shortest_dwell
            extra = {"scope": "robot", "robot_dwells": [dwell(d) for d in self.robot_dwells],
                     "min_dwell_robot": None if short is None else short.robot + 1}
        return {**extra,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "samples": self.samples,
            "switches": self.switches,
            "dwells": [dwell(d) for d in self.dwells],
            "min_dwell": self.min_dwell,
            "event_flags": [list(f.words()) for f in self.event_flags],
            "chattering": self.chattering,
            "min_obstacle_clearance": ext(self.clearance),
            "min_robot_separation": ext(self.separation),
            "min_body_gap": self.body_gap,
            "time_to_goal": self.time_to_goal,
            "final_goal_distance": self.final_goal_distance,
            "final_centroid_distance": self.final_centroid_distance,
            "path_lengths": list(self.path_lengths),
            "final_mode": self.final_mode,
            "final_costs": list(self.final_costs),
            "termination": self.termination,
            "sliding": [{"between": [a, b], "start": t0, "end": t1, "exit": ex} for a, b, t0, t1, ex in self.sliding],
            "sliding_time": self.sliding_time,
        }


def _team_view(traj: Trajectory) -> tuple[Dwell, ...]:
    """Robot scope: the stays of ``Trajectory.modes`` (the formation most robots hold),
    from the samples; a change between rows k and k+1 is placed at ``t[k+1]`` (at a
    switch both rows share the switch time)."""
    names = traj.mode_names
    t = np.asarray(traj.t, dtype=float)
    m = np.asarray(traj.modes, dtype=int)
    out, start = [], float(t[0])
    for k in np.flatnonzero(m[1:] != m[:-1]):
        out.append(Dwell(names[int(m[k])], int(m[k]), start, float(t[k + 1]), False))
        start = float(t[k + 1])
    out.append(Dwell(names[int(m[-1])], int(m[-1]), start, float(t[-1]), True))
    return tuple(out)


def _robot_dwells(traj: Trajectory) -> tuple[Dwell, ...]:
    """Robot scope: each robot's own stays, from its first row and its own events."""
    names = traj.mode_names
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    first = np.asarray(traj.robot_modes, dtype=int)[0]
    out = []
    for i in range(len(first)):
        cur, start = int(first[i]), t0
        for ev in traj.events:
            if ev.robot != i:
                continue
            out.append(Dwell(names[cur], cur, start, float(ev.t), False, robot=i))
            cur = ev.target_index if ev.target_index >= 0 else names.index(ev.target)
            start = float(ev.t)
        out.append(Dwell(names[cur], cur, start, t1, True, robot=i))
    return tuple(out)


def _robot_scope(traj: Trajectory) -> bool:
    return traj.robot_modes is not None and all(e.robot is not None for e in traj.events)


def _dwells(traj: Trajectory) -> tuple[Dwell, ...]:
    if _robot_scope(traj):
        return _team_view(traj)
    names = traj.mode_names
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    cur = int(traj.modes[0])
    start = t0
    out = []
    for ev in traj.events:
        out.append(Dwell(names[cur], cur, start, float(ev.t), False))
        cur = ev.target_index if ev.target_index >= 0 else names.index(ev.target)
        start = float(ev.t)
    out.append(Dwell(names[cur], cur, start, t1, True))
    return tuple(out)


def _flags(model: Model, traj: Trajectory) -> tuple[EventFlags, ...]:
    win = model.switching.chatter_window
    count = model.switching.chatter_count
    # the switches that count together: the team's, or under robot scope each robot's own
    if _robot_scope(traj):
        groups: dict = {}
        for k, ev in enumerate(traj.events):
            groups.setdefault(ev.robot, []).append(k)
        chains = list(groups.values())
    else:
        chains = [list(range(len(traj.events)))]
    burst = np.zeros(len(traj.events), dtype=bool)
    previous = {}
    for chain in chains:
        times = np.array([traj.events[k].t for k in chain], dtype=float)
        previous.update(zip(chain[1:], chain[:-1]))
        if count >= 2 and len(times) >= count:
            # switches q .. q+count-1 of the chain lie inside one window of length `win`
            for q in range(len(times) - count + 1):
                if times[q + count - 1] - times[q] <= win:
                    burst[chain[q:q + count]] = True
    out = []
    for k, ev in enumerate(traj.events):
        rapid = reversal = False
        if k in previous:
            prev = traj.events[previous[k]]
            rapid = ev.t - prev.t < win
            reversal = rapid and ev.source == prev.target and ev.target == prev.source
        scale = max([1.0] + [abs(c) for c in ev.costs if np.isfinite(c)])
        rate = ev.guard_rate
        grazing = (not np.isfinite(rate)) or abs(rate) <= GRAZING_RTOL * scale
        out.append(EventFlags(rapid=bool(rapid), reversal=bool(reversal), burst=bool(burst[k]),
                              grazing=bool(grazing)))
    return tuple(out)


def _bodies(traj: Trajectory) -> np.ndarray:
    return np.asarray(traj.states, dtype=float)[..., :2]


def _argmin(a: np.ndarray) -> int:
    """Flat index of the smallest finite entry: a failed run can end on a non-finite row,
    which must not win the minimum (np.argmin returns the first NaN)."""
    return int(np.argmin(np.where(np.isfinite(a), a, np.inf)))


def obstacle_clearance(model: Model, traj: Trajectory) -> Extremum | None:
    """Smallest body-surface-to-obstacle-surface gap [m] over the samples (None without obstacles)."""
    if not model.obstacles:
        return None
    p = _bodies(traj)  # (T, N, 2)
    c = np.array([o.center for o in model.obstacles], dtype=float)  # (O, 2)
    r = np.array([o.radius for o in model.obstacles], dtype=float)
    gap = np.linalg.norm(p[:, :, None, :] - c[None, None], axis=-1) - r - model.team.radius  # (T, N, O)
    if not np.isfinite(gap).any():
        return None
    ti, i, o = np.unravel_index(_argmin(gap), gap.shape)
    return Extremum(float(gap[ti, i, o]), float(traj.t[ti]), int(i), int(o))


def centre_separation(traj: Trajectory) -> Extremum | None:
    """Smallest centre-to-centre distance between two robots [m] over the samples (None for one robot)."""
    p = _bodies(traj)
    n = p.shape[1]
    if n < 2:
        return None
    iu, ku = np.triu_indices(n, 1)
    d = np.linalg.norm(p[:, iu] - p[:, ku], axis=-1)  # (T, P)
    if not np.isfinite(d).any():
        return None
    ti, j = np.unravel_index(_argmin(d), d.shape)
    return Extremum(float(d[ti, j]), float(traj.t[ti]), int(iu[j]), int(ku[j]))


def goal_distance(model: Model, traj: Trajectory) -> np.ndarray:
    """What the stop rule of ``goal.target`` measures, per sample ``(T,)`` [m]: the largest
    distance of a robot's output point to the goal (``"each"``), the distance of the team's
    centroid (``"centroid"``), or the largest distance of a robot to its slot in the
    sample's formation (``"slots"``). The run stops when it is within ``stop_radius``."""
    g = np.asarray(model.goal.position, dtype=float)
    x = np.asarray(traj.points, dtype=float)  # (T, N, 2)
    if model.goal.target is GoalTarget.CENTROID:
        return np.linalg.norm(x.mean(axis=1) - g, axis=-1)
    if model.goal.target is GoalTarget.SLOTS:
        off = np.stack(goal_slots(model))  # (M, N, 2)
        x = x - off[np.asarray(traj.modes, dtype=int)]
    return np.linalg.norm(x - g, axis=-1).max(axis=1)


def _time_to_goal(model: Model, traj: Trajectory) -> float | None:
    if model.goal is None:
        return None
    inside = goal_distance(model, traj) <= model.goal.stop_radius
    hit = np.flatnonzero(inside)
    return float(traj.t[hit[0]]) if len(hit) else None


def run_stats(model: Model, traj: Trajectory) -> RunStats:
    """Reduce a trajectory's samples to the numbers a report states (see module docstring).

    Raises
    ------
    ValueError
        If the trajectory has no samples or its arrays disagree in length.
    """
    t = np.asarray(traj.t, dtype=float)
    if t.ndim != 1 or len(t) == 0:
        raise ValueError("trajectory has no samples (t must be a non-empty 1-D array)")
    for name in ("states", "points", "modes", "costs"):
        arr = np.asarray(getattr(traj, name))
        if arr.shape[0] != len(t):
            raise ValueError(f"trajectory.{name} has {arr.shape[0]} rows for {len(t)} sample times")
    flags = _flags(model, traj)
    chattering = traj.termination.key == "chattering" or any(f.rapid or f.reversal or f.burst for f in flags)
    sep = centre_separation(traj)
    seg = np.linalg.norm(np.diff(np.asarray(traj.points, dtype=float), axis=0), axis=-1)  # (T-1, N)
    seg = np.where(np.isfinite(seg), seg, 0.0)
    term = traj.termination.value + (f" ({traj.detail})" if traj.detail else "")
    last = int(traj.modes[-1])
    return RunStats(
        t_start=float(t[0]),
        t_end=float(t[-1]),
        samples=len(t),
        switches=len(traj.events),
        dwells=_dwells(traj),
        event_flags=flags,
        chattering=bool(chattering),
        clearance=obstacle_clearance(model, traj),
        separation=sep,
        body_gap=None if sep is None else sep.value - 2.0 * model.team.radius,
        time_to_goal=_time_to_goal(model, traj),
        final_goal_distance=None if model.goal is None else float(goal_distance(model, traj)[-1]),
        final_centroid_distance=None if model.goal is None else float(np.linalg.norm(
            np.asarray(traj.points, dtype=float)[-1].mean(axis=0) - np.asarray(model.goal.position, dtype=float))),
        path_lengths=tuple(float(x) for x in seg.sum(axis=0)),
        final_mode=traj.mode_names[last],
        final_costs=tuple(float(c) for c in np.asarray(traj.costs)[-1]),
        termination=term,
        sliding=tuple((sl.source, sl.target, float(sl.start), float(sl.end), sl.exit)
                      for sl in getattr(traj, "slides", ())),
        robot_dwells=_robot_dwells(traj) if _robot_scope(traj) else (),
        scope="robot" if _robot_scope(traj) else "team",
    )
