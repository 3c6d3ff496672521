"""The interface between Python and the compiled stepper, defined once.

Contract
--------
Every number that crosses the ``ctypes`` boundary by *position* or by *value* is named
here: the slots of the option vector handed to ``hf_new`` (:class:`Option`), the codes
``hf_run`` returns (:class:`Status`), what ``hf_get`` reads (:class:`Counter`), why a
run failed (:class:`FailKind`), the Runge–Kutta pair (:class:`Method`), the functions
``hf_eval`` and ``hf_time_fn`` evaluate (:class:`EvalTarget`, :class:`TimedFunction`)
the columns of an event row (:class:`EventColumn`) and what a row records (:class:`EventKind`). The C side never spells these
numbers: :func:`header` writes them as ``hf_abi.h``, which the engine puts next to the
generated code at build time and the stepper includes. The C name of a member is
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

__all__ = ["ABI_VERSION", "KSlot", "TEAM_PARAMS", "Option", "Status", "Counter", "FailKind", "Method", "EvalTarget",
           "TimedFunction", "EventColumn", "EventKind", "ENUMS", "header"]

ABI_VERSION = 5
"""Version of the C interface (1 was the positional interface before it was generated; 2 had
one unrolled function per team; 3 added the tie tolerance, the rest termination, the
guard-rate counter and Filippov sliding; 4 loops over kernels with the team as run-time
data k; 5 added the goal target (``KSlot.GOAL_TARGET``, the slot offsets in k, the
approach-target kernel ``hf_kgoalb`` and its input to ``hf_krobot``))."""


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
    HEADER = 23  # length of the header: the arrays start here


TEAM_PARAMS = tuple(s for s in KSlot if KSlot.RADIUS <= s <= KSlot.SKIN)
"""The kernels' team-parameter vector: ``k[RADIUS:SKIN + 1]``."""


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
    NS = 19  # held sensor block (sonar 2N + range mask E)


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


class TimedFunction(enum.IntEnum):
    """The function ``hf_time_fn`` times."""

    RHS = 0
    SAMPLE = 1
    EVENTS = 2


class EventColumn(enum.IntEnum):
    """Columns of one row of the event buffer ``hf_run`` fills (``HF_N_EVCOL`` doubles)."""

    T = 0
    SOURCE = 1  # mode before; -1 for a terminal event (collision, goal)
    TARGET = 2  # mode after; for a terminal event the clearance (or goal) index
    GUARD_RATE = 3  # d h_{source,target}/dt at the switch; NaN for a terminal event
    KIND = 4  # an EventKind
    ALPHA = 5  # sliding rows: the equivalent control alpha (the weight of the target's flow)


class EventKind(enum.IntEnum):
    """What an event row records (``EventColumn.KIND``)."""

    SWITCH = 0  # a switch (source -> target) or a terminal event (source -1)
    SLIDE_START = 1  # sliding starts between source and target
    SLIDE_ALPHA = 2  # alpha at a step end while sliding
    SLIDE_END = 3  # sliding ends; target: the mode it leaves into, or -1 (the run ended on it)


# enumeration -> prefix of its C names
ENUMS: dict[type[enum.IntEnum], str] = {
    KSlot: "K", Option: "OPT", Status: "STATUS", Counter: "GET", FailKind: "FAIL", Method: "METHOD",
    EvalTarget: "EVAL", TimedFunction: "TIME", EventColumn: "EVCOL", EventKind: "EVENT",
}


def c_name(member: enum.IntEnum) -> str:
    """The C spelling of ``member`` (``Option.RTOL`` -> ``HF_OPT_RTOL``)."""
    return f"HF_{ENUMS[type(member)]}_{member.name}"


def header() -> str:
    """The text of ``hf_abi.h``: :data:`ABI_VERSION` and every enumeration as ``#define`` s."""
    lines = ["/* hf_abi.h: generated by hybridform.simulation._abi.header(); do not edit.",
             " * The C interface of the stepper: option slots, status codes, hf_get readings,",
             " * failure kinds, methods, hf_eval / hf_time_fn selectors and event-row columns. */",
             "#ifndef HF_ABI_H", "#define HF_ABI_H", "", f"#define HF_ABI_VERSION {int(ABI_VERSION)}"]
    for cls, prefix in ENUMS.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0].replace("``", "")
        lines += ["", f"/* {cls.__name__}: {doc} */"]
        lines += [f"#define {c_name(m)} {int(m)}" for m in cls]
        if sorted(int(m) for m in cls) == list(range(len(cls))):  # a count only where the codes are 0..n-1
            lines.append(f"#define HF_N_{prefix} {len(cls)}")
    lines += ["", "/* the kernels' team-parameter vector: k[HF_K_RADIUS .. HF_K_SKIN] */",
              f"#define HF_N_TP {len(TEAM_PARAMS)}", "", "#endif", ""]
    return "\n".join(lines)
