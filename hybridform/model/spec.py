"""The scenario as plain, immutable data.

This module is the contract between a model file and everything downstream. It knows
nothing of CasADi, solvers or integration: a :class:`Model` is a tree of frozen
dataclasses holding floats, ints, strings and tuples, so it can be hashed, compared,
pickled to a dask worker and built directly from Python.

Conventions
-----------
* Robots are indexed ``0..N-1`` here. Model files (and every user-facing message or
  report) are 1-based, as in the paper; the loader converts.
* Positions are ``(N, 2)`` arrays, one row per robot; unicycle states are ``(N, 3)``
  rows ``(x, y, θ)`` with θ in radians.
* A formation's pair ``(i, k)`` is stored with ``i < k``. ``W_ik = 2 τ_ik (‖x_i − x_k‖² −
  Δ_ik²)²`` is *one* term per unordered pair, so ``V_j = Σ_pairs W_ik`` equals the
  paper's double sum ``Σ_i Σ_{k≠i} τ_ik (…)²`` (the README's conventions).

Constructing these objects from Python coerces containers (lists, numpy arrays → tuples,
numpy scalars → Python numbers) and enum spellings (``dynamics="unicycle"`` →
:attr:`Dynamics.UNICYCLE`) but does not validate anything (an unknown spelling is left for
validation to report); use
:func:`hybridform.validate` to get every problem at once. It applies the rules of
:mod:`hybridform.model._rules`, the same ones the loader applies to what it read from a file.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import math
from dataclasses import dataclass, field, fields

__all__ = [
    "Dynamics",
    "InputLaw",
    "Team",
    "Formation",
    "Goal",
    "GoalTarget",
    "Avoidance",
    "Obstacle",
    "Sensing",
    "Sliding",
    "Scope",
    "LocalCost",
    "Switching",
    "Simulation",
    "CertifyOptions",
    "Model",
]


_ATOMS = frozenset((int, float, str, bool, type(None)))


def _freeze(value):
    """Lists, tuples and numpy arrays → nested tuples; numpy scalars → Python numbers.

    Returns ``value`` itself when it is already frozen (the loader's tuples of floats), at
    the cost of one type check per element."""
    t = type(value)
    if t in _ATOMS or isinstance(value, enum.Enum):
        return value
    if t is tuple:
        if all(type(v) in _ATOMS for v in value):
            return value
        new = tuple(_freeze(v) for v in value)
        return value if all(a is b for a, b in zip(new, value)) else new
    if t is list:
        return tuple(_freeze(v) for v in value)
    if hasattr(value, "tolist") and callable(value.tolist):  # numpy arrays and scalars
        return _freeze(value.tolist())
    return value


def _coerce(obj, enums: dict | None = None) -> None:
    """Freeze every container field of the frozen dataclass ``obj`` and turn enum spellings
    into members; a wrong spelling is left as given for :func:`hybridform.validate` to
    report with the choices (with every other problem, at once)."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        cls = (enums or {}).get(f.name)
        if cls is not None and isinstance(value, str):
            try:
                object.__setattr__(obj, f.name, cls(value))
            except ValueError:
                pass  # left as given: validate() reports it with the choices, with every other problem
            continue
        new = _freeze(value)
        if new is not value:
            object.__setattr__(obj, f.name, new)


class _ByDynamics:
    """The default of ``Team.speed``: 1.0 for unicycles, None (unsaturated) for single
    integrators, as in a model file; replaced by the value when a Team is built."""

    def __repr__(self) -> str:
        return "<by dynamics>"


_BY_DYNAMICS = _ByDynamics()


class Dynamics(enum.Enum):
    """Robot dynamics; the value is the spelling in model files."""

    UNICYCLE = "unicycle"
    SINGLE_INTEGRATOR = "single_integrator"


class InputLaw(enum.Enum):
    """How the summed behaviour vector B becomes unicycle inputs (Sec. 2–3 of the paper).

    ``PAPER``: Sec. 3 of the paper, ``u1 = min(v0, 1/‖B‖)``, ``u2 = C·wrap(φ_B − θ)``.
    ``OFFSET``: Sec. 2's feedback linearisation, ``ẋ = sat_v0(B)``, ``u = R(θ, l)⁻¹ ẋ``.
    """

    PAPER = "paper"
    OFFSET = "offset"


@dataclass(frozen=True)
class Team:
    """The robots: count, dynamics, input law and initial states.

    Parameters
    ----------
    robots : int
        N, the number of robots.
    initial : tuple of tuple of float
        One row per robot: ``(x, y)`` or ``(x, y, θ)`` [m, m, rad]. θ defaults to 0
        for unicycles when omitted (the loader fills it in; the default is documented).
    dynamics : Dynamics
    law : InputLaw
        Only meaningful for unicycles.
    offset : float
        l > 0 [m], distance of the controlled output point ahead of the axle.
    speed : float or None
        v0 [m/s]; ``None`` means unsaturated. Default as in a model file: 1.0 for unicycles,
        ``None`` (no saturation) for single integrators.
    heading_gain : float
        C [1/s] of the paper law.
    radius : float
        Body radius [m]: seen by other robots' sensors, used for collision checks.
    paper_epsilon : float
        ε ≥ 0 of the paper law's regularisation where the behaviours cancel (B = 0):
        ``u2 = C·wrap(φ_B − θ)·r_B²/(r_B² + ε²)``; 0 = the raw, singular law (the default:
        under sampled control, the paper law's default, the singularity is never inside
        the flow; give ε > 0 only with ``control = "continuous"``).
    control : {"continuous", "sampled"} or None
        Whether inputs are evaluated continuously or computed at the sampling instants
        (sonar rate) and held (zero-order hold, recomputed right after every switch).
        ``None`` = sampled for the paper law, continuous otherwise (see
        :mod:`hybridform.simulation._dynamics`).
    names : tuple of str
        Display names, ``("1", "2", ...)`` unless given.
    """

    robots: int
    initial: tuple[tuple[float, ...], ...]
    dynamics: Dynamics = Dynamics.UNICYCLE
    law: InputLaw = InputLaw.OFFSET
    offset: float = 0.1
    speed: float | None = _BY_DYNAMICS  # type: ignore[assignment]  (resolved in __post_init__)
    heading_gain: float = 3.0
    radius: float = 0.1
    paper_epsilon: float = 0.0
    control: str | None = None
    names: tuple[str, ...] = ()

    def __post_init__(self):
        _coerce(self, {"dynamics": Dynamics, "law": InputLaw})
        if self.speed is _BY_DYNAMICS:
            object.__setattr__(self, "speed", None if self.dynamics is Dynamics.SINGLE_INTEGRATOR else 1.0)

    @property
    def state_dim(self) -> int:
        """Per-robot state dimension: 3 for unicycles, 2 for single integrators."""
        return 3 if self.dynamics is Dynamics.UNICYCLE else 2

    def robot_name(self, i: int) -> str:
        """Display name of 0-based robot ``i`` (its 1-based index unless named)."""
        return self.names[i] if self.names else str(i + 1)


@dataclass(frozen=True)
class Formation:
    """One formation (one discrete mode of the automaton).

    Parameters
    ----------
    name : str
    pairs : tuple of (int, int)
        Constrained unordered pairs ``(i, k)``, 0-based, ``i < k``.
    distances : tuple of float
        Δ_ik [m] for each pair, same order.
    weights : tuple of float
        τ_ik ≥ 0 for each pair, same order (default 1).
    gain : float
        γ, the formation gain of the full-information law.
    cost_scale, cost_offset : float
        ``G_j(V) = cost_scale · V + cost_offset``.
    shape : tuple of (float, float) or None
        A realisation of the target (for drawing and rigidity), when the file gave one.
    pair_gains : tuple of (int, int, float)
        Directed gains ``(i, k, γ_ik)``, 0-based: robot i's gain on neighbour k
        (Sec. 5). Empty = not declared. Verified by ``certify``, never replaced.
    edges : str or None
        How ``pairs`` were chosen from ``shape``: ``"all"`` (every pair), ``"delaunay"``,
        ``"rigid"``, ``"rigid:K"`` or ``"knn:K"`` (see :func:`hybridform.model.geometry.shape_edges`); ``pairs`` must
        then be exactly that edge set, in its order (the rules check it). ``None``: the
        pairs were given one by one (``distances``, or a list of ``edges`` in a file).
    """

    name: str
    pairs: tuple[tuple[int, int], ...]
    distances: tuple[float, ...]
    weights: tuple[float, ...] = ()
    gain: float = 0.1
    cost_scale: float = 1.0
    cost_offset: float = 0.0
    shape: tuple[tuple[float, float], ...] | None = None
    pair_gains: tuple[tuple[int, int, float], ...] = ()
    edges: str | None = None

    def __post_init__(self):
        _coerce(self)
        if not self.weights:
            object.__setattr__(self, "weights", tuple(1.0 for _ in self.pairs))

    def cost(self, v: float) -> float:
        """``G_j(V)``; kept here so every layer uses the same cost."""
        return self.cost_scale * v + self.cost_offset


class GoalTarget(enum.Enum):
    """What the approach-target behaviour pulls on; the value is the spelling in model files
    (``[goal] target``).

    ``EACH``: every robot's output point ``x_i`` is pulled to the goal point (the paper's
    behaviour). Near the goal it squeezes whatever formation the team holds; the run stops
    when every ``x_i`` is within ``stop_radius`` of the goal.
    ``CENTROID``: every robot receives the same vector, the approach-target vector computed
    for the team's centroid ``x̄ = (1/N) Σ_i x_i``; it translates the formation without
    deforming it. The run stops when ``‖x̄ − x_g‖ ≤ stop_radius``.
    ``SLOTS``: robot i is pulled to its slot ``x_g + o_ji`` in the active formation j, the
    formation's target shape centred on the goal (:func:`hybridform.model.geometry.goal_slots`
    fixes the shape, its rotation and the assignment). The run stops when every robot is
    within ``stop_radius`` of its slot.
    """

    EACH = "each"
    CENTROID = "centroid"
    SLOTS = "slots"


@dataclass(frozen=True)
class Goal:
    """Approach-target behaviour: ``B_AT = C_AT (cos φ, sin φ)``, φ = atan2 towards the goal.

    ``smoothing`` ε_AT ≥ 0 [m]: the direction field jumps at the goal itself (a robot
    that arrives first would chatter there); the simulator uses
    ``B_AT = C_AT (x_g − x)/sqrt(‖x_g − x‖² + ε_AT²)``, the paper's vector outside a ball of a
    few ε_AT. 0 = the raw atan2 law.

    ``target`` (:class:`GoalTarget`): which point the vector is computed for — each robot's
    own output point (the paper), the team's centroid, or each robot's slot — and, with
    it, what the stop rule measures.
    """

    position: tuple[float, float]
    gain: float = 1.0
    stop_radius: float = 0.5
    smoothing: float = 0.05
    target: GoalTarget = GoalTarget.EACH

    def stop_rule(self) -> str:
        """The stop rule of this goal in words, e.g. ``"the team's centroid within 0.25 m of
        the goal"`` (for messages, ``check`` and reports)."""
        r = f"{self.stop_radius:g} m"
        if self.target is GoalTarget.CENTROID:
            return f"the team's centroid within {r} of the goal"
        if self.target is GoalTarget.SLOTS:
            return f"every robot within {r} of its slot (the active formation's shape centred on the goal)"
        return f"every robot within {r} of the goal"

    def __post_init__(self):
        _coerce(self, {"target": GoalTarget})


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle [m]."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self):
        _coerce(self)


@dataclass(frozen=True)
class Avoidance:
    """Obstacle avoidance from a ring of range sensors.

    Parameters
    ----------
    gain : float
        C_OA.
    safety_distance : float
        D [m]: beams reading more than D contribute nothing.
    angles : tuple of float
        Beam angles relative to the heading [rad].
    rate : float or None
        Sampling rate of the sonar ring [Hz]; readings are held between samples.
        ``None`` = continuous ray casting (hazardous for an adaptive stepper: beam-grazing surfaces can attract the state, see :mod:`hybridform.simulation._dynamics`).
    """

    gain: float = 1.5
    safety_distance: float = 0.8
    # in degrees first, as a model file's `sensors = 16` is read: the same 16 floats, bit for bit
    angles: tuple[float, ...] = tuple(math.radians(360.0 * m / 16) for m in range(16))
    rate: float | None = 20.0

    def __post_init__(self):
        _coerce(self)


@dataclass(frozen=True)
class Sensing:
    """Limited sensing range (Sec. 5): robot i sees k iff ‖x_i − x_k‖ ≤ range.

    ``rate``: how the in-range relation is observed. ``None`` (the default): sampled with
    the sonar (``avoidance.rate``, or 20 Hz without sonar) and held between samples. A
    number [Hz]: sampled at that rate (with sampled sonar it must equal
    ``avoidance.rate``: one sampling clock). ``"continuous"``: every pair entering or
    leaving range (‖x_i − x_k‖ = range) is located as an event and the relation changes
    exactly there.
    """

    range: float
    band: float = 0.1
    rate: float | str | None = None

    @property
    def continuous(self) -> bool:
        return self.rate == "continuous"


class Sliding(enum.Enum):
    """What the simulator does on a sliding surface (both flows push the state onto a
    guard); the value is the spelling in model files (``[switching] sliding``).

    ``STOP``: the argmin rule switches at ever shorter intervals; the run stops with the
    chattering termination, which names the surface and the fixes (hysteresis, min_dwell,
    or ``sliding = "filippov"``).
    ``FILIPPOV``: the run continues along the surface with Filippov's convex combination
    ``(1 − α) f_j + α f_k`` of the two flows (the equivalent control α makes the guard rate
    zero), records a sliding interval, and leaves the surface when α leaves [0, 1].
    """

    STOP = "stop"
    FILIPPOV = "filippov"


class Scope(enum.StrEnum):
    """Who switches (``[switching] scope``). ``TEAM``: one team-wide mode, the argmin of
    the full costs G_j(V_j) (Sec. 4). ``ROBOT``: one automaton per robot (Sec. 5–6): robot
    i holds its own mode j_i, the argmin of G_j(V_j^i) over what it can compute, and uses
    the distances of its own mode in its formation behaviour; the team is the
    synchronous product of the robots' automata. A string enum: a member equals its
    value (``Scope.TEAM == "team"``) and prints as it."""

    TEAM = "team"
    ROBOT = "robot"


class LocalCost(enum.Enum):
    """What robot i's potential V_j^i sums under robot scope (``[switching] local_cost``).

    ``INCIDENT``: the paper's V^i, the pair terms W_ik of the pairs that involve i with k
    sensed by i. ``SENSED``: every constrained pair among the robots i senses, itself
    included (with a range that covers every pair this is the team's V_j)."""

    INCIDENT = "incident"
    SENSED = "sensed"


@dataclass(frozen=True)
class Switching:
    """Switching rule options; the defaults are the paper's argmin rule.

    ``hysteresis`` h ≥ 0: leave mode j for k only when ``G_k < G_j − h``.
    ``min_dwell`` [s]: no switch sooner than this after the previous one.
    ``chatter_window`` [s] and ``chatter_count``: that many switches within the window
    is reported as chattering and stops the run.
    ``sliding``: :class:`Sliding` (``"stop"`` by default: the paper's rule as it stands;
    ``"filippov"`` needs ``hysteresis = 0`` and ``min_dwell = 0``, whose surfaces are the
    cost ties themselves).
    ``scope``: :class:`Scope` (``"team"`` by default); ``local_cost``: :class:`LocalCost`,
    used under robot scope. Under robot scope hysteresis, ``min_dwell`` (robot i's own last
    switch starts its dwell) and the chattering rule apply per robot (a burst counts one
    robot's switches); Filippov sliding is team scope only.
    """

    hysteresis: float = 0.0
    min_dwell: float = 0.0
    chatter_window: float = 0.1
    chatter_count: int = 6
    sliding: Sliding = Sliding.STOP
    scope: Scope = Scope.TEAM
    local_cost: LocalCost = LocalCost.INCIDENT

    def __post_init__(self):
        _coerce(self, {"sliding": Sliding, "scope": Scope, "local_cost": LocalCost})


@dataclass(frozen=True)
class Simulation:
    """Simulation horizon and numerics.

    ``rtol``, ``atol``: tolerances of the adaptive Runge–Kutta stepper (DOP853 by default;
    the defaults locate switch times to ≈1e-12 s on smooth problems: measured ≤ 2e-12 s
    against closed forms and scipy DOP853 at 1e-13, see tests/test_simulate*.py).
    ``max_steps``: bound on steps (accepted + rejected), so a stalling run stops with a
    reason instead of hanging. ``max_events``: bound on switches.
    """

    t_final: float = 30.0
    rtol: float = 1e-12
    atol: float = 1e-12
    max_steps: int = 500_000
    max_events: int = 10_000


@dataclass(frozen=True)
class CertifyOptions:
    """Options of the gain search (Sec. 5).

    ``gain_bounds`` ``(low, high)`` bound every directed gain; ``robot_gain_max``
    (optional, one per robot, 0-based order) lowers the upper bound of robot i's gains on
    all its neighbours (robots with different actuation).
    """

    gain_bounds: tuple[float, float] = (0.05, 1.0)
    robot_gain_max: tuple[float, ...] | None = None

    def __post_init__(self):
        _coerce(self)


@dataclass(frozen=True)
class Model:
    """A whole scenario: one model file.

    ``formations`` are in declaration order, which is also the tie-break order of the
    argmin switching rule.
    """

    name: str
    team: Team
    formations: tuple[Formation, ...]
    goal: Goal | None = None
    avoidance: Avoidance | None = None
    obstacles: tuple[Obstacle, ...] = ()
    sensing: Sensing | None = None
    switching: Switching = field(default_factory=Switching)
    simulation: Simulation = field(default_factory=Simulation)
    certify: CertifyOptions = field(default_factory=CertifyOptions)
    source: str | None = None
    """Path of the file the model was read from, if any (for messages and provenance)."""

    def __post_init__(self):
        _coerce(self)
        if self.source is not None and not isinstance(self.source, str):
            object.__setattr__(self, "source", str(self.source))

    def formation(self, name: str) -> Formation:
        """The formation called ``name``; raises ``KeyError`` listing the known names."""
        for f in self.formations:
            if f.name == name:
                return f
        known = ", ".join(f.name for f in self.formations)
        raise KeyError(f"no formation {name!r}; the model has: {known}")

    @property
    def formation_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.formations)

    def replace(self, **changes) -> Model:
        """A copy with ``changes`` applied, validated: the parameter-study idiom that
        ``dataclasses.replace`` offers without the check.

        Top-level fields by name (``team=...``, ``goal=...``); a field of a section by
        ``section__field`` (``team__speed=0.5``, ``switching__hysteresis=0.05``); a field
        of one formation by ``formation__NAME__field`` (``formation__triangle__gain=0.2``;
        a name that is not an identifier: build the Formation and pass ``formations=``).

        Raises
        ------
        ModelError
            The changed model breaks a rule (every problem, as :func:`hybridform.validate`).
        KeyError
            An unknown field or formation, naming the known ones.
        """
        top: dict = {}
        nested: dict = {}
        forms: dict = {}
        names = {f.name for f in fields(self)}
        for key, value in changes.items():
            parts = key.split("__")
            if parts[0] == "formation" and len(parts) == 3:
                self.formation(parts[1])  # KeyError naming the formations
                forms.setdefault(parts[1], {})[parts[2]] = value
            elif len(parts) == 2 and parts[0] in names:
                nested.setdefault(parts[0], {})[parts[1]] = value
            elif len(parts) == 1 and key in names:
                top[key] = value
            else:
                raise KeyError(f"Model.replace: unknown field {key!r}; fields: {', '.join(sorted(names))} (a "
                               "section's field as section__field, a formation's as formation__NAME__field)")
        for section, values in nested.items():
            base = top.get(section, getattr(self, section))
            if base is None:
                raise KeyError(f"Model.replace: the model has no [{section}] section to change; pass {section}=...")
            top[section] = dataclasses.replace(base, **values)
        if forms:
            top["formations"] = tuple(dataclasses.replace(f, **forms[f.name]) if f.name in forms else f
                                      for f in top.get("formations", self.formations))
        new = dataclasses.replace(self, **top)
        return importlib.import_module("hybridform.model._door").ensure_valid(new)
