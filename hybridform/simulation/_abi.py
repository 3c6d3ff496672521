"""The interface between Python and the compiled stepper, defined once.

Contract
--------
Every number that crosses the ``ctypes`` boundary by *position* or by *value* is named
here: the slots of the option vector handed to ``hf_new`` (:class:`Option`), the codes
``hf_run`` returns (:class:`Status`), what ``hf_get`` reads (:class:`Counter`), why a
run failed (:class:`FailKind`), the Runge–Kutta pair (:class:`Method`), the functions
``hf_eval`` evaluates (:class:`EvalTarget`), the columns of an event row
(:class:`EventColumn`), what a row records (:class:`EventKind`), the codes of the run-time
data ``k`` (:class:`SonarCode`, :class:`GoalTargetCode`, :class:`ScopeCode`), the layout of
the arrays of ``k`` after its header (:data:`K_ARRAYS`) and the signatures of the exported
functions (:data:`FUNCTIONS`). The C side never spells these numbers: :func:`header` writes
them as ``hf_abi.h``, which the engine puts next to the generated code at build time and
the stepper includes. The header declares every exported function from :data:`FUNCTIONS`,
so a definition in ``csrc/`` that differs from its row does not compile; the engine
declares the ``ctypes`` signatures from the same rows (:func:`ctypes_signature`), and
:func:`k_layout` gives Python the offsets the C reads (``hf_k_layout``). The C name of a member is
``HF_<PREFIX>_<NAME>`` (``Option.RTOL`` is ``HF_OPT_RTOL``, ``Status.GOAL`` is
``HF_STATUS_GOAL``); an enumeration numbered 0..n-1 also gets its count ``HF_N_<PREFIX>``
(``HF_N_OPT`` is the length of the option vector).

:data:`ABI_VERSION` names this interface. The library exports ``hf_abi_version()``;
the engine refuses a library built for another version and keys its cache by the
version (and the header text), so a changed interface rebuilds instead of loading a
stale library. Raise it whenever a member is added, removed or renumbered, or a
function of the library changes its signature.
"""

from __future__ import annotations

import enum

__all__ = ["ABI_VERSION", "KSlot", "TEAM_PARAMS", "K_ARRAYS", "k_layout", "Option", "Status", "Counter", "FailKind",
           "Method", "EvalTarget", "EventColumn", "EventKind", "BatchColumn", "SonarCode", "GoalTargetCode", "ScopeCode", "FUNCTIONS",
           "ctypes_signature", "ENUMS", "header"]

ABI_VERSION = 9
"""Version of the C interface (1 was the positional interface before it was generated; 2 had
one unrolled function per team; 3 added the tie tolerance, the rest termination, the
guard-rate counter and Filippov sliding; 4 loops over kernels with the team as run-time
data k; 5 added the goal target (``KSlot.GOAL_TARGET``, the slot offsets in k, the
approach-target kernel ``hf_kgoalb`` and its input to ``hf_krobot``); 6 adds robot scope (a
mode per robot, N·M guards), range events, the robot and pair columns of event rows and the
per-row cost buffer hf_set_rowbuf; 7 generates the layout of k's arrays, the codes of k and the
prototypes of the exported functions, and drops the benchmark-only hf_time_fn)."""


class Option(enum.IntEnum):
    """Slots of the option vector (``double[HF_N_OPT]``) read by ``hf_new``."""

    RTOL = 0
    ATOL = 1
    H0 = 2  # first step [s]
    HMAX = 3  # largest step [s]
    T_FINAL = 4
    SAMPLE_DT = 5  # sampling period of the held block [s]
    OUT_DT = 6  # output period when nothing is held [s]
    HYSTERESIS = 7
    MIN_DWELL = 8
    CHATTER_WINDOW = 9
    CHATTER_COUNT = 10
    MAX_STEPS = 11
    MAX_EVENTS = 12
    NSUB = 13  # sign checks per step
    HOLD = 14  # 1: sample the held block at sampling instants
    HAS_GOAL = 15
    SAMPLED_CONTROL = 16
    METHOD = 17  # a Method
    TIE_RTOL = 18  # costs equal within this fraction of their magnitude are a tie, not a crossing
    CONVERGE = 19  # 1: end a run at rest (no event ahead) with Status.CONVERGED
    SLIDING = 20  # 1: Filippov sliding on surfaces both flows push onto (0: switch, i.e. chatter)


