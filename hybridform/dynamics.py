"""Robot dynamics and behaviours as CasADi expressions (the simulator's right-hand side).

Contract
--------
:func:`build` turns a :class:`~hybridform.spec.Model` into a handful of CasADi
``Function`` s over the flat team state ``z`` (row-major ``(N, 3)`` unicycle rows
``(x, y, θ)`` of the axle point, or ``(N, 2)`` single-integrator positions) and a parameter
vector ``p`` of quantities that are *held* between sampling instants. Formation terms
come from :mod:`hybridform.symbolic` (derived by AD, never hand-written); this module only
adds the behaviours and input maps of the paper (DESIGN.md §1) and knows nothing of
integration.

Parameter vector ``p`` (length ``M + 2N + N²``)::

    p[0:M]          one-hot active formation (declaration order)
    p[M:M+2N]       held sonar vector s_i = Σ_m r_m (cos(θ_i + α_m), sin(θ_i + α_m)), world frame
    p[M+2N:M+2N+N²] held range mask m_ik ∈ {0, 1}, row-major (N, N); 1 = k sensed by i
    p[M+2N+N²:]     held inputs (u1, u2) per unicycle, or (vx, vy) per single integrator,
                    used only under sampled control (``team.control = "sampled"``)

Treatment of each discontinuity (DESIGN.md §4)
----------------------------------------------
* **Sonar (ray casting).** A beam's reading jumps when it grazes a circle. The ring is
  *sampled* at ``avoidance.rate`` Hz and the readings are held between samples (a
  time-triggered sensor, as on real robots). What is held is the repulsion in the *world*
  frame, ``B_OA,i = −s_i`` with ``s_i = Σ_m r_m (cos(θ_i + α_m), sin(θ_i + α_m))`` and θ_i
  the heading at the sample (``φ_m = π + θ_i + α_m``): obstacles do not move when the
  robot turns between two pings. (Holding the body-frame readings instead makes the held
  repulsion turn with the robot; with the paper law the heading error then sits on its
  ±π jump and the run stalled at t ≈ 2.6 s for every ε tried — measured on the provisional
  Fig. 5 parameters of commit 124e74b, continuous control.) Rays start
  at the body centre (the axle point); obstacles and the other robots' bodies are circles.
  ``rate = "continuous"`` evaluates the ring inside the flow instead (the hazard measured in
  DESIGN.md §4; kept for comparison, bounded by the step limit). Measured on the bundled
  Fig. 5 model: the first switch is at 4.1560, 4.0999, 4.0689, 4.0539, 4.0476 s for 20, 40,
  80, 160, 320 Hz and 4.0415 s with continuous sonar — first-order convergence in the
  sampling period; the continuous run then stalls (100,000 steps by t = 9.2 s). The second
  switch (11.0–12.3 s) does not settle monotonically over that range: the team passes near
  obstacle 5 with beams close to tangency, where the hit distance is a square-root function
  of the state (see analysis/sensitivity_simulate.py).
* **Sensing range.** Under ``[sensing] range`` the in-range mask is sampled with the sonar
  (same instants) and held, so pairs entering or leaving range do not make the flow jump
  mid-step. The directed-gain flow is :attr:`FormationFunctions.flow` evaluated with
  ``γ ⊙ mask`` (its own range test disabled).
* **Heading error** (paper law). ``wrap(φ_B − θ)`` is computed as
  ``atan2(B × h, B · h)`` with ``h = (cos θ, sin θ)``: no explicit angle of B is formed.
  It jumps only where B points exactly backwards; there ``u_2 = ±Cπ`` turns the robot
  away, so the surface is repelling and crossed at most transversally. Not located; the
  adaptive step rejects around it (counted in ``stats``).
* **Goal point.** ``φ = atan2(x_g − x)`` jumps at the goal itself: a robot arriving before
  its team-mates would chatter there and stall an adaptive stepper (measured: 280,000
  steps in 0.1 s). Regularised with the named parameter ``goal.smoothing`` ε_AT [m]
  (:class:`~hybridform.spec.Goal`); ``0`` is the raw law.
* **Kinks** ``min(v0, 1/r_B)`` (paper law) and ``sat_v0`` (offset law, single integrators):
  continuous with a derivative jump. Not located; the embedded error estimate sees them.
* **Sampled control** (``team.control = "sampled"``, the default for the paper law): the
  inputs are computed at the sampling instants (and again right after every switch, so a
  jump always acts with the new formation's law) and held in between; the unicycles then
  move on exact arcs and no discontinuity of the input map is inside the flow at all —
  the guard is still located exactly inside each interval. This is how the paper law
  runs without stalling (DESIGN.md §4; with continuous paper-law control the bundled
  Fig. 5 run hits the 500,000-step limit at t ≈ 6.3 s for ε = 0.1 and t ≈ 5.6 s for
  ε ≤ 0.01 — measured; sampled, it reaches the goal in ≈8 ms).
* **Paper-law singularity at B = 0** (φ_B undefined). Regularised with the named parameter
  ``ε = team.paper_epsilon`` [behaviour units]: ``u_2 = C · wrap(φ_B − θ) · r_B²/(r_B² + ε²)``,
  which is the paper's law for ``r_B ≫ ε`` and turns the heading controller off smoothly as
  the behaviours cancel. ``ε = 0`` (the default) is the raw law (``atan2(0, 0) = 0`` at B = 0
  exactly); under sampled control it needs no regularisation. Measured on the bundled Fig. 5
  model (sampled control): the first switch moves 2e-4, 2e-6, < 1e-8 s for ε = 1e-4 → 1e-5
  → 1e-6 → 0, the second 2e-2, 5e-4, 5e-6 s; ε ≥ 1e-3 changes the switching sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from . import symbolic
from .errors import SimulationError
from .spec import Dynamics, InputLaw, Model

__all__ = ["Layout", "DynamicsFunctions", "build", "param_layout", "onehot", "control_mode"]

_NO_RANGE = 1e150  # δ passed to symbolic.flow so that its own range test always passes


@dataclass(frozen=True)
class Layout:
    """Sizes and offsets of the flat state ``z`` and the held parameters ``p``."""

    n: int
    d: int
    m: int

    @property
    def nz(self) -> int:
        return self.n * self.d

    @property
    def off_sonar(self) -> int:
        return self.m

    @property
    def off_mask(self) -> int:
        return self.m + 2 * self.n

    @property
    def n_sample(self) -> int:
        """Length of the sensor block written at sampling instants (sonar + mask)."""
        return 2 * self.n + self.n * self.n

    @property
    def off_input(self) -> int:
        return self.m + self.n_sample

    @property
    def np(self) -> int:
        return self.m + self.n_sample + 2 * self.n


def control_mode(model: Model) -> str:
    """``"sampled"`` or ``"continuous"``: ``team.control``, or by default sampled for the
    paper law (whose input map is singular inside the flow) and continuous otherwise."""
    c = model.team.control
    if c is not None:
        return c
    return "sampled" if (model.team.dynamics is Dynamics.UNICYCLE and model.team.law is InputLaw.PAPER) else "continuous"


def param_layout(model: Model) -> Layout:
    return Layout(model.team.robots, model.team.state_dim, len(model.formations))


def onehot(m: int, j: int) -> list[float]:
    return [1.0 if k == j else 0.0 for k in range(m)]


@dataclass(frozen=True)
class DynamicsFunctions:
    """The generated functions (all take the flat state ``z``).

    ``rhs(z, p) → zdot``; ``sample(z) → [s; mask]`` (the held quantities, sampled);
    ``costs(z) → G (M)``; ``clear(z) → q (K)`` squared-gap collision functions
    ``q = ‖p_i − c‖² − R²`` (R = sum of the two radii; negative = overlap; no square root in
    the event loop), robot–obstacle pairs first then robot–robot pairs — the clearance in
    metres is ``sqrt(q + R²) − R`` (:meth:`DynamicsFunctions.clearance`); ``goal(z) → g`` (max over robots of
    ``‖x_i − goal‖² − stop_radius²``, negative = every robot inside); ``points(z) → x (N·2)``
    offset points; ``gdot(z, p) → dG/dt (M)`` along the flow; ``readings(z) → d (N·k)``
    beam ranges capped at D (for diagnostics).
    """

    layout: Layout
    rhs: ca.Function
    sample: ca.Function
    costs: ca.Function
    clear: ca.Function
    goal: ca.Function | None
    points: ca.Function
    gdot: ca.Function
    control: ca.Function
    sampled_control: bool
    readings: ca.Function | None
    clear_labels: tuple[str, ...]
    clear_radii: tuple[float, ...]

    def clearance(self, q):
        """Clearances [m] from the squared-gap values ``q`` of :attr:`clear`."""
        import numpy as np

        R = np.asarray(self.clear_radii)
        return np.sqrt(np.maximum(np.asarray(q) + R * R, 0.0)) - R


def _rows(z: ca.SX, n: int, d: int) -> list[ca.SX]:
    return [z[i * d:(i + 1) * d] for i in range(n)]


def _body_and_points(model: Model, z: ca.SX):
    """Body centres (N, 2), output points X (N, 2) and headings (list) from flat z."""
    t = model.team
    rows = _rows(z, t.robots, t.state_dim)
    bodies = ca.vertcat(*[ca.horzcat(r[0], r[1]) for r in rows])
    if t.dynamics is Dynamics.UNICYCLE:
        th = [r[2] for r in rows]
        pts = ca.vertcat(*[ca.horzcat(r[0] + t.offset * ca.cos(r[2]), r[1] + t.offset * ca.sin(r[2]))
                           for r in rows])
    else:
        th = [ca.SX(0.0) for _ in rows]
        pts = bodies
    return bodies, pts, th


def _ray_ranges(model: Model, bodies: ca.SX, th) -> list[list[ca.SX]]:
    """Per robot, per beam: distance from the body centre to the nearest circle along the
    beam, capped at D (obstacles and the other robots' bodies)."""
    av = model.avoidance
    n = model.team.robots
    D = av.safety_distance
    out = []
    for i in range(n):
        circles = [(ca.SX(o.center[0]), ca.SX(o.center[1]), o.radius) for o in model.obstacles]
        circles += [(bodies[k, 0], bodies[k, 1], model.team.radius) for k in range(n) if k != i]
        px, py = bodies[i, 0], bodies[i, 1]
        ct, st = ca.cos(th[i]), ca.sin(th[i])  # one cos/sin per robot, beams rotate constants
        beams = []
        for a in av.angles:
            ca_, sa_ = math.cos(a), math.sin(a)
            ux, uy = ct * ca_ - st * sa_, st * ca_ + ct * sa_
            d = ca.SX(D)
            for cx, cy, rho in circles:
                wx, wy = cx - px, cy - py
                b = wx * ux + wy * uy
                c = wx * wx + wy * wy - rho * rho
                disc = b * b - c
                hit = b - ca.sqrt(ca.fmax(disc, 0.0))
                # a hit needs a real intersection in front of the sensor
                ok = ca.logic_and(disc >= 0, hit > 0)
                d = ca.if_else(ca.logic_and(ok, hit < d), hit, d)
            beams.append(d)
        out.append(beams)
    return out


def _sonar_vector(model: Model, ranges, th) -> list[tuple[ca.SX, ca.SX]]:
    """World-frame s_i = Σ_m r_m (cos(θ_i + α_m), sin(θ_i + α_m)), r_m = C_OA (D − d)/d²
    for d ≤ D (the repulsion is −s_i)."""
    av = model.avoidance
    D, C = av.safety_distance, av.gain
    out = []
    for i, beams in enumerate(ranges):
        bx, by = ca.SX(0.0), ca.SX(0.0)
        for a, d in zip(av.angles, beams, strict=True):
            r = ca.if_else(d < D, C * (D - d) / (d * d), 0.0)
            bx += r * math.cos(a)
            by += r * math.sin(a)
        c, s = ca.cos(th[i]), ca.sin(th[i])
        out.append((c * bx - s * by, s * bx + c * by))
    return out


def _gamma_matrix(model: Model, j: int) -> list[list[float]]:
    """Directed gains of formation j: declared ``pair_gains``, else its ``gain``."""
    f = model.formations[j]
    n = model.team.robots
    g = [[0.0] * n for _ in range(n)]
    for i, k in f.pairs:
        g[i][k] = g[k][i] = f.gain
    for i, k, v in f.pair_gains:
        g[i][k] = v
    return g


def _formation_behaviour(model: Model, sym: symbolic.SymbolicModel, pts: ca.SX, p: ca.SX, lay: Layout) -> ca.SX:
    """Σ_j onehot_j · B_F,j (N, 2)."""
    n = lay.n
    out = ca.SX.zeros(n, 2)
    if model.sensing is not None:
        mask = ca.reshape(p[lay.off_mask:lay.off_mask + n * n], n, n).T  # row-major → (N, N)
    for j, ff in enumerate(sym.formations):
        if model.sensing is None:
            bf = -model.formations[j].gain * ff.grad(pts)
        else:
            gam = ca.DM(_gamma_matrix(model, j)) * mask
            bf = ff.flow(pts, gam, _NO_RANGE)
        out += p[j] * bf
    return out


def _sat(vx, vy, vmax):
    n2 = vx * vx + vy * vy
    s = ca.if_else(n2 > vmax * vmax, vmax / ca.sqrt(n2), 1.0)
    return vx * s, vy * s


def build(model: Model, sym: symbolic.SymbolicModel | None = None, *, prefix: str = "hf_") -> DynamicsFunctions:
    """Build the simulator's CasADi functions for ``model`` (see :class:`DynamicsFunctions`).

    The paper law's regularisation ε is ``model.team.paper_epsilon`` (module docstring).

    Parameters
    ----------
    prefix : str
        Prefix of the Function names (they become C symbol names when generated).
    """
    t = model.team
    if t.dynamics is Dynamics.UNICYCLE and t.law is InputLaw.PAPER and t.speed is None:
        raise SimulationError("team.speed is required by the paper law (u1 = min(v0, 1/r_B)); "
                              "give team.speed = v0 [m/s]")
    sym = sym or symbolic.build(model)
    paper_epsilon = t.paper_epsilon
    lay = param_layout(model)
    n = lay.n
    z = ca.SX.sym("z", lay.nz)
    p = ca.SX.sym("p", lay.np)
    bodies, pts, th = _body_and_points(model, z)

    # -- behaviours --------------------------------------------------------------
    B = _formation_behaviour(model, sym, pts, p, lay)
    if model.goal is not None:
        gx, gy = model.goal.position
        eps = model.goal.smoothing
        for i in range(n):
            dx, dy = gx - pts[i, 0], gy - pts[i, 1]
            if eps > 0:
                nrm = ca.sqrt(dx * dx + dy * dy + eps * eps)
                B[i, 0] += model.goal.gain * dx / nrm
                B[i, 1] += model.goal.gain * dy / nrm
            else:
                phi = ca.atan2(dy, dx)
                B[i, 0] += model.goal.gain * ca.cos(phi)
                B[i, 1] += model.goal.gain * ca.sin(phi)
    has_sonar = model.avoidance is not None
    continuous = has_sonar and model.avoidance.rate is None
    ranges = _ray_ranges(model, bodies, th) if has_sonar else None
    if has_sonar:
        if continuous:
            svec = _sonar_vector(model, ranges, th)
        else:
            svec = [(p[lay.off_sonar + 2 * i], p[lay.off_sonar + 2 * i + 1]) for i in range(n)]
        for i in range(n):
            sx, sy = svec[i]
            B[i, 0] -= sx
            B[i, 1] -= sy

    # -- input maps ----------------------------------------------------------------
    sampled = control_mode(model) == "sampled"
    zdot, uvec = [], []
    for i in range(n):
        bx, by = B[i, 0], B[i, 1]
        if t.dynamics is Dynamics.SINGLE_INTEGRATOR:
            vx, vy = _sat(bx, by, t.speed) if t.speed is not None else (bx, by)
            uvec += [vx, vy]
            if sampled:
                vx, vy = p[lay.off_input + 2 * i], p[lay.off_input + 2 * i + 1]
            zdot += [vx, vy]
            continue
        c, s = ca.cos(th[i]), ca.sin(th[i])
        if t.law is InputLaw.OFFSET:
            vx, vy = _sat(bx, by, t.speed) if t.speed is not None else (bx, by)
            u1 = c * vx + s * vy
            u2 = (-s * vx + c * vy) / t.offset
        else:
            r2 = bx * bx + by * by
            rb = ca.sqrt(r2)
            u1 = ca.if_else(rb * t.speed > 1.0, 1.0 / rb, t.speed)
            err = ca.atan2(c * by - s * bx, c * bx + s * by)
            damp = r2 / (r2 + paper_epsilon ** 2) if paper_epsilon > 0 else 1.0
            u2 = t.heading_gain * err * damp
        uvec += [u1, u2]
        if sampled:
            u1, u2 = p[lay.off_input + 2 * i], p[lay.off_input + 2 * i + 1]
        zdot += [u1 * c, u1 * s, u2]
    zdot = ca.vertcat(*zdot)

    # -- held quantities (sampled) ---------------------------------------------------
    held = []
    if has_sonar and not continuous:
        for sx, sy in _sonar_vector(model, ranges, th):
            held += [sx, sy]
    else:
        held += [ca.SX(0.0)] * (2 * n)
    if model.sensing is not None:
        dl = model.sensing.range
        for i in range(n):
            for k in range(n):
                if i == k:
                    held.append(ca.SX(0.0))
                else:
                    dd = pts[i, :] - pts[k, :]
                    held.append(ca.if_else(ca.dot(dd, dd) <= dl * dl, 1.0, 0.0))
    else:
        held += [ca.SX(1.0)] * (n * n)

    # -- events and diagnostics -------------------------------------------------------
    G = sym.costs(pts)
    clear, labels, radii = [], [], []
    for i in range(n):
        for m, o in enumerate(model.obstacles):
            dv = bodies[i, :] - ca.DM(o.center).T
            clear.append(ca.dot(dv, dv) - (o.radius + t.radius) ** 2)
            radii.append(o.radius + t.radius)
            labels.append(f"robot {t.robot_name(i)} / obstacle {m + 1}")
    for i in range(n):
        for k in range(i + 1, n):
            dv = bodies[i, :] - bodies[k, :]
            clear.append(ca.dot(dv, dv) - (2 * t.radius) ** 2)
            radii.append(2 * t.radius)
            labels.append(f"robot {t.robot_name(i)} / robot {t.robot_name(k)}")
    if not clear:  # keep the generated interface uniform: one clearance that never crosses
        clear.append(ca.SX(1.0))
        labels.append("")
        radii.append(0.0)
    mk = lambda name, ins, outs, ni, no: ca.Function(prefix + name, ins, outs, ni, no)  # noqa: E731
    goal = None
    if model.goal is not None:
        gpos = ca.DM(model.goal.position).T
        gv = [ca.dot(pts[i, :] - gpos, pts[i, :] - gpos) - model.goal.stop_radius ** 2 for i in range(n)]
        goal = mk("goal", [z], [ca.mmax(ca.vertcat(*gv))], ["z"], ["g"])
    readings = None
    if has_sonar:
        readings = mk("readings", [z], [ca.vertcat(*[d for beams in ranges for d in beams])], ["z"], ["d"])
    return DynamicsFunctions(
        layout=lay,
        rhs=mk("rhs", [z, p], [zdot], ["z", "p"], ["zdot"]),
        sample=mk("sample", [z], [ca.vertcat(*held)], ["z"], ["held"]),
        costs=mk("costs", [z], [G], ["z"], ["G"]),
        clear=mk("clear", [z], [ca.vertcat(*clear)], ["z"], ["c"]),
        goal=goal,
        points=mk("points", [z], [ca.vec(pts.T)], ["z"], ["x"]),
        gdot=mk("gdot", [z, p], [ca.jtimes(G, z, zdot)], ["z", "p"], ["Gdot"]),
        control=mk("control", [z, p], [ca.vertcat(*uvec)], ["z", "p"], ["u"]),
        sampled_control=sampled,
        readings=readings,
        clear_labels=tuple(labels),
        clear_radii=tuple(radii),
    )
