"""Compiled hybrid integrator: CasADi-generated C for the model, plus one C stepper.

Contract
--------
:func:`compile_model` generates C for the kernels of :mod:`hybridform.simulation._dynamics`
(one robot's behaviours and input map, one pair term, one beam against one circle, …:
the same size for every team), compiles it together with the hand-written stepper in
``csrc/`` as one translation unit (``stepper.c`` includes ``hf_gen.c``; ``rk.c``: DOP853 and
Dormand–Prince 5(4); ``model.c``: the loops over robots, edges and neighbour lists with
the team as run-time data; ``events.c``: event location and its contract; ``apply.c``: what an event does;
``hybrid.c``: the hybrid loop in named phases; ``context.c``: the context and the other
exported functions) into a shared library and loads it with ``ctypes``. The C interface —
option slots, status codes, readings — is defined once, in
:mod:`hybridform.simulation._abi`, and written as ``hf_abi.h`` next to the generated
code at build time; a loaded library must report that module's ``ABI_VERSION``
(``hf_abi_version()``) or it is refused.
The generated code depends only on the model's *structure*
(:func:`hybridform.simulation._dynamics.structure`); its numbers (gains, distances, obstacles, …) are
the run-time vector ``k`` (:func:`hybridform.simulation._dynamics.parameters`), handed to the library
per run by :meth:`Engine.new`. So a sweep over perturbed models compiles once.

Libraries are cached on disk under ``$HYBRIDFORM_CACHE`` (default
``~/.cache/hybridform``) by the SHA-256 of the structure, the source of the modules the
kernels are derived in, the stepper sources, the interface header and its version, the
compiler (resolved path and first line of ``--version``), its flags and the CasADi
version — these fix the generated code, so a cached library is found without deriving
anything; a second run of any model of that structure built with the same toolchain
skips code generation and gcc. The compiler's version line and CasADi's version are
remembered in the cache directory per installed file (path, inode, size, modification
time of the compiler binary, of ``casadi/__init__.py`` and CasADi's compiled core), so
a warm run neither starts a compiler process nor imports CasADi (the symbolic layer
imports it on first use); a reinstalled compiler or CasADi is asked again. The toolchain
(:class:`Toolchain`: ``$CC``, ``$HF_EXTRA_CFLAGS``, ``$HF_OPT_STEPPER``)
is read from the environment each time a library is looked up, not at import, so a
library built with other flags is never reused; :attr:`Engine.provenance` records it
with the key. The cache write is atomic (compiled in a private directory, then
``os.replace``) and, where ``fcntl`` exists, serialised per key by a lock file, so two
processes (or threads) that need the same library compile it once and never load a
half-written file. Code generation writes into that private directory by path: nothing
here changes the working directory or other process-wide state.

In-process state (the memo of loaded engines, its lock, the compiler-run counter) lives
in an :class:`EngineCache`; :func:`compile_model`, :func:`compiler_runs` and
:func:`clear_memo` use the default instance. The memo keeps the last 32 (structure,
toolchain, cache directory) combinations.

The whole hybrid loop — steps, sampling instants, event search, switching, chatter and
limit checks — runs in C; Python calls ``hf_run`` once per chunk of simulated time (for
progress reports) and copies the output buffers out, or :meth:`Engine.run_batch` runs many
parameter sets in one call with summaries only. :func:`run_options` builds the option
vector of a run from a model (the one place it is built).

Only the simulator uses this module.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib.util
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import hybridform.symbolic._formation as formation
from hybridform.errors import SimulationError
from hybridform.model.spec import Model, Simulation, Sliding, Switching
from hybridform.simulation import _abi
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation._abi import Counter, EvalTarget, KSlot, Method, Option, SwitchColumn

__all__ = ["Engine", "EngineCache", "Toolchain", "toolchain", "compile_model", "library_path", "cache_dir", "compiler_runs",
           "clear_memo", "adopt_library", "casadi_version", "run_options", "option_vector"]

_CSRC = Path(__file__).with_name("csrc")
_STEPPER_UNIT = "stepper.c"  # the translation unit; it includes the other .c files of csrc/
# The generated kernels are small (a few dozen operations each) and compiled in the
# stepper's one translation unit at -O3, so they inline into the loops of model.c;
# -fno-semantic-interposition lets gcc inline the library's own exported functions.
_BASE_CFLAGS = ("-fPIC", "-fno-math-errno", "-fno-semantic-interposition")
_DEFAULT_OPT_STEPPER = "-O3"
# what the toolchain is read from (PATH: where $CC is looked up)
_TOOLCHAIN_VARS = ("CC", "PATH", "HF_EXTRA_CFLAGS", "HF_OPT_STEPPER")

_MEMO_SIZE = 32  # engines kept per cache object (a sweep over many models must not grow without bound)


@dataclass(frozen=True)
class Toolchain:
    """The C compiler and flags a library is built with.

    Attributes
    ----------
    compiler : str
        Resolved path of the compiler (``""`` when none was found).
    version : str
        First line of ``compiler --version`` (``""`` when it could not run).
    cflags : tuple of str
        Flags of both compilations (``-fPIC -fno-math-errno`` and ``$HF_EXTRA_CFLAGS``).
    opt_stepper : str
        Optimisation level of the library (``$HF_OPT_STEPPER``, default ``-O3``): the
        stepper and the generated kernels are one translation unit.
    """

    compiler: str
    version: str
    cflags: tuple[str, ...]
    opt_stepper: str

    @property
    def flags(self) -> str:
        """All flags as one string, in the order they are keyed."""
        return " ".join((*self.cflags, self.opt_stepper))

    def identity(self) -> str:
        """What of the toolchain enters the library key."""
        return "\0".join((self.compiler, self.version, self.flags))


def _find_compiler(env) -> str:
    cc = shutil.which(env.get("CC", "gcc")) or shutil.which("cc")
    return os.path.realpath(cc) if cc else ""


def _run_version(cc: str) -> str:
    """First line of ``cc --version`` (``""`` when it cannot run)."""
    import subprocess  # here, not at import: a warm run finds the answer in the cache below

    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return ""
    lines = (proc.stdout or proc.stderr).splitlines()
    return lines[0].strip() if lines else ""


def _version_line(cc: str, root: Path | None = None) -> str:
    """First line of ``cc --version``, remembered on disk (``root``, default :func:`cache_dir`)
    per compiler binary: the file ``cc-<hash>.txt`` is named by the hash of the binary's
    resolved path, device, inode, size and modification time, so a reinstalled or
    upgraded compiler (a new file) runs ``--version`` again, and an unchanged one costs a
    ``stat`` instead of a process. An unwritable cache only means running it each time."""
    if not cc:
        return ""
    try:
        ident = _file_ident(cc)
    except OSError:
        return _run_version(cc)
    memo = _memo_path(root, "cc", ident)
    got = _recall(memo, ident)
    if got:
        return got
    version = _run_version(cc)
    if version:
        _remember(memo, ident, version)
    return version


def toolchain(env=None) -> Toolchain:
    """The toolchain a library would be built with now, read from ``env`` (default
    ``os.environ``): ``$CC`` (default gcc, else cc), ``$HF_EXTRA_CFLAGS``,
    ``$HF_OPT_STEPPER``. The compiler's version line comes from ``compiler --version``, run
    once per compiler binary and remembered in :func:`cache_dir` (:func:`_version_line`);
    :meth:`EngineCache.toolchain` also remembers the whole answer in the process."""
    env = os.environ if env is None else env
    cc = _find_compiler(env)
    return _toolchain(env, cc, _version_line(cc))


def _toolchain(env, cc: str, version: str) -> Toolchain:
    return Toolchain(compiler=cc, version=version,
                     cflags=_BASE_CFLAGS + tuple(env.get("HF_EXTRA_CFLAGS", "").split()),
                     opt_stepper=env.get("HF_OPT_STEPPER", _DEFAULT_OPT_STEPPER))


_CACHE_DIRS: dict[tuple[str | None, str | None], Path] = {}  # (HOME, the temp dir) -> the home cache


def cache_dir() -> Path:
    """Where compiled libraries are kept (``$HYBRIDFORM_CACHE`` or ``~/.cache/hybridform``;
    a per-user directory under the system temp dir when the home is not writable).

    The home directory's answer is remembered per value of ``$HOME`` (and ``$TMPDIR``):
    finding it creates and probes a directory, which cost ≈ 0.7 ms on every run."""
    env = os.environ.get("HYBRIDFORM_CACHE")
    if env:
        return Path(env)
    key = (os.environ.get("HOME"), os.environ.get("TMPDIR"))
    got = _CACHE_DIRS.get(key)
    if got is not None:
        return got
    home = Path.home() / ".cache" / "hybridform"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            _CACHE_DIRS[key] = home
            return home
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / f"hybridform-{os.getuid() if hasattr(os, 'getuid') else 'user'}"


def run_options(model: Model | None = None, *, t_final: float | None = None, rtol: float | None = None,
                atol: float | None = None, max_steps: int | None = None, max_events: int | None = None,
                method: Method = Method.DOP853, nsub: int = 4, output_rate: float = 20.0, tie_rtol: float = 1e-12,
                converge: bool = True, hold: bool | None = None, sample_dt: float | None = None,
                sampled_control: bool | None = None) -> dict[Option, float]:
    """The option vector of :meth:`Engine.new`, one value per :class:`~hybridform.simulation._abi.Option`:
    what :func:`hybridform.simulate` runs ``model`` with. A keyword given overrides what the
    model says (``None``: the model's value). Without a model: a context for evaluating the
    model functions (defaults of :class:`~hybridform.model.spec.Simulation` and
    :class:`~hybridform.model.spec.Switching`, nothing held, no goal).

    What the model fixes: the horizon, tolerances and limits (``[simulation]``), the
    switching rule (hysteresis, dwell, chattering, Filippov sliding), whether a goal ends
    the run, and what is held between sampling instants — sampled sonar, a sampled sensing
    range, sampled control — with its period (the sonar's rate, else the sensing rate, else
    20 Hz). The largest step is the sampling period when something is held (a step never
    spans two samples), unbounded otherwise; the first step is at most 10 ms.
    """
    sim = model.simulation if model is not None else Simulation()
    sw = model.switching if model is not None else Switching()
    av = model.avoidance if model is not None else None
    sn = model.sensing if model is not None else None
    if sampled_control is None:
        sampled_control = model is not None and dynamics.control_mode(model) == "sampled"
    sampled_sonar = av is not None and av.rate is not None
    continuous_range = sn is not None and sn.continuous
    if hold is None:
        hold = sampled_sonar or (sn is not None and not continuous_range) or sampled_control
    if sample_dt is None:
        sample_dt = 1.0 / av.rate if sampled_sonar else (
            1.0 / sn.rate if sn is not None and not continuous_range and sn.rate is not None else 1.0 / 20.0)
    return {Option.RTOL: float(sim.rtol if rtol is None else rtol), Option.ATOL: float(sim.atol if atol is None else atol),
            Option.H0: min(1e-2, sample_dt), Option.HMAX: sample_dt if hold else math.inf,
            Option.T_FINAL: float(sim.t_final if t_final is None else t_final), Option.SAMPLE_DT: sample_dt,
            Option.OUT_DT: 1.0 / output_rate, Option.HYSTERESIS: sw.hysteresis, Option.MIN_DWELL: sw.min_dwell,
            Option.CHATTER_WINDOW: sw.chatter_window, Option.CHATTER_COUNT: sw.chatter_count,
            Option.MAX_STEPS: int(sim.max_steps if max_steps is None else max_steps),
            Option.MAX_EVENTS: int(sim.max_events if max_events is None else max_events), Option.NSUB: nsub,
            Option.HOLD: float(hold), Option.HAS_GOAL: float(model is not None and model.goal is not None),
            Option.SAMPLED_CONTROL: float(sampled_control), Option.METHOD: float(method),
            Option.TIE_RTOL: tie_rtol, Option.CONVERGE: float(converge),
            Option.SLIDING: float(sw.sliding is Sliding.FILIPPOV)}


def option_vector(opts: dict[Option, float]) -> np.ndarray:
    """``opts`` as the ``double[HF_N_OPT]`` :meth:`Engine.new` hands to ``hf_new`` (slot = the
    member's value); every :class:`~hybridform.simulation._abi.Option` must have a value."""
    missing = [o.name for o in Option if o not in opts]
    unknown = [k for k in opts if not isinstance(k, Option)]
    if missing or unknown:
        raise SimulationError(f"engine options: missing {missing}, not an Option {unknown!r}; "
                              "build them with hybridform.simulation._engine.run_options")
    return np.array([float(opts[o]) for o in Option], dtype=float)


# the row width of each hf_eval target: (the context's size it is a multiple of, the factor)
_EVAL_WIDTH = {EvalTarget.COSTS: (Counter.NG, 1), EvalTarget.CLEAR: (Counter.NC, 1),
               EvalTarget.SAMPLE: (Counter.NS, 1), EvalTarget.RHS: (Counter.NZ, 1), EvalTarget.GOAL: (None, 1),
               EvalTarget.CONTROL: (Counter.NC, 2), EvalTarget.GDOT: (Counter.NG, 1)}


@dataclass
class Engine:
    """A loaded library for one model *structure* (any model with equal
    :func:`~hybridform.simulation._dynamics.structure` runs on it, whatever its team, with
    its own :func:`~hybridform.simulation._dynamics.parameters`)."""

    structure: dynamics.Structure
    lib: ctypes.CDLL
    path: Path
    build_seconds: float
    compile_seconds: float
    cached: bool
    toolchain: Toolchain
    casadi: str = ""  # the CasADi version the library's key was computed with (read once, at load)

    @property
    def key(self) -> str:
        """The structure hash (the cache key of the library)."""
        return self.path.stem.removeprefix("hf_")

    @property
    def provenance(self) -> tuple[tuple[str, str], ...]:
        """How the library was built, as ``(name, value)`` pairs: compiler path and version,
        flags of the library (one translation unit), CasADi version, library key. Nothing is
        looked up per run: the CasADi version is the one read when the engine was loaded."""
        tc = self.toolchain
        return (("compiler", tc.compiler), ("compiler_version", tc.version),
                ("cflags", " ".join((*tc.cflags, tc.opt_stepper))),
                ("casadi_codegen", self.casadi or casadi_version()), ("library_key", self.key))

    def new(self, opts: dict[Option, float], params: np.ndarray) -> int:
        """A context with run options ``opts`` (a value for every :class:`~hybridform.simulation._abi.Option`)
        and run-time data ``params`` (``dynamics.parameters(model).values`` of a model of this
        structure)."""
        params = np.ascontiguousarray(np.asarray(params, dtype=float))
        if params.ndim != 1 or params.size < int(KSlot.HEADER) or int(params[KSlot.D]) != self.structure.d:
            raise SimulationError(f"run-time data of {params.size} values for state dimension "
                                  f"{params[KSlot.D] if params.size > KSlot.D else '?'}: this library runs "
                                  f"{self.structure.dynamics.value} robots (dimension {self.structure.d})")
        arr = option_vector(opts)
        P = ctypes.POINTER(ctypes.c_double)
        ctx = self.lib.hf_new(arr.ctypes.data_as(P), params.ctypes.data_as(P), params.size)
        if not ctx:
            raise SimulationError("could not allocate the integrator context (out of memory, or run-time "
                                  "data that do not describe a team: build it with dynamics.parameters)")
        return ctx

    def run_batch(self, opts: dict[Option, float], params: np.ndarray, z0: np.ndarray,
                  max_switches: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """Runs of this structure in one C call (``hf_batch``), rows discarded: ``params``
        (K, nk) run-time data of K models with equal sizes, ``z0`` (K, nz) their initial
        states, one option vector ``opts`` for all. Returns the summaries (K, ``len(BatchColumn)``)
        and the first ``max_switches`` switches of each run (K, max_switches, len(SwitchColumn): time, source,
        target, robot; NaN beyond its last)."""
        params = np.ascontiguousarray(np.atleast_2d(np.asarray(params, dtype=float)))
        z0 = np.ascontiguousarray(np.atleast_2d(np.asarray(z0, dtype=float)))
        if params.shape[0] != z0.shape[0]:
            raise SimulationError(f"batch: {params.shape[0]} parameter sets but {z0.shape[0]} initial states")
        out = np.empty((params.shape[0], len(_abi.BatchColumn)))
        sw = np.empty((params.shape[0], max(int(max_switches), 1), len(SwitchColumn)))
        P = ctypes.POINTER(ctypes.c_double)
        arr = option_vector(opts)
        if params.shape[0]:
            self.lib.hf_batch(arr.ctypes.data_as(P), params.ctypes.data_as(P), params.shape[1], params.shape[0],
                              z0.ctypes.data_as(P), z0.shape[1], out.ctypes.data_as(P), sw.shape[1],
                              sw.ctypes.data_as(P))
        return out, sw

    def set_held(self, ctx, mode: int, held: np.ndarray) -> None:
        """Set the context's mode and held block (sonar, range mask, held inputs: length
        ``np − M``) as they are, for :meth:`eval` (a run sets them itself)."""
        held = np.ascontiguousarray(np.asarray(held, dtype=float))
        want = int(self.lib.hf_get(ctx, Counter.NP)) - int(self.lib.hf_get(ctx, Counter.PM))
        if held.shape != (want,):
            raise SimulationError(f"held block of {held.size} values given, the context has {want}")
        self.lib.hf_set_held(ctx, int(mode), held.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def set_modes(self, ctx, modes) -> None:
        """Robot scope: set every robot's mode (N formation indices) as they are, for :meth:`eval`."""
        arr = np.ascontiguousarray(np.asarray(modes, dtype=np.int32))
        self.lib.hf_set_modes(ctx, arr.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))

    def free(self, ctx) -> None:
        self.lib.hf_free(ctx)

    def eval(self, ctx, which: str, Z: np.ndarray) -> np.ndarray:
        """Evaluate a model function row-wise in C (``costs``, ``clear`` — one smallest
        squared gap per robot —, ``sample``, ``rhs`` with the context's held vector, ``goal``: an
        :class:`~hybridform.simulation._abi.EvalTarget` by its lower-case name) on states ``Z`` (rows, nz)."""
        code = EvalTarget[which.upper()]
        count, times = _EVAL_WIDTH[code]  # one size asked of the context, not all of them
        width = times if count is None else times * int(self.lib.hf_get(ctx, count))
        Z = np.ascontiguousarray(np.atleast_2d(np.asarray(Z, dtype=float)))
        out = np.empty((Z.shape[0], width))
        P = ctypes.POINTER(ctypes.c_double)
        if Z.shape[0]:
            self.lib.hf_eval(ctx, code, Z.ctypes.data_as(P), Z.shape[0], out.ctypes.data_as(P))
        return out


@contextlib.contextmanager
def _key_lock(path: Path):
    """Exclusive lock per cache key across processes (no-op without fcntl)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: the atomic rename alone keeps it safe
        yield
        return
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _generate(kernels: dynamics.Kernels, outdir: Path) -> str:
    """Write ``hf_gen.c`` and ``hf_gen.h`` (the kernels) into ``outdir`` (by path: the working
    directory is not touched) and return their text."""
    import casadi as ca  # only a build generates code (a cached library needs no CasADi)

    cg = ca.CodeGenerator("hf_gen.c", {"with_header": True})
    for f in kernels.functions:
        cg.add(f)
    # the argument is a prefix of the file names (CasADi 3.8): a directory with a trailing
    # separator writes the same files the bare name writes into the working directory
    cg.generate(str(outdir) + os.sep)
    return (outdir / "hf_gen.c").read_text() + (outdir / "hf_gen.h").read_text()


def _derivation_sources() -> str:
    """The text of the modules the kernels are derived in (with the structure, this fixes
    the generated code, so the library key needs no code generation)."""
    return "\0".join(Path(m.__file__).read_text() for m in (dynamics, formation))


def _remember(memo: Path, ident: str, value: str) -> None:
    """Write ``ident`` and ``value`` to ``memo`` atomically (a concurrent reader sees the old
    file or the new one); an unwritable cache directory only means no memo."""
    with contextlib.suppress(OSError):
        memo.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=memo.parent, prefix=f".{memo.stem}-", suffix=".txt")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(f"{ident}\n{value}\n")
            os.replace(tmp, memo)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise


def _recall(memo: Path, ident: str) -> str | None:
    """The value :func:`_remember` wrote for ``ident`` in ``memo``, or None."""
    try:
        text = memo.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    if not text.startswith(ident + "\n"):  # (a hash collision would name another file)
        return None
    return text[len(ident) + 1:].rstrip("\n")


def _file_ident(path: str | Path) -> str:
    st = os.stat(path)
    return "\0".join((str(path), str(st.st_dev), str(st.st_ino), str(st.st_size), str(st.st_mtime_ns)))


def _memo_path(root: Path | None, kind: str, ident: str) -> Path:
    return (root if root is not None else cache_dir()) / f"{kind}-{hashlib.sha256(ident.encode()).hexdigest()[:24]}.txt"


def casadi_version(root: Path | None = None) -> str:
    """``casadi.__version__`` (it enters the library key and the provenance), without
    importing CasADi when a cached library is all a run needs: once CasADi is imported it is
    read from the module; otherwise from a memo in ``root`` (default :func:`cache_dir`)
    named by the installed package's files (``casadi/__init__.py`` and the compiled
    ``_casadi*`` core: path, inode, size, modification time), so an upgraded or reinstalled
    CasADi is imported and asked again."""
    mod = sys.modules.get("casadi")
    if mod is not None and hasattr(mod, "__version__"):
        return mod.__version__
    spec = importlib.util.find_spec("casadi")
    origin = spec.origin if spec is not None else None
    if not origin:
        import casadi  # (not installed: let the import raise its own error)

        return casadi.__version__
    pkg = Path(origin).parent
    try:
        core = sorted(e.path for e in os.scandir(pkg) if e.name.startswith("_casadi") and e.is_file())
        ident = "\0".join(_file_ident(p) for p in (origin, *core))
    except OSError:
        ident = None
    memo = _memo_path(root, "casadi", ident) if ident is not None else None
    if memo is not None:
        got = _recall(memo, ident)
        if got:
            return got
    import casadi

    version = casadi.__version__
    if memo is not None:
        _remember(memo, ident, version)
    return version


def _stepper_files() -> list[tuple[str, str]]:
    """``(name, text)`` of the stepper's sources (``csrc/*.c``, ``csrc/*.h``) and of the
    interface header ``hf_abi.h``."""
    files = [(src.name, src.read_text()) for src in sorted((*_CSRC.glob("*.c"), *_CSRC.glob("*.h")))]
    return files + [("hf_abi.h", _abi.header())]


def _stepper_sources() -> str:
    """What of the stepper enters the library key: every file's name and text, and the
    interface version."""
    return "\0".join([f"abi {_abi.ABI_VERSION}", *(part for nt in _stepper_files() for part in nt)])


def _write_stepper(outdir: Path) -> str:
    """Write the stepper's sources and ``hf_abi.h`` into ``outdir``; return
    :func:`_stepper_sources`."""
    for name, text in _stepper_files():
        (outdir / name).write_text(text)
    return _stepper_sources()


class EngineCache:
    """Loaded engines of one process part (memo, its lock, the compiler-run counter).

    :func:`compile_model` uses a default instance; make another for an isolated memo
    and counter (tests, benchmarks). Thread-safe: two threads asking for the same key
    build it once (the second waits), different keys build concurrently.

    Parameters
    ----------
    size : int
        Engines kept (least recently used dropped first).
    """

    def __init__(self, size: int = _MEMO_SIZE):
        self._size = int(size)
        self._memo: OrderedDict = OrderedDict()
        self._lock = threading.Lock()
        self._building: dict = {}  # memo key -> lock held while that key is being built
        self._toolchains: dict = {}  # values of _TOOLCHAIN_VARS -> Toolchain
        self._compiler_runs = 0

    @property
    def compiler_runs(self) -> int:
        """Libraries this cache compiled with the C compiler (cache and memo hits do not count)."""
        return self._compiler_runs

    def clear(self) -> None:
        """Forget the loaded engines (the on-disk cache is untouched)."""
        with self._lock:
            self._memo.clear()

    def toolchain(self, env=None) -> Toolchain:
        """:func:`toolchain`, resolved once per value of the variables it reads (and
        ``$PATH``): a memo hit must stay cheap, a changed variable takes effect at once."""
        env = os.environ if env is None else env
        vkey = tuple(env.get(k) for k in _TOOLCHAIN_VARS)
        with self._lock:
            tc = self._toolchains.get(vkey)
        if tc is None:
            tc = toolchain(env)
            if tc.compiler:  # none found: look again next time (it may have been installed)
                with self._lock:
                    self._toolchains[vkey] = tc
        return tc

    def compile(self, model: Model | dynamics.Structure, *, cache: Path | None = None) -> Engine:
        """:func:`compile_model` on this cache."""
        structure = model if isinstance(model, dynamics.Structure) else dynamics.structure(model)
        tc = self.toolchain()
        root = Path(cache) if cache is not None else cache_dir()
        mkey = (structure, tc, str(root))
        with self._lock:
            eng = self._memo.get(mkey)
            if eng is not None:
                self._memo.move_to_end(mkey)
                return eng
            building = self._building.setdefault(mkey, threading.Lock())
        with building:  # a second thread asking for this key waits for the first
            try:
                with self._lock:
                    eng = self._memo.get(mkey)
                if eng is None:
                    eng = self._build(structure, tc, root)
                    with self._lock:
                        self._memo[mkey] = eng
                        while len(self._memo) > self._size:
                            self._memo.popitem(last=False)
            finally:
                with self._lock:
                    self._building.pop(mkey, None)
        return eng

    def adopt(self, structure: dynamics.Structure, key: str, data: bytes, built_with: Toolchain, *,
              cache: Path | None = None) -> Engine:
        """:func:`adopt_library` on this cache."""
        root = Path(cache) if cache is not None else cache_dir()
        mkey = (structure, self.toolchain(), str(root))
        with self._lock:
            eng = self._memo.get(mkey)
        if eng is not None and eng.key == key:
            return eng
        root.mkdir(parents=True, exist_ok=True)
        lib_path = root / f"hf_{key}.so"
        with _key_lock(root / f"hf_{key}.lock"):
            if not (lib_path.exists() and lib_path.read_bytes() == data):
                fd, tmp = tempfile.mkstemp(dir=root, prefix=f".hf_{key}-", suffix=".so")
                try:
                    with os.fdopen(fd, "wb") as fh:
                        fh.write(data)
                    os.replace(tmp, lib_path)  # atomic, as a compiled library
                except BaseException:
                    with contextlib.suppress(OSError):
                        os.unlink(tmp)
                    raise
        eng = Engine(structure=structure, lib=_load(lib_path), path=lib_path, build_seconds=0.0,
                     compile_seconds=0.0, cached=True, toolchain=built_with, casadi=casadi_version(root))
        with self._lock:
            self._memo[mkey] = eng
            self._memo.move_to_end(mkey)
            while len(self._memo) > self._size:
                self._memo.popitem(last=False)
        return eng

    def _build(self, structure: dynamics.Structure, tc: Toolchain, root: Path) -> Engine:
        version = casadi_version(root)
        lib_path = _library_path(structure, tc, root, version)
        digest = lib_path.stem[len("hf_"):]
        build_s = 0.0
        t1 = time.perf_counter()
        cached = lib_path.exists()
        if not cached:
            try:
                root.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise SimulationError(f"cache directory {root}: cannot create it ({exc.strerror or exc}); point "
                                      "$HYBRIDFORM_CACHE at a directory you can write") from None
            with _key_lock(root / f"hf_{digest}.lock"):
                cached = lib_path.exists()  # another process may have built it while we waited
                if not cached:
                    with tempfile.TemporaryDirectory(dir=root, prefix="gen-") as tmp:
                        tmpd = Path(tmp)
                        t0 = time.perf_counter()
                        _generate(dynamics.build(structure), tmpd)  # from the structure alone
                        _write_stepper(tmpd)
                        build_s = time.perf_counter() - t0
                        _build_library(tmpd, lib_path, tc)
                    with self._lock:
                        self._compiler_runs += 1
        compile_s = time.perf_counter() - t1 - build_s
        lib = _load(lib_path)
        return Engine(structure=structure, lib=lib, path=lib_path, build_seconds=build_s,
                      compile_seconds=compile_s, cached=cached, toolchain=tc, casadi=version)


_DEFAULT = EngineCache()


def compile_model(model: Model, *, cache: Path | None = None) -> Engine:
    """Generate, compile (or reuse from the cache) and load the engine for the structure
    of ``model``. Run it with ``dynamics.parameters(model).values`` (:meth:`Engine.new`).

    ``cache`` is the directory of compiled libraries (default :func:`cache_dir`). The
    toolchain (:func:`toolchain`) is read from the environment on every call.

    Raises
    ------
    SimulationError
        When no C compiler is found or compilation fails (with gcc's message).
    """
    return _DEFAULT.compile(model, cache=cache)


def adopt_library(structure: dynamics.Structure, key: str, data: bytes, built_with: Toolchain, *,
                  cache: Path | None = None) -> Engine:
    """Load a library compiled by another process — a sweep's client shipping it to a worker
    that has no compiler and no shared cache — and make it this process's engine for
    ``structure``: the bytes are written atomically as ``hf_<key>.so`` into ``cache``
    (default :func:`cache_dir`) and loaded (the interface version is checked as for a
    compiled one); later :func:`compile_model` calls for that structure find it in the memo
    whatever this machine's toolchain. ``built_with`` is the toolchain that built it (the
    engine's provenance)."""
    return _DEFAULT.adopt(structure, key, data, built_with, cache=cache)


def compiler_runs() -> int:
    """How many libraries this process has compiled with the C compiler through
    :func:`compile_model` (cache and memo hits do not count)."""
    return _DEFAULT.compiler_runs


def clear_memo() -> None:
    """Forget the engines :func:`compile_model` has loaded (the on-disk cache is untouched)."""
    _DEFAULT.clear()


def _build_library(tmpd: Path, lib_path: Path, tc: Toolchain) -> None:
    """Compile the generated code and the stepper (both written into ``tmpd``) with ``tc``;
    move the library into place."""
    cc = tc.compiler
    if not cc:
        raise SimulationError("no C compiler found (gcc or cc); install gcc or set $CC")
    tmp_lib = tmpd / "lib.so"
    # one translation unit: stepper.c includes hf_gen.c, so the kernels inline into model.c
    cmds = [
        [cc, *tc.cflags, tc.opt_stepper, "-I", str(tmpd), "-c", str(tmpd / _STEPPER_UNIT), "-o",
         str(tmpd / "stepper.o")],
        [cc, "-shared", str(tmpd / "stepper.o"), "-o", str(tmp_lib), "-lm"],
    ]
    import subprocess  # only a build runs the compiler (a warm run never imports it)

    for cmd in cmds:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SimulationError(f"compiling the model failed ({' '.join(cmd[:3])} ...): "
                                  f"{proc.stderr.strip()[:2000]}")
    os.replace(tmp_lib, lib_path)  # atomic: concurrent runs never see a half-written library


def _load(lib_path: Path) -> ctypes.CDLL:
    """Load a compiled library and check that it was built for this interface
    (:data:`hybridform.simulation._abi.ABI_VERSION`, read when called)."""
    lib = ctypes.CDLL(str(lib_path))
    try:
        fn = lib.hf_abi_version
    except AttributeError:
        got = "an interface without a version"
    else:
        fn.restype, fn.argtypes = ctypes.c_int, []
        got = fn()
        if got == _abi.ABI_VERSION:
            _declare(lib)
            return lib
        got = f"interface version {got}"
    raise SimulationError(f"{lib_path}: the compiled library was built for {got}, this hybridform expects "
                          f"interface version {_abi.ABI_VERSION}; delete the file (or the cache directory, "
                          "$HYBRIDFORM_CACHE) and run again to rebuild it")


def _declare(lib: ctypes.CDLL) -> None:
    """The ``ctypes`` signatures of the exported functions, from the rows of
    :data:`hybridform.simulation._abi.FUNCTIONS` (the rows ``hf_abi.h`` declares to the C)."""
    for name, ret, params in _abi.FUNCTIONS:
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = _abi.ctypes_signature(ret, params)


def _library_path(structure: dynamics.Structure, tc: Toolchain, root: Path, casadi: str | None = None) -> Path:
    """Where the library of ``structure`` is cached. The key is fixed by the structure, the
    derivation's sources, the stepper's sources, the toolchain and CasADi: a cached library
    is found without deriving anything."""
    digest = hashlib.sha256("\0".join([repr(structure), _derivation_sources(), _stepper_sources(), tc.identity(),
                                       casadi if casadi is not None else casadi_version(root)]).encode()
                            ).hexdigest()[:24]
    return root / f"hf_{digest}.so"


def library_path(model: Model, *, cache: Path | None = None) -> Path:
    """The cached library :func:`compile_model` would load for ``model`` (it exists once
    compiled; callers use it to say "compiling ..." before a first run)."""
    root = Path(cache) if cache is not None else cache_dir()
    return _library_path(dynamics.structure(model), _DEFAULT.toolchain(), root)