class KSlot(enum.IntEnum):
    """Header of the run-time data vector ``k`` handed to ``hf_new`` (``double[nk]``).

    Sizes are stored as doubles (exact up to 2^53). The scalars from ``RADIUS`` to
    ``SKIN`` are the kernels' team-parameter vector (``HF_N_TP`` of them, in this order);
    the arrays follow the header, in the order :func:`hybridform.simulation._dynamics.parameters`
    documents."""

    N = 0  # robots
    D = 1  # state dimension per robot (2 or 3)
    M = 2  # formations
    E = 3  # edges of all formations together
    NOBST = 4  # obstacles
    NBEAM = 5  # beams of the sonar ring (0: no avoidance)
    SONAR = 6  # 0 none, 1 sampled, 2 evaluated in the flow
    SENSING = 7  # 1: gains masked by the held range mask
    RADIUS = 8  # body radius [m]; first team parameter
    OFFSET = 9  # l [m]
    HEADING_GAIN = 10  # C
    PAPER_EPS = 11  # ε of the paper law
    SPEED = 12  # v0 [m/s]
    GOAL_X = 13
    GOAL_Y = 14
    GOAL_GAIN = 15  # C_AT
    GOAL_STOP = 16  # stop radius [m]
    GOAL_SMOOTH = 17  # ε_AT [m]
    AV_GAIN = 18  # C_OA
    AV_D = 19  # safety distance D [m]
    RANGE = 20  # sensing range δ [m]
    SKIN = 21  # Verlet skin of the neighbour lists [m]; last team parameter
    GOAL_TARGET = 22  # 0 no goal, 1 each robot, 2 the team's centroid, 3 slots (offsets in k)
    SCOPE = 23  # 0: one team mode; 1: one mode per robot, incident local costs; 2: ... sensed local costs
    RANGE_EVENTS = 24  # 1: pairs entering or leaving range are located as events (continuous sensing)
    HEADER = 25  # length of the header: the arrays start here


TEAM_PARAMS = tuple(s for s in KSlot if KSlot.RADIUS <= s <= KSlot.SKIN)
"""The kernels' team-parameter vector: ``k[RADIUS:SKIN + 1]``."""


class SonarCode(enum.IntEnum):
    """``k[KSlot.SONAR]``: how the sonar ring is evaluated."""

    NONE = 0
    SAMPLED = 1  # at the sampling instants, held between them
    FLOW = 2  # inside the flow (continuous ray casting)


class GoalTargetCode(enum.IntEnum):
    """``k[KSlot.GOAL_TARGET]``: the reference point of the approach-target vector."""

    NONE = 0  # no goal
    EACH = 1  # each robot's own point
    CENTROID = 2  # the team's centroid
    SLOTS = 3  # each robot's point minus its slot offset in the formations (k's ``slot`` array)


class ScopeCode(enum.IntEnum):
    """``k[KSlot.SCOPE]``: who switches, and on what costs."""

    TEAM = 0  # one team mode
    ROBOT_INCIDENT = 1  # a mode per robot, incident local costs
    ROBOT_SENSED = 2  # a mode per robot, sensed local costs


K_ARRAYS: tuple[tuple[str, str, str], ...] = (
    ("fstart", "M + 1", "edge offsets: formation j's edges are fstart[j] .. fstart[j + 1] - 1"),
    ("cw", "2 * M", "cost scale and offset of each formation"),
    ("ei", "E", "first robot of each edge (0-based)"),
    ("ek", "E", "second robot of each edge"),
    ("dw", "2 * E", "distance and weight of each edge"),
    ("gik", "E", "gain of robot i towards k, per edge"),
    ("gki", "E", "gain of robot k towards i, per edge"),
    ("obst", "3 * NOBST", "centre x, y and radius of each obstacle"),
    ("beam", "2 * NBEAM", "cos, sin of each beam angle of the sonar ring"),
    ("slot", "SLOTS", "goal target SLOTS: robot i's slot offset in formation j at 2 (j N + i)"),
)
"""The arrays of ``k`` after its header, in order: ``(name, length, meaning)``. A length is an
expression (C and Python alike) of the header's sizes ``N``, ``M``, ``E``, ``NOBST``,
``NBEAM`` and ``SLOTS`` (``2 M N`` when the goal target is :attr:`GoalTargetCode.SLOTS`,
else 0). :func:`header` writes ``hf_k_layout`` (the offsets, for model.c) from these rows;
:func:`k_layout` computes the same offsets in Python."""


