"""The self-contained HTML page of a report (Jinja2 with autoescaping).

Contract: :func:`render_html` takes the finished parts of a report (model, trajectory,
statistics, provenance, figures as bytes, optional certificate) and returns one HTML
string that references nothing outside itself: CSS and JavaScript are inlined from
``hybridform/reporting/templates/``, figures are ``data:`` URIs, the animation reads a JSON island,
and a Content-Security-Policy forbids every fetch, so a forgotten reference fails loudly
in a browser instead of silently phoning out.

Escaping: every user string (model, formation and robot names, causes, certificate
text) goes through Jinja2's autoescape, or through ``|tojson`` (which escapes ``<``,
``>``, ``&`` and ``'``) into the JSON island, whose text the script only ever places with
``textContent``/``fillText``.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from hybridform.model.spec import Dynamics, GoalTarget, InputLaw, Model
from hybridform.model.summary import ModelSummary
from hybridform.reporting import _certificate_view
from hybridform.reporting import _plots as plots
from hybridform.reporting._provenance import Provenance
from hybridform.simulation import RunStats, Termination, Trajectory

__all__ = ["GAINS_NOT_RECORDED", "FigureFile", "render_html", "animation_data", "event_rows", "stat_rows", "outcome", "cert_title", "cert_verdict",
           "fmt", "LAW_TEXT", "MAX_FRAMES", "SENSED_MAX_ROBOTS"]

#: Animation frames embedded in the page at most; longer runs are decimated uniformly in
#: sample index, keeping both samples of every switch. 2,000 frames of a 10-robot team is
#: ≈0.5 MB of JSON, a size a browser parses in milliseconds.
MAX_FRAMES = 2000

#: Teams up to this size carry their sensing graph (the pairs within range) per frame in the
#: animation data: at most 496 pairs a frame, ≈2 MB of JSON over 2,000 frames when every pair
#: is in range. Larger teams leave it out and the page draws the links from the rounded
#: frame positions instead.
SENSED_MAX_ROBOTS = 32

#: Decimals of times [s] and coordinates [m] in the animation data (and of the event rows'
#: ``data-t``, so that clicking a row lands exactly on the switch's frames).
ANIM_DECIMALS = 5

LAW_TEXT = {
    InputLaw.PAPER: "paper (Sec. 3): u1 = min(v0, 1/‖B‖), u2 = C·wrap(φ_B − θ)",
    InputLaw.OFFSET: "offset point (Sec. 2): ẋ_i = sat_v0(B), u = R(θ, l)⁻¹ ẋ_i",
}


@dataclass(frozen=True)
class FigureFile:
    """One figure of the report: its file stem, caption and SVG bytes."""

    stem: str
    caption: str
    svg: bytes

    @property
    def uri(self) -> str:
        return "data:image/svg+xml;base64," + base64.b64encode(self.svg).decode("ascii")


def fmt(v, digits: int = 4) -> str:
    """Numbers for tables: ``digits`` significant digits, "—" for None, "n/a" for NaN."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        v = float(v)
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        return f"{v:.{digits}g}"
    return str(v)


def animation_data(model: Model, traj: Trajectory, *, max_frames: int = MAX_FRAMES) -> tuple[dict, bool]:
    """The JSON island the animation script reads, and whether frames were decimated.

    Times and coordinates are rounded to 1e-5 (s, m): far below a pixel at any zoom the
    canvas offers, and it keeps the page small. The frame list can be empty (no finite
    sample); the script then shows a note instead of a canvas.
    """
    t = np.asarray(traj.t, dtype=float)
    n_t = len(t)
    keep = np.arange(n_t)
    decimated = n_t > max_frames
    if decimated:
        ev_idx = set()
        for ev in traj.events:
            hit = np.flatnonzero(np.isclose(t, ev.t, rtol=0, atol=1e-12))
            ev_idx.update(int(h) for h in hit)
        base = np.unique(np.linspace(0, n_t - 1, max_frames).round().astype(int))
        keep = np.unique(np.concatenate([base, np.array(sorted(ev_idx), dtype=int)]))
    # JSON has no NaN: frames with a non-finite coordinate (a failed run's last row) are
    # left out of the animation; the figures and statistics still show what happened.
    finite = np.isfinite(np.asarray(traj.points, dtype=float)[keep]).all(axis=(1, 2)) & \
        np.isfinite(np.asarray(traj.states, dtype=float)[keep]).all(axis=(1, 2)) & np.isfinite(t[keep])
    decimated = decimated or not finite.all()
    keep = keep[finite]
    states = np.asarray(traj.states, dtype=float)[keep]
    r5 = lambda a: np.round(np.asarray(a, dtype=float), ANIM_DECIMALS).tolist()
    unicycle = states.shape[-1] == 3
    data = {
        "t": r5(t[keep]),
        "mode": np.asarray(traj.modes)[keep].astype(int).tolist(),
        "points": r5(np.asarray(traj.points)[keep]),
        "bodies": r5(states[..., :2]),
        "heading": r5(states[..., 2]) if unicycle else None,
        # G_j per frame, 4 significant digits; null where not finite
        "costs": [[float(f"{c:.4g}") if np.isfinite(c) else None for c in row]
                  for row in np.asarray(traj.costs, dtype=float)[keep]],
        "radius": float(model.team.radius),
        "robots": [{"name": model.team.robot_name(i), "colour": plots.robot_colour(i)}
                   for i in range(model.team.robots)],
        "modes": [{"name": f.name, "colour": plots.mode_colour(j), "pairs": [list(p) for p in f.pairs]}
                  for j, f in enumerate(model.formations)],
        "obstacles": [{"center": list(o.center), "radius": o.radius} for o in model.obstacles],
        "sensing_range": None if model.sensing is None else float(model.sensing.range),
        "sensed": _sensed_pairs(model, np.asarray(traj.points, dtype=float)[keep]),
        "goal": None if model.goal is None else {"position": list(model.goal.position),
                                                 "stop_radius": model.goal.stop_radius,
                                                 "target": model.goal.target.value},
    }
    return data, decimated


