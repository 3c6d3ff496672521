"""Compiled hybrid integrator: CasADi-generated C for the model, plus one C stepper.

Contract
--------
:func:`compile_model` generates C for the functions of :mod:`hybridform.dynamics`
(right-hand side, sampled sensors, costs, clearances, goal — *not* an unrolled
integrator, which exhausted gcc's memory here, DESIGN.md §4), compiles it together with
the hand-written stepper ``_stepper.c`` (DOP853 or Dormand–Prince 5(4), event
location; see that file's header) into a shared library and loads it with ``ctypes``.
Libraries are cached on disk under ``$HYBRIDFORM_CACHE`` (default
``~/.cache/hybridform``) by the SHA-256 of the generated source, the stepper source, the
compiler flags and the CasADi version; a second run of the same model skips gcc. Within
a process, :func:`compile_model` also memoises by the model's value (the last 32 models).

The whole hybrid loop — steps, sampling instants, event search, switching, chatter and
limit checks — runs in C; Python calls :meth:`Engine.run` once per chunk of simulated
time (for progress reports) and copies the output buffers out.

Only the simulator uses this module.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from . import dynamics
from .errors import SimulationError
from .spec import Model

__all__ = ["Engine", "compile_model", "cache_dir", "STATUS"]

_STEPPER = Path(__file__).with_name("_stepper.c")
# The generated model code is large (the sonar ring alone is ~8,500 SX nodes): -O1 keeps
# gcc at ~3 s; the hand-written stepper is small and hot, so it gets -O3 (measured:
# 14.1 → 13.1 ms per Fig. 5 run; -O2 on the generated code cost 3× the compile time).
_CFLAGS = ("-fPIC", "-fno-math-errno") + tuple(os.environ.get("HF_EXTRA_CFLAGS", "").split())
_OPT_GEN = os.environ.get("HF_OPT_GEN", "-O1")
_OPT_STEPPER = os.environ.get("HF_OPT_STEPPER", "-O3")

# option slots, in the order of the enum in _stepper.c
_OPTS = ("rtol", "atol", "h0", "hmax", "t_final", "sample_dt", "out_dt", "hysteresis", "min_dwell",
         "chatter_window", "chatter_count", "max_steps", "max_events", "nsub", "hold", "continuous_sonar",
         "has_goal", "sampled_control", "method")

STATUS = {0: "running", 1: "final", 2: "goal", 3: "chatter", 4: "collision", 5: "fail", 6: "limit", 100: "buffer"}

_MEMO_SIZE = 32  # engines kept per process (a sweep over many models must not grow without bound)
_memo: OrderedDict = OrderedDict()
_memo_lock = threading.Lock()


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
    """A loaded library for one model."""

    model: Model
    funcs: dynamics.DynamicsFunctions
    lib: ctypes.CDLL
    path: Path
    build_seconds: float
    compile_seconds: float
    cached: bool

    @property
    def layout(self) -> dynamics.Layout:
        return self.funcs.layout

    def new(self, opts: dict) -> int:
        arr = np.array([float(opts[k]) for k in _OPTS], dtype=float)
        ctx = self.lib.hf_new(arr.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))
        if not ctx:
            raise SimulationError("could not allocate the integrator context (out of memory)")
        return ctx

    def free(self, ctx) -> None:
        self.lib.hf_free(ctx)

    def eval(self, ctx, which: str, Z: np.ndarray) -> np.ndarray:
        """Evaluate a generated function row-wise in C (``costs``, ``clear``, ``sample``,
        ``rhs`` with the context's held parameters, ``goal``) on states ``Z`` (rows, nz)."""
        code = {"costs": 0, "clear": 1, "sample": 2, "rhs": 3, "goal": 4}[which]
        lay = self.layout
        width = {0: lay.m, 1: self.funcs.clear.size1_out(0), 2: lay.n_sample, 3: lay.nz, 4: 1}[code]
        Z = np.ascontiguousarray(np.atleast_2d(np.asarray(Z, dtype=float)))
        out = np.empty((Z.shape[0], width))
        P = ctypes.POINTER(ctypes.c_double)
        if Z.shape[0]:
            self.lib.hf_eval(ctx, code, Z.ctypes.data_as(P), Z.shape[0], out.ctypes.data_as(P))
        return out


def _model_key(model: Model):
    # Everything that shapes the generated code. Initial states, t_final, switching
    # options and tolerances are run-time inputs and deliberately left out.
    return (replace(model, source=None, simulation=None, switching=None,
                    team=replace(model.team, initial=())))


def _generate(funcs: dynamics.DynamicsFunctions, outdir: Path) -> str:
    cg = ca.CodeGenerator("hf_gen.c", {"with_header": True})
    for f in (funcs.rhs, funcs.sample, funcs.costs, funcs.clear, funcs.gdot, funcs.control):
        cg.add(f)
    if funcs.goal is not None:
        cg.add(funcs.goal)
    else:  # keep the C interface uniform
        z = ca.SX.sym("z", funcs.layout.nz)
        cg.add(ca.Function("hf_goal", [z], [ca.SX(1.0)], ["z"], ["g"]))
    cwd = os.getcwd()
    try:
        os.chdir(outdir)
        cg.generate()
    finally:
        os.chdir(cwd)
    return (outdir / "hf_gen.c").read_text() + (outdir / "hf_gen.h").read_text()


def compile_model(model: Model, *, cache: Path | None = None) -> Engine:
    """Generate, compile (or reuse from the cache) and load the engine for ``model``.

    Raises
    ------
    SimulationError
        When no C compiler is found or compilation fails (with gcc's message).
    """
    key = _model_key(model)
    with _memo_lock:
        eng = _memo.get(key)
        if eng is not None:
            _memo.move_to_end(key)
    if eng is not None:
        return eng
    t0 = time.perf_counter()
    funcs = dynamics.build(model)
    build_s = time.perf_counter() - t0
    root = Path(cache) if cache is not None else cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    stepper = _STEPPER.read_text()
    with tempfile.TemporaryDirectory(dir=root, prefix="gen-") as tmp:
        tmpd = Path(tmp)
        gen = _generate(funcs, tmpd)
        flags = " ".join((*_CFLAGS, _OPT_GEN, _OPT_STEPPER))
        digest = hashlib.sha256("\0".join([gen, stepper, flags, ca.__version__]).encode()).hexdigest()[:24]
        lib_path = root / f"hf_{digest}.so"
        cached = lib_path.exists()
        t1 = time.perf_counter()
        if not cached:
            cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
            if cc is None:
                raise SimulationError("no C compiler found (gcc or cc); install gcc or set $CC")
            shutil.copy(_STEPPER, tmpd / "_stepper.c")
            tmp_lib = tmpd / "lib.so"
            cmds = [
                [cc, *_CFLAGS, _OPT_GEN, "-c", str(tmpd / "hf_gen.c"), "-o", str(tmpd / "hf_gen.o")],
                [cc, *_CFLAGS, _OPT_STEPPER, "-I", str(tmpd), "-c", str(tmpd / "_stepper.c"), "-o",
                 str(tmpd / "_stepper.o")],
                [cc, "-shared", str(tmpd / "hf_gen.o"), str(tmpd / "_stepper.o"), "-o", str(tmp_lib), "-lm"],
            ]
            for cmd in cmds:
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    raise SimulationError(f"compiling the model failed ({' '.join(cmd[:3])} ...): "
                                          f"{proc.stderr.strip()[:2000]}")
            os.replace(tmp_lib, lib_path)  # atomic: concurrent runs never see a half-written library
    compile_s = time.perf_counter() - t1
    lib = ctypes.CDLL(str(lib_path))
    _declare(lib)
    eng = Engine(model=model, funcs=funcs, lib=lib, path=lib_path, build_seconds=build_s,
                 compile_seconds=compile_s, cached=cached)
    with _memo_lock:
        _memo[key] = eng
        while len(_memo) > _MEMO_SIZE:
            _memo.popitem(last=False)
    return eng


def _declare(lib: ctypes.CDLL) -> None:
    P = ctypes.POINTER
    d, i = ctypes.c_double, ctypes.c_int
    lib.hf_new.restype = ctypes.c_void_p
    lib.hf_new.argtypes = [P(d)]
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
