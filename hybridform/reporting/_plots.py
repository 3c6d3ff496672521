"""Report figures (matplotlib, headless): formation shapes, trajectory, costs, mode timeline.

Contract: every public function takes plain results — a :class:`~hybridform.model.spec.Model`,
a :class:`~hybridform.simulation._trajectory.Trajectory`, the formation targets from
:func:`hybridform.model.summary.summarise` — and returns a :class:`matplotlib.figure.Figure`.
Nothing here integrates, solves or prints. Figures are built on ``Figure`` objects
directly, never through ``pyplot``, so no global figure registry or interactive backend
is touched (rendering uses the Agg/SVG canvases whatever ``MPLBACKEND`` says).

The colours of modes and robots are fixed here (:data:`MODE_COLOURS`,
:data:`ROBOT_COLOURS`) and reused by the HTML animation, so a formation has one colour
everywhere in a report.
"""

from __future__ import annotations

import functools
import io

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from hybridform.model.geometry import goal_slots
from hybridform.model.spec import GoalTarget, Model
from hybridform.simulation import Trajectory

__all__ = [
    "MODE_COLOURS",
    "ROBOT_COLOURS",
    "mode_colour",
    "robot_colour",
    "formation_shapes",
    "trajectory_plot",
    "cost_plot",
    "guard_series",
    "guard_window",
    "mode_timeline",
    "robot_timeline",
    "robot_cost_plot",
    "ROBOT_COST_PANELS",
    "render",
    "drawable",
    "formation_label",
    "robot_label",
    "figure_names",
]

#: Tableau-10 hues for formations (declaration order), cycled when there are more.
MODE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
                "#bcbd22", "#7f7f7f")
#: Darker, distinct hues for robots (paths, bodies).
ROBOT_COLOURS = ("#333333", "#b8860b", "#008b8b", "#8b008b", "#556b2f", "#a0522d", "#483d8b", "#2f4f4f")

#: Switches drawn with their number (and, on the trajectory, the team's snapshot) at most;
#: later ones get a plain mark, so a chattering run with hundreds of switches stays legible
#: (the event table lists them all).
MAX_LABELLED_EVENTS = 30

#: Lower clip of log-scale cost plots: a cost of exactly 0 has no logarithm; values below
#: this are drawn at it (and the axis label says so).
LOG_FLOOR = 1e-12


@functools.cache
def _glyphs() -> frozenset[int]:
    """Code points the figure font (matplotlib's default sans, DejaVu Sans) can draw."""
    from matplotlib import font_manager, ft2font  # loaded with the figures

    path = font_manager.findfont(font_manager.FontProperties(family=["sans-serif"]), fallback_to_default=True)
    return frozenset(ft2font.FT2Font(path).get_charmap())


def drawable(text: str) -> bool:
    """Whether the figure font has a glyph for every character of ``text`` (else
    matplotlib draws boxes and warns "Glyph … missing from font")."""
    have = _glyphs()
    return all(ch.isspace() or ord(ch) in have for ch in text)


def _safe(text: str) -> str:
    """``text`` as matplotlib text, not mathtext (a ``$`` is drawn as a dollar sign)."""
    return text.replace("$", r"\$")


def formation_label(model: Model, j: int) -> str:
    """Formation ``j``'s name as figures show it: as written, or ``F{j+1}`` when the figure
    font cannot draw it (CJK, emoji); :func:`figure_names` lists such replacements."""
    name = model.formations[j].name
    return _safe(name) if drawable(name) else f"F{j + 1}"


def robot_label(model: Model, i: int) -> str:
    """Robot ``i``'s name as figures show it: as written, or ``#{i+1}`` when undrawable."""
    name = model.team.robot_name(i)
    return _safe(name) if drawable(name) else f"#{i + 1}"


