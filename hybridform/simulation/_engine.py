"""Compiled hybrid integrator: CasADi-generated C for the model, plus one C stepper.

Contract
--------
:func:`compile_model` generates C for the functions of :mod:`hybridform.simulation._dynamics`
(right-hand side, sampled sensors, costs, clearances, goal — *not* an unrolled
integrator, which exhausted gcc's memory here), compiles it together with
the hand-written stepper in ``csrc/`` (``stepper.c`` includes ``rk.c``: DOP853 and
Dormand–Prince 5(4); ``events.c``: event location and its contract; ``hybrid.c``: the
hybrid loop) into a shared library and loads it with ``ctypes``. The C interface —
option slots, status codes, readings — is defined once, in
:mod:`hybridform.simulation._abi`, and written as ``hf_abi.h`` next to the generated
code at build time; a loaded library must report that module's ``ABI_VERSION``
(``hf_abi_version()``) or it is refused.
The generated code depends only on the model's *structure*
(:func:`hybridform.simulation._dynamics.structure`); its numbers (gains, distances, obstacles, …) are
the run-time vector ``k`` (:func:`hybridform.simulation._dynamics.parameters`), handed to the library
per run by :meth:`Engine.new`. So a sweep over perturbed models compiles once.

Libraries are cached on disk under ``$HYBRIDFORM_CACHE`` (default
``~/.cache/hybridform``) by the SHA-256 of the generated source, the stepper sources, the
interface header and its version, the compiler (resolved path and first line of ``--version``), its flags and the CasADi
version — a structure hash, since no number of the model is in the source; a second run
of any model of that structure built with the same toolchain skips gcc. The toolchain
(:class:`Toolchain`: ``$CC``, ``$HF_EXTRA_CFLAGS``, ``$HF_OPT_GEN``, ``$HF_OPT_STEPPER``)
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
limit checks — runs in C; Python calls :meth:`Engine.run` once per chunk of simulated
time (for progress reports) and copies the output buffers out.

Only the simulator uses this module.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from hybridform.errors import SimulationError
from hybridform.model.spec import Model
from hybridform.simulation import _abi
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation._abi import EvalTarget, Option

__all__ = ["Engine", "EngineCache", "Toolchain", "toolchain", "compile_model", "cache_dir", "compiler_runs",
           "clear_memo"]

_CSRC = Path(__file__).with_name("csrc")
_STEPPER_UNIT = "stepper.c"  # the translation unit; it includes the other .c files of csrc/
# The generated model code is large (the sonar ring alone is ~8,500 SX nodes): -O1 keeps
# gcc at ~3 s; the hand-written stepper is small and hot, so it gets -O3 (measured:
# 14.1 → 13.1 ms per Fig. 5 run; -O2 on the generated code cost 3× the compile time).
_BASE_CFLAGS = ("-fPIC", "-fno-math-errno")
_DEFAULT_OPT_GEN = "-O1"
_DEFAULT_OPT_STEPPER = "-O3"
# what the toolchain is read from (PATH: where $CC is looked up)
_TOOLCHAIN_VARS = ("CC", "PATH", "HF_EXTRA_CFLAGS", "HF_OPT_GEN", "HF_OPT_STEPPER")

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
    opt_generated, opt_stepper : str
        Optimisation level of the generated model code (``$HF_OPT_GEN``, default ``-O1``)
        and of the hand-written stepper (``$HF_OPT_STEPPER``, default ``-O3``).
    """

    compiler: str
    version: str
    cflags: tuple[str, ...]
    opt_generated: str
    opt_stepper: str

    @property
    def flags(self) -> str:
        """All flags as one string, in the order they are keyed (cflags, generated, stepper)."""
        return " ".join((*self.cflags, self.opt_generated, self.opt_stepper))

    def identity(self) -> str:
        """What of the toolchain enters the library key."""
        return "\0".join((self.compiler, self.version, self.flags))


def _find_compiler(env) -> str:
    cc = shutil.which(env.get("CC", "gcc")) or shutil.which("cc")
    return os.path.realpath(cc) if cc else ""


def _version_line(cc: str) -> str:
    if not cc:
        return ""
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return ""
    lines = (proc.stdout or proc.stderr).splitlines()
    return lines[0].strip() if lines else ""


def toolchain(env=None) -> Toolchain:
    """The toolchain a library would be built with now, read from ``env`` (default
    ``os.environ``): ``$CC`` (default gcc, else cc), ``$HF_EXTRA_CFLAGS``, ``$HF_OPT_GEN``,
    ``$HF_OPT_STEPPER``. Runs ``compiler --version`` (:meth:`EngineCache.toolchain`
    remembers the answer)."""
    env = os.environ if env is None else env
    cc = _find_compiler(env)
    return _toolchain(env, cc, _version_line(cc))


