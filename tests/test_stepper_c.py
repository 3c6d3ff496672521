"""The C stepper on its own: its tableaux, its convergence order, its interface, and a
sanitized build of the whole loop.

* The DOP853 and Dormand–Prince 5(4) coefficients in ``csrc/rk.c`` equal scipy's to the
  last bit (reference: ``scipy.integrate._ivp.dop853_coefficients`` and
  ``scipy.integrate._ivp.rk.RK45``) and satisfy the order conditions.
* Convergence order on ``ż = A z`` against ``expm(A t) z0``, with fixed steps: ``rk.c``
  is compiled with a hand-written linear right-hand side into a small test library
  (the stepper's ``hf_rk_rhs`` hook), so the steps under test are the stepper's own.
* A library built for another interface version is refused; the version is in the key.
* A C driver built with ``-Wall -Wextra -Werror -fsanitize=address,undefined`` runs
  the whole stepper (``stepper.c``) on small models and must exit cleanly.
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate._ivp import dop853_coefficients as d853
from scipy.integrate._ivp.rk import RK45

import hybridform as hf
from hybridform.errors import SimulationError
from hybridform.simulation import _abi
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine
from hybridform.simulation._abi import Method, Option, Status

CSRC = Path(engine.__file__).with_name("csrc")
RK_C = (CSRC / "rk.c").read_text()
CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (gcc or cc)")


# --- the tableaux --------------------------------------------------------------------

def _c_array(name: str) -> np.ndarray:
    """The literals of ``static const double NAME[...] = {...};`` in rk.c, parsed with float()."""
    m = re.search(rf"static const double {name}((?:\[\d+\])+) = \{{(.*?)\}};", RK_C, re.S)
    assert m, f"{name} not found in rk.c"
    dims = [int(x) for x in re.findall(r"\d+", m.group(1))]
    vals = [float(x) for x in re.findall(r"-?\d+\.\d*(?:[eE][-+]?\d+)?", m.group(2))]
    return np.array(vals).reshape(dims)


def _c_fractions(function: str) -> dict[str, float]:
    """Named coefficients ``x = p / q`` of a C function in rk.c, as C folds them: the
    correctly rounded quotient of two exact doubles (IEEE division; Python's ``/`` is the same)."""
    body = RK_C[RK_C.index(function):]
    body = body[:body.index("\n}\n")]
    return {n: float(p) / float(q) for n, p, q in re.findall(r"\b(\w+) = (-?\d+\.\d*) / (\d+\.\d*)", body)}


def test_dop853_coefficients_equal_scipy_to_the_last_bit():
    # reference: scipy's coefficients; tolerance 0 — the C literals were printed with repr,
    # which round-trips, so float() of them must give the very doubles scipy holds
    n = d853.N_STAGES
    assert np.array_equal(_c_array("D8_A"), d853.A[:n, :n])
    assert np.array_equal(_c_array("D8_B"), d853.B)
    assert np.array_equal(_c_array("D8_E3"), d853.E3)
    assert np.array_equal(_c_array("D8_E5"), d853.E5)


def test_dopri5_coefficients_equal_scipy_to_the_last_bit():
    # reference: scipy's RK45 (A, B, E, and the last column of P, Hairer's dense-output
    # d_j); tolerance 0: both sides are the correctly rounded quotients of the same integers
    a = _c_fractions("static double dp_step")
    A = np.zeros((6, 5))
    for name, v in a.items():
        if name[0] == "a" and name[1] != "7":
            A[int(name[1]) - 1, int(name[2]) - 1] = v
    assert np.array_equal(A, RK45.A)
    B = np.array([a.get(f"a7{j}", 0.0) for j in range(1, 7)])
    assert np.array_equal(B, RK45.B)
    E = np.array([-a.get(f"e{j}", 0.0) for j in range(1, 8)])  # rk.c keeps e = -E
    assert np.array_equal(E, RK45.E)
    d = _c_fractions("static void rk_dense_prepare")
    D = np.array([d.get(f"d{j}", 0.0) for j in range(1, 8)])
    assert np.array_equal(D, RK45.P[:, 3])


@pytest.mark.parametrize("method", ["dop853", "dopri5"])
def test_order_conditions(method):
    """Row sums of A equal the nodes c; Σ b c^(k-1) = 1/k for k = 1..p (the quadrature
    conditions of order p; k = 1, 2 are Σb = 1 and Σb·c = 1/2).
    Tolerance 1e-15 relative to the sum of |terms|: every coefficient is a rational
    rounded to a double (relative error ≤ 2^-53 ≈ 1.1e-16), and fsum adds them exactly,
    so the residual is bounded by ≈1.1e-16 Σ|terms|; 1e-15 leaves a factor 9 and still
    catches any mistyped digit (DOP853's rows have entries up to 43, so an absolute 1e-15
    would be below their rounding)."""
    if method == "dop853":
        n = d853.N_STAGES
        A, B, C, p = _c_array("D8_A"), _c_array("D8_B"), d853.C[:n], 8
    else:
        a = _c_fractions("static double dp_step")
        A = np.zeros((6, 6))
        for name, v in a.items():
            if name[0] == "a" and name[1] != "7":
                A[int(name[1]) - 1, int(name[2]) - 1] = v
        B, C, p = np.array([a.get(f"a7{j}", 0.0) for j in range(1, 7)]), RK45.C, 5
    for i in range(len(C)):
        assert abs(math.fsum(A[i]) - C[i]) <= 1e-15 * max(1.0, math.fsum(abs(A[i]))), i
    for k in range(1, p + 1):
        terms = B * C ** (k - 1)
        assert abs(math.fsum(terms) - 1.0 / k) <= 1e-15 * max(1.0, math.fsum(abs(terms))), k


# --- convergence order, with the stepper's own steps -----------------------------------

_RK_DRIVER = r"""
#include <string.h>
#include "rk.c"

typedef struct { int n; const double *A; } linear;

/* zdot = A z (row-major A) */
static void hf_rk_rhs(void *user, const double *z, double *zdot) {
    const linear *L = (const linear *)user;
    int i, j;
    for (i = 0; i < L->n; i++) {
        double s = 0.0;
        for (j = 0; j < L->n; j++) s += L->A[i * L->n + j] * z[j];
        zdot[i] = s;
    }
}

/* nsteps fixed steps of size h from z0; the step ends to ends (nsteps x n), the dense
 * output at theta of every step to mid (nsteps x n); 0 on success */
int rk_fixed(int method, double h, int nsteps, int n, const double *A, const double *z0, double theta,
             double *ends, double *mid) {
    linear L = {n, A};
    hf_rk r;
    int s;
    memset(&r, 0, sizeof r);
    r.n = n; r.method = method; r.rtol = 1.0; r.atol = 1.0; r.user = &L;
    r.y = (double *)malloc(sizeof(double) * n);
    if (!r.y || rk_setup(&r) != 0) return -1;
    memcpy(r.y, z0, sizeof(double) * n);
    for (s = 0; s < nsteps; s++) {
        (void)rk_step(&r, h); /* the error norm is not used: fixed steps */
        rk_dense_prepare(&r, h);
        rk_dense(&r, theta, mid + (size_t)s * n);
        memcpy(r.y, r.y1, sizeof(double) * n);
        memcpy(r.k[0], r.k[r.klast], sizeof(double) * n);
        memcpy(ends + (size_t)s * n, r.y, sizeof(double) * n);
    }
    rk_release(&r);
    free(r.y);
    return 0;
}
"""


@pytest.fixture(scope="module")
def rk_lib(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler (gcc or cc)")
    d = tmp_path_factory.mktemp("rk")
    for name in ("rk.c", "rk.h"):
        shutil.copy(CSRC / name, d / name)
    (d / "hf_abi.h").write_text(_abi.header())
    (d / "rk_driver.c").write_text(_RK_DRIVER)
    # the library's flags for the stepper (-O3) plus warnings as errors
    cmd = [CC, "-O3", "-fPIC", "-fno-math-errno", "-Wall", "-Wextra", "-Werror", "-shared", "-I", str(d),
           str(d / "rk_driver.c"), "-o", str(d / "rk.so"), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lib = ctypes.CDLL(str(d / "rk.so"))
    P = ctypes.POINTER(ctypes.c_double)
    lib.rk_fixed.restype = ctypes.c_int
    lib.rk_fixed.argtypes = [ctypes.c_int, ctypes.c_double, ctypes.c_int, ctypes.c_int, P, P, ctypes.c_double, P, P]
    return lib


# a lightly damped oscillator driven by a decaying mode (eigenvalues -0.8 ± 16i, -4), over
# T = 1 (2.5 periods): fast enough that the finest DOP853 error (≈5e-12) stays two decades
# above the rounding floor of this system (≈4e-14, where the error stops decreasing)
_A = np.array([[0.0, 16.0, 0.0], [-16.0, -1.6, 4.0], [0.0, 0.0, -4.0]])
_Z0 = np.array([1.0, 0.0, 0.5])
_T = 1.0


def _errors(lib, method: Method, n_steps: int, theta: float = 0.5) -> tuple[float, float]:
    """Max-norm errors at t = T and of the dense output at theta of every step."""
    P = ctypes.POINTER(ctypes.c_double)
    A = np.ascontiguousarray(_A)
    ends, mid = np.empty((n_steps, 3)), np.empty((n_steps, 3))
    h = _T / n_steps
    rc = lib.rk_fixed(int(method), h, n_steps, 3, A.ctypes.data_as(P), _Z0.ctypes.data_as(P), theta,
                      ends.ctypes.data_as(P), mid.ctypes.data_as(P))
    assert rc == 0
    exact = lambda t: scipy.linalg.expm(_A * t) @ _Z0  # noqa: E731
    end_err = np.max(np.abs(ends[-1] - exact(_T)))
    mid_err = max(np.max(np.abs(mid[s] - exact((s + theta) * h))) for s in range(n_steps))
    return float(end_err), float(mid_err)


def _slope(hs, errs) -> float:
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0])


@pytest.mark.parametrize(("method", "order", "n0"), [(Method.DOP853, 8, 4), (Method.DOPRI5, 5, 16)])
def test_convergence_order_with_fixed_steps(rk_lib, method, order, n0):
    """Reference: expm(A t) z0. Fixed steps h0 / 2^k, k = 0..4 (halved four times); the
    least-squares slope of log(error) against log(h) is the order: 8 ± 0.5 for DOP853,
    5 ± 0.5 for DOPRI5 (±0.5: the pre-asymptotic coarsest step, h|λ| = 4, shifts the fit
    by a few tenths; measured 8.16 and 5.08). The step counts keep the finest error
    (≈5e-12 for DOP853, ≈2e-9 for DOPRI5) far above the rounding floor (≈4e-14).
    Dense output (at θ = 0.5 of every step): DOPRI5's continuous extension has order 4,
    DOP853's cubic Hermite interpolant local error O(h^4): slope ≥ 4 − 0.5 for both
    (measured 3.83 for DOP853, 5.10 for DOPRI5)."""
    ns = [n0 * 2**k for k in range(5)]
    hs = [_T / n for n in ns]
    errs = [_errors(rk_lib, method, n) for n in ns]
    end, mid = [e[0] for e in errs], [e[1] for e in errs]
    assert min(end) > 1e-12, end  # above the rounding floor: the slope measures truncation
    assert abs(_slope(hs, end) - order) <= 0.5, (end, _slope(hs, end))
    assert _slope(hs, mid) >= 3.5, (mid, _slope(hs, mid))


# --- the interface version -----------------------------------------------------------

_THREE = """
name = "three"
[team]
robots = 3
dynamics = "single_integrator"
radius = 0.1
initial = [[0.0, 0.0], [1.6, 0.1], [0.3, 1.5]]
[formations.unit]
distances = [[1, 2, 1.0], [1, 3, 1.0], [2, 3, 1.0]]
gain = 0.5
cost_offset = 0.2
[formations.larger]
distances = [[1, 2, 1.02], [1, 3, 1.02], [2, 3, 1.02]]
gain = 0.5
cost_scale = 10.0
[[obstacles]]
center = [8.0, 8.0]
radius = 0.3
[simulation]
t_final = 2.0
"""

# a robot drives into an obstacle on its way to the goal (tests/test_simulate.py's
# closed-form collision case): exercises the clearance and goal events
_COLLIDE = """
name = "collide"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.1
initial = [[0.0, 0.0], [0.0, 5.0]]
[formations.f]
distances = [[1, 2, 5.0]]
gain = 1e-15
[goal]
position = [3.0, 0.0]
stop_radius = 0.5
smoothing = 0.05
[[obstacles]]
center = [1.0, 0.0]
radius = 0.3
[simulation]
t_final = 10.0
"""


def test_header_names_every_member():
    text = _abi.header()
    assert f"#define HF_ABI_VERSION {_abi.ABI_VERSION}" in text
    for cls in _abi.ENUMS:
        for m in cls:
            assert f"#define {_abi.c_name(m)} {int(m)}\n" in text
    # the option vector is indexed by the members' values: they must be 0..n-1
    assert [int(o) for o in Option] == list(range(len(Option)))
    assert f"#define HF_N_OPT {len(Option)}\n" in text
    assert "continuous_sonar".upper() not in Option.__members__  # never read by the C


@needs_cc
def test_library_of_another_interface_version_is_refused(tmp_path, monkeypatch):
    model = hf.loads(_THREE)
    cache = engine.EngineCache()
    eng = cache.compile(model, cache=tmp_path)
    assert eng.lib.hf_abi_version() == _abi.ABI_VERSION
    monkeypatch.setattr(_abi, "ABI_VERSION", _abi.ABI_VERSION + 1)
    with pytest.raises(SimulationError, match=r"built for interface version \d+, this hybridform expects "
                                              r"interface version \d+; delete the file"):
        engine._load(eng.path)
    # the version is part of the key: the same structure under the new version is a new
    # library, built (not the old one loaded and refused)
    other = engine.EngineCache().compile(model, cache=tmp_path)
    assert other.path != eng.path and not other.cached
    assert other.lib.hf_abi_version() == _abi.ABI_VERSION


# --- a sanitized build of the whole loop ---------------------------------------------

_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hf_abi.h" /* the exported functions' prototypes: the rows the engine declares to ctypes */

/* small buffers on purpose: the loop must return HF_STATUS_BUFFER and resume */
#define CAP 24
#define EVCAP 3

int main(void) {
    double o[HF_N_OPT];
    static const double k[] = {PARAMS};
    static const double z0[] = {Z0};
    int nz, np, M;
    double *held, *G, *oz, ot[CAP], ev[EVCAP * HF_N_EVCOL], *zs, *ps;
    int om[CAP], on = 0, evn = 0, mode = 0, j, status, rows = 0, chunk;
    hf_ctx *c;
    if (hf_abi_version() != HF_ABI_VERSION) return 3;
OPTIONS
    c = hf_new(o, k, (int)(sizeof(k) / sizeof(k[0])));
    if (!c) return 2;
    nz = (int)hf_get(c, HF_GET_NZ); np = (int)hf_get(c, HF_GET_NP); M = (int)hf_get(c, HF_GET_NM);
    held = calloc((size_t)(np - M), sizeof(double)); G = calloc((size_t)M, sizeof(double));
    oz = calloc((size_t)CAP * nz, sizeof(double));
    zs = calloc((size_t)nz, sizeof(double)); ps = calloc((size_t)np, sizeof(double));
    if (!held || !G || !oz || !zs || !ps) return 2;
    hf_eval(c, HF_EVAL_SAMPLE, z0, 1, held);
    hf_eval(c, HF_EVAL_COSTS, z0, 1, G);
    for (j = 1; j < M; j++) if (G[j] < G[mode]) mode = j;
    hf_init(c, 0.0, z0, mode, held);
    status = HF_STATUS_RUNNING;
    for (chunk = 1; chunk <= 4 && (status == HF_STATUS_RUNNING || status == HF_STATUS_BUFFER); chunk++) {
        double t_stop = o[HF_OPT_T_FINAL] * chunk / 4;
        do {
            status = hf_run(c, t_stop, ot, oz, om, CAP, &on, ev, EVCAP, &evn);
            rows += on;
            for (j = 0; j < evn; j++)
                printf("event %.17g %d %d\n", ev[j * HF_N_EVCOL + HF_EVCOL_T], (int)ev[j * HF_N_EVCOL + HF_EVCOL_SOURCE],
                       (int)ev[j * HF_N_EVCOL + HF_EVCOL_TARGET]);
        } while (status == HF_STATUS_BUFFER);
    }
    {   /* the same run twice through hf_batch, and a third parameter set that cannot start */
        int nk = (int)(sizeof(k) / sizeof(k[0])), r, failed;
        double *K3 = calloc((size_t)3 * nk, sizeof(double)), *Z3 = calloc((size_t)3 * nz, sizeof(double));
        double bout[3 * HF_N_BCOL], bsw[3 * 2 * HF_N_SWCOL];
        if (!K3 || !Z3) return 2;
        for (r = 0; r < 3; r++) { memcpy(K3 + r * nk, k, sizeof k); memcpy(Z3 + r * nz, z0, sizeof(double) * nz); }
        K3[2 * nk + HF_K_D] = 7.0; /* no such state dimension */
        failed = hf_batch(o, K3, nk, 3, Z3, nz, bout, 2, bsw);
        printf("batch %d %.0f %.0f %.0f %.0f %.0f\n", failed, bout[HF_BCOL_STATUS], bout[HF_BCOL_STEPS],
               bout[HF_N_BCOL + HF_BCOL_STATUS], bout[HF_N_BCOL + HF_BCOL_STEPS], bout[2 * HF_N_BCOL + HF_BCOL_STATUS]);
        free(K3); free(Z3);
    }
    hf_state(c, zs, ps);
    printf("status %d rows %d steps %.0f t %.17g\n", status, rows, hf_get(c, HF_GET_STEPS), hf_get(c, HF_GET_T));
    hf_free(c);
    free(held); free(G); free(oz); free(zs); free(ps);
    return 0;
}
"""

_SANITIZE = ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


def _c_list(values) -> str:
    return ", ".join(repr(float(v)) for v in values)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize(("text", "method"), [(_THREE, "dop853"), (_COLLIDE, "dopri5")])
def test_sanitized_driver_runs_the_stepper(tmp_path, text, method):
    """The stepper's one unit (rk.c, model.c, events.c, apply.c, hybrid.c, context.c,
    batch.c) under AddressSanitizer and UBSan, with the stepper's warnings as errors (the
    CasADi-generated hf_gen.c it includes is exempt from the warnings stepper.c lists:
    generated code is not ours to fix). The run (and a batch of it) must exit 0 with no
    sanitizer report, and reproduce the library's switch times and termination to 1e-9 s
    (same arithmetic; the tolerance only allows for the different optimisation level)."""
    model = hf.loads(text)
    st = dynamics.structure(model)
    engine._generate(dynamics.build(st), tmp_path)
    engine._write_stepper(tmp_path)
    ref = hf.simulate(model, method=method)
    # what simulate() passes (the step is not capped: HMAX is infinite there, 1e300 here
    # because C has no literal inf)
    opts = engine.run_options(model, method=Method[method.upper()])
    opts[Option.HMAX] = 1e300
    z0 = np.array(model.team.initial, dtype=float)[:, :st.d].ravel()
    src = (_DRIVER.replace("PARAMS", _c_list(dynamics.parameters(model).values) or "0.0")
           .replace("Z0", _c_list(z0))
           .replace("OPTIONS", "\n".join(f"    o[{_abi.c_name(k)}] = {float(v)!r};" for k, v in opts.items())))
    (tmp_path / "driver.c").write_text(src)
    strict = ["-Wall", "-Wextra", "-Werror"]
    cmds = [
        [CC, *_SANITIZE, *strict, "-I", ".", "-c", "stepper.c", "-o", "stepper.o"],
        [CC, *_SANITIZE, *strict, "-I", ".", "-c", "driver.c", "-o", "driver.o"],
        [CC, *_SANITIZE, "stepper.o", "driver.o", "-o", "driver", "-lm"],
    ]
    for cmd in cmds:
        proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
        assert proc.returncode == 0, (cmd, proc.stderr)
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    proc = subprocess.run(["./driver"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Sanitizer" not in proc.stderr and "runtime error" not in proc.stderr, proc.stderr
    lines = proc.stdout.splitlines()
    events = [line.split() for line in lines if line.startswith("event ")]
    status = int(lines[-1].split()[1])
    # hf_batch on the same parameter set twice gives the run's status and steps; the third
    # (a state dimension the kernels do not have) fails on its own row
    failed, st0, steps0, st1, steps1, st2 = (int(v) for v in next(x for x in lines if x.startswith("batch ")).split()[1:])
    assert (failed, st0, st1, st2) == (1, status, status, int(Status.FAIL))
    assert steps0 == steps1 == int(lines[-1].split()[5])
    switches = [(float(t), int(a), int(b)) for _, t, a, b in events if int(a) >= 0]
    assert [(a, b) for _, a, b in switches] == [(e.source_index, e.target_index) for e in ref.events]
    for (t, _, _), e in zip(switches, ref.events):
        assert abs(t - e.t) <= 1e-9
    expected = {"final_time": Status.FINAL, "collision": Status.COLLISION, "goal_reached": Status.GOAL,
                "converged": Status.CONVERGED}
    assert status == expected[ref.termination.key]
    if ref.termination.key == "collision":
        assert abs(float(events[-1][1]) - ref.t[-1]) <= 1e-9


# --- white-box: a sliding exit that lands on a sampling instant ----------------------------

# The sliding model of tests/test_event_semantics.py (_slide) with a sensing range beyond
# every distance, sampled at 20 Hz: the held block is the range mask (all ones at every
# state), so a sample that is taken shows in the held vector.
_SLIDE_SENSED = """
name = "slide-sensed"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[-0.6123724356957945, 0.0], [0.6123724356957945, 0.0]]
[formations.a]
distances = [[1, 2, 2.0]]
gain = 0.001
cost_offset = -12.0
[formations.b]
distances = [[1, 2, 1.4142135623730951]]
gain = 0.1
[goal]
position = [0.0, 10.0]
stop_radius = 0.05
smoothing = 0.05
[sensing]
range = 100.0
[switching]
sliding = "filippov"
[simulation]
t_final = 12.0
"""

# Includes the stepper's translation unit, so it reaches the loop's state: it puts the
# context on a sliding surface with a stale held block (mask 0 instead of the sample's 1),
# then makes the next hf_run pass handle a sliding exit that landed on a sampling instant.
_LANDING_DRIVER = r"""
#include <stdio.h>
#include "stepper.c"

