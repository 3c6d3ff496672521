"""Reproduce the paper's Fig. 1, Fig. 3 and Fig. 5 and write ``reports/paper/``.

Simulates the bundled models (``models/fig1_triangle.toml``,
``models/fig1_triangle_unicycle.toml``, ``models/fig3_wall.toml``,
``models/fig5_line_triangle.toml`` and its comparison ``models/fig5_line_triangle_each.toml``,
every robot pulled to the goal point), draws figures in the spirit of the paper's
(trajectories with obstacles and goal; formation errors over time with switch markers),
runs a robustness sweep around the Fig. 5 parameters (initial positions jittered,
gains ±20 %), and writes a Markdown page that puts each figure's described behaviour
beside what we measured. The directory is replaced atomically.

Run::

    python analysis/reproduce_paper.py [--out reports/paper] [--seed 0] [--samples 200]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = {
    "fig1": "models/fig1_triangle.toml",
    "fig1u": "models/fig1_triangle_unicycle.toml",
    "fig3": "models/fig3_wall.toml",
    "fig5": "models/fig5_line_triangle.toml",
    "fig5each": "models/fig5_line_triangle_each.toml",
}
#: The mode pattern the paper describes for Fig. 5 (consecutive duplicates removed).
FIG5_PATTERN = ("triangle", "line", "triangle")


def _perturbation(spread: float):
    """The robustness study's perturbation: positions jittered (σ = 0.1 m per coordinate),
    every behaviour gain scaled by U(1 − spread, 1 + spread)."""
    from hybridform.simulation import Perturbation

    return Perturbation(gain_spread=spread, position_jitter=0.1)


def _row(summary) -> dict:
    seq = summary.mode_sequence
    return {"seed": summary.seed, "sequence": seq, "pattern": seq == FIG5_PATTERN,
            "termination": summary.termination.lower(), "t_end": summary.t_end,
            "clearance": summary.min_clearance}


# ---------------------------------------------------------------------------------
def _plot_scene(ax, model, traj, *, title):
    import numpy as np
    from matplotlib.patches import Circle

    for ob in model.obstacles:
        ax.add_patch(Circle(ob.center, ob.radius, color="0.55"))
    pts = np.asarray(traj.points)
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    for i in range(pts.shape[1]):
        ax.plot(pts[:, i, 0], pts[:, i, 1], color=colors[i % 5], lw=1.2, label=f"robot {model.team.robot_name(i)}")
        ax.plot(*pts[0, i], "o", color=colors[i % 5], ms=4)
    # the formation at a few instants (edges of the active mode)
    idx = np.linspace(0, len(traj.t) - 1, 7).astype(int)
    for m_i in idx:
        f = model.formations[int(traj.modes[m_i])]
        for i, k in f.pairs:
            ax.plot(*zip(pts[m_i, i], pts[m_i, k], strict=True), color="0.3", lw=0.6, alpha=0.6)
    for n_e, e in enumerate(traj.events, start=1):
        c = np.mean(np.asarray(e.positions), axis=0) if e.positions else None
        if c is not None:
            ax.annotate(f"{n_e}: {e.source}→{e.target}", c, xytext=(8, -12), textcoords="offset points",
                        fontsize=8, color="crimson")
            ax.plot(*c, "x", color="crimson", ms=7)
    if model.goal:
        ax.plot(*model.goal.position, "*", color="k", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="best")


def _plot_costs(ax, traj):
    import numpy as np

    c = np.asarray(traj.costs)
    for j, name in enumerate(traj.mode_names):
        ax.semilogy(traj.t, np.maximum(c[:, j], 1e-12), label=f"V_{name}")
    for e in traj.events:
        ax.axvline(e.t, color="crimson", lw=0.8, ls="--")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("formation error (G = V)")
    ax.legend(fontsize=8)


def _figure(model, traj, path, title):
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.6))
    _plot_scene(a, model, traj, title=title)
    _plot_costs(b, traj)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


def _plot_sweep(sweeps, path):
    import matplotlib.pyplot as plt
    import numpy as np

    keys = []
    for rows in sweeps.values():
        for r in rows:
            k = " → ".join(r["sequence"]) + f"  [{r['termination']}]"
            if k not in keys:
                keys.append(k)
    counts = {label: [sum(" → ".join(r["sequence"]) + f"  [{r['termination']}]" == k for r in rows) for k in keys]
              for label, rows in sweeps.items()}
    order = np.argsort([-sum(c[i] for c in counts.values()) for i in range(len(keys))])[::-1]
    fig, ax = plt.subplots(figsize=(9, 0.8 + 0.5 * len(keys)))
    y = np.arange(len(keys))
    h = 0.8 / len(sweeps)
    for m, (label, c) in enumerate(counts.items()):
        ax.barh(y + m * h, [c[i] for i in order], height=h, label=f"jittered {label}")
    ax.set_yticks(y + h * (len(sweeps) - 1) / 2, [keys[i] for i in order], fontsize=8)
    ax.set_xlabel(f"runs (of {len(next(iter(sweeps.values())))} per sweep)")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 5 robustness: mode sequences and terminations")
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


def _params(model) -> str:
    t = model.team
    rows = [f"- team: {t.robots} robots, {t.dynamics.value}"
            + (f", law `{t.law.value}`, offset l = {t.offset:g} m, v0 = {t.speed:g} m/s" if t.dynamics.value == "unicycle" else "")
            + f", body radius {t.radius:g} m; initial {[list(r) for r in t.initial]}"]
    for f in model.formations:
        d = ", ".join(f"Δ{i + 1}{k + 1} = {x:.4g}" for (i, k), x in zip(f.pairs, f.distances))
        rows.append(f"- formation `{f.name}`: {d}; γ = {f.gain:g}; G = {f.cost_scale:g}·V")
    if model.goal:
        rows.append(f"- goal {list(model.goal.position)}, C_AT = {model.goal.gain:g}, target `{model.goal.target.value}`, "
                    f"stops with {model.goal.stop_rule()}")
    if model.avoidance:
        a = model.avoidance
        rows.append(f"- avoidance: {len(a.angles)} beams, C_OA = {a.gain:g}, D = {a.safety_distance:g} m, "
                    + ("continuous" if a.rate is None else f"sampled at {a.rate:g} Hz"))
    if model.obstacles:
        rows.append("- obstacles: " + "; ".join(f"({o.center[0]:g}, {o.center[1]:g}) r {o.radius:g}" for o in model.obstacles))
    sw = model.switching
    rows.append(f"- switching: hysteresis {sw.hysteresis:g}, min dwell {sw.min_dwell:g} s")
    return "\n".join(rows)


def _measured(r) -> str:
    import numpy as np

    tr, m = r["traj"], r["model"]
    ev = "; ".join(f"{e.t:.4f} s {e.source} → {e.target}" for e in tr.events) or "none"
    text = (f"termination **{tr.termination.key}** at t = {tr.t[-1]:.2f} s; switches: {ev}; "
            f"minimum clearance (bodies to obstacles and to each other) {r['clearance']:.3f} m")
    if m.goal is not None:
        pts = np.asarray(tr.points)[-1]
        g = np.asarray(m.goal.position)
        j = int(tr.modes[-1])
        text += (f"; at the end: formation **{tr.mode_names[j]}** (V = {np.asarray(tr.costs)[-1, j]:.2g}), the team's "
                 f"centroid {np.linalg.norm(pts.mean(axis=0) - g):.3f} m and the farthest robot "
                 f"{np.linalg.norm(pts - g, axis=1).max():.3f} m from the goal")
    return text


def _sweep_summary(label, rows) -> str:
    n_pat = sum(r["pattern"] for r in rows)
    n_goal = sum(r["termination"] == "goal_reached" for r in rows)
    n_contact = sum(r["clearance"] <= 0 for r in rows)
    n_chat = sum(r["termination"] == "chattering" for r in rows)
    return (f"- jittered {label}: triangle → line → triangle in **{n_pat}/{len(rows)}**, goal reached in "
            f"{n_goal}/{len(rows)}, chattering in {n_chat}/{len(rows)}, body contact in {n_contact}/{len(rows)}; "
            f"smallest clearance {min(r['clearance'] for r in rows):.3f} m")


def _fig3_text(r) -> str:
    """V_T before, at and after the wall (by the team's mean x relative to the wall), and on
    the final approach (the last 2 m before the stop)."""
    import numpy as np

    tr, m = r["traj"], r["model"]
    v = np.asarray(tr.costs)[:, 0]
    x = np.asarray(tr.points)[:, :, 0].mean(axis=1)
    wall = m.obstacles[0].center[0]
    before, near = v[x < wall - 1.5], v[np.abs(x - wall) < 1.0]
    peak = int(np.argmax(np.where(np.abs(x - wall) < 1.0, v, -np.inf)))
    back = np.flatnonzero((np.arange(len(v)) > peak) & (v < 0.01))
    k = int(back[0]) if len(back) else len(v) - 1
    final = v[x > x[-1] - 2.0]
    text = (f"V_T stays below {before.max():.2g} before the wall, peaks at {near.max():.3g} while the team passes "
            f"it, and is back below 0.01 at t = {tr.t[k]:.1f} s ({x[k] - wall:.1f} m past the wall); ")
    if m.goal.target.value == "each":
        return text + (f"it rises again to {final.max():.2g} on the final approach (the last 2 m), where all three "
                       "robots are pulled towards the same goal point.")
    return text + (f"on the final approach (the last 2 m) it stays below {final.max():.2g}, and it is {v[-1]:.2g} at the "
                   "stop: every robot receives the approach-target vector of the team's centroid, which translates "
                   "the triangle without deforming it.")


def _misses(rows) -> str:
    counts: dict[str, int] = {}
    for r in rows:
        if not r["pattern"]:
            k = f"{' → '.join(r['sequence'])} ({r['termination']})"
            counts[k] = counts.get(k, 0) + 1
    return "; ".join(f"{k}: {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])) or "none"


def _filippov_paragraph(r: dict) -> str:
    """The paper-law Fig. 5 run under Filippov sliding: what happened on the surface."""
    tr = r["traj"]
    slides = "; ".join(f"{s.source}/{s.target} from t = {s.start:.4f} s to {s.end:.4f} s (α {s.alpha[0]:.3f} → "
                       f"{s.alpha[-1]:.3f}; left into {s.exit or '— the run ended on it'})" for s in tr.slides)
    return (f"The paper's input map again, with `[switching] sliding = \"filippov\"` (`{r['path']}`): where the "
            "argmin rule chatters, the run slides along the surface with Filippov's convex combination of the two "
            f"flows instead. Mode sequence {' → '.join(r['sequence'])}; "
            f"{len(tr.slides)} sliding interval{'s' if len(tr.slides) != 1 else ''}"
            f"{': ' + slides if slides else ''}; termination **{tr.termination.key}** at t = {tr.t[-1]:.2f} s"
            f"{' (' + tr.detail + ')' if tr.detail else ''}; smallest clearance {r['clearance']:.3f} m.")


def write_page(path, results, sweeps, compare, args):
    """The reproduction page: each figure's described behaviour beside ours."""
    import numpy as np

    rows = sweeps["positions and gains"]

    f1 = results["fig1"]["traj"]
    v1 = np.asarray(f1.costs)[:, 0]
    mono = bool(np.all(np.diff(v1) <= 1e-12 * max(v1[0], 1.0)))
    f5 = results["fig5"]
    lines = [
        "# Reproducing the paper's figures",
        "",
        "Regenerated by `python analysis/reproduce_paper.py` (seed "
        f"{args.seed}, {args.samples} robustness samples). The paper gives no numeric gains, radii or speeds; "
        "every parameter below was chosen by us and is stated with the reason.",
        "",
        "## Fig. 1 — three robots converge to the isosceles triangle",
        "",
        "Paper: Δ12 = 1, Δ13 = √2, Δ23 = 1; V_T decreases to zero under ẋ_i = −γ ∂V_T/∂x_i.",
        "",
        f"Ours (single integrator, `{results['fig1']['path']}`): V_T from {v1[0]:.3g} to {v1[-1]:.2e} "
        f"in {f1.t[-1]:.0f} s, non-increasing at every sample: **{mono}**. {_measured(results['fig1'])}.",
        "",
        "![fig1](fig1.png)",
        "",
        f"Unicycle version (`{results['fig1u']['path']}`, offset law): V_T from "
        f"{np.asarray(results['fig1u']['traj'].costs)[0, 0]:.3g} to {np.asarray(results['fig1u']['traj'].costs)[-1, 0]:.2e}. "
        f"{_measured(results['fig1u'])}.",
        "",
        "![fig1 unicycle](fig1u.png)",
        "",
        "Parameters (γ = 0.05 keeps the quartic flow's initial speed below ~1 m/s from this start):",
        "",
        _params(results["fig1"]["model"]),
        "",
        "## Fig. 3 — a triangle negotiates a wall of obstacles",
        "",
        "Paper: the robots keep the triangle until the wall, deform while passing, and recover the triangle as "
        "the obstacle-avoidance influence decreases.",
        "",
        f"Ours (`{results['fig3']['path']}`): {_fig3_text(results['fig3'])} {_measured(results['fig3'])}.",
        "",
        "![fig3](fig3.png)",
        "",
        "What changed and why: the model now uses the team goal (`[goal] target = \"centroid\"`, stop radius "
        "0.25 m: the run ends when the team's centroid has arrived). Before, every robot was pulled to the goal "
        "point itself, which squeezes the triangle on the final approach; the comparison, "
        f"`{results['fig3each']['path']}` (the model as it was): {_fig3_text(results['fig3each'])} "
        f"{_measured(results['fig3each'])}.",
        "",
        "![fig3, every robot pulled to the goal point](fig3each.png)",
        "",
        _params(results["fig3"]["model"]),
        "",
        "## Fig. 5 — switching between a triangle and a line",
        "",
        "Paper: the team starts as a triangle; the narrow passage formed by the obstacles at (2, 3), (3, 2), (4, 3), "
        "(3, 4) deforms it so that V_L < V_T and it switches to the line; at the obstacle at (5, 5) the leading robot "
        "is pushed off its heading, V_T < V_L, and it switches back to the triangle; G_j = V_j.",
        "",
        f"Ours (`{f5['path']}`): mode sequence **{' → '.join(f5['sequence'])}**. {_measured(f5)}.",
        "",
        "![fig5](fig5.png)",
        "",
        "What changed and why: the paper's approach-target behaviour pulls every robot to the goal point, so near "
        "the goal it squeezes whatever formation the team holds. With a stop radius that means arrival this forces a "
        f"third switch: `{results['fig5each025']['path']}` gives mode sequence "
        f"{' → '.join(results['fig5each025']['sequence'])}; {_measured(results['fig5each025'])}. The model used to "
        "stop early instead (stop radius 1.5 m, twice the triangle's size), which the comparison model "
        f"`{results['fig5each']['path']}` keeps: {' → '.join(results['fig5each']['sequence'])}; "
        f"{_measured(results['fig5each'])}. The bundled model now uses the team goal, `[goal] target = "
        "\"centroid\"`: every robot receives the approach-target vector computed for the team's centroid, which "
        "moves the formation without deforming it, and the run stops when the centroid is within 0.25 m of the "
        "goal (about a third of the triangle's circumradius, 0.71 m: the team has arrived). Nothing else changed: "
        "the gains, spacing and sonar are those the robustness sweep selected for the old goal (a scan of line "
        "spacing, γ and C_OA on seeds 10000–10099, disjoint from the page's, found none better with the team "
        "goal; see the model file).",
        "",
        "![fig5, every robot pulled to the goal point](fig5each.png)",
        "",
        f"With `target = \"slots\"` instead (`{results['fig5slots']['path']}`: robot i pulled to its place in the "
        "active formation's shape centred on the goal, rotated to fit the start): mode sequence "
        f"{' → '.join(results['fig5slots']['sequence'])}; {_measured(results['fig5slots'])}. The team comes back from "
        "the line in the mirror image of its starting triangle, and the slots, fixed at the start, pull it through "
        "a line into the starting orientation; the team goal leaves the orientation free.",
        "",
        f"The same model with the paper's input map (`law = \"paper\"`, inputs held between sonar samples, "
        f"`{results['fig5p']['path']}`): mode sequence {' → '.join(results['fig5p']['sequence'])}; "
        f"{_measured(results['fig5p'])}. The parameters were tuned for the offset law. With every robot pulled to "
        f"the goal point (`{results['fig5eachp']['path']}`): mode sequence "
        f"{' → '.join(results['fig5eachp']['sequence'][:6])}{' → …' if len(results['fig5eachp']['sequence']) > 6 else ''}; "
        f"termination **{results['fig5eachp']['traj'].termination.key}** at t = {results['fig5eachp']['traj'].t[-1]:.2f} s "
        f"({results['fig5eachp']['traj'].detail or 'no detail'}).",
        "",
        _filippov_paragraph(results["fig5pf"]),
        "",
        "![fig5 paper law, Filippov sliding](fig5pf.png)",
        "",
        "Parameters — why: robot 2 sits at the right angle with the hypotenuse 1–3 along the direction of travel, "
        "so squeezing the triangle sideways in the passage pushes robot 2 between 1 and 3, i.e. towards the line "
        "1–2–3; the line's spacing 0.75 m makes V_L and V_T comparable when the triangle is squeezed; the safety "
        "distance D = 0.5 m lets the team enter the 0.8 m gap; the team goal with a 0.25 m stop radius for the "
        "centroid: the team arrives in formation (see above). No hysteresis and no minimum dwell: the paper's "
        "argmin rule.",
        "",
        _params(f5["model"]),
        "",
        "### Robustness",
        "",
        f"Two sweeps of {len(rows)} runs each: initial positions jittered (σ = 0.1 m per coordinate), and in the "
        "second also every behaviour gain (both formation γ, C_AT, C_OA, and the heading gain C, which the offset law "
        "does not use) scaled by an independent U(0.8, 1.2) (`hybridform.simulation.Perturbation`):",
        "",
        *[_sweep_summary(label, rs) for label, rs in sweeps.items()],
        "",
        "Runs that miss the pattern, by mode sequence and termination (both sweeps together): "
        + _misses([r for rs in sweeps.values() for r in rs]) + ". A run that ends in the line reached (5, 5) "
        "without its leading robot being pushed far enough off its heading; `final_time` means the team stalled "
        "in a local minimum of the summed behaviours before the goal.",
        "",
        "For comparison, the same seeds on the comparison model (every robot pulled to the goal point, stop "
        "radius 1.5 m), which the sweep was first tuned on:",
        "",
        *[_sweep_summary(label, rs) for label, rs in compare.items()],
        "",
        "With the team goal fewer runs follow the pattern; most misses never switch back at (5, 5) and reach the "
        "goal in the line, which the team goal, unlike the point goal, does not squeeze. A scan on other seeds "
        "found no setting of γ, C_OA or the line spacing that does better (see the model file).",
        "",
        "![robustness](robustness.png)",
        "",
        "Runs with positions and gains perturbed:",
        "",
        "| seed | mode sequence | termination | t end [s] | min clearance [m] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(f"| {r['seed']} | {' → '.join(r['sequence'])} | {r['termination']} | {r['t_end']:.2f} | "
                     f"{r['clearance']:.3f} |")
    lines += [
        "",
        "## Where the printed paper is wrong",
        "",
        "Each is checked by a test (the derivation wins):",
        "",
        "1. The temporal difference of a pair term, `ΔW_ij/h`, printed with `(γ_ik − γ_jk)⟨g_ij, g_ik + g_jk⟩`, "
        "is exact only for edges in no triangle; the exact form is "
        "`−(γ_ij+γ_ji)‖g_ij‖² − Σ_{k∈N(i)∖j} γ_ik⟨g_ij, g_ik⟩ + Σ_{k∈N(j)∖i} γ_jk⟨g_ij, g_jk⟩` "
        "(`tests/test_symbolic.py::test_printed_paper_formula_is_wrong_on_a_triangle`, "
        "`::test_temporal_difference_exact_formula_and_finite_differences`).",
        "2. The three-robot chain: robot 3 must use γ_32 (printed γ_31); the summed difference is "
        "`−[a;b]ᵀ(M⊗I₂)[a;b]` (`tests/test_symbolic.py::test_three_robot_chain_sum_matches_closed_form`).",
        "3. The summed constraint is called \"stricter\"; it is weaker: it can hold while a single edge grows "
        "(the certification tests).",
        "4. The formation behaviour's direction subtracts x_i inside the atan (a typo; we use −∂V/∂x_i), and the "
        "approach-target angle needs atan2, not atan.",
        "",
        "## Deviations",
        "",
        "- Sonar readings are sampled at the declared rate and held between samples (a time-triggered sensing model; "
        "continuous ray casting makes the right-hand side discontinuous where beams graze obstacles).",
        "- The unicycle runs use the `offset` input law of Sec. 2 (ẋ = sat_v0(B), u = R⁻¹ẋ) unless a model says "
        "`law = \"paper\"`.",
        "- Body radii, gains, speeds and the stop radius are ours (the paper gives none).",
        "- In Fig. 3 and Fig. 5 the approach-target behaviour acts on the team's centroid (`[goal] target = "
        "\"centroid\"`), so the team arrives in formation; the paper's per-robot behaviour (`target = \"each\"`) "
        "is kept as the comparison above.",
        "",
    ]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))