def _toolchain(env, cc: str, version: str) -> Toolchain:
    return Toolchain(compiler=cc, version=version,
                     cflags=_BASE_CFLAGS + tuple(env.get("HF_EXTRA_CFLAGS", "").split()),
                     opt_generated=env.get("HF_OPT_GEN", _DEFAULT_OPT_GEN),
                     opt_stepper=env.get("HF_OPT_STEPPER", _DEFAULT_OPT_STEPPER))


def cache_dir() -> Path:
    """Where compiled libraries are kept (``$HYBRIDFORM_CACHE`` or ``~/.cache/hybridform``;
    a per-user directory under the system temp dir when the home is not writable)."""
    env = os.environ.get("HYBRIDFORM_CACHE")
    if env:
        return Path(env)
    home = Path.home() / ".cache" / "hybridform"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / f"hybridform-{os.getuid() if hasattr(os, 'getuid') else 'user'}"


@dataclass
class Engine:
    """A loaded library for one model *structure* (any model with equal
    :func:`~hybridform.simulation._dynamics.structure` runs on it, with its own :func:`parameters`)."""

    structure: Model
    funcs: dynamics.DynamicsFunctions
    lib: ctypes.CDLL
    path: Path
    build_seconds: float
    compile_seconds: float
    cached: bool
    toolchain: Toolchain

    @property
    def layout(self) -> dynamics.Layout:
        return self.funcs.layout

    @property
    def key(self) -> str:
        """The structure hash (the cache key of the library)."""
        return self.path.stem.removeprefix("hf_")

    @property
    def provenance(self) -> tuple[tuple[str, str], ...]:
        """How the library was built, as ``(name, value)`` pairs: compiler path and version,
        flags of the generated code and of the stepper, CasADi version, library key."""
        tc = self.toolchain
        return (("compiler", tc.compiler), ("compiler_version", tc.version),
                ("cflags_generated", " ".join((*tc.cflags, tc.opt_generated))),
                ("cflags_stepper", " ".join((*tc.cflags, tc.opt_stepper))),
                ("casadi_codegen", ca.__version__), ("library_key", self.key))

    def new(self, opts: dict[Option, float], params: np.ndarray) -> int:
        """A context with run options ``opts`` (a value for every :class:`~hybridform.simulation._abi.Option`)
        and run-time constants ``params`` (``dynamics.parameters(model).values`` of a model of this
        structure)."""
        params = np.ascontiguousarray(np.asarray(params, dtype=float))
        if params.shape != (self.funcs.n_params,):
            raise SimulationError(f"{params.size} run-time constants given, the library expects "
                                  f"{self.funcs.n_params}: the model's structure differs from the library's")
        missing = [o.name for o in Option if o not in opts]
        unknown = [k for k in opts if not isinstance(k, Option)]
        if missing or unknown:
            raise SimulationError(f"engine options: missing {missing}, not an Option {unknown!r}; "
                                  "give one value per hybridform.simulation._abi.Option")
        arr = np.array([float(opts[o]) for o in Option], dtype=float)  # slot = the member's value
        P = ctypes.POINTER(ctypes.c_double)
        ctx = self.lib.hf_new(arr.ctypes.data_as(P))
        if not ctx:
            raise SimulationError("could not allocate the integrator context (out of memory)")
        self.lib.hf_set_params(ctx, params.ctypes.data_as(P))
        return ctx

    def free(self, ctx) -> None:
        self.lib.hf_free(ctx)

    def eval(self, ctx, which: str, Z: np.ndarray) -> np.ndarray:
        """Evaluate a generated function row-wise in C (``costs``, ``clear``, ``sample``,
        ``rhs`` with the context's held parameters, ``goal``: an
        :class:`~hybridform.simulation._abi.EvalTarget` by its lower-case name) on states ``Z`` (rows, nz)."""
        code = EvalTarget[which.upper()]
        lay = self.layout
        width = {EvalTarget.COSTS: lay.m, EvalTarget.CLEAR: self.funcs.clear.size1_out(0),
                 EvalTarget.SAMPLE: lay.n_sample, EvalTarget.RHS: lay.nz, EvalTarget.GOAL: 1}[code]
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