def _sensed_pairs(model: Model, points: np.ndarray) -> list[list[int]] | None:
    """The sensing graph of every frame: the pairs (i, k), i < k, 0-based, whose output
    points are within range (‖x_i − x_k‖ ≤ δ, the rule of ``Trajectory.disconnected``),
    from the unrounded positions, flattened to [i1, k1, i2, k2, ...]; None without
    ``[sensing]`` or above :data:`SENSED_MAX_ROBOTS` robots."""
    n = model.team.robots
    if model.sensing is None or n < 2 or n > SENSED_MAX_ROBOTS:
        return None
    d2 = float(model.sensing.range) ** 2
    ii, kk = np.triu_indices(n, 1)
    out = []
    for p in points:
        dv = p[ii] - p[kk]
        on = (dv * dv).sum(axis=1) <= d2
        out.append(np.stack([ii[on], kk[on]], axis=1).ravel().astype(int).tolist())
    return out


#: The gains column when the trajectory did not record them (built outside :func:`hybridform.simulate`).
GAINS_NOT_RECORDED = "not recorded by the run"


def _formation_rows(model: Model, summary: ModelSummary, traj: Trajectory) -> list[dict]:
    ran = dict(traj.gains)
    rows = []
    for j, (f, fs) in enumerate(zip(model.formations, summary.formations, strict=True)):
        pairs = ", ".join(f"{i}–{k}: {fmt(d)}" + (f" ({fmt(w)})" if w != 1.0 else "") for i, k, d, w in fs.pairs)
        cost = f"{fmt(f.cost_scale)}·V" + (f" + {fmt(f.cost_offset)}" if f.cost_offset else "")
        real = ("realisable" if fs.realisable else "NOT realisable") + f" ({fs.realisation_method})"
        rows.append({"name": f.name, "colour": plots.mode_colour(j), "pairs": pairs,
                     "gains": ran.get(f.name, GAINS_NOT_RECORDED),
                     "cost": cost, "realisable": real, "rigidity": fs.rigidity.explain(),
                     "warnings": fs.warnings})
    return rows


def event_rows(model: Model, traj: Trajectory, stats: RunStats) -> list[dict]:
    """Display rows of the event table (also used by the Markdown report)."""
    rows = []
    for k, ev in enumerate(traj.events):
        pos = [f"{model.team.robot_name(i)}: ({p[0]:.3f}, {p[1]:.3f})" for i, p in enumerate(ev.positions)]
        costs = [fmt(c) for c in ev.costs] or ["n/a"] * len(model.formations)
        rows.append({"number": k + 1, "t": f"{ev.t:.6f}", "t_raw": repr(float(np.round(ev.t, ANIM_DECIMALS))),
                     "source": ev.source if ev.robot is None else f"robot {model.team.robot_name(ev.robot)}: {ev.source}",
                     "target": ev.target, "costs": costs, "rate": fmt(ev.guard_rate), "positions": pos,
                     "cause": ev.cause or "—", "flags": ", ".join(stats.event_flags[k].words()) or "—"})
    return rows