def figure_names(model: Model) -> list[tuple[str, str]]:
    """``(label, name)`` of every name the figures show replaced (see :func:`formation_label`),
    for the captions: the page and ``report.md`` print the names as written."""
    out = [(f"F{j + 1}", f.name) for j, f in enumerate(model.formations) if not drawable(f.name)]
    return out + [(f"#{i + 1}", model.team.robot_name(i)) for i in range(model.team.robots)
                  if not drawable(model.team.robot_name(i))]


def mode_colour(j: int) -> str:
    return MODE_COLOURS[j % len(MODE_COLOURS)]


def robot_colour(i: int) -> str:
    return ROBOT_COLOURS[i % len(ROBOT_COLOURS)]


def _event_mode_index(traj: Trajectory, ev, attr: str) -> int:
    idx = getattr(ev, f"{attr}_index")
    return idx if idx >= 0 else traj.mode_names.index(getattr(ev, attr))


def formation_shapes(model: Model, targets: list[np.ndarray]) -> Figure:
    """Small multiples: each formation's target shape, constrained pairs labelled with Δ.

    Parameters
    ----------
    targets : list of ndarray (N, 2)
        A realisation of each formation's target (``checks.summarise(model).formations[j].target``).
    """
    m = len(model.formations)
    cols = min(m, 4)
    rows = -(-m // cols)
    fig = Figure(figsize=(2.6 * cols + 0.4, 2.9 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[m:]:
        ax.set_visible(False)
    for j, (f, ax) in enumerate(zip(model.formations, axes[:m], strict=True)):
        pts = np.asarray(targets[j], dtype=float)
        pts = pts - pts.mean(axis=0)
        col = mode_colour(j)
        for (i, k), d in zip(f.pairs, f.distances, strict=True):
            ax.plot(pts[[i, k], 0], pts[[i, k], 1], "-", color=col, lw=1.6, zorder=1)
            mid = 0.5 * (pts[i] + pts[k])
            ax.text(mid[0], mid[1], f"{d:.3g}", fontsize=7, color=col, ha="center", va="center",
                    bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8), zorder=2)
        for i, p in enumerate(pts):
            ax.add_patch(Circle(p, 0.06 * max(1.0, np.ptp(pts, axis=0).max()), color=robot_colour(i), zorder=3))
            ax.annotate(robot_label(model, i), p, xytext=(4, 4), textcoords="offset points", fontsize=8)
        ax.set_title(formation_label(model, j), fontsize=10, color=col)
        ax.set_aspect("equal", adjustable="datalim")
        ax.margins(0.25)
        ax.set_xticks([])
        ax.set_yticks([])
    return fig


def trajectory_plot(model: Model, traj: Trajectory) -> Figure:
    """Paths of the output points, obstacles, goal, and numbered switch markers.

    At each switch the team is drawn at its event positions with the edges of the
    formation it switches *to*; the marker number is the event's row in the event table.
    """
    fig = Figure(figsize=(7.0, 6.2), layout="constrained")
    ax = fig.subplots()
    pts = np.asarray(traj.points, dtype=float)
    for o, ob in enumerate(model.obstacles):
        ax.add_patch(Circle(ob.center, ob.radius, fc="#bbbbbb", ec="#555555", lw=1, zorder=1))
        ax.annotate(f"O{o + 1}", ob.center, ha="center", va="center", fontsize=7, color="#222222", zorder=2)
    if model.goal is not None:
        g = model.goal.position
        ax.add_patch(Circle(g, model.goal.stop_radius, fill=False, ls="--", ec="#2ca02c", lw=1, zorder=1))
        ax.plot([g[0]], [g[1]], marker="*", ms=14, color="#2ca02c", ls="none", zorder=4, label="goal")
        if model.goal.target is GoalTarget.CENTROID:  # what the behaviour and the stop rule act on
            c = pts.mean(axis=1)
            ax.plot(c[:, 0], c[:, 1], ":", color="#2ca02c", lw=1.2, zorder=3, label="centroid")
        elif model.goal.target is GoalTarget.SLOTS:  # the slots of the final formation
            sl = np.asarray(g, dtype=float) + goal_slots(model)[int(traj.modes[-1])]
            ax.plot(sl[:, 0], sl[:, 1], "+", color="#2ca02c", ms=9, ls="none", zorder=4, label="slots (final formation)")
    # colour each path segment by the active mode would need a LineCollection per robot;
    # a plain path per robot plus event snapshots reads better at lab-meeting size.
    for i in range(pts.shape[1]):
        ax.plot(pts[:, i, 0], pts[:, i, 1], "-", color=robot_colour(i), lw=1.2, zorder=3,
                label=f"robot {robot_label(model, i)}" if pts.shape[1] <= 10 else None)
        ax.plot(pts[0, i, 0], pts[0, i, 1], "o", color=robot_colour(i), ms=5, zorder=4)
        ax.plot(pts[-1, i, 0], pts[-1, i, 1], "s", color=robot_colour(i), ms=5, zorder=4)
    for k, ev in enumerate(traj.events):
        if not ev.positions:
            continue
        q = np.asarray(ev.positions, dtype=float)
        j = _event_mode_index(traj, ev, "target")
        if k >= MAX_LABELLED_EVENTS:
            c = q.mean(axis=0)
            ax.plot([c[0]], [c[1]], "x", color=mode_colour(j), ms=4, zorder=6)
            continue
        f = model.formations[j]
        for a, b in f.pairs:
            ax.plot(q[[a, b], 0], q[[a, b], 1], "--", color=mode_colour(j), lw=0.9, zorder=5)
        ax.plot(q[:, 0], q[:, 1], "o", color=mode_colour(j), ms=3, zorder=6)
        c = q.mean(axis=0)
        ax.annotate(str(k + 1), c, xytext=(0, 0), textcoords="offset points", ha="center", va="center",
                    fontsize=8, color="white", weight="bold", zorder=7,
                    bbox=dict(boxstyle="circle,pad=0.25", fc=mode_colour(j), ec="black", lw=0.6))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.6)
    title = "output points x_i: start o, end \u25a0, switches numbered (edges of the new formation)"
    if len(traj.events) > MAX_LABELLED_EVENTS:
        title += f"; switches after #{MAX_LABELLED_EVENTS}: \u00d7"
    ax.set_title(title, fontsize=9)
    fig.legend(loc="outside right upper", fontsize=8)
    return fig


def _row_segments(t: np.ndarray, modes: np.ndarray) -> dict[int, list[tuple[float, float]]]:
    """Stays in each mode from per-row modes (a change between two rows at one time is a jump)."""
    out: dict[int, list[tuple[float, float]]] = {}
    if not len(t):
        return out
    start, cur = float(t[0]), int(modes[0])
    for k in range(1, len(t)):
        if int(modes[k]) != cur:
            out.setdefault(cur, []).append((start, max(float(t[k]) - start, 1e-9)))
            start, cur = float(t[k]), int(modes[k])
    out.setdefault(cur, []).append((start, max(float(t[-1]) - start, 1e-9)))
    return out


def _segments(traj: Trajectory) -> dict[int, list[tuple[float, float]]]:
    """Stays in each mode as ``{mode index: [(start, duration), ...]}`` (robot scope: of the
    formation most robots hold, ``traj.modes``)."""
    if traj.robot_modes is not None:
        return _row_segments(np.asarray(traj.t, dtype=float), np.asarray(traj.modes))
    t = np.asarray(traj.t, dtype=float)
    starts = [float(t[0])] + [float(e.t) for e in traj.events]
    ends = [float(e.t) for e in traj.events] + [float(t[-1])]
    modes = [int(traj.modes[0])] + [_event_mode_index(traj, e, "target") for e in traj.events]
    out: dict[int, list[tuple[float, float]]] = {}
    for a, b, j in zip(starts, ends, modes, strict=True):
        out.setdefault(j, []).append((a, max(b - a, 1e-9)))
    return out


def _shade_modes(ax, traj: Trajectory, alpha: float = 0.08) -> None:
    # one collection per mode, spanning the axes' height: hundreds of switches stay cheap
    for j, segs in _segments(traj).items():
        ax.broken_barh(segs, (0, 1), transform=ax.get_xaxis_transform(), color=mode_colour(j), alpha=alpha, lw=0)


def _mark_events(ax, traj: Trajectory, *, numbers: bool) -> None:
    times = np.array([ev.t for ev in traj.events], dtype=float)
    if not len(times):
        return
    head = times[:MAX_LABELLED_EVENTS]
    ax.vlines(head, 0, 1, transform=ax.get_xaxis_transform(), colors="black", lw=0.7, linestyles=":")
    if len(times) > MAX_LABELLED_EVENTS:
        ax.vlines(times[MAX_LABELLED_EVENTS:], 0, 1, transform=ax.get_xaxis_transform(), colors="black", lw=0.3,
                  linestyles=":")
    if numbers:
        for k, t in enumerate(head):
            ax.annotate(str(k + 1), (t, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                        textcoords="offset points", fontsize=7)


#: How many switches the costs figure explains with a guard panel of their own.
GUARD_PANELS = 4


def guard_window(traj: Trajectory, k: int) -> tuple[float, float]:
    """The time window of switch ``k``'s guard panel: half the time to the neighbouring
    switches (or run ends) on each side, at most 1 s, widened to hold a few samples."""
    t = np.asarray(traj.t, dtype=float)
    times = [ev.t for ev in traj.events]
    te = times[k]
    before = te - (times[k - 1] if k > 0 else float(t[0]))
    after = (times[k + 1] if k + 1 < len(times) else float(t[-1])) - te
    lo, hi = te - min(1.0, 0.5 * before), te + min(1.0, 0.5 * after)
    i = int(np.searchsorted(t, te))
    lo = min(lo, float(t[max(i - 4, 0)]))
    hi = max(hi, float(t[min(i + 4, len(t) - 1)]))
    return lo, hi


def guard_series(traj: Trajectory, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(t, h)`` in :func:`guard_window` of switch ``k``: the guard it crossed, read from
    the stored costs (nothing re-evaluated). A team switch crosses the team guard
    ``h = G_to(V_to) − G_from(V_from)`` (``Trajectory.costs``); a robot's switch (robot
    scope) crosses its own local guard ``h^i = G_to(V_to^i) − G_from(V_from^i)``
    (``Trajectory.robot_costs[:, i]``), the one that is 0 at its switch."""
    ev = traj.events[k]
    src, dst = _event_mode_index(traj, ev, "source"), _event_mode_index(traj, ev, "target")
    t = np.asarray(traj.t, dtype=float)
    if ev.robot is not None and traj.robot_costs is not None:
        g = np.asarray(traj.robot_costs, dtype=float)[:, ev.robot, :]
    else:
        g = np.asarray(traj.costs, dtype=float)
    lo, hi = guard_window(traj, k)
    on = (t >= lo) & (t <= hi)
    return t[on], g[on, dst] - g[on, src]


def cost_plot(model: Model, traj: Trajectory) -> Figure:
    """Why each switch happened: V_j(t) of every formation on a log axis (modes shaded,
    switches marked), and below, for the first :data:`GUARD_PANELS` switches, the guard
    each one crossed (:func:`guard_series`: under robot scope the switching robot's own
    local guard), on a linear axis around the switch (it falls through 0, or through
    −hysteresis, at the dotted line).

    V_j is read back from the stored costs through the (affine) cost map,
    ``V_j = (G_j − cost_offset_j) / cost_scale_j``; nothing is re-evaluated.
    """
    t = np.asarray(traj.t, dtype=float)
    g = np.asarray(traj.costs, dtype=float)
    shown = min(len(traj.events), GUARD_PANELS)
    fig = Figure(figsize=(8.0, 5.4), layout="constrained")
    grid = fig.add_gridspec(2, max(shown, 1), height_ratios=(1.1, 1.0))
    ax_v = fig.add_subplot(grid[0, :])
    for j, f in enumerate(model.formations):
        v = (g[:, j] - f.cost_offset) / f.cost_scale
        ax_v.plot(t, np.maximum(v, LOG_FLOOR), color=mode_colour(j), lw=1.3, label=formation_label(model, j))
    ax_v.set_yscale("log")
    _shade_modes(ax_v, traj)
    _mark_events(ax_v, traj, numbers=True)
    ax_v.set_ylabel("V_j (formation error)")
    ax_v.set_xlabel(f"t [s]   (shading: active formation; dotted: switches; values below {LOG_FLOOR:g} drawn at "
                    f"{LOG_FLOOR:g})", fontsize=8)
    ax_v.grid(True, which="major", lw=0.3, alpha=0.6)
    # outside the axes: loc="best" scans every artist (seconds with hundreds of switches)
    fig.legend(loc="outside right upper", fontsize=8, title="formation", title_fontsize=8)
    hyst = float(model.switching.hysteresis)
    if not shown:
        ax = fig.add_subplot(grid[1, 0])
        ax.axis("off")
        ax.text(0.5, 0.5, "no switch in this run: no guard was crossed", ha="center", va="center",
                transform=ax.transAxes, fontsize=9)
        return fig
    for k in range(shown):
        ax = fig.add_subplot(grid[1, k])
        ev = traj.events[k]
        ts, h = guard_series(traj, k)
        ax.plot(ts, h, color=mode_colour(_event_mode_index(traj, ev, "target")), lw=1.3, marker=".", ms=2.5)
        ax.axhline(0.0, color="black", lw=0.6)
        if hyst > 0:
            ax.axhline(-hyst, color="black", lw=0.6, ls="--")
        ax.axvline(ev.t, color="black", lw=0.7, ls=":")
        who = "" if ev.robot is None else f"robot {robot_label(model, ev.robot)}: "
        src, dst = _event_mode_index(traj, ev, "source"), _event_mode_index(traj, ev, "target")
        ax.set_title(f"{k + 1}: {who}{formation_label(model, src)} → {formation_label(model, dst)}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
        ax.set_xlabel("t [s]", fontsize=7)
        if k == 0:
            ax.set_ylabel("G_to − G_from" if ev.robot is None else "local G_to^i − G_from^i", fontsize=8)
        ax.grid(True, lw=0.3, alpha=0.6)
    return fig


def robot_timeline(model: Model, traj: Trajectory) -> Figure:
    """Robot scope: every robot's formation over time, one lane per robot (coloured by
    formation), intervals in which the robots disagree shaded."""
    t = np.asarray(traj.t, dtype=float)
    n = model.team.robots
    rm = np.asarray(traj.robot_modes)
    fig = Figure(figsize=(8.0, 0.4 * n + 1.2), layout="constrained")
    ax = fig.subplots()
    for d in traj.disagreements:
        ax.axvspan(d.start, d.end, color="gold", alpha=0.35, lw=0)
    for i in range(n):
        for j, segs in _row_segments(t, rm[:, i]).items():
            ax.broken_barh(segs, (i - 0.35, 0.7), color=mode_colour(j))
    for j in range(len(model.formations)):
        ax.plot([], [], lw=6, color=mode_colour(j), label=formation_label(model, j))
    ax.set_yticks(range(n), [f"robot {robot_label(model, i)}" for i in range(n)])
    ax.set_ylim(n - 0.5, -0.5)
    ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    ax.set_xlabel("t [s]   (shaded: robots in different formations)")
    ax.grid(True, axis="x", lw=0.3, alpha=0.6)
    fig.legend(loc="outside right upper", fontsize=8, title="formation", title_fontsize=8)
    return fig


#: Robot scope: robots with a panel of their own local errors V_j^i (the first ones, in
#: robot order; the caption names how many were left out).
ROBOT_COST_PANELS = 12


def robot_cost_plot(model: Model, traj: Trajectory) -> Figure:
    """Robot scope: what each robot switches on. One panel per robot (the first
    :data:`ROBOT_COST_PANELS`): its local formation errors V_j^i(t) of every formation on a
    log axis, read back from ``traj.robot_costs`` through the affine cost map
    ``V_j^i = (G_j(V_j^i) − cost_offset_j) / cost_scale_j``; background: the robot's own
    formation; dotted lines: its own switches."""
    t = np.asarray(traj.t, dtype=float)
    rc = np.asarray(traj.robot_costs, dtype=float)
    rm = np.asarray(traj.robot_modes)
    n = min(model.team.robots, ROBOT_COST_PANELS)
    cols = 1 if n == 1 else 2
    rows = -(-n // cols)
    fig = Figure(figsize=(8.0, 1.9 * rows + 0.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False)).ravel()
    for i in range(n):
        ax = axes[i]
        for j, f in enumerate(model.formations):
            v = (rc[:, i, j] - f.cost_offset) / f.cost_scale
            ax.plot(t, np.maximum(v, LOG_FLOOR), color=mode_colour(j), lw=1.2,
                    label=formation_label(model, j) if i == 0 else None)
        for j, segs in _row_segments(t, rm[:, i]).items():
            ax.broken_barh(segs, (0, 1), transform=ax.get_xaxis_transform(), color=mode_colour(j), alpha=0.1, lw=0)
        for ev in traj.events:
            if ev.robot == i:
                ax.axvline(ev.t, color="black", lw=0.6, ls=":")
        ax.set_yscale("log")
        ax.set_title(f"robot {robot_label(model, i)}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", lw=0.3, alpha=0.6)
        if i % cols == 0:
            ax.set_ylabel("V_j^i", fontsize=8)
    for ax in axes[n:]:
        ax.axis("off")
    for ax in axes[max(n - cols, 0):n]:  # the lowest panel of each column (sharex hid the rest's ticks)
        ax.set_xlabel("t [s]", fontsize=8)
        ax.xaxis.set_tick_params(labelbottom=True)
    fig.legend(loc="outside right upper", fontsize=8, title="formation", title_fontsize=8)
    return fig


def mode_timeline(model: Model, traj: Trajectory) -> Figure:
    """The active formation over time, one lane per formation, switches numbered (robot
    scope: :func:`robot_timeline`)."""
    if traj.robot_modes is not None:
        return robot_timeline(model, traj)
    t = np.asarray(traj.t, dtype=float)
    m = len(model.formations)
    fig = Figure(figsize=(8.0, 0.55 * m + 1.0), layout="constrained")
    ax = fig.subplots()
    for j, segs in _segments(traj).items():
        ax.broken_barh(segs, (j - 0.35, 0.7), color=mode_colour(j))
    _mark_events(ax, traj, numbers=True)
    ax.set_yticks(range(m), [formation_label(model, j) for j in range(m)])
    ax.set_ylim(m - 0.5, -0.5)
    ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    ax.set_xlabel("t [s]")
    ax.grid(True, axis="x", lw=0.3, alpha=0.6)
    return fig


def render(fig: Figure, fmt: str, *, dpi: int = 110) -> bytes:
    """The figure as ``svg`` or ``png`` bytes, deterministic (no date, fixed SVG ids)."""
    import matplotlib  # for rcParams only; the module already imports matplotlib.figure at the top

    buf = io.BytesIO()
    meta = {"Date": None} if fmt == "svg" else {}
    with matplotlib.rc_context({"svg.hashsalt": "hybridform", "svg.fonttype": "path"}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=meta)
    return buf.getvalue()
