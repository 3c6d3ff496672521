"""Robot dynamics and behaviours as CasADi expressions (the simulator's right-hand side).

Contract
--------
:func:`build` turns a :class:`~hybridform.model.spec.Model` into a handful of CasADi
``Function`` s over the flat team state ``z`` (row-major ``(N, 3)`` unicycle rows
``(x, y, θ)`` of the axle point, or ``(N, 2)`` single-integrator positions) and a parameter
vector ``p`` of quantities that are *held* between sampling instants. Formation terms
come from :mod:`hybridform.symbolic` (derived by AD, never hand-written); this module only
adds the behaviours and input maps of the paper (Sec. 2–3) and knows nothing of
integration.

Run-time constants ``k`` (:func:`parameters`): every numeric quantity of the model — formation
distances Δ, weights τ, cost scales and offsets, gains γ and directed pair gains, C_AT,
C_OA, D, v0, l, C, ε, body radius, goal position and stop radius, obstacle centres and
radii, beam directions, sensing range δ — is an *input* of the generated functions, not a
constant in them. What remains in the generated code is the model's *structure*
(:func:`structure`: N, dynamics, law, control mode, the formations' pair sets, the
number of obstacles and beams, which behaviours are present, whether ε and ε_AT are
zero); so one compiled library serves every model of the same structure, and a
parameter sweep compiles once. ``k`` is packed per run from the model by
:func:`parameters` and passed by the C stepper to every generated call; all generated
functions take ``(z, p, k)``.

Held vector ``p`` (length ``M + 2N + N²``)::

    p[0:M]          one-hot active formation (declaration order)
    p[M:M+2N]       held sonar vector s_i = Σ_m r_m (cos(θ_i + α_m), sin(θ_i + α_m)), world frame
    p[M+2N:M+2N+N²] held range mask m_ik ∈ {0, 1}, row-major (N, N); 1 = k sensed by i
    p[M+2N+N²:]     held inputs (u1, u2) per unicycle, or (vx, vy) per single integrator,
                    used only under sampled control (``team.control = "sampled"``)

Treatment of each discontinuity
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
  measured on this machine; kept for comparison, bounded by the step limit). Measured on the bundled
  Fig. 5 model: the first switch is at 4.1560, 4.0999, 4.0689, 4.0539, 4.0476 s for 20, 40,
  80, 160, 320 Hz and 4.0415 s with continuous sonar — first-order convergence in the
  sampling period; the continuous run then stalls (100,000 steps by t = 9.2 s). The second
  switch (11.0–12.3 s) does not settle monotonically over that range: the team passes near
  obstacle 5 with beams close to tangency, where the hit distance is a square-root function
  of the state (see analysis/sensitivity_simulate.py).
* **Directed gains.** A formation that declares ``pair_gains``, or any formation of a model
  with ``[sensing]``, runs ``ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i`` with every γ_ik (declared, else the
  formation's ``gain``) a run-time constant; without ``[sensing]`` every pair is sensed.
  Whether a formation runs it is structure (:func:`directed`), because the uniform flow
  ``−γ ∂V/∂x_i`` is a different expression; :func:`gains_run` says which gains ran.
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
  (:class:`~hybridform.model.spec.Goal`); ``0`` is the raw law.
* **Kinks** ``min(v0, 1/r_B)`` (paper law) and ``sat_v0`` (offset law, single integrators):
  continuous with a derivative jump. Not located; the embedded error estimate sees them.
* **Sampled control** (``team.control = "sampled"``, the default for the paper law): the
  inputs are computed at the sampling instants (and again right after every switch, so a
  jump always acts with the new formation's law) and held in between; the unicycles then
  move on exact arcs and no discontinuity of the input map is inside the flow at all —
  the guard is still located exactly inside each interval. This is how the paper law
  runs without stalling (with continuous paper-law control the bundled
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
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

import hybridform.symbolic._formation as symbolic
from hybridform.errors import SimulationError
from hybridform.model.spec import (
    Avoidance,
    Dynamics,
    Goal,
    InputLaw,
    Model,
    Obstacle,
    Sensing,
    Simulation,
    Switching,
    Team,
)

__all__ = ["Layout", "DynamicsFunctions", "Parameters", "build", "param_layout", "onehot", "control_mode",
           "parameters", "structure", "clear_radii", "directed", "gains_run"]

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
class Parameters:
    """The run-time constants ``k`` of a model: names (for messages and tests) and values,
    in the order the generated functions expect them."""

    names: tuple[str, ...]
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def directed(model: Model, j: int) -> bool:
    """Whether formation j runs the directed-gain flow ``ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i``: when it
    declares ``pair_gains`` or the model has ``[sensing]`` (gains masked by range). Otherwise
    it runs the uniform flow ``ẋ_i = −γ ∂V_j/∂x_i`` (the same vector field when every γ_ik = γ,
    but a different expression: kept so full-information models without declared gains
    simulate bit for bit as before and carry no 2E gain inputs)."""
    return model.sensing is not None or bool(model.formations[j].pair_gains)


def gains_run(model: Model) -> tuple[tuple[str, str], ...]:
    """``(formation name, what ran)`` per formation, read back from the run-time constants
    :func:`parameters` hands to the generated code (robot indices 1-based): ``"declared
    pair_gains γ_12 = 1, γ_21 = 0.1"`` (directions left undeclared are named with the gain
    they ran with) or ``"uniform gain γ = 0.5"``. Under ``[sensing]`` every γ_ik is further
    multiplied by the held range mask."""
    par = parameters(model)
    val = lambda name: float(par.values[par.index(name)])  # noqa: E731
    out = []
    for j, f in enumerate(model.formations):
        tag = f"formations[{j}]"
        if not f.pair_gains:  # uniform flow, or (under [sensing]) every γ_ik = gain
            out.append((f.name, f"uniform gain γ = {val(tag + '.gain'):g}"))
            continue
        ran = {}
        for q, (i, k) in enumerate(f.pairs):
            ran[(i, k)] = val(f"{tag}.gamma_ik[{q}]")
            ran[(k, i)] = val(f"{tag}.gamma_ki[{q}]")
        declared = [(i, k) for i, k, _ in f.pair_gains]
        text = "declared pair_gains " + ", ".join(f"γ_{i + 1}{k + 1} = {ran[(i, k)]:g}" for i, k in declared)
        rest = sorted({v for ik, v in ran.items() if ik not in declared})
        if rest:
            text += "; other directions γ = " + ", ".join(f"{v:g}" for v in rest)
        out.append((f.name, text))
    return tuple(out)


def _directed_gains(model: Model, j: int) -> list[float]:
    """γ_ik then γ_ki for every pair (i, k) of formation j (declared ``pair_gains``, else
    its ``gain``)."""
    g = _gamma_matrix(model, j)
    return [v for i, k in model.formations[j].pairs for v in (g[i][k], g[k][i])]


def _table(model: Model) -> list[tuple[str, float]]:
    """(name, value) of every run-time constant, in ``k`` order; which entries exist
    depends only on :func:`structure`."""
    t = model.team
    out = [("team.radius", t.radius)]
    if t.dynamics is Dynamics.UNICYCLE:
        out += [("team.offset", t.offset), ("team.heading_gain", t.heading_gain),
                ("team.paper_epsilon", t.paper_epsilon)]
    if t.speed is not None:
        out.append(("team.speed", t.speed))
    for j, f in enumerate(model.formations):
        tag = f"formations[{j}]"
        out.append((f"{tag}.gain", f.gain))
        theta = symbolic.ParametricFormation.values(f)
        e = len(f.pairs)
        out += [(f"{tag}.distance[{q}]", theta[q]) for q in range(e)]
        out += [(f"{tag}.weight[{q}]", theta[e + q]) for q in range(e)]
        out += [(f"{tag}.cost_scale", theta[2 * e]), (f"{tag}.cost_offset", theta[2 * e + 1])]
        if directed(model, j):
            gs = _directed_gains(model, j)
            for q in range(e):
                out += [(f"{tag}.gamma_ik[{q}]", gs[2 * q]), (f"{tag}.gamma_ki[{q}]", gs[2 * q + 1])]
    if model.goal is not None:
        g = model.goal
        out += [("goal.x", g.position[0]), ("goal.y", g.position[1]), ("goal.gain", g.gain),
                ("goal.stop_radius", g.stop_radius), ("goal.smoothing", g.smoothing)]
    if model.avoidance is not None:
        av = model.avoidance
        out += [("avoidance.gain", av.gain), ("avoidance.safety_distance", av.safety_distance)]
        for m, a in enumerate(av.angles):
            out += [(f"avoidance.cos[{m}]", math.cos(a)), (f"avoidance.sin[{m}]", math.sin(a))]
    for m, o in enumerate(model.obstacles):
        out += [(f"obstacles[{m}].x", o.center[0]), (f"obstacles[{m}].y", o.center[1]),
                (f"obstacles[{m}].radius", o.radius)]
    if model.sensing is not None:
        out.append(("sensing.range", model.sensing.range))
    return [(name, float(v)) for name, v in out]


def parameters(model: Model) -> Parameters:
    """Pack the run-time constants ``k`` of ``model`` (see the module docstring)."""
    tab = _table(model)
    return Parameters(tuple(n for n, _ in tab), np.array([v for _, v in tab], dtype=float))


def structure(model: Model) -> Model:
    """``model`` with every run-time constant (and everything else the generated code does
    not depend on: initial state, options, names of the model and formations, source)
    replaced by a placeholder. Two models with equal structures share one compiled library.

    Kept: N, dynamics, law, control mode, robot names (collision labels), the formations'
    pair sets, which formations run directed gains (:func:`directed`), the number of
    obstacles and beams, which of goal / avoidance / sensing is present, continuous vs sampled sonar, and whether ε (``team.paper_epsilon``) and ε_AT
    (``goal.smoothing``) are zero — ε = 0 selects the raw law, not a limit of the
    regularised one (r²/(r² + 0) is 0/0 at B = 0)."""
    t = model.team
    team = Team(robots=t.robots, initial=(), dynamics=t.dynamics, law=t.law, offset=0.0,
                speed=None if t.speed is None else 0.0, heading_gain=0.0, radius=0.0,
                paper_epsilon=float(t.paper_epsilon > 0), control=control_mode(model), names=t.names)
    forms = tuple(replace(f, name="", distances=(0.0,) * len(f.pairs), weights=(0.0,) * len(f.pairs), gain=0.0,
                          cost_scale=0.0, cost_offset=0.0, shape=None, pair_gains=_directed_marker(model, f))
                  for f in model.formations)
    goal = None if model.goal is None else Goal(position=(0.0, 0.0), gain=0.0, stop_radius=0.0,
                                               smoothing=float(model.goal.smoothing > 0))
    av = model.avoidance
    av = None if av is None else Avoidance(gain=0.0, safety_distance=0.0, angles=(0.0,) * len(av.angles),
                                           rate=None if av.rate is None else 1.0)
    return Model(name="", team=team, formations=forms, goal=goal, avoidance=av,
                 obstacles=tuple(Obstacle((0.0, 0.0), 0.0) for _ in model.obstacles),
                 sensing=None if model.sensing is None else Sensing(range=0.0, band=0.0),
                 switching=Switching(), simulation=Simulation(), source=None)


def _directed_marker(model: Model, f) -> tuple[tuple[int, int, float], ...]:
    """What of ``f.pair_gains`` is structure: only whether they are declared, and only
    without ``[sensing]`` (with it every formation is directed anyway, :func:`directed`).
    Which directions and values were declared are run-time constants (both directions of
    every pair are in ``k``), so this marker is the same for every declaration."""
    if not f.pair_gains or model.sensing is not None:
        return ()
    return tuple((a, b, 0.0) for i, k in f.pairs for a, b in ((i, k), (k, i)))


def clear_radii(model: Model) -> tuple[float, ...]:
    """Sum of the two radii of every clearance pair of :attr:`DynamicsFunctions.clear`
    (robot–obstacle pairs first, then robot–robot pairs), for :meth:`DynamicsFunctions.clearance`."""
    t = model.team
    n = t.robots
    out = [o.radius + t.radius for _i in range(n) for o in model.obstacles]
    out += [2 * t.radius for i in range(n) for _k in range(i + 1, n)]
    return tuple(out) if out else (0.0,)


@dataclass(frozen=True)
class DynamicsFunctions:
    """The generated functions. Every one takes ``(z, p, k)``: the flat state, the held
    vector and the run-time constants (:func:`parameters`); an input a function does not
    need is simply unused, which keeps the C interface uniform.

    ``rhs → zdot``; ``sample → [s; mask]`` (the held quantities, sampled);
    ``costs → G (M)``; ``clear → q (K)`` squared-gap collision functions
    ``q = ‖p_i − c‖² − R²`` (R = sum of the two radii; negative = overlap; no square root in
    the event loop), robot–obstacle pairs first then robot–robot pairs — the clearance in
    metres is ``sqrt(q + R²) − R`` (:meth:`DynamicsFunctions.clearance`); ``goal → g`` (max over robots of
    ``‖x_i − goal‖² − stop_radius²``, negative = every robot inside); ``points → x (N·2)``
    offset points; ``gdot → dG/dt (M)`` along the flow; ``control → u`` the inputs;
    ``readings → d (N·k)`` beam ranges capped at D (for diagnostics).

    Built from :func:`structure` alone, so one instance serves every model of that structure.
    """

    layout: Layout
    n_params: int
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

    @staticmethod
    def clearance(q, radii):
        """Clearances [m] from the squared-gap values ``q`` of :attr:`clear` and the radius
        sums ``radii`` of the model (:func:`clear_radii`)."""
        R = np.asarray(radii)
        return np.sqrt(np.maximum(np.asarray(q) + R * R, 0.0)) - R


def _rows(z: ca.SX, n: int, d: int) -> list[ca.SX]:
    return [z[i * d:(i + 1) * d] for i in range(n)]


def _body_and_points(model: Model, P: dict, z: ca.SX):
    """Body centres (N, 2), output points X (N, 2) and headings (list) from flat z."""
    t = model.team
    rows = _rows(z, t.robots, t.state_dim)
    bodies = ca.vertcat(*[ca.horzcat(r[0], r[1]) for r in rows])
    if t.dynamics is Dynamics.UNICYCLE:
        th = [r[2] for r in rows]
        l = P["team.offset"]  # noqa: E741
        pts = ca.vertcat(*[ca.horzcat(r[0] + l * ca.cos(r[2]), r[1] + l * ca.sin(r[2])) for r in rows])
    else:
        th = [ca.SX(0.0) for _ in rows]
        pts = bodies
    return bodies, pts, th


def _beams(model: Model, P: dict) -> list[tuple[ca.SX, ca.SX]]:
    return [(P[f"avoidance.cos[{m}]"], P[f"avoidance.sin[{m}]"]) for m in range(len(model.avoidance.angles))]


def _ray_ranges(model: Model, P: dict, bodies: ca.SX, th) -> list[list[ca.SX]]:
    """Per robot, per beam: distance from the body centre to the nearest circle along the
    beam, capped at D (obstacles and the other robots' bodies)."""
    n = model.team.robots
    D = P["avoidance.safety_distance"]
    obst = [(P[f"obstacles[{m}].x"], P[f"obstacles[{m}].y"], P[f"obstacles[{m}].radius"])
            for m in range(len(model.obstacles))]
    # Beam-independent terms are built once and shared by every beam (an SX node is
    # evaluated once per call): with the radii and centres now run-time inputs, nothing
    # is constant-folded any more, so sharing is what keeps the ring's cost down.
    rad2 = P["team.radius"] * P["team.radius"]
    obst = [(cx, cy, rho * rho) for cx, cy, rho in obst]
    out = []
    for i in range(n):
        circles = obst + [(bodies[k, 0], bodies[k, 1], rad2) for k in range(n) if k != i]
        px, py = bodies[i, 0], bodies[i, 1]
        rel = []
        for cx, cy, rho2 in circles:
            wx, wy = cx - px, cy - py
            rel.append((wx, wy, wx * wx + wy * wy - rho2))
        ct, st = ca.cos(th[i]), ca.sin(th[i])  # one cos/sin per robot, beams rotate (cos α, sin α)
        beams = []
        for ca_, sa_ in _beams(model, P):
            ux, uy = ct * ca_ - st * sa_, st * ca_ + ct * sa_
            d = D
            for wx, wy, c in rel:
                b = wx * ux + wy * uy
                disc = b * b - c
                hit = b - ca.sqrt(ca.fmax(disc, 0.0))
                # a hit needs a real intersection in front of the sensor
                ok = ca.logic_and(disc >= 0, hit > 0)
                d = ca.if_else(ca.logic_and(ok, hit < d), hit, d)
            beams.append(d)
        out.append(beams)
    return out


def _sonar_vector(model: Model, P: dict, ranges, th) -> list[tuple[ca.SX, ca.SX]]:
    """World-frame s_i = Σ_m r_m (cos(θ_i + α_m), sin(θ_i + α_m)), r_m = C_OA (D − d)/d²
    for d ≤ D (the repulsion is −s_i)."""
    D, C = P["avoidance.safety_distance"], P["avoidance.gain"]
    out = []
    for i, beams in enumerate(ranges):
        bx, by = ca.SX(0.0), ca.SX(0.0)
        for (ca_, sa_), d in zip(_beams(model, P), beams, strict=True):
            r = ca.if_else(d < D, C * (D - d) / (d * d), 0.0)
            bx += r * ca_
            by += r * sa_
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


def _formation_theta(model: Model, P: dict, j: int) -> ca.SX:
    tag = f"formations[{j}]"
    e = len(model.formations[j].pairs)
    return ca.vertcat(*[P[f"{tag}.distance[{q}]"] for q in range(e)], *[P[f"{tag}.weight[{q}]"] for q in range(e)],
                      P[f"{tag}.cost_scale"], P[f"{tag}.cost_offset"])


def _formation_behaviour(model: Model, P: dict, forms, pts: ca.SX, p: ca.SX, lay: Layout) -> ca.SX:
    """Σ_j onehot_j · B_F,j (N, 2)."""
    n = lay.n
    out = ca.SX.zeros(n, 2)
    if model.sensing is not None:
        mask = ca.reshape(p[lay.off_mask:lay.off_mask + n * n], n, n).T  # row-major → (N, N)
    for j, ff in enumerate(forms):
        theta = _formation_theta(model, P, j)
        if not directed(model, j):
            bf = -P[f"formations[{j}].gain"] * ff.grad(pts, theta)
        else:
            gam = ca.SX.zeros(n, n)
            for q, (i, k) in enumerate(ff.pairs):
                gam[i, k] = P[f"formations[{j}].gamma_ik[{q}]"]
                gam[k, i] = P[f"formations[{j}].gamma_ki[{q}]"]
            bf = ff.flow(pts, theta, gam if model.sensing is None else gam * mask)
        out += p[j] * bf
    return out


def _sat(vx, vy, vmax):
    n2 = vx * vx + vy * vy
    s = ca.if_else(n2 > vmax * vmax, vmax / ca.sqrt(n2), 1.0)
    return vx * s, vy * s


def build(model: Model, *, prefix: str = "hf_") -> DynamicsFunctions:
    """Build the simulator's CasADi functions for the *structure* of ``model`` (see
    :class:`DynamicsFunctions`; its numbers enter through ``k = parameters(model).values``).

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
    names = parameters(model).names
    k = ca.SX.sym("k", len(names))
    P = {name: k[q] for q, name in enumerate(names)}
    lay = param_layout(model)
    n = lay.n
    z = ca.SX.sym("z", lay.nz)
    p = ca.SX.sym("p", lay.np)
    bodies, pts, th = _body_and_points(model, P, z)
    forms = [symbolic.parametric_formation(f, n) for f in model.formations]

    # -- behaviours --------------------------------------------------------------
    B = _formation_behaviour(model, P, forms, pts, p, lay)
    if model.goal is not None:
        gx, gy, C_at = P["goal.x"], P["goal.y"], P["goal.gain"]
        for i in range(n):
            dx, dy = gx - pts[i, 0], gy - pts[i, 1]
            if model.goal.smoothing > 0:
                eps = P["goal.smoothing"]
                nrm = ca.sqrt(dx * dx + dy * dy + eps * eps)
                B[i, 0] += C_at * dx / nrm
                B[i, 1] += C_at * dy / nrm
            else:
                phi = ca.atan2(dy, dx)
                B[i, 0] += C_at * ca.cos(phi)
                B[i, 1] += C_at * ca.sin(phi)
    has_sonar = model.avoidance is not None
    continuous = has_sonar and model.avoidance.rate is None
    ranges = _ray_ranges(model, P, bodies, th) if has_sonar else None
    if has_sonar:
        if continuous:
            svec = _sonar_vector(model, P, ranges, th)
        else:
            svec = [(p[lay.off_sonar + 2 * i], p[lay.off_sonar + 2 * i + 1]) for i in range(n)]
        for i in range(n):
            sx, sy = svec[i]
            B[i, 0] -= sx
            B[i, 1] -= sy

    # -- input maps ----------------------------------------------------------------
    sampled = control_mode(model) == "sampled"
    v0 = P.get("team.speed")
    zdot, uvec = [], []
    for i in range(n):
        bx, by = B[i, 0], B[i, 1]
        if t.dynamics is Dynamics.SINGLE_INTEGRATOR:
            vx, vy = _sat(bx, by, v0) if v0 is not None else (bx, by)
            uvec += [vx, vy]
            if sampled:
                vx, vy = p[lay.off_input + 2 * i], p[lay.off_input + 2 * i + 1]
            zdot += [vx, vy]
            continue
        c, s = ca.cos(th[i]), ca.sin(th[i])
        if t.law is InputLaw.OFFSET:
            vx, vy = _sat(bx, by, v0) if v0 is not None else (bx, by)
            u1 = c * vx + s * vy
            u2 = (-s * vx + c * vy) / P["team.offset"]
        else:
            r2 = bx * bx + by * by
            rb = ca.sqrt(r2)
            u1 = ca.if_else(rb * v0 > 1.0, 1.0 / rb, v0)
            err = ca.atan2(c * by - s * bx, c * bx + s * by)
            eps = P["team.paper_epsilon"]
            damp = r2 / (r2 + eps * eps) if t.paper_epsilon > 0 else 1.0
            u2 = P["team.heading_gain"] * err * damp
        uvec += [u1, u2]
        if sampled:
            u1, u2 = p[lay.off_input + 2 * i], p[lay.off_input + 2 * i + 1]
        zdot += [u1 * c, u1 * s, u2]
    zdot = ca.vertcat(*zdot)

    # -- held quantities (sampled) ---------------------------------------------------
    held = []
    if has_sonar and not continuous:
        for sx, sy in _sonar_vector(model, P, ranges, th):
            held += [sx, sy]
    else:
        held += [ca.SX(0.0)] * (2 * n)
    if model.sensing is not None:
        dl = P["sensing.range"]
        for i in range(n):
            for q in range(n):
                if i == q:
                    held.append(ca.SX(0.0))
                else:
                    dd = pts[i, :] - pts[q, :]
                    held.append(ca.if_else(ca.dot(dd, dd) <= dl * dl, 1.0, 0.0))
    else:
        held += [ca.SX(1.0)] * (n * n)

    # -- events and diagnostics -------------------------------------------------------
    G = ca.vertcat(*[ff.G(pts, _formation_theta(model, P, j)) for j, ff in enumerate(forms)])
    clear, labels = [], []
    rad = P["team.radius"]
    r2_obst = [(P[f"obstacles[{m}].radius"] + rad) ** 2 for m in range(len(model.obstacles))]  # shared nodes
    r2_body = (2 * rad) ** 2
    for i in range(n):
        for m in range(len(model.obstacles)):
            dv = bodies[i, :] - ca.horzcat(P[f"obstacles[{m}].x"], P[f"obstacles[{m}].y"])
            clear.append(ca.dot(dv, dv) - r2_obst[m])
            labels.append(f"robot {t.robot_name(i)} / obstacle {m + 1}")
    for i in range(n):
        for q in range(i + 1, n):
            dv = bodies[i, :] - bodies[q, :]
            clear.append(ca.dot(dv, dv) - r2_body)
            labels.append(f"robot {t.robot_name(i)} / robot {t.robot_name(q)}")
    if not clear:  # keep the generated interface uniform: one clearance that never crosses
        clear.append(ca.SX(1.0))
        labels.append("")
    ins, in_names = [z, p, k], ["z", "p", "k"]
    mk = lambda name, out, oname: ca.Function(prefix + name, ins, [out], in_names, [oname])  # noqa: E731
    goal = None
    if model.goal is not None:
        gpos = ca.horzcat(P["goal.x"], P["goal.y"])
        R = P["goal.stop_radius"]
        gv = [ca.dot(pts[i, :] - gpos, pts[i, :] - gpos) - R * R for i in range(n)]
        goal = mk("goal", ca.mmax(ca.vertcat(*gv)), "g")
    readings = None
    if has_sonar:
        readings = mk("readings", ca.vertcat(*[d for beams in ranges for d in beams]), "d")
    return DynamicsFunctions(
        layout=lay,
        n_params=len(names),
        rhs=mk("rhs", zdot, "zdot"),
        sample=mk("sample", ca.vertcat(*held), "held"),
        costs=mk("costs", G, "G"),
        clear=mk("clear", ca.vertcat(*clear), "c"),
        goal=goal,
        points=mk("points", ca.vec(pts.T), "x"),
        gdot=mk("gdot", ca.jtimes(G, z, zdot), "Gdot"),
        control=mk("control", ca.vertcat(*uvec), "u"),
        sampled_control=sampled,
        readings=readings,
        clear_labels=tuple(labels),
    )