def _generate(funcs: dynamics.DynamicsFunctions, outdir: Path) -> str:
    """Write ``hf_gen.c`` and ``hf_gen.h`` into ``outdir`` (by path: the working directory is
    not touched) and return their text."""
    cg = ca.CodeGenerator("hf_gen.c", {"with_header": True})
    for f in (funcs.rhs, funcs.sample, funcs.costs, funcs.clear, funcs.gdot, funcs.control):
        cg.add(f)
    if funcs.goal is not None:
        cg.add(funcs.goal)
    else:  # keep the C interface uniform
        ins = [ca.SX.sym(n, funcs.rhs.sparsity_in(i)) for i, n in enumerate(funcs.rhs.name_in())]
        cg.add(ca.Function("hf_goal", ins, [ca.SX(1.0)], funcs.rhs.name_in(), ["g"]))
    # the argument is a prefix of the file names (CasADi 3.8): a directory with a trailing
    # separator writes the same files the bare name writes into the working directory
    cg.generate(str(outdir) + os.sep)
    return (outdir / "hf_gen.c").read_text() + (outdir / "hf_gen.h").read_text()


def _write_stepper(outdir: Path) -> str:
    """Copy the stepper's sources (``csrc/*.c``, ``csrc/*.h``) into ``outdir`` and write the
    interface header ``hf_abi.h`` there; return what of them enters the library key (every
    file's name and text, and the interface version)."""
    parts = [f"abi {_abi.ABI_VERSION}"]
    for src in sorted((*_CSRC.glob("*.c"), *_CSRC.glob("*.h"))):
        text = src.read_text()
        (outdir / src.name).write_text(text)
        parts += [src.name, text]
    abi = _abi.header()
    (outdir / "hf_abi.h").write_text(abi)
    parts += ["hf_abi.h", abi]
    return "\0".join(parts)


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

    def compile(self, model: Model, *, cache: Path | None = None) -> Engine:
        """:func:`compile_model` on this cache."""
        structure = dynamics.structure(model)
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

    def _build(self, structure: Model, tc: Toolchain, root: Path) -> Engine:
        t0 = time.perf_counter()
        funcs = dynamics.build(structure)  # from the structure alone: no number can leak into the code
        build_s = time.perf_counter() - t0
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=root, prefix="gen-") as tmp:
            tmpd = Path(tmp)
            gen = _generate(funcs, tmpd)
            stepper = _write_stepper(tmpd)
            digest = hashlib.sha256("\0".join([gen, stepper, tc.identity(), ca.__version__]).encode()).hexdigest()[:24]
            lib_path = root / f"hf_{digest}.so"
            t1 = time.perf_counter()
            cached = lib_path.exists()
            if not cached:
                with _key_lock(root / f"hf_{digest}.lock"):
                    cached = lib_path.exists()  # another process may have built it while we waited
                    if not cached:
                        _build_library(tmpd, lib_path, tc)
                        with self._lock:
                            self._compiler_runs += 1
        compile_s = time.perf_counter() - t1
        lib = _load(lib_path)
        return Engine(structure=structure, funcs=funcs, lib=lib, path=lib_path, build_seconds=build_s,
                      compile_seconds=compile_s, cached=cached, toolchain=tc)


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
    cmds = [
        [cc, *tc.cflags, tc.opt_generated, "-c", str(tmpd / "hf_gen.c"), "-o", str(tmpd / "hf_gen.o")],
        [cc, *tc.cflags, tc.opt_stepper, "-I", str(tmpd), "-c", str(tmpd / _STEPPER_UNIT), "-o",
         str(tmpd / "stepper.o")],
        [cc, "-shared", str(tmpd / "hf_gen.o"), str(tmpd / "stepper.o"), "-o", str(tmp_lib), "-lm"],
    ]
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
    P = ctypes.POINTER
    d, i = ctypes.c_double, ctypes.c_int
    lib.hf_new.restype = ctypes.c_void_p
    lib.hf_new.argtypes = [P(d)]
    lib.hf_set_params.restype = i
    lib.hf_set_params.argtypes = [ctypes.c_void_p, P(d)]
    lib.hf_free.restype = None
    lib.hf_free.argtypes = [ctypes.c_void_p]
    lib.hf_init.restype = i
    lib.hf_init.argtypes = [ctypes.c_void_p, d, P(d), i, P(d)]
    lib.hf_run.restype = i
    lib.hf_run.argtypes = [ctypes.c_void_p, d, P(d), P(d), P(i), i, P(i), P(d), i, P(i)]
    lib.hf_get.restype = d
    lib.hf_get.argtypes = [ctypes.c_void_p, i]
    lib.hf_eval.restype = i
    lib.hf_eval.argtypes = [ctypes.c_void_p, i, P(d), i, P(d)]
    lib.hf_time_fn.restype = d
    lib.hf_time_fn.argtypes = [ctypes.c_void_p, i, ctypes.c_long]
    lib.hf_state.restype = None
    lib.hf_state.argtypes = [ctypes.c_void_p, P(d), P(d)]