def _k_sizes(head) -> dict[str, int]:
    n, m = int(head[KSlot.N]), int(head[KSlot.M])
    return {"N": n, "M": m, "E": int(head[KSlot.E]), "NOBST": int(head[KSlot.NOBST]), "NBEAM": int(head[KSlot.NBEAM]),
            "SLOTS": 2 * m * n if int(head[KSlot.GOAL_TARGET]) == GoalTargetCode.SLOTS else 0}


def k_layout(head) -> dict[str, slice]:
    """Where each array of :data:`K_ARRAYS` lies in ``k``, from the header ``head`` (the first
    ``KSlot.HEADER`` values of ``k``), as ``hf_k_layout`` computes it in C."""
    sizes, pos, out = _k_sizes(head), int(KSlot.HEADER), {}
    for name, length, _ in K_ARRAYS:
        n = int(eval(length, {"__builtins__": {}}, sizes))  # noqa: S307 - the expressions above, nothing else
        out[name] = slice(pos, pos + n)
        pos += n
    return out


FUNCTIONS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("hf_abi_version", "int", ()),
    ("hf_new", "hf_ctx *", ("const double *o", "const double *k", "int nk")),
    ("hf_free", "void", ("hf_ctx *c",)),
    ("hf_init", "int", ("hf_ctx *c", "double t0", "const double *z0", "int mode", "const double *p_held")),
    ("hf_run", "int", ("hf_ctx *c", "double t_stop", "double *ot", "double *oz", "int *om", "int cap", "int *on",
                       "double *ev", "int evcap", "int *evn")),
    ("hf_get", "double", ("hf_ctx *c", "int what")),
    ("hf_state", "void", ("hf_ctx *c", "double *z", "double *p")),
    ("hf_eval", "int", ("hf_ctx *c", "int which", "const double *Z", "int rows", "double *out")),
    ("hf_set_held", "void", ("hf_ctx *c", "int mode", "const double *p_held")),
    ("hf_set_modes", "void", ("hf_ctx *c", "const int *modes")),
    ("hf_set_rowbuf", "void", ("hf_ctx *c", "double *buf")),
    ("hf_batch", "int", ("const double *o", "const double *K", "int nk", "int nruns", "const double *Z0", "int nz",
                         "double *out", "int ns", "double *sw")),
    ("hf_batch_geo", "int", ("const double *o", "const double *K", "int nk", "int nruns", "const double *Z0",
                             "int nz", "const double *G", "int ng", "double *out", "int ns", "double *sw")),
)
"""The functions the library exports: ``(name, C return type, C parameters)``. :func:`header`
declares them in ``hf_abi.h`` (a definition that differs does not compile), the engine
declares their ``ctypes`` signatures from the same rows (:func:`ctypes_signature`)."""


def _ctype(decl: str):
    """The ctypes type of a C declaration ``"<type> <name>"`` (``const`` ignored)."""
    import ctypes
    import re

    m = re.fullmatch(r"\s*(?:const\s+)?(.*?)\s*\b\w+\s*", decl)
    key = m.group(1).replace(" ", "") if m else decl
    table = {"int": ctypes.c_int, "double": ctypes.c_double, "long": ctypes.c_long, "void": None,
             "hf_ctx*": ctypes.c_void_p, "double*": ctypes.POINTER(ctypes.c_double),
             "int*": ctypes.POINTER(ctypes.c_int)}
    if key not in table:
        raise ValueError(f"no ctypes type for the C declaration {decl!r}")
    return table[key]


def ctypes_signature(ret: str, params: tuple[str, ...]):
    """``(restype, argtypes)`` of one row of :data:`FUNCTIONS`."""
    return _ctype(ret + " x"), [_ctype(p) for p in params]


class Status(enum.IntEnum):
    """What ``hf_run`` returns. Every code except ``RUNNING`` and ``BUFFER`` ends the run."""

    RUNNING = 0  # t_stop reached: call again with a later t_stop
    FINAL = 1
    GOAL = 2
    CHATTER = 3
    COLLISION = 4
    FAIL = 5  # integration failure (the FailKind says which)
    LIMIT = 6  # step or event limit (the FailKind says which)
    CONVERGED = 7  # at rest within tolerance, no event ahead before t_final
    BUFFER = 100  # not a termination: an output buffer is full, call again


