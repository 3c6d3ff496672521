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

import io

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from hybridform.model.geometry import goal_slots
from hybridform.model.spec import GoalTarget, Model
from hybridform.simulation._trajectory import Trajectory

__all__ = [
    "MODE_COLOURS",
    "ROBOT_COLOURS",
    "mode_colour",
    "robot_colour",
    "formation_shapes",
    "trajectory_plot",
    "cost_plot",
    "mode_timeline",
    "render",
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
            ax.annotate(model.team.robot_name(i), p, xytext=(4, 4), textcoords="offset points", fontsize=8)
        ax.set_title(f.name, fontsize=10, color=col)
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
                label=f"robot {model.team.robot_name(i)}" if pts.shape[1] <= 10 else None)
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


def _segments(traj: Trajectory) -> dict[int, list[tuple[float, float]]]:
    """Stays in each mode as ``{mode index: [(start, duration), ...]}``."""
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


def cost_plot(model: Model, traj: Trajectory) -> Figure:
    """V_j(t) and G_j(t) of every formation on log axes, modes shaded, switches marked.

    V_j is read back from the stored costs through the (affine) cost map,
    ``V_j = (G_j − cost_offset_j) / cost_scale_j``; nothing is re-evaluated.
    """
    t = np.asarray(traj.t, dtype=float)
    g = np.asarray(traj.costs, dtype=float)
    fig = Figure(figsize=(8.0, 5.4), layout="constrained")
    ax_v, ax_g = fig.subplots(2, 1, sharex=True)
    for j, f in enumerate(model.formations):
        v = (g[:, j] - f.cost_offset) / f.cost_scale
        ax_v.plot(t, np.maximum(v, LOG_FLOOR), color=mode_colour(j), lw=1.3, label=f.name)
        ax_g.plot(t, np.maximum(g[:, j], LOG_FLOOR), color=mode_colour(j), lw=1.3)
    for ax, what in ((ax_v, "V_j (formation error)"), (ax_g, "G_j (switching cost)")):
        ax.set_yscale("log")
        _shade_modes(ax, traj)
        _mark_events(ax, traj, numbers=ax is ax_v)
        ax.set_ylabel(what)
        ax.grid(True, which="major", lw=0.3, alpha=0.6)
    # outside the axes: loc="best" scans every artist (seconds with hundreds of switches)
    fig.legend(loc="outside right upper", fontsize=8, title="formation", title_fontsize=8)
    ax_g.set_xlabel("t [s]   (shading: active formation; dotted: switches; values below "
                    f"{LOG_FLOOR:g} drawn at {LOG_FLOOR:g})")
    return fig


def mode_timeline(model: Model, traj: Trajectory) -> Figure:
    """The active formation over time, one lane per formation, switches numbered."""
    t = np.asarray(traj.t, dtype=float)
    m = len(model.formations)
    fig = Figure(figsize=(8.0, 0.55 * m + 1.0), layout="constrained")
    ax = fig.subplots()
    for j, segs in _segments(traj).items():
        ax.broken_barh(segs, (j - 0.35, 0.7), color=mode_colour(j))
    _mark_events(ax, traj, numbers=True)
    ax.set_yticks(range(m), [f.name for f in model.formations])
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
