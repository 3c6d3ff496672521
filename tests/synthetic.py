"""A small synthetic run for report tests, built here so report tests need no simulator.

Three unicycle-like robots; their output points follow the gradient flow of the active
formation plus a drift towards the goal and, in two time windows, an attraction to
explicit anchor points (first a line, then a triangle). The active mode is the argmin of
the costs, evaluated at every sample, so the run has exactly two switches:
triangle → line (the anchors flatten the team) and line → triangle. Event times, positions
and costs are interpolated linearly between the two samples that bracket the sign change
of the guard — this is test data, not a simulator, and nothing in the package uses it.
"""

from __future__ import annotations

import numpy as np

from hybridform.model import Formation, Goal, Model, Obstacle, Team
from hybridform.simulation._trajectory import Event, Termination, Trajectory

L = 0.1  # offset of the output point ahead of the axle [m]


def model(triangle_name: str = "triangle", line_name: str = "line", name: str = "synthetic") -> Model:
    s2 = float(np.sqrt(2.0))
    tri = Formation(triangle_name, pairs=((0, 1), (0, 2), (1, 2)), distances=(1.0, s2, 1.0), gain=0.1,
                    shape=((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)))
    line = Formation(line_name, pairs=((0, 1), (0, 2), (1, 2)), distances=(0.5, 1.0, 0.5), gain=0.1,
                     shape=((0.0, 0.0), (0.5, 0.0), (1.0, 0.0)))
    team = Team(robots=3, initial=((0.0, 0.0, 0.785), (1.0, 0.0, 0.785), (0.0, 1.0, 0.785)), offset=L)
    return Model(name=name, team=team, formations=(tri, line), goal=Goal((4.0, 4.0), 1.0, 0.9),
                 obstacles=(Obstacle((3.5, 1.5), 0.3), Obstacle((1.5, 4.0), 0.4)))


def _grad(x, f: Formation):
    g = np.zeros_like(x)
    for (i, k), d, w in zip(f.pairs, f.distances, f.weights, strict=True):
        e = x[i] - x[k]
        s = 8.0 * w * (e @ e - d * d) * e
        g[i] += s
        g[k] -= s
    return g


def _costs(x, m: Model):
    out = []
    for f in m.formations:
        v = sum(2.0 * w * (np.sum((x[i] - x[k]) ** 2) - d * d) ** 2
                for (i, k), d, w in zip(f.pairs, f.distances, f.weights, strict=True))
        out.append(f.cost(v))
    return np.array(out)


def run(m: Model | None = None, *, dt: float = 0.02, t_final: float = 10.0) -> tuple[Model, Trajectory]:
    m = m or model()
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]) + L * np.array([np.cos(0.785), np.sin(0.785)])
    theta = np.full(3, 0.785)
    goal = np.array(m.goal.position)
    line_anchor = np.array([[-1.0, -1.0], [0.0, 0.0], [1.0, 1.0]]) * (0.5 / np.sqrt(2.0))
    tri_anchor = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]) - np.array([2.0, 1.0]) / 3.0
    mode = int(np.argmin(_costs(x, m)))
    ts, xs, ths, modes, cs, events = [0.0], [x.copy()], [theta.copy()], [mode], [_costs(x, m)], []
    t = 0.0
    for _ in range(int(round(t_final / dt))):
        f = m.formations[mode]
        c = x.mean(axis=0)
        to_goal = goal - c
        v = -f.gain * _grad(x, f) + 0.8 * to_goal / max(np.linalg.norm(to_goal), 1.0)
        if 1.0 <= t < 3.0:
            v += 10.0 * (c + line_anchor - x)
        if 4.5 <= t < 6.0:
            v += 10.0 * (c + tri_anchor - x)
        x_new = x + dt * v
        speed = np.linalg.norm(v, axis=1)
        theta = np.where(speed > 1e-9, np.arctan2(v[:, 1], v[:, 0]), theta)
        t_new = t + dt
        c_new = _costs(x_new, m)
        best = int(np.argmin(c_new))
        if best != mode:
            h0 = cs[-1][best] - cs[-1][mode]
            h1 = c_new[best] - c_new[mode]
            a = h0 / (h0 - h1)
            te = t + a * dt
            xe = x + a * (x_new - x)
            ce = cs[-1] + a * (c_new - cs[-1])
            events.append(Event(t=te, source=m.formations[mode].name, target=m.formations[best].name,
                                source_index=mode, target_index=best, costs=tuple(ce),
                                guard_rate=(h1 - h0) / dt, positions=tuple(map(tuple, xe)),
                                cause="anchor field (synthetic)"))
            for mm in (mode, best):
                ts.append(te)
                xs.append(xe.copy())
                ths.append(theta.copy())
                modes.append(mm)
                cs.append(ce)
            mode = best
        x, t = x_new, t_new
        ts.append(t)
        xs.append(x.copy())
        ths.append(theta.copy())
        modes.append(mode)
        cs.append(c_new)
    pts = np.array(xs)
    th = np.array(ths)
    bodies = pts - L * np.stack([np.cos(th), np.sin(th)], axis=-1)
    states = np.concatenate([bodies, th[..., None]], axis=-1)
    traj = Trajectory(t=np.array(ts), states=states, points=pts, modes=np.array(modes), mode_names=m.formation_names,
                      costs=np.array(cs), events=tuple(events), termination=Termination.FINAL_TIME,
                      stats={"law": "synthetic", "steps": len(ts)})
    return m, traj


def stand_in_simulator(monkeypatch, simulate=None) -> None:
    """Make ``hybridform report`` run ``simulate(model, *, t_final=None, progress=None)``
    (default: the synthetic run, 2 s unless ``--t-final``) instead of the compiled
    simulator, and compile nothing: the report verb's own names are replaced."""
    import hybridform.cli._report_verb as report_verb

    if simulate is None:
        def simulate(model, *, t_final=None, progress=None):
            return run(model, t_final=t_final or 2.0)[1]

    monkeypatch.setattr(report_verb, "simulate", simulate)
    monkeypatch.setattr(report_verb, "compile_announced", lambda model, stream=None, *, announce=True: None)