class Counter(enum.IntEnum):
    """What ``hf_get`` reads: counters of the run and the loop's state."""

    T = 0  # current time [s]
    STEPS = 1  # accepted steps
    REJECTED_STEPS = 2
    RHS_EVALUATIONS = 3
    SWITCHES = 4
    SAMPLES = 5  # sampling instants (held block evaluated)
    ROOT_ITERATIONS = 6  # Illinois and Newton iterations of the event search
    FAIL_KIND = 7  # a FailKind
    FAIL_T = 8  # time of the failure [s]
    FAIL_H = 9  # step at the failure [s]
    MODE = 10
    H = 11  # next step size [s]
    EVENT_EVALUATIONS = 12  # evaluations of the event vector
    RATE_EVALUATIONS = 13  # evaluations of the guard rates (hf_gdot) by the event search
    NEIGHBOUR_REBUILDS = 14  # neighbour lists (collisions, sonar) rebuilt
    NZ = 15  # state length
    NP = 16  # held-vector length
    NM = 17  # formations (costs per row of hf_eval)
    NC = 18  # clearance events (one per robot)
    NS = 19  # held sensor block (sonar 2N + range mask E [+ sensed points 2N under robot scope])
    NG = 20  # guard slots: M (team scope) or N·M (robot scope: robot i's guards are i·M .. i·M + M − 1)
    PM = 21  # length of the mode block of the held vector: M (one-hot team mode) or N (a mode per robot)


class FailKind(enum.IntEnum):
    """Why a run ended with ``Status.FAIL`` or ``Status.LIMIT``."""

    NONE = 0
    STEP_UNDERFLOW = 1
    NON_FINITE = 2  # non-finite right-hand side or step
    STEP_LIMIT = 3
    EVENT_LIMIT = 4
    OUT_OF_MEMORY = 5  # a neighbour list could not grow


class Method(enum.IntEnum):
    """The embedded Runge–Kutta pair."""

    DOPRI5 = 0
    DOP853 = 1


class EvalTarget(enum.IntEnum):
    """The generated function ``hf_eval`` evaluates row-wise."""

    COSTS = 0  # M per row
    CLEAR = 1  # body clearances
    SAMPLE = 2  # the held sensor block
    RHS = 3  # the flow, with the context's held vector
    GOAL = 4
    CONTROL = 5  # the inputs (2 per robot), with the context's held vector
    GDOT = 6  # dG_j/dt along the flow (M per row)


class EventColumn(enum.IntEnum):
    """Columns of one row of the event buffer ``hf_run`` fills (``HF_N_EVCOL`` doubles)."""

    T = 0
    SOURCE = 1  # mode before; -1 for a terminal event (collision, goal)
    TARGET = 2  # mode after; for a terminal event the clearance (or goal) index
    GUARD_RATE = 3  # d h_{source,target}/dt at the switch; NaN for a terminal event
    KIND = 4  # an EventKind
    ALPHA = 5  # sliding rows: the equivalent control alpha (the weight of the target's flow)
    ROBOT = 6  # robot scope: the robot that switched (0-based); -1 under team scope
    PAIR_I = 7  # range events (EventKind.RANGE): the pair (i < k, 0-based); -1 otherwise
    PAIR_K = 8


class BatchColumn(enum.IntEnum):
    """Columns of one run's summary row written by ``hf_batch`` (``HF_N_BCOL`` doubles)."""

    STATUS = 0  # the Status the run ended with
    T_END = 1  # [s]
    SWITCHES = 2  # switches made (the first ns are in the switch array)
    STEPS = 3
    REJECTED_STEPS = 4
    RHS_EVALUATIONS = 5
    FAIL_KIND = 6  # a FailKind
    # hf_batch_geo only (NaN from hf_batch): reductions over the run's output rows
    ROWS = 7  # output rows the run wrote
    T_LAST = 8  # [s] the last row's time
    MODE0 = 9  # the first row's mode (robot scope: the formation most robots start in)
    MIN_CLEARANCE = 10  # [m] smallest body-to-obstacle gap over the rows (NaN: none)
    MIN_DISTANCE = 11  # [m] smallest centre-to-centre robot distance over the rows (NaN: none)
    TIME_TO_GOAL = 12  # [s] first row time at which the goal's stop rule holds (NaN: never)


