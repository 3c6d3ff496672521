"""Robot dynamics and behaviours as small CasADi kernels (the simulator's right-hand side).

Contract
--------
:func:`build` derives a handful of *kernels* — CasADi ``Function`` s over one robot, one
pair, one beam against one circle — that the compiled driver (``csrc/model.c``) loops
over at run time. The team is data, not code: the number of robots, the formations' pair
lists, gains, obstacles, beam directions and every other number of the model are packed
into one vector ``k`` by :func:`parameters` and read by the driver. So the generated code
has the same size for every team, and the library depends only on :func:`structure`
(dynamics, input law, control mode, which behaviours the robot kernel contains). One
library serves 3 robots and 10,000; a parameter sweep compiles nothing.

Formation terms come from :mod:`hybridform.symbolic` (:func:`~hybridform.symbolic._formation.pair_kernels`:
the pair term ``W_e`` and its gradient by AD, the cost ``G_j(V)``); this module adds the
behaviours and input maps of the paper (Sec. 2–3) and knows nothing of integration.

Per-step cost is proportional to robots + edges: the formation flow and the costs loop
over each formation's edges; collisions and the sonar's view of other robots use
neighbour lists from a uniform grid (cell list) with a Verlet skin, rebuilt when some
robot has moved more than half the skin (so a pair left out of the list can never be
in contact, or within the sonar's reach, before the next rebuild); the range mask is
one value per edge.

Run-time data ``k`` (:func:`parameters`; the arrays after the header are the rows of
:data:`hybridform.simulation._abi.K_ARRAYS`, in that order, which the C reads through the
generated ``hf_k_layout``)::

    k[0:HEADER]      header (hybridform.simulation._abi.KSlot): sizes N, D, M, E, obstacles,
                     beams, sonar kind, sensing flag, then the team parameters
                     (radius, l, C, ε, v0, goal, C_OA, D, δ, skin)
    fstart  (M+1)    formation j's edges are fstart[j] .. fstart[j+1]-1
    cw      (2·M)    cost_scale, cost_offset per formation: G_j(V) = scale·V + offset
    ei, ek  (E each) the pair (i < k), 0-based
    dw      (2·E)    Δ_e, τ_e per edge
    gik, gki (E each)        directed gains γ_ik (robot i on k) and γ_ki: declared
                     ``pair_gains``, else the formation's ``gain``
    obst    (3·NOBST)        centre x, centre y, radius per obstacle
    beam    (2·NBEAM)        cos α_m, sin α_m per beam (body frame)
    slot    (2·M·N)          ``[goal] target = "slots"`` only: slot offset o_ji (x, y) of
                     robot i in formation j, formation-major
                     (:func:`hybridform.model.geometry.goal_slots`); empty otherwise

Held vector ``p`` (length ``pm + 2N + E [+ 2N] + 2N``)::

    p[0:pm]          team scope (pm = M): weights of the formations' flows, one-hot of the
                     active formation; robot scope (pm = N): robot i's mode j_i (a number)
    p[M:M+2N]        held sonar vector s_i = Σ_m r_m (cos(θ_i + α_m), sin(θ_i + α_m)), world frame
    p[M+2N:M+2N+E]   held range mask per edge, 1 = the pair senses each other (1 without [sensing])
    [2N]             robot scope with sensed local costs, or range events: the output
                     points the sensed relation is taken at (held with the mask)
    last 2N          held inputs (u1, u2) per unicycle, or (vx, vy) per single integrator,
                     used only under sampled control (``team.control = "sampled"``)

Robot scope (``[switching] scope = "robot"``): robot i's formation term is
``−Σ_k γ_ik m_ik ∂W_ik/∂x_i`` over the edges of its own mode j_i; its costs are
``G_j(V_j^i)`` (``model.c``, ``local_potentials``).

The formation flow of robot i is ``−Σ_k γ_ik m_ik ∂W_ik/∂x_i`` summed over the active
formation's edges (m_ik the mask). Without declared ``pair_gains`` every γ_ik is the
formation's ``gain``, which is the paper's ``−γ ∂V_j/∂x_i``.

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
* **Goal target** (``[goal] target``, header ``GOAL_TARGET``). The approach-target vector is
  its own kernel, ``goalb(x_r, tp)``, evaluated by the driver at a *reference point* x_r and
  added to the robot kernel's input ``bg``: ``x_r = x_i`` (``"each"``, the paper); the team's
  centroid ``x̄ = (1/N) Σ x_i`` for every robot (``"centroid"``: evaluated once per state,
  so the coupling of all robots costs O(N), not O(N²)); ``x_i − o_i`` with o_i the slot
  offset of robot i in the formation weighted by the held weights p_j (``"slots"``:
  ``x_g − x_r = (x_g + o_i) − x_i``, the pull towards the slot). The stop rule is the goal
  kernel ``‖x_r − x_g‖² − R²`` at the same reference points (max over robots; once for the
  centroid), an event of the stepper located like every other.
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
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hybridform.errors import SimulationError
from hybridform.model.geometry import goal_slots
from hybridform.model.spec import Dynamics, GoalTarget, InputLaw, LocalCost, Model, Scope
from hybridform.simulation._abi import K_ARRAYS, TEAM_PARAMS, GoalTargetCode, KSlot, ScopeCode, SonarCode, k_layout
from hybridform.symbolic._formation import pair_kernels

if TYPE_CHECKING:
    import casadi as ca
# CasADi is imported by :func:`build` alone: a run whose library is cached needs only the
# structure and the parameters, so it never imports it

__all__ = ["Layout", "Structure", "Kernels", "Parameters", "build", "param_layout", "control_mode",
           "parameters", "structure", "gains_run", "skin"]

_TP = {slot: q for q, slot in enumerate(TEAM_PARAMS)}  # team parameter → index in the kernels' tp vector
#: ``KSlot.GOAL_TARGET`` of each goal target (0: no goal)
_TARGET_CODE = {GoalTarget.EACH: GoalTargetCode.EACH, GoalTarget.CENTROID: GoalTargetCode.CENTROID,
                GoalTarget.SLOTS: GoalTargetCode.SLOTS}


@dataclass(frozen=True)
class Layout:
    """Sizes and offsets of the flat state ``z`` and the held vector ``p``.

    ``robot``: robot scope (the mode block is one mode per robot, N values, and there are
    N·M guards); ``heldx``: the sensor block ends with the sensed points (2N: robot scope
    with sensed local costs, or range events)."""

    n: int
    d: int
    m: int
    e: int = 0
    robot: bool = False
    heldx: bool = False

    @property
    def nz(self) -> int:
        return self.n * self.d

    @property
    def pm(self) -> int:
        """Length of the mode block of ``p``."""
        return self.n if self.robot else self.m

    @property
    def ng(self) -> int:
        """Guard slots (costs per row): M, or N·M under robot scope."""
        return self.n * self.m if self.robot else self.m

    @property
    def n_sample(self) -> int:
        """Length of the sensor block written at sampling instants (sonar + mask [+ points])."""
        return 2 * self.n + self.e + (2 * self.n if self.heldx else 0)

    @property
    def np(self) -> int:
        return self.pm + self.n_sample + 2 * self.n


def control_mode(model: Model) -> str:
    """``"sampled"`` or ``"continuous"``: ``team.control``, or by default sampled for the
    paper law (whose input map is singular inside the flow) and continuous otherwise."""
    c = model.team.control
    if c is not None:
        return c
    return "sampled" if (model.team.dynamics is Dynamics.UNICYCLE and model.team.law is InputLaw.PAPER) else "continuous"


def param_layout(model: Model) -> Layout:
    sw, sn = model.switching, model.sensing
    robot = sw.scope is Scope.ROBOT
    rev = sn is not None and sn.continuous
    return Layout(model.team.robots, model.team.state_dim, len(model.formations),
                  sum(len(f.pairs) for f in model.formations), robot=robot,
                  heldx=(robot and sw.local_cost is LocalCost.SENSED) or rev)


@dataclass(frozen=True)
class Structure:
    """What the generated kernels depend on: two models with equal structures share one
    compiled library, whatever their team size, formations, obstacles or numbers.

    ``paper_epsilon`` and ``goal_smoothing`` say whether ε and ε_AT are non-zero: ε = 0
    selects the raw law, not a limit of the regularised one (r²/(r² + 0) is 0/0 at B = 0)."""

    dynamics: Dynamics
    law: InputLaw | None  # None for single integrators
    sampled_control: bool
    speed: bool  # v0 given (saturation / the paper law's u1)
    goal: bool
    goal_smoothing: bool
    paper_epsilon: bool

    @property
    def d(self) -> int:
        return 3 if self.dynamics is Dynamics.UNICYCLE else 2


def structure(model: Model) -> Structure:
    """The :class:`Structure` of ``model`` (cheap: nothing symbolic is built)."""
    t = model.team
    uni = t.dynamics is Dynamics.UNICYCLE
    return Structure(dynamics=t.dynamics, law=t.law if uni else None,
                     sampled_control=control_mode(model) == "sampled", speed=t.speed is not None,
                     goal=model.goal is not None, goal_smoothing=model.goal is not None and model.goal.smoothing > 0,
                     paper_epsilon=uni and t.paper_epsilon > 0)


@dataclass(frozen=True)
class Parameters:
    """The run-time data ``k`` of a model: its values and where each named part lies
    (``fields[name]`` is a slice of ``values``; header slots by their
    :class:`~hybridform.simulation._abi.KSlot` name in lower case)."""

    values: np.ndarray
    fields: dict

    def __len__(self) -> int:
        return len(self.values)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[self.fields[name]]


def skin(model: Model) -> float:
    """Verlet skin of the neighbour lists [m]: half the largest reach that needs them (two
    bodies touching, the sonar seeing a body), so lists are rebuilt about every
    quarter-reach of travel."""
    t = model.team
    reach = 2.0 * t.radius
    if model.avoidance is not None:
        reach = max(reach, model.avoidance.safety_distance + t.radius)
    return 0.5 * reach


def _gamma(f) -> tuple[list[float], list[float]]:
    """γ_ik and γ_ki per pair of formation f: declared ``pair_gains``, else its ``gain``."""
    if not f.pair_gains:  # every direction runs the formation's gain (no lookup per pair)
        return [f.gain] * len(f.pairs), [f.gain] * len(f.pairs)
    declared = {(i, k): v for i, k, v in f.pair_gains}
    gik = [declared.get((i, k), f.gain) for i, k in f.pairs]
    gki = [declared.get((k, i), f.gain) for i, k in f.pairs]
    return gik, gki


def parameters(model: Model) -> Parameters:
    """Pack the run-time data ``k`` of ``model`` (layout in the module docstring)."""
    t = model.team
    forms = model.formations
    E = sum(len(f.pairs) for f in forms)
    av, goal = model.avoidance, model.goal
    head = np.zeros(int(KSlot.HEADER))
    head[KSlot.N], head[KSlot.D], head[KSlot.M], head[KSlot.E] = t.robots, t.state_dim, len(forms), E
    head[KSlot.NOBST] = len(model.obstacles)
    head[KSlot.NBEAM] = 0 if av is None else len(av.angles)
    head[KSlot.SONAR] = SonarCode.NONE if av is None else (SonarCode.FLOW if av.rate is None else SonarCode.SAMPLED)
    head[KSlot.SENSING] = float(model.sensing is not None)
    head[KSlot.RADIUS], head[KSlot.OFFSET] = t.radius, t.offset
    head[KSlot.HEADING_GAIN], head[KSlot.PAPER_EPS] = t.heading_gain, t.paper_epsilon
    head[KSlot.SPEED] = 0.0 if t.speed is None else t.speed
    slots: list[float] = []
    if goal is not None:
        head[KSlot.GOAL_X], head[KSlot.GOAL_Y] = goal.position
        head[KSlot.GOAL_GAIN], head[KSlot.GOAL_STOP], head[KSlot.GOAL_SMOOTH] = goal.gain, goal.stop_radius, goal.smoothing
        head[KSlot.GOAL_TARGET] = _TARGET_CODE[goal.target]
        if goal.target is GoalTarget.SLOTS:
            slots = [v for o in goal_slots(model) for v in np.asarray(o, dtype=float).ravel()]
    if av is not None:
        head[KSlot.AV_GAIN], head[KSlot.AV_D] = av.gain, av.safety_distance
    head[KSlot.RANGE] = 0.0 if model.sensing is None else model.sensing.range
    head[KSlot.SKIN] = skin(model)
    sw = model.switching
    if sw.scope is Scope.ROBOT:
        head[KSlot.SCOPE] = ScopeCode.ROBOT_INCIDENT if sw.local_cost is LocalCost.INCIDENT else ScopeCode.ROBOT_SENSED
    head[KSlot.RANGE_EVENTS] = float(model.sensing is not None and model.sensing.continuous)
    fstart = np.cumsum([0] + [len(f.pairs) for f in forms])
    ei, ek, dw, gik, gki = [], [], [], [], []
    for f in forms:
        ei += [i for i, _ in f.pairs]
        ek += [k for _, k in f.pairs]
        dw += [v for d, w in zip(f.distances, f.weights, strict=True) for v in (d, w)]
        a, b = _gamma(f)
        gik += a
        gki += b
    parts = {"fstart": fstart, "cw": [v for f in forms for v in (f.cost_scale, f.cost_offset)],
             "ei": ei, "ek": ek, "dw": dw, "gik": gik, "gki": gki,
             "obst": [v for o in model.obstacles for v in (*o.center, o.radius)],
             "beam": [] if av is None else [v for a in av.angles for v in (math.cos(a), math.sin(a))],
             "slot": slots}
    fields = k_layout(head)  # where the C reads each array (hf_k_layout, the same table)
    arrays = [head]
    for name, _, _ in K_ARRAYS:
        arr = np.asarray(parts[name], dtype=float).ravel()
        if arr.size != fields[name].stop - fields[name].start:
            raise SimulationError(f"run-time data: array {name} has {arr.size} values, the interface's layout "
                                  f"(K_ARRAYS) gives it {fields[name].stop - fields[name].start}")
        arrays.append(arr)
    fields["header"] = slice(0, int(KSlot.HEADER))
    for slot in KSlot:
        if slot is not KSlot.HEADER:
            fields[slot.name.lower()] = slice(int(slot), int(slot) + 1)
    return Parameters(np.concatenate(arrays), fields)


def gains_run(model: Model, par: Parameters | None = None) -> tuple[tuple[str, str], ...]:
    """``(formation name, what ran)`` per formation, read back from the run-time data
    :func:`parameters` hands to the compiled code (robot indices 1-based): ``"declared
    pair_gains γ_12 = 1, γ_21 = 0.1"`` (directions left undeclared are named with the gain
    they ran with) or ``"uniform gain γ = 0.5"``. Under ``[sensing]`` every γ_ik is further
    multiplied by the held range mask. ``par``: ``parameters(model)``, when the caller has
    packed it already (packing is O(N + E))."""
    par = parameters(model) if par is None else par
    fstart, gik, gki = par["fstart"].astype(int), par["gik"], par["gki"]
    out = []
    for j, f in enumerate(model.formations):
        a, b = fstart[j], fstart[j + 1]
        if not f.pair_gains:  # the distinct gains that ran, in both directions
            vals = [float(v) for v in np.unique(np.concatenate([gik[a:b], gki[a:b]]))] or [float(f.gain)]
            out.append((f.name, "uniform gain γ = " + ", ".join(f"{v:g}" for v in vals)))
            continue
        ran = {}
        for q, (i, k) in enumerate(f.pairs):
            ran[(i, k)], ran[(k, i)] = float(gik[a + q]), float(gki[a + q])
        assert b - a == len(f.pairs)
        declared = [(i, k) for i, k, _ in f.pair_gains]
        text = "declared pair_gains " + ", ".join(f"γ_{i + 1}{k + 1} = {ran[(i, k)]:g}" for i, k in declared)
        rest = sorted({v for ik, v in ran.items() if ik not in declared})
        if rest:
            text += "; other directions γ = " + ", ".join(f"{v:g}" for v in rest)
        out.append((f.name, text))
    return tuple(out)


@dataclass(frozen=True)
class Kernels:
    """The generated kernels (``hf_k*`` C functions); ``tp`` is the team-parameter vector
    ``k[RADIUS:SKIN + 1]``, positions are columns.

    ``point(zi, zdi, tp) → (x, xd, h)`` output point of robot i, its velocity along ``zdi``
    and the heading ``h = (cos θ, sin θ)`` (``(1, 0)`` for single integrators);
    ``robot(zi, h, bf, s, uh, tp, bg) → (zdot, u)`` robot i's flow and inputs from its formation
    behaviour ``bf``, held sonar vector ``s``, held inputs ``uh`` (used under sampled
    control) and approach-target vector ``bg`` (ignored without a goal);
    ``goalb(x, tp) → b`` the approach-target vector of reference point ``x``; ``pair``, ``pair_w``, ``cost`` from :class:`~hybridform.symbolic._formation.PairKernels`;
    ``dir(th, cs) → u`` a beam's world direction; ``ray(p, u, c, d) → d'`` one beam from
    body centre ``p`` against circle ``c = (cx, cy, ρ)``, the reading so far ``d``;
    ``sonar(d, tp) → r`` the beam's repulsion magnitude ``C_OA (D − d)/d²`` (0 beyond D); ``clear(pa, pb, rs) → ‖pa − pb‖² − rs²``;
    ``goal(x, tp) → ‖x − x_g‖² − R²``; ``inrange(xi, xk, tp) → 1 or 0``."""

    structure: Structure
    functions: tuple[ca.Function, ...]


def _sat(vx, vy, vmax):
    import casadi as ca

    n2 = vx * vx + vy * vy
    s = ca.if_else(n2 > vmax * vmax, vmax / ca.sqrt(n2), 1.0)
    return vx * s, vy * s


def build(st: Structure, *, prefix: str = "hf_k") -> Kernels:
    """Derive the kernels of structure ``st`` (see :class:`Kernels`)."""
    import casadi as ca

    if st.dynamics is Dynamics.UNICYCLE and st.law is InputLaw.PAPER and not st.speed:
        raise SimulationError("team.speed is required by the paper law (u1 = min(v0, 1/r_B)); "
                              "give team.speed = v0 [m/s]")
    d = st.d
    tp = ca.SX.sym("tp", len(TEAM_PARAMS))
    P = lambda slot: tp[_TP[slot]]  # noqa: E731
    zi, zdi = ca.SX.sym("zi", d), ca.SX.sym("zdi", d)
    uni = st.dynamics is Dynamics.UNICYCLE
    l = P(KSlot.OFFSET)  # noqa: E741
    if uni:
        hd = ca.vertcat(ca.cos(zi[2]), ca.sin(zi[2]))
        x = ca.vertcat(zi[0] + l * hd[0], zi[1] + l * hd[1])
    else:
        hd = ca.vertcat(1.0, 0.0)
        x = zi[0:2]
    # The heading's (cos θ, sin θ) is an output of the point kernel and an input of the robot
    # kernel: one sincos per robot and evaluation (it was 18% of a Fig. 5 run when both
    # kernels computed it).
    fns = [ca.Function(prefix + "point", [zi, zdi, tp], [x, ca.jtimes(x, zi, zdi), hd], ["zi", "zdi", "tp"],
                       ["x", "xd", "h"])]
    h = ca.SX.sym("h", 2)
    c, s = h[0], h[1]

    # -- approach target: the vector of a reference point (the driver chooses it) -------
    xr = ca.SX.sym("x", 2)
    dx, dy = P(KSlot.GOAL_X) - xr[0], P(KSlot.GOAL_Y) - xr[1]
    C_at = P(KSlot.GOAL_GAIN)
    if st.goal_smoothing:
        eps = P(KSlot.GOAL_SMOOTH)
        nrm = ca.sqrt(dx * dx + dy * dy + eps * eps)
        bat = ca.vertcat(C_at * dx / nrm, C_at * dy / nrm)
    else:
        phi = ca.atan2(dy, dx)
        bat = ca.vertcat(C_at * ca.cos(phi), C_at * ca.sin(phi))
    fns.append(ca.Function(prefix + "goalb", [xr, tp], [bat], ["x", "tp"], ["b"]))

    # -- one robot: behaviours and input map -------------------------------------------
    bf, sv, uh, bg = ca.SX.sym("bf", 2), ca.SX.sym("s", 2), ca.SX.sym("uh", 2), ca.SX.sym("bg", 2)
    bx, by = bf[0] - sv[0], bf[1] - sv[1]  # formation + avoidance (the repulsion is −s)
    if st.goal:
        bx, by = bx + bg[0], by + bg[1]
    v0 = P(KSlot.SPEED) if st.speed else None
    if not uni:
        vx, vy = _sat(bx, by, v0) if v0 is not None else (bx, by)
        u = ca.vertcat(vx, vy)
        zdot = uh if st.sampled_control else u
    else:
        if st.law is InputLaw.OFFSET:
            vx, vy = _sat(bx, by, v0) if v0 is not None else (bx, by)
            u1 = c * vx + s * vy
            u2 = (-s * vx + c * vy) / l
        else:
            r2 = bx * bx + by * by
            rb = ca.sqrt(r2)
            u1 = ca.if_else(rb * v0 > 1.0, 1.0 / rb, v0)
            err = ca.atan2(c * by - s * bx, c * bx + s * by)
            eps = P(KSlot.PAPER_EPS)
            damp = r2 / (r2 + eps * eps) if st.paper_epsilon else 1.0
            u2 = P(KSlot.HEADING_GAIN) * err * damp
        u = ca.vertcat(u1, u2)
        w1, w2 = (uh[0], uh[1]) if st.sampled_control else (u1, u2)
        zdot = ca.vertcat(w1 * c, w1 * s, w2)
    fns.append(ca.Function(prefix + "robot", [zi, h, bf, sv, uh, tp, bg], [zdot, u],
                           ["zi", "h", "bf", "s", "uh", "tp", "bg"], ["zdot", "u"]))

    # -- formation terms (derived in the symbolic layer) --------------------------------
    pk = pair_kernels(prefix)
    fns += [pk.pair, pk.pair_w, pk.cost]

    # -- sonar: one beam against one circle ---------------------------------------------
    th, cs = ca.SX.sym("th"), ca.SX.sym("cs", 2)
    ct, st_ = ca.cos(th), ca.sin(th)
    fns.append(ca.Function(prefix + "dir", [th, cs], [ca.vertcat(ct * cs[0] - st_ * cs[1], st_ * cs[0] + ct * cs[1])],
                           ["th", "cs"], ["u"]))
    p, ub, circ, dcur = ca.SX.sym("p", 2), ca.SX.sym("u", 2), ca.SX.sym("c", 3), ca.SX.sym("d")
    wx, wy = circ[0] - p[0], circ[1] - p[1]
    b = wx * ub[0] + wy * ub[1]
    disc = b * b - (wx * wx + wy * wy - circ[2] * circ[2])
    hit = b - ca.sqrt(ca.fmax(disc, 0.0))
    ok = ca.logic_and(disc >= 0, hit > 0)  # a real intersection in front of the sensor
    fns.append(ca.Function(prefix + "ray", [p, ub, circ, dcur], [ca.if_else(ca.logic_and(ok, hit < dcur), hit, dcur)],
                           ["p", "u", "c", "d"], ["dnew"]))
    D, C = P(KSlot.AV_D), P(KSlot.AV_GAIN)
    r = ca.if_else(dcur < D, C * (D - dcur) / (dcur * dcur), 0.0)
    fns.append(ca.Function(prefix + "sonar", [dcur, tp], [r], ["d", "tp"], ["r"]))

    # -- events and masks ------------------------------------------------------------------
    pa, pb, rs = ca.SX.sym("pa", 2), ca.SX.sym("pb", 2), ca.SX.sym("rs")
    dv = pa - pb
    fns.append(ca.Function(prefix + "clear", [pa, pb, rs], [ca.dot(dv, dv) - rs * rs], ["pa", "pb", "rs"], ["q"]))
    xg = ca.SX.sym("x", 2)
    gv = xg - ca.vertcat(P(KSlot.GOAL_X), P(KSlot.GOAL_Y))
    fns.append(ca.Function(prefix + "goal", [xg, tp], [ca.dot(gv, gv) - P(KSlot.GOAL_STOP) ** 2], ["x", "tp"], ["g"]))
    dl = P(KSlot.RANGE)
    fns.append(ca.Function(prefix + "inrange", [pa, pb, tp], [ca.if_else(ca.dot(dv, dv) <= dl * dl, 1.0, 0.0)],
                           ["xi", "xk", "tp"], ["m"]))
    return Kernels(structure=st, functions=tuple(fns))