def _glance(model: Model, stats: RunStats) -> list[tuple[str, str]]:
    """The header's one-line summary: the numbers people ask for first."""
    out = [("switches", str(stats.switches))]
    if model.goal is not None:
        out.append(("time to goal", "not reached" if stats.time_to_goal is None else f"{fmt(stats.time_to_goal)} s"))
    if stats.clearance is not None:
        out.append(("min obstacle clearance", f"{fmt(stats.clearance.value)} m"))
    if stats.body_gap is not None:
        out.append(("min body gap", f"{fmt(stats.body_gap)} m"))
    out.append(("chattering" + (" (per robot)" if stats.scope == "robot" else ""),
                "yes" if stats.chattering else "no"))
    if stats.scope == "robot":
        out.insert(0, ("scope", f"robot: one automaton per robot ({model.switching.local_cost.value} local costs)"))
    return out


def _chatter_text(model: Model, stats: RunStats) -> str:
    if not stats.chattering:
        whose = "the same robot's previous switch" if stats.scope == "robot" else "the previous one"
        return f"no (no switch within {fmt(model.switching.chatter_window)} s of {whose})"
    flagged = [f"#{k + 1}: {', '.join(w for w in f.words() if w != 'grazing')}"
               for k, f in enumerate(stats.event_flags) if f.rapid or f.reversal or f.burst]
    return "YES — " + ("; ".join(flagged) or "the run stopped for chattering")


def outcome(model: Model, traj: Trajectory, stats: RunStats) -> str:
    """The closing note of a report: the switch times, the final formation and, with a goal,
    how far the team's centroid ended from it."""
    sw = "; ".join(f"{e.t:.6f} s " + ("" if e.robot is None else f"robot {model.team.robot_name(e.robot)} ")
                   + f"{e.source} → {e.target}" for e in traj.events) or "none"
    text = f"Switches: {sw}. The run ends at t = {fmt(stats.t_end)} s in {stats.final_mode}"
    if model.goal is not None:
        text += f", the team's centroid {fmt(stats.final_centroid_distance)} m from the goal"
    return text + f"; termination: {stats.termination}."


def stat_rows(model: Model, stats: RunStats) -> list[tuple[str, str]]:
    """(label, value) rows of the statistics table (also used by the Markdown report)."""
    name = model.team.robot_name
    short = stats.shortest_dwell
    if stats.scope == "robot":
        per_robot = {}  # each completed stay of a robot ends in one of its own switches
        for d in stats.robot_dwells:
            per_robot[d.robot] = per_robot.get(d.robot, 0) + (not d.censored)
        dwell_rows = [
            ("switches", f"{stats.switches} in all, each by one robot: " + ", ".join(
                f"robot {name(i)}: {per_robot.get(i, 0)}" for i in range(model.team.robots))),
            ("shortest completed dwell (per robot: a robot's own stay between its own switches)",
             "—" if short is None else f"{fmt(short.duration)} s — robot {name(short.robot)} in {short.mode} "
             f"({fmt(short.start)} s → {fmt(short.end)} s)"),
            ("chattering (per robot: a robot's own switches)", _chatter_text(model, stats)),
            ("time per formation (team view: the formation most robots hold)",
             ", ".join(f"{m}: {fmt(v)} s" for m, v in stats.dwell_totals().items()))]
    else:
        dwell_rows = [
            ("switches", str(stats.switches)),
            ("shortest completed dwell", "—" if short is None else f"{fmt(short.duration)} s"),
            ("time per formation", ", ".join(f"{m}: {fmt(v)} s" for m, v in stats.dwell_totals().items())),
            ("chattering", _chatter_text(model, stats))]
    rows = [("termination", stats.termination),
            ("simulated time", f"{fmt(stats.t_start)} s → {fmt(stats.t_end)} s"),
            *dwell_rows,
            ("grazing switches",
             ", ".join(f"#{k + 1}" for k, f in enumerate(stats.event_flags) if f.grazing) or "none")]
    c = stats.clearance
    rows.append(("minimum obstacle clearance (body surface to obstacle surface, at samples)",
                 "no obstacles" if c is None else
                 f"{fmt(c.value)} m — robot {name(c.robot)} to O{c.other + 1} at t = {fmt(c.t)} s"
                 + (" (OVERLAP)" if c.value < 0 else "")))
    s = stats.separation
    rows.append(("minimum robot separation (centre to centre, at samples)",
                 "single robot" if s is None else
                 f"{fmt(s.value)} m — robots {name(s.robot)} and {name(s.other)} at t = {fmt(s.t)} s; "
                 f"body gap {fmt(stats.body_gap)} m" + (" (OVERLAP)" if stats.body_gap < 0 else "")))
    rows.append(("time to goal" + ("" if model.goal is None else f" ({model.goal.stop_rule()})"),
                 "no goal" if model.goal is None else
                 ("not reached" if stats.time_to_goal is None else f"{fmt(stats.time_to_goal)} s")))
    if model.goal is not None:
        if model.goal.target is GoalTarget.CENTROID:
            rows.append(("at the end: the team's centroid to the goal", f"{fmt(stats.final_centroid_distance)} m"))
        else:
            what = ("the farthest robot to the goal" if model.goal.target is GoalTarget.EACH
                    else "the farthest robot to its slot")
            rows.append((f"at the end: {what}; the team's centroid to the goal",
                         f"{fmt(stats.final_goal_distance)} m; {fmt(stats.final_centroid_distance)} m"))
    rows.append(("path length per robot",
                 ", ".join(f"{name(i)}: {fmt(v)} m" for i, v in enumerate(stats.path_lengths))))
    rows.append(("final formation and costs", f"{stats.final_mode}; " + ", ".join(
        f"G[{f.name}] = {fmt(c)}" for f, c in zip(model.formations, stats.final_costs, strict=True))))
    return rows


