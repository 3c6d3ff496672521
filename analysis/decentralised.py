"""Team scope against robot scope (Sec. 5–6): write ``reports/decentralised/``.

Runs each compared scenario twice from the same model file, once with one team-wide
formation (``[switching] scope = "team"``: argmin of the full costs G_j(V_j)) and once
with one automaton per robot (``scope = "robot"``: robot i switches on its own local cost
G_j(V_j^i)), and compares switch times, disagreement (robots in different formations),
obstacle clearance, sensing-graph disconnection and time to goal. It measures the cost of
robot scope against team scope on Fig. 5 (median wall time of interleaved runs, same
process, the compiled library loaded once). Finally it runs the certified gains of the
limited-range chain and triangle under robot scope with range events located exactly
(``[sensing] rate = "continuous"``) and reports whether the certificate's claim — no edge
leaves range — held in the run.

Writes ``README.md`` (the comparison and what it means), ``summary.json`` (every number
of the page) and one figure per scenario (``<key>.png``: paths under both scopes; every
robot's formation over time, disagreement shaded). The directory is replaced atomically.

Run::

    .venv/bin/python analysis/decentralised.py [--out reports/decentralised] [--repeats 15]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIOS = {
    "fig5": "models/fig5_decentralised.toml",
    "wedge7": "models/wedge7_column.toml",
}
CERTIFIED = {
    "chain3": "models/chain3_limited_range.toml",
    "triangle": "models/triangle_limited_range.toml",
}
FIG5_TEAM = "models/fig5_line_triangle.toml"


def _scoped(model, scope, local=None):
    from hybridform.model.spec import Scope

    sw = dataclasses.replace(model.switching, scope=Scope(scope))
    if local is not None:
        sw = dataclasses.replace(sw, local_cost=local)
    return dataclasses.replace(model, switching=sw)


def _metrics(model, traj, wall):
    from hybridform.simulation import run_stats

    st = run_stats(model, traj)
    clear = st.clearance
    dis = traj.disagreements
    return {
        "termination": traj.termination.key,
        "t_end": float(traj.t[-1]),
        "time_to_goal": st.time_to_goal,
        "switches": [{"t": e.t, "robot": None if e.robot is None else e.robot + 1, "from": e.source, "to": e.target}
                     for e in traj.events],
        "disagreements": [d.to_dict() for d in dis],
        "disagreement_count": len(dis),
        "disagreement_time": traj.disagreement_time,
        "longest_disagreement": max((d.duration for d in dis), default=0.0),
        "min_obstacle_clearance": None if clear is None else clear.value,
        "sensing_disconnected": [list(iv) for iv in traj.disconnected],
        "wall_seconds": wall,
    }


def _timed(model):
    import hybridform as hf

    t0 = time.perf_counter()
    traj = hf.simulate(model)
    return traj, time.perf_counter() - t0


def _cost_of_robot_scope(repeats):
    """Median wall time per run [s] of Fig. 5 under team scope and under robot scope (both
    local costs), interleaved so that load on the machine hits all three alike."""
    import hybridform as hf
    from hybridform.model.spec import LocalCost

    base = hf.load(os.path.join(ROOT, FIG5_TEAM))
    variants = {"team": base, "robot (incident)": _scoped(base, "robot", LocalCost.INCIDENT),
                "robot (sensed)": _scoped(base, "robot", LocalCost.SENSED)}
    for m in variants.values():
        hf.simulate(m)  # load the library and warm caches once
    times = {k: [] for k in variants}
    steps = {}
    for _ in range(repeats):
        for k, m in variants.items():
            traj, wall = _timed(m)
            times[k].append(wall)
            steps[k] = (traj.stats["steps"], traj.stats["rhs_evaluations"], len(traj.events))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {k: {"median_seconds": med[k], "ratio_to_team": med[k] / med["team"], "runs": repeats,
                "steps": steps[k][0], "rhs_evaluations": steps[k][1], "switch_events": steps[k][2]}
            for k in variants}


def _certified_runs():
    """Certified gains of the limited-range models run under robot scope with located
    range events: did every formation edge stay in range?"""
    import numpy as np

    import hybridform as hf
    from hybridform.certification import certify

    out = {}
    for key, rel in CERTIFIED.items():
        model = hf.load(os.path.join(ROOT, rel))
        f = model.formations[0]
        res = {"model": rel, "formation": f.name, "range": model.sensing.range}
        for level in ("band", "global"):
            cert = certify(model, formation=f.name, level=level)
            res[level] = {"certified": cert.certified, "reason": cert.reason,
                          "gains": [[i + 1, k + 1, g] for i, k, g in cert.gains]}
        gains = tuple((int(i), int(k), float(g)) for i, k, g in certify(model, formation=f.name, level="band").gains)
        run = dataclasses.replace(
            _scoped(model, "robot"),
            formations=(dataclasses.replace(f, pair_gains=gains),) + model.formations[1:],
            sensing=dataclasses.replace(model.sensing, rate="continuous"))
        traj = hf.simulate(run)
        edges = set(f.pairs)
        left = [r for r in traj.range_events if not r.entered and (r.i, r.k) in edges]
        pts = np.asarray(traj.points)
        longest = max(float(np.max(np.linalg.norm(pts[:, i] - pts[:, k], axis=-1))) for i, k in f.pairs)
        res["run"] = {"termination": traj.termination.key, "t_end": float(traj.t[-1]),
                      "edge_left_range": bool(left), "exits": [r.to_dict() for r in left],
                      "longest_edge": longest, "range_events": len(traj.range_events),
                      "switches": len(traj.events)}
        out[key] = res
    return out


def _figure(key, model, team, robot, path):
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Circle

    n, names = model.team.robots, model.formation_names
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), gridspec_kw={"width_ratios": [1, 1, 1.3]})
    cmap = plt.get_cmap("tab10")
    for ax, traj, title in ((axes[0], team, "team scope"), (axes[1], robot, "robot scope")):
        for ob in model.obstacles:
            ax.add_patch(Circle(ob.center, ob.radius, color="0.6"))
        pts = np.asarray(traj.points)
        for i in range(n):
            ax.plot(pts[:, i, 0], pts[:, i, 1], color=cmap(i % 10), lw=1.1, label=f"robot {i + 1}")
        for e in traj.events:
            p = np.asarray(e.positions)
            who = slice(None) if e.robot is None else slice(e.robot, e.robot + 1)
            ax.plot(p[who, 0], p[who, 1], "x", color="crimson", ms=6)
        if model.goal:
            ax.plot(*model.goal.position, "*", color="k", ms=12)
        ax.set_aspect("equal")
        ax.set_title(f"{model.name}: {title} ({traj.termination.key}, {traj.t[-1]:.2f} s)", fontsize=9)
        ax.set_xlabel("x [m]")
    axes[0].legend(fontsize=7, loc="best")
    ax = axes[2]
    for d in robot.disagreements:
        ax.axvspan(d.start, d.end, color="gold", alpha=0.35, lw=0)
    rm = np.asarray(robot.robot_modes)
    for i in range(n):
        ax.step(robot.t, i + 0.35 * (rm[:, i] - (len(names) - 1) / 2), where="post", color=cmap(i % 10), lw=1.3)
    ax.step(team.t, n + 0.35 * (np.asarray(team.modes) - (len(names) - 1) / 2), where="post", color="k", lw=1.3)
    ax.set_yticks(list(range(n)) + [n], [f"robot {i + 1}" for i in range(n)] + ["team scope"])
    ax.set_xlabel("t [s]")
    ax.set_title("formation per robot (up: " + names[-1] + ", down: " + names[0] + "); disagreement shaded",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


def _fmt(v, unit="s", nd=3):
    return "—" if v is None else f"{v:.{nd}f} {unit}".strip()


def _switch_list(sw):
    if not sw:
        return "none"
    return "; ".join(f"{s['t']:.3f} s" + (f" r{s['robot']}" if s["robot"] else "") + f" → {s['to']}" for s in sw)


def _page(summary, args) -> str:
    L = ["# Decentralised formation switching: team scope against robot scope", "",
         "Generated by `analysis/decentralised.py` (" + " ".join([".venv/bin/python analysis/decentralised.py",
                                                                   f"--repeats {args.repeats}"]) + ").", "",
         "Under **team scope** one formation is active for the whole team, the argmin of the costs G_j(V_j) over "
         "every constrained pair (Sec. 4). Under **robot scope** (Sec. 5–6) each robot runs its own automaton: "
         "robot i holds its own formation j_i, switches to the argmin of G_j(V_j^i) over what it can compute, "
         "and its formation behaviour uses the distances and gains of its own formation. With the paper's "
         "*incident* local cost V_j^i sums the pair terms W_ik of the pairs that involve i with k within range "
         "δ; with *sensed* it sums every constrained pair among the robots i senses. The team is the "
         "synchronous product of the robots' automata: robots can **disagree** (be in different formations).",
         "", "Per-robot switches are located by the compiled engine exactly as team switches are (one guard "
         "h_i,jk = G_k(V_k^i) − G_{j_i}(V_{j_i}^i) per robot and formation; robots whose guards cross at one "
         "instant switch together, in robot order). Range relations are sampled with the sonar (20 Hz) in the "
         "two scenarios below; under `[sensing] rate = \"continuous\"` (used in the certificate runs) a pair "
         "entering or leaving range is an event located where ‖x_i − x_k‖ = δ.", ""]
    for key, sc in summary["scenarios"].items():
        t, r = sc["team"], sc["robot"]
        L += [f"## {sc['name']} (`{sc['model']}`)", "", f"![{key}]({key}.png)", "",
              "| | team scope | robot scope |", "|---|---|---|",
              f"| termination | {t['termination']} at {t['t_end']:.2f} s | {r['termination']} at {r['t_end']:.2f} s |",
              f"| time to goal | {_fmt(t['time_to_goal'])} | {_fmt(r['time_to_goal'])} |",
              f"| switches | {len(t['switches'])} | {len(r['switches'])} (per robot) |",
              f"| switch times | {_switch_list(t['switches'])} | {_switch_list(r['switches'])} |",
              f"| disagreement | — | {r['disagreement_count']} intervals, {r['disagreement_time']:.3f} s in all, "
              f"longest {r['longest_disagreement']:.3f} s |",
              f"| min obstacle clearance | {_fmt(t['min_obstacle_clearance'], 'm')} | "
              f"{_fmt(r['min_obstacle_clearance'], 'm')} |",
              f"| sensing graph disconnected | {_intervals(t['sensing_disconnected'])} | "
              f"{_intervals(r['sensing_disconnected'])} |", ""]
        L += [sc["why"] + f" First switch of each robot in this run: {_order(r['switches'])}.", ""]
    c = summary["cost"]
    L += ["## Cost of robot scope (Fig. 5, `models/fig5_line_triangle.toml`)", "",
          f"Median wall time per run over {c['team']['runs']} interleaved runs of each variant in one process "
          "(library loaded once; load on the shared machine hits all variants alike):", "",
          "| variant | median per run | ratio to team | steps | rhs evaluations | switch events |",
          "|---|---|---|---|---|---|"]
    for k, v in c.items():
        L.append(f"| {k} | {v['median_seconds'] * 1e3:.1f} ms | {v['ratio_to_team']:.2f} | {v['steps']} | "
                 f"{v['rhs_evaluations']} | {v['switch_events']} |")
    L += ["", "Robot scope evaluates N·M guards instead of M and computes every robot's local costs; "
          "with the sensed local cost every robot's potential loops over the pairs it senses (O(N·E) per "
          "evaluation). The run lengths differ as well: the incident variant takes another path and time to the "
          "goal, so its ratio mixes the per-step cost with a different trip.", "",
          "## Certified gains under robot scope", "",
          "The certified gains (`hybridform certify`, band and global levels) of the limited-range models, run "
          "with one automaton per robot and range events located exactly: the claim is that no edge of the "
          "formation leaves range.", "",
          "| model | band certified | global certified | edge left range in the run | longest edge / δ |",
          "|---|---|---|---|---|"]
    for cr in summary["certified"].values():
        run = cr["run"]
        L.append(f"| `{cr['model']}` | {cr['band']['certified']} | {cr['global']['certified']} | "
                 f"{'yes' if run['edge_left_range'] else 'no'} ({run['range_events']} range events) | "
                 f"{run['longest_edge']:.4f} / {cr['range']:g} |")
    L += ["", "These are single-formation models, so robot scope changes nothing in their flow: the rows say "
          "that the located range events agree with the certificate (no exit), not that robot scope needs "
          "the certificate less or more.", "", "## Closing note", "", summary["closing"], ""]
    return "\n".join(L)


def _intervals(iv):
    if not iv:
        return "never"
    return ", ".join(f"[{a:.2f}, {b:.2f}] s" for a, b in iv)


_WHY = {
    "fig5": ("Fig. 5 with δ = 2 m: under team scope all three robots switch together (triangle → line at the "
             "passage, back to the triangle at the last post). Under robot scope each robot compares only the "
             "terms of the pairs it is part of, which the passage distorts at different times, so the robots "
             "leave the triangle one after another and the product state passes through mixed formations; the "
             "mixed flows then cause further switches (a robot in the line pulls its neighbours towards line "
             "distances, which raises their triangle terms)."),
    "wedge7": ("Seven robots, range 2.5 m: under team scope the wedge's total cost must exceed the column's "
               "(scaled by 0.15) before anything changes. Under robot scope a robot switches as soon as its own "
               "incident terms say so; the outermost wings pass outside the rows of posts. Switches at multiples of "
               "0.05 s fall on sampling instants: a pair entering or leaving range there changes a robot's "
               "incident cost at once."),
}


def _order(sw) -> str:
    """The order in which robots first switched (robot scope), from the run."""
    first = {}
    for s in sw:
        first.setdefault(s["robot"], s["t"])
    return ", ".join(f"robot {r} at {t:.3f} s" for r, t in first.items())


def _closing(summary) -> str:
    parts = []
    for sc in summary["scenarios"].values():
        r = sc["robot"]
        parts.append(f"{sc['name']}: the robots disagree {r['disagreement_count']} time(s), "
                     f"{r['disagreement_time']:.2f} s in all (longest {r['longest_disagreement']:.2f} s) of a "
                     f"{r['t_end']:.2f} s run; team scope reaches the goal at {_fmt(sc['team']['time_to_goal'])}, "
                     f"robot scope at {_fmt(r['time_to_goal'])}.")
    c = summary["cost"]
    parts.append(f"On Fig. 5 robot scope costs {c['robot (sensed)']['ratio_to_team']:.2f}× the team-scope wall time "
                 f"per run with sensed local costs ({c['robot (sensed)']['steps']} steps against "
                 f"{c['team']['steps']}, {c['robot (sensed)']['switch_events']} robot switches against "
                 f"{c['team']['switch_events']} team switches; "
                 f"{c['robot (sensed)']['median_seconds'] * 1e3:.1f} ms against {c['team']['median_seconds'] * 1e3:.1f} ms) "
                 f"and {c['robot (incident)']['ratio_to_team']:.2f}× with the paper's incident costs (a different "
                 f"trip: {c['robot (incident)']['steps']} steps and {c['robot (incident)']['switch_events']} switch "
                 f"events against {c['team']['steps']} and {c['team']['switch_events']}).")
    held = [k for k, v in summary["certified"].items() if not v["run"]["edge_left_range"]]
    parts.append("Certified gains under robot scope: no edge left range in " + ", ".join(held) + " ("
                 + str(len(held)) + f" of {len(summary['certified'])} models).")
    return " ".join(parts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "reports", "decentralised"))
    ap.add_argument("--repeats", type=int, default=15, help="timed runs per variant (median)")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import hybridform as hf

    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".decentralised-", dir=os.path.dirname(out))
    summary = {"scenarios": {}, "version": getattr(hf, "__version__", "")}
    for key, rel in SCENARIOS.items():
        model = hf.load(os.path.join(ROOT, rel))
        team_model, robot_model = _scoped(model, "team"), _scoped(model, "robot")
        team, tw = _timed(team_model)
        robot, rw = _timed(robot_model)
        summary["scenarios"][key] = {"name": model.name, "model": rel,
                                     "local_cost": model.switching.local_cost.value,
                                     "team": _metrics(team_model, team, tw), "robot": _metrics(robot_model, robot, rw),
                                     "why": _WHY[key]}
        _figure(key, model, team, robot, os.path.join(tmp, f"{key}.png"))
        print(f"{key}: team {team.termination.key} at {team.t[-1]:.2f} s, robot {robot.termination.key} at "
              f"{robot.t[-1]:.2f} s, disagreement {robot.disagreement_time:.2f} s", file=sys.stderr)
    summary["cost"] = _cost_of_robot_scope(args.repeats)
    summary["certified"] = _certified_runs()
    summary["closing"] = _closing(summary)
    with open(os.path.join(tmp, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1, allow_nan=False)
    with open(os.path.join(tmp, "README.md"), "w") as fh:
        fh.write(_page(summary, args))
    old = None
    if os.path.exists(out):
        old = out + ".old"
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
    os.replace(tmp, out)
    if old:
        shutil.rmtree(old, ignore_errors=True)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