int main(void) {
    double o[HF_N_OPT];
    static const double k[] = {PARAMS};
    static const double z0[] = {Z0};
    double held[64] = {0}, ot[64], oz[64 * 8], ev[8 * HF_N_EVCOL], s[64];
    int om[64], on = 0, evn = 0, i, bad = 0;
    hf_ctx *c;
OPTIONS
    c = hf_new(o, k, (int)(sizeof(k) / sizeof(k[0])));
    if (!c || c->np - c->pm > 64 || c->ns < 1) return 2;
    hf_init(c, 0.0, z0, 0, held);
    for (i = 0; i < c->ns; i++) c->p[c->pm + i] = 0.0; /* stale: the sample is all ones */
    c->sl.sj = c->mode; c->sl.sk = 1 - c->mode; /* on the surface between the two formations */
    slide_hold(c);
    c->sl.on = 1;
    f_events(c, c->z, c->eprev);
    c->pend.ev = c->sl.sk; c->pend.sample = 1; /* the exit into sk landed on a sampling instant */
    hf_run(c, c->t, ot, oz, om, 64, &on, ev, 8, &evn);
    m_sample(c, c->z, s);
    for (i = 0; i < c->ns; i++) {
        printf("held %d %.17g sample %.17g\n", i, c->p[c->pm + i], s[i]);
        if (c->p[c->pm + i] != s[i]) bad = 1;
    }
    printf("samples %ld sliding %d mode %d\n", c->st.nsamples, c->sl.on, c->mode);
    hf_free(c);
    return bad;
}
"""


def _driver_opts(model) -> dict:
    """What simulate() passes for ``model`` (C has no literal inf: an uncapped step is 1e300)."""
    opts = engine.run_options(model)
    opts[Option.HMAX] = min(opts[Option.HMAX], 1e300)
    return opts


@needs_cc
def test_sliding_exit_on_a_sampling_instant_keeps_the_sample(tmp_path):
    """When an event that ends a sliding interval lands exactly on a sampling instant, the
    sample taken there must reach the held vector after the exit. Both sliding flows keep
    their own held vectors; the sample has to be copied into them (slide_hold), or the
    next evaluation of the sliding rates puts the old held vector back and the sample is
    lost until the next sampling instant. Reference: the sample at the landing state
    (m_sample, the range mask: all ones). Tolerance 0: the held vector is a copy."""
    model = hf.loads(_SLIDE_SENSED)
    st = dynamics.structure(model)
    engine._generate(dynamics.build(st), tmp_path)
    engine._write_stepper(tmp_path)
    z0 = np.array(model.team.initial, dtype=float)[:, :st.d].ravel()
    opts = _driver_opts(model)
    src = (_LANDING_DRIVER.replace("PARAMS", _c_list(dynamics.parameters(model).values))
           .replace("Z0", _c_list(z0))
           .replace("OPTIONS", "\n".join(f"    o[{_abi.c_name(k)}] = {float(v)!r};" for k, v in opts.items())))
    (tmp_path / "landing.c").write_text(src)
    proc = subprocess.run([CC, "-O1", "-I", ".", "landing.c", "-o", "landing", "-lm"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run(["./landing"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert "samples 2 sliding 0" in proc.stdout, proc.stdout  # hf_init's sample and the landing's
    assert proc.returncode == 0, proc.stdout


def _one_run(eng, ctx, model, opts):
    """hf_init at the model's start, then the simulator's loop (_run): rows, events, counters."""
    from hybridform.simulation import _simulator
    from hybridform.simulation._abi import Counter

    lay = dynamics.param_layout(model)
    z0 = np.ascontiguousarray(np.array(model.team.initial, dtype=float)[:, :lay.d].ravel())
    held = np.ascontiguousarray(np.concatenate([eng.eval(ctx, "sample", z0)[0], np.zeros(2 * lay.n)]))
    P = ctypes.POINTER(ctypes.c_double)
    eng.lib.hf_init(ctx, 0.0, z0.ctypes.data_as(P), 0, held.ctypes.data_as(P))
    status, t, z, m, ev, _ = _simulator._run(eng.lib, ctx, lay, opts[Option.T_FINAL], 3, None)
    counters = {c.name: eng.lib.hf_get(ctx, c) for c in Counter}
    return status, t, z, m, ev, counters


@needs_cc
@pytest.mark.parametrize("path", ["models/fig5_line_triangle.toml", "models/fig5_decentralised.toml"])
def test_a_context_runs_again_as_a_fresh_one(path):
    """hf_init starts a run as on a new context: the second run on one context (after a
    first that ended with a termination) gives the rows, events, status and every counter
    of a run on a fresh context, bitwise (same arithmetic from the same state; reference:
    the fresh context's run). Premise: the first run ended (goal reached) and switched."""
    model = hf.load(Path(__file__).parents[1] / path)
    eng = engine.compile_model(model)
    opts = _driver_opts(model)
    params = dynamics.parameters(model).values
    fresh = eng.new(opts, params)
    try:
        ref = _one_run(eng, fresh, model, opts)
    finally:
        eng.free(fresh)
    assert ref[0] == Status.GOAL and len(ref[4]) >= 2
    ctx = eng.new(opts, params)
    try:
        runs = [_one_run(eng, ctx, model, opts) for _ in range(2)]
    finally:
        eng.free(ctx)
    for got in runs:
        assert got[0] == ref[0]
        for a, b in zip(got[1:5], ref[1:5], strict=True):
            np.testing.assert_array_equal(a, b)
        assert got[5] == ref[5]


# --- one source for the interface, and a loop one can read ----------------------------------

@needs_cc
def test_a_prototype_that_differs_from_the_interface_table_does_not_compile(tmp_path, monkeypatch):
    """hf_abi.h declares every exported function from _abi.FUNCTIONS (the rows the engine
    declares to ctypes), so a C definition and the table cannot disagree: the stepper
    compiles with the table as it is, and with one row changed (hf_get returning int, as a
    stale ctypes declaration would have it) gcc refuses the definition."""
    model = hf.loads(_THREE)
    engine._generate(dynamics.build(dynamics.structure(model)), tmp_path)
    engine._write_stepper(tmp_path)
    cmd = [CC, "-fsyntax-only", "-I", ".", "stepper.c"]
    ok = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    rows = tuple(("hf_get", "int", p) if n == "hf_get" else (n, r, p) for n, r, p in _abi.FUNCTIONS)
    monkeypatch.setattr(_abi, "FUNCTIONS", rows)
    (tmp_path / "hf_abi.h").write_text(_abi.header())
    bad = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode != 0 and "conflicting types for" in bad.stderr and "hf_get" in bad.stderr, bad.stderr


def test_every_exported_function_is_declared_from_the_table():
    """The library's exports are the table's rows and nothing else: every non-static
    function defined in csrc/ has a row (and a row names a function csrc/ defines)."""
    src = "\n".join(p.read_text() for p in sorted(CSRC.glob("*.c")))
    defined = set(re.findall(r"^(?!static)[A-Za-z_][\w \*]*?\b(hf_\w+)\(", src, re.M))
    assert defined == {name for name, _, _ in _abi.FUNCTIONS}


def test_k_layout_is_the_one_table():
    """The arrays of k lie where the interface's table puts them (k_layout, the C's
    hf_k_layout), one after the other, and parameters() fills each with its length."""
    model = hf.load(Path(__file__).parents[1] / "models" / "fig5_line_triangle.toml")
    par = dynamics.parameters(model)
    lay = _abi.k_layout(par.values[:_abi.KSlot.HEADER])
    assert [name for name, _, _ in _abi.K_ARRAYS] == list(lay)
    stops = [int(_abi.KSlot.HEADER)] + [s.stop for s in lay.values()]
    assert [s.start for s in lay.values()] == stops[:-1] and stops[-1] == len(par)
    E = sum(len(f.pairs) for f in model.formations)
    assert lay["ei"].stop - lay["ei"].start == E and lay["obst"].stop - lay["obst"].start == 3 * len(model.obstacles)


def test_no_function_of_the_stepper_is_above_complexity_20():
    """The stepper stays readable: lizard's cyclomatic complexity of every C function in
    csrc/ is at most 20 (hf_run was 92, m_open 58, hf_new 51 before the loop was cut into
    named phases)."""
    import lizard  # the test extra (pyproject.toml)

    worst = []
    for path in sorted(CSRC.glob("*.c")):
        info = lizard.analyze_file(str(path))
        worst += [(f.cyclomatic_complexity, f"{path.name}:{f.name}") for f in info.function_list]
    assert len(worst) > 50  # premise: lizard parsed the functions
    assert max(worst)[0] <= 20, sorted(worst)[-5:]