class SwitchColumn(enum.IntEnum):
    """Columns of one switch in a batch run's switch array (``HF_N_SWCOL`` doubles; NaN past
    the run's last switch)."""

    T = 0
    SOURCE = 1
    TARGET = 2
    ROBOT = 3  # robot scope: the robot that switched (0-based); -1 under team scope


class EventKind(enum.IntEnum):
    """What an event row records (``EventColumn.KIND``)."""

    SWITCH = 0  # a switch (source -> target) or a terminal event (source -1)
    SLIDE_START = 1  # sliding starts between source and target
    SLIDE_ALPHA = 2  # alpha at a step end while sliding
    SLIDE_END = 3  # sliding ends; target: the mode it leaves into, or -1 (the run ended on it)
    RANGE = 4  # a pair enters (target 1) or leaves (target 0) sensing range (continuous sensing)


# enumeration -> prefix of its C names
ENUMS: dict[type[enum.IntEnum], str] = {
    KSlot: "K", Option: "OPT", Status: "STATUS", Counter: "GET", FailKind: "FAIL", Method: "METHOD",
    EvalTarget: "EVAL", EventColumn: "EVCOL", EventKind: "EVENT", SonarCode: "SONAR", GoalTargetCode: "TARGET",
    ScopeCode: "SCOPE", BatchColumn: "BCOL", SwitchColumn: "SWCOL",
}


def c_name(member: enum.IntEnum) -> str:
    """The C spelling of ``member`` (``Option.RTOL`` -> ``HF_OPT_RTOL``)."""
    return f"HF_{ENUMS[type(member)]}_{member.name}"


def header() -> str:
    """The text of ``hf_abi.h``: :data:`ABI_VERSION` and every enumeration as ``#define`` s."""
    lines = ["/* hf_abi.h: generated by hybridform.simulation._abi.header(); do not edit.",
             " * The C interface of the stepper: option slots, status codes, hf_get readings,",
             " * failure kinds, methods, hf_eval selectors, event-row columns, the codes and the layout",
             " * of the run-time data k, and the prototypes of the exported functions. */",
             "#ifndef HF_ABI_H", "#define HF_ABI_H", "", f"#define HF_ABI_VERSION {int(ABI_VERSION)}"]
    for cls, prefix in ENUMS.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0].replace("``", "")
        lines += ["", f"/* {cls.__name__}: {doc} */"]
        lines += [f"#define {c_name(m)} {int(m)}" for m in cls]
        if sorted(int(m) for m in cls) == list(range(len(cls))):  # a count only where the codes are 0..n-1
            lines.append(f"#define HF_N_{prefix} {len(cls)}")
    lines += ["", "/* the kernels' team-parameter vector: k[HF_K_RADIUS .. HF_K_SKIN] */",
              f"#define HF_N_TP {len(TEAM_PARAMS)}"]
    lines += _layout_lines() + _prototype_lines() + ["", "#endif", ""]
    return "\n".join(lines)


def _layout_lines() -> list[str]:
    names = [name for name, _, _ in K_ARRAYS]
    lines = ["", "/* K_ARRAYS: the arrays of k after its header, in order (offsets into k; end: k's length) */",
             f"typedef struct hf_klayout {{ long {', '.join(names)}, end; }} hf_klayout;", "",
             "static inline void hf_k_layout(const double *k, hf_klayout *L) {",
             "    long N = (long)k[HF_K_N], M = (long)k[HF_K_M], E = (long)k[HF_K_E];",
             "    long NOBST = (long)k[HF_K_NOBST], NBEAM = (long)k[HF_K_NBEAM];",
             "    long SLOTS = (long)k[HF_K_GOAL_TARGET] == HF_TARGET_SLOTS ? 2 * M * N : 0;",
             "    long pos = HF_K_HEADER;"]
    for name, length, meaning in K_ARRAYS:
        lines.append(f"    L->{name} = pos; pos += {length}; /* {meaning} */")
    lines += ["    L->end = pos;", "}"]
    return lines


def _prototype_lines() -> list[str]:
    lines = ["", "/* FUNCTIONS: what the library exports (the engine declares the same rows to ctypes) */",
             "typedef struct hf_ctx hf_ctx;"]
    for name, ret, params in FUNCTIONS:
        sep = "" if ret.endswith("*") else " "
        lines.append(f"{ret}{sep}{name}({', '.join(params) or 'void'});")
    return lines