def _atomic_replace_dir(tmp, out):
    """Swap the finished ``tmp`` directory in for ``out`` (old copy removed only after)."""
    import shutil

    old = None
    if os.path.exists(out):
        old = out + ".old"
        if os.path.exists(old):
            shutil.rmtree(old)
        os.replace(out, old)
    os.replace(tmp, out)
    if old:
        shutil.rmtree(old)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "reports", "paper"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=200, help="runs per robustness sweep")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    import tempfile

    import matplotlib

    matplotlib.use("Agg")
    import hybridform as hf
    from hybridform.model import Sliding
    from hybridform.simulation import summarize

    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".paper-", dir=os.path.dirname(out))
    results = {}
    for key, rel in MODELS.items():
        model = hf.load(os.path.join(ROOT, rel))
        t0 = time.perf_counter()
        traj = hf.simulate(model)
        wall = time.perf_counter() - t0
        results[key] = dict(model=model, traj=traj, wall=wall, clearance=summarize(model, traj).min_clearance,
                            sequence=traj.mode_sequence, path=rel)
        _figure(model, traj, os.path.join(tmp, f"{key}.png"), f"{model.name}: {traj.termination.value}")
        print(f"{key}: {rel}: {traj.termination.key} at t = {traj.t[-1]:.2f} s, modes {' -> '.join(traj.mode_sequence)}, "
              f"{wall * 1e3:.0f} ms", file=sys.stderr)
    def derived(key, model, path, fig=None, title=None):
        tr = hf.simulate(model)
        results[key] = dict(model=model, traj=tr, wall=float("nan"), sequence=tr.mode_sequence, path=path,
                            clearance=summarize(model, tr).min_clearance)
        if fig:
            _figure(model, tr, os.path.join(tmp, fig), title or f"{model.name}: {tr.termination.key}")

    def with_goal(model, **kw):
        return dataclasses.replace(model, goal=dataclasses.replace(model.goal, **kw))

    def paper(model):
        return dataclasses.replace(model, team=dataclasses.replace(model.team, law=hf.InputLaw.PAPER))

    base, each = results["fig5"]["model"], results["fig5each"]["model"]
    # "each" with the team goal's stop radius: the third switch the team goal removes
    derived("fig5each025", with_goal(each, stop_radius=base.goal.stop_radius),
            MODELS["fig5each"] + f" with stop_radius = {base.goal.stop_radius:g}")
    # Fig. 3 as it was: every robot pulled to the goal point, 1.5 m stop radius
    derived("fig3each", with_goal(results["fig3"]["model"], target=hf.GoalTarget.EACH, stop_radius=1.5),
            MODELS["fig3"] + ' with target = "each" and stop_radius = 1.5', "fig3each.png",
            'Fig. 3 with target = "each" (comparison)')
    derived("fig5slots", with_goal(base, target=hf.GoalTarget.SLOTS), MODELS["fig5"] + ' with target = "slots"')
    derived("fig5p", paper(base), MODELS["fig5"] + " with law = \"paper\"")
    derived("fig5eachp", paper(each), MODELS["fig5each"] + " with law = \"paper\"")
    filippov = dataclasses.replace(paper(each), switching=dataclasses.replace(each.switching, sliding=Sliding.FILIPPOV))
    derived("fig5pf", filippov, MODELS["fig5each"] + " with law = \"paper\" and sliding = \"filippov\"", "fig5pf.png",
            "paper law, Filippov sliding")
    sweeps = {}
    for label, spread in (("positions", 0.0), ("positions and gains", 0.2)):
        t0 = time.perf_counter()
        seeds = range(args.seed * 100_000, args.seed * 100_000 + args.samples)
        sweeps[label] = [_row(s) for s in hf.sweep(base, seeds, _perturbation(spread))]
        print(f"robustness sweep ({label}): {args.samples} runs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    _plot_sweep(sweeps, os.path.join(tmp, "robustness.png"))
    compare = {}
    for label, spread in (("positions, target = \"each\"", 0.0), ("positions and gains, target = \"each\"", 0.2)):
        seeds = range(args.seed * 100_000, args.seed * 100_000 + args.samples)
        compare[label] = [_row(s) for s in hf.sweep(each, seeds, _perturbation(spread))]
    write_page(os.path.join(tmp, "README.md"), results, sweeps, compare, args)
    _atomic_replace_dir(tmp, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
