"""What ``hybridform check`` reports about a valid model (computed, not printed here).

For each formation: its constrained pairs, whether the distance set is realisable in
the plane (and how that was decided), the infinitesimal rigidity of the target shape,
and warnings a user should read before simulating (collinear targets converge
sub-exponentially; flexible ones can fold). Model-wide: the guards derived from the
formations, obstacles, sensing. The CLI renders :meth:`ModelSummary.text`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridform.model import geometry
from hybridform.model.spec import Formation, GoalTarget, Model

__all__ = ["FormationSummary", "ModelSummary", "summarise", "model_warnings", "PAIRS_SHOWN"]

#: How many pairs (and unconstrained robots) :meth:`ModelSummary.text` lists per formation;
#: the rest are counted. A thousand-robot team has thousands of pairs: nobody reads them.
PAIRS_SHOWN = 40

#: How many guards and obstacles :meth:`ModelSummary.text` lists; the rest are counted
#: (300 formations have 89,700 guards, and 100,000 obstacles would print megabytes).
LISTED = 20


@dataclass(frozen=True)
class FormationSummary:
    name: str
    pairs: tuple[tuple[int, int, float, float], ...]  # (i, k, Δ, τ), 1-based robots
    target: np.ndarray  # (N, 2) a realisation of the target shape
    realisable: bool
    realisation_method: str
    residual: float
    rigidity: geometry.Rigidity
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class ModelSummary:
    model: Model
    formations: tuple[FormationSummary, ...]
    guards: tuple[str, ...]
    warnings: tuple[str, ...]

    def text(self) -> str:
        m = self.model
        t = m.team
        lines = [f"model {m.name!r}" + (f" ({m.source})" if m.source else "")]
        law = f", law {t.law.value}" if t.dynamics.value == "unicycle" else ""
        speed = "unsaturated" if t.speed is None else f"v0 = {t.speed:g} m/s"
        lines.append(f"  team: {t.robots} robots, {t.dynamics.value}{law}, {speed}, "
                     f"offset l = {t.offset:g} m, radius {t.radius:g} m")
        lines.append(f"  formations ({len(self.formations)}, declaration order = tie-break order):")
        for fs in self.formations:
            f = m.formation(fs.name)
            rule = "" if f.edges is None else f' (edges = "{f.edges}")'
            lines.append(f"    {fs.name}: {len(fs.pairs)} constrained pairs{rule}, gain γ = {f.gain:g}, "
                         f"G(V) = {f.cost_scale:g}·V" + (f" + {f.cost_offset:g}" if f.cost_offset else ""))
            shown = fs.pairs[:PAIRS_SHOWN]
            pairs = ", ".join(f"{i}-{k}: {d:.4g}" + (f" (τ {w:g})" if w != 1.0 else "") for i, k, d, w in shown)
            more = f", … {len(fs.pairs) - len(shown):,} more" if len(fs.pairs) > len(shown) else ""
            lines.append(f"      pairs Δ: {pairs}{more}")
            real = "realisable" if fs.realisable else "NOT realisable"
            lines.append(f"      {real} in the plane ({fs.realisation_method}, max relative error {fs.residual:.1e})")
            lines.append(f"      {fs.rigidity.explain()}")
            for w in fs.warnings:
                lines.append(f"      warning: {w}")
        lines.append(f"  guards (h_jk = G_k - G_j, leave j for k when it falls below 0): {len(self.guards):,}")
        for g in self.guards[:LISTED]:
            lines.append(f"    {g}")
        if len(self.guards) > LISTED:
            lines.append(f"    … {len(self.guards) - LISTED:,} more (every ordered pair of formations)")
        if m.goal:
            g = m.goal
            lines.append(f"  goal: {g.position}, C_AT = {g.gain:g}, target \"{g.target.value}\": "
                         + _TARGET_TEXT[g.target] + f"; stops with {g.stop_rule()}")
            if g.target is GoalTarget.SLOTS:
                lines.append("    slots (the formation's target shape centred on the goal, rotated to fit the start):")
                for f, off in zip(m.formations, geometry.goal_slots(m), strict=True):
                    sl = ", ".join(f"{m.team.robot_name(i)}: ({g.position[0] + a:.3f}, {g.position[1] + b:.3f})"
                                   for i, (a, b) in enumerate(off[:PAIRS_SHOWN]))
                    more = f", ... and {len(off) - PAIRS_SHOWN} more" if len(off) > PAIRS_SHOWN else ""
                    lines.append(f"      {f.name}: {sl}{more}")
        if m.avoidance:
            a = m.avoidance
            rate = "continuous ray casting" if a.rate is None else f"sampled at {a.rate:g} Hz"
            lines.append(f"  avoidance: {len(a.angles)} beams, C_OA = {a.gain:g}, D = {a.safety_distance:g} m, {rate}")
        lines.append(f"  obstacles: {len(m.obstacles):,}" + "".join(
            f"\n    {o + 1}: center {ob.center}, radius {ob.radius:g}" for o, ob in enumerate(m.obstacles[:LISTED]))
            + (f"\n    … {len(m.obstacles) - LISTED:,} more" if len(m.obstacles) > LISTED else ""))
        if m.sensing:
            rate = m.sensing.rate
            how = ("; pairs entering or leaving range located as events" if rate == "continuous"
                   else "" if rate is None else f"; sampled at {rate:g} Hz")
            lines.append(f"  sensing: range δ = {m.sensing.range:g} m, band {m.sensing.band:g} m{how}")
        else:
            lines.append("  sensing: full information")
        sw = m.switching
        lines.append(f"  switching: hysteresis {sw.hysteresis:g}, min dwell {sw.min_dwell:g} s"
                     + (" (the paper's argmin rule)" if sw.hysteresis == 0 and sw.min_dwell == 0 else ""))
        if sw.scope.value == "robot":
            lines.append(f"  switching scope: robot (one automaton per robot, {sw.local_cost.value} local costs)")
        for w in self.warnings:
            lines.append(f"  warning: {w}")
        lines.append("  valid")
        return "\n".join(lines)


_TARGET_TEXT = {
    GoalTarget.EACH: "every robot is pulled to the goal point",
    GoalTarget.CENTROID: "every robot gets the approach-target vector of the team's centroid",
    GoalTarget.SLOTS: "robot i is pulled to its slot in the active formation",
}


#: An edge longer than this many times the formation's typical spacing (the median
#: nearest-neighbour distance of the target) is named in a warning.
LONG_EDGE_FACTOR = 3.0

#: Seconds of rigidity work after which ``check`` says on stderr what it is doing.
HEARTBEAT_S = 2.0


def _long_edges(f: Formation, pts: np.ndarray) -> str | None:
    """A warning about pairs much longer than the typical spacing, or None."""
    n = pts.shape[0]
    if n < 3 or not f.pairs:
        return None
    if n <= 64:
        d = np.sqrt(np.sum((pts[:, None, :] - pts[None, :, :]) ** 2, axis=2))
        np.fill_diagonal(d, np.inf)
        nn = d.min(axis=1)
    else:
        from scipy.spatial import cKDTree

        nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
    spacing = float(np.median(nn))
    dist = np.asarray(f.distances, dtype=float)
    if spacing <= 0 or not np.all(np.isfinite(dist)):
        return None
    long = np.flatnonzero(dist > LONG_EDGE_FACTOR * spacing)
    if not len(long):
        return None
    worst = long[np.argsort(-dist[long], kind="stable")]
    named = _pairs_text([f"{f.pairs[m][0] + 1}-{f.pairs[m][1] + 1}: {dist[m]:.4g} m" for m in worst])
    ratio = (float(dist.max()) / spacing) ** 2
    fix = ('use edges = "rigid" (the shortest pairs that make the shape rigid) or "knn:K"' if f.shape is not None
           else "constrain near neighbours instead (or give a shape with edges = \"rigid\")")
    return (f"{len(long):,} pair(s) longer than {LONG_EDGE_FACTOR:g}x the typical spacing {spacing:.4g} m ({named}): "
            f"a pair's rate grows as its gain times Δ², so the longest is {ratio:.3g}x stiffer than a pair at the "
            f"spacing and forces that much smaller steps; {fix}")


def _summarise_formation(f: Formation, n: int, initial=None) -> FormationSummary:
    warnings = []
    complete = len(f.pairs) == n * (n - 1) // 2
    uncertainty = 0.0
    if f.shape is not None:
        # a formation given by a shape is realised by the shape itself: no search
        pts = np.asarray(f.shape, dtype=float)
        method, residual, ok = "given as a shape", 0.0, True
    else:
        real = geometry.realise(n, f.pairs, f.distances, initial=initial)
        pts, residual, ok, method = real.points, real.residual, real.realisable, real.method
        uncertainty = geometry.realisation_uncertainty(real, f.distances)
    involved = np.zeros(n, dtype=bool)
    involved[np.asarray(f.pairs, dtype=np.int64).ravel()] = True
    if not involved.all():
        free = [int(i) + 1 for i in np.flatnonzero(~involved)]
        more = f" and {len(free) - PAIRS_SHOWN} more" if len(free) > PAIRS_SHOWN else ""
        warnings.append(f"robot(s) {free[:PAIRS_SHOWN]}{more} take part in no pair: the formation does not "
                        "constrain them")
    import sys
    import threading

    beat = threading.Timer(HEARTBEAT_S, lambda: print(
        f"hybridform check: formation {f.name}: deciding the rigidity of {n:,} robots and {len(f.pairs):,} pairs "
        f"(still working after {HEARTBEAT_S:g} s)", file=sys.stderr, flush=True))
    beat.daemon = True
    beat.start()
    try:
        rig = geometry.rigidity(pts, f.pairs, uncertainty=uncertainty)
    finally:
        beat.cancel()
    long = _long_edges(f, np.asarray(pts, dtype=float))
    if long:
        warnings.append(long)
    if rig.collinear:
        warnings.append("collinear target: never infinitesimally rigid, expect slow (sub-exponential) convergence")
        if not complete and not geometry.line_is_locked(pts, f.pairs):
            warnings.append("a line given only by some distances can fold: add the end-to-end distances "
                            "(or use edges = \"delaunay\", which adds each robot's second neighbour)")
    elif not rig.rigid:
        warnings.append("flexible target: V = 0 on a continuum of shapes, the formation can bend or fold")
    pairs = tuple((i + 1, k + 1, d, w) for (i, k), d, w in zip(f.pairs, f.distances, f.weights))
    return FormationSummary(f.name, pairs, pts, ok, method, residual, rig, tuple(warnings))


def summarise(model: Model) -> ModelSummary:
    """Summarise a (validated) model for ``hybridform check``."""
    n = model.team.robots
    init = [row[:2] for row in model.team.initial]
    fss = tuple(_summarise_formation(f, n, init) for f in model.formations)
    names = model.formation_names
    guards = tuple(f"{a} -> {b}: h = G_{b}(V_{b}) - G_{a}(V_{a})"
                   for a in names for b in names if a != b)
    return ModelSummary(model, fss, guards, model_warnings(model))


#: How many pairs one warning names before it counts the rest.
NAMED_IN_WARNING = 5


def _pairs_text(items: list[str]) -> str:
    more = f" and {len(items) - NAMED_IN_WARNING:,} more" if len(items) > NAMED_IN_WARNING else ""
    return ", ".join(items[:NAMED_IN_WARNING]) + more


def model_warnings(model: Model) -> tuple[str, ...]:
    """Model-wide warnings of a valid model: things that make a run fail or mean something
    other than intended, each naming what to change. Cheap (O(pairs + obstacles)), so
    ``simulate`` prints them too."""
    warnings = []
    names = model.formation_names
    if len(names) == 1:
        warnings.append("one formation only: the automaton has a single mode and never switches")
    r = float(model.team.radius)
    for f in model.formations:
        close = [f"{i + 1}-{k + 1}: {d:.4g} m" for (i, k), d in zip(f.pairs, f.distances) if r > 0 and d < 2 * r]
        if close:
            warnings.append(f"formation {f.name}: desired distance below the body diameter 2·team.radius = {2 * r:g} m "
                            f"({_pairs_text(close)}): the bodies overlap in that formation, so a run that comes close "
                            f"to it ends in a collision; fix: increase those distances or reduce team.radius (0 = "
                            f"point robots)")
        if model.sensing is not None:
            far = [f"{i + 1}-{k + 1}: {d:.4g} m" for (i, k), d in zip(f.pairs, f.distances) if d > model.sensing.range]
            if far:
                warnings.append(f"formation {f.name}: desired distance above the sensing range δ = "
                                f"{model.sensing.range:g} m ({_pairs_text(far)}): in formation those robots cannot "
                                f"sense each other; fix: raise sensing.range or shrink those distances")
    seen = {}
    for f in model.formations:
        key = (tuple(sorted(zip(f.pairs, f.distances, f.weights))), f.cost_scale, f.cost_offset)
        if key in seen:
            warnings.append(f"formations {seen[key]} and {f.name} have the same pairs, distances, weights and cost: "
                            f"their costs tie everywhere, so {f.name} is never entered (the argmin rule keeps the "
                            f"first declared); fix: remove one or make them differ")
        else:
            seen[key] = f.name
    if model.goal is not None:
        gx, gy = model.goal.position
        for m, ob in enumerate(model.obstacles):
            gap = float(np.hypot(gx - ob.center[0], gy - ob.center[1])) - ob.radius
            if gap < 0:
                warnings.append(f"goal {tuple(model.goal.position)} is inside obstacle {m + 1} (center {ob.center}, "
                                f"radius {ob.radius:g}): the robots cannot reach it; fix: move goal.position or the "
                                f"obstacle")
    return tuple(warnings)