def cert_title(cert: dict, k: int) -> str:
    """"formation — level" when the certificate names them, else "certificate k+1"."""
    parts = [str(cert[key]) for key in ("formation", "level") if isinstance(cert.get(key), str | int | float)]
    return " — ".join(parts) if parts else f"certificate {k + 1}"


def cert_verdict(cert: dict) -> bool | None:
    """True/False from a boolean ``certified`` or a ``verdict`` string; None if neither says."""
    for key in ("certified", "verdict"):
        v = cert.get(key)
        if isinstance(v, bool):
            return v
        if isinstance(v, str):
            low = v.lower()
            if low.startswith("not") or low in {"false", "refuted", "failed", "inconclusive"}:
                return False
            if low in {"certified", "true", "yes"}:
                return True
    return None


def _template():
    import jinja2  # loaded when a page is rendered

    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=False,
                             keep_trailing_newline=True)
    env.filters["num"] = fmt
    src = resources.files("hybridform.reporting").joinpath("templates/report.html.j2").read_text(encoding="utf-8")
    return env.from_string(src)


def _asset(name: str) -> str:
    return resources.files("hybridform.reporting").joinpath(f"templates/{name}").read_text(encoding="utf-8")


def render_html(model: Model, traj: Trajectory, *, stats: RunStats, summary: ModelSummary, prov: Provenance,
                figures: dict[str, FigureFile], certificates: list[dict] | None = None,
                model_text: str | None = None, certificate_views: list | None = None) -> str:
    """The whole page as a string (see the module docstring for the guarantees)."""
    import markupsafe  # loaded when a page is rendered (comes with jinja2)

    anim, decimated = animation_data(model, traj)
    initial = []
    for i, row in enumerate(model.team.initial):
        vals = list(row) + ([0.0] if model.team.dynamics is Dynamics.UNICYCLE and len(row) == 2 else [])
        initial.append({"name": model.team.robot_name(i), "vals": vals})
    law_used = traj.stats.get("law") if isinstance(traj.stats.get("law"), str) else None
    law = {"text": LAW_TEXT[model.team.law] if model.team.dynamics is Dynamics.UNICYCLE
           else "single integrator: ẋ_i = sat_v0(B)", "used": law_used}
    counters = [(k, fmt(v)) for k, v in traj.stats.items() if k != "law"]
    term_bad = traj.termination not in (Termination.GOAL_REACHED, Termination.FINAL_TIME, Termination.CONVERGED)
    # our own assets, inlined raw: guard the one thing that would end their element early
    css_src, js_src = _asset("report.css"), _asset("report.js")
    if "</style" in css_src.lower() or "</script" in js_src.lower():
        raise ValueError("report.css / report.js must not contain '</style' / '</script'")
    css = markupsafe.Markup(css_src)
    return _template().render(
        model=model, traj=traj, stats=stats, prov=prov, figures=figures,
        certificates=[{"title": v.title, "html": _certificate_view.html(v, k + 1, fmt)}
                      for k, v in enumerate(certificate_views if certificate_views is not None else
                                            _certificate_view.views(model, certificates or [], recheck=False,
                                                                    titles=[cert_title(c, k) for k, c in
                                                                            enumerate(certificates or [])]))],
        model_text=model_text,
        formations=_formation_rows(model, summary, traj), model_warnings=summary.warnings, initial=initial,
        law=law, events=event_rows(model, traj, stats), stat_rows=stat_rows(model, stats),
        outcome=outcome(model, traj, stats),
        run_counters=counters, term_bad=term_bad, glance=_glance(model, stats), anim=anim, frames=len(anim["t"]),
        decimated=decimated, t0=anim["t"][0] if anim["t"] else 0.0, css=css, js=markupsafe.Markup(js_src))
