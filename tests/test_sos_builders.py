"""The exact band proof's SOS program, built by the certifier's one builder (cvxpy,
:func:`_exact_sos._program` → :func:`_programs.solve_identity`), gives the optimum of an
independent implementation — the direct conic builder it replaced, kept in
``analysis/bench_sos_builders.py`` as the benchmark's baseline (it writes the svec scaling,
column order and constraint rows by hand; the two share only the polynomial data of
:func:`edge_problem`) — and its Gram matrices pass the exact check below the optimum and
none pass above it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from hybridform.certification import _exact_sos
from hybridform.certification.solvers import _programs
from hybridform.certification.solvers._interval import Neighbour

ROOT = Path(__file__).resolve().parents[1]

# chain edge 1-2 with robot 3 on robot 2 (the chain model's gains, delta 1.5, band 0.1);
# triangle edge with one common neighbour (gains 1, delta 1.6, band 0.1)
CASES = {
    "chain": dict(S=(1.0, 0.1), tau=1.0, dist=1.0, neighbours=[Neighbour(gj=0.1, tj=1.0, dj=1.0)], delta=1.5, band=0.1),
    "triangle": dict(S=(1.0, 1.0), tau=1.0, dist=1.0,
                     neighbours=[Neighbour(gi=1.0, ti=1.0, di=1.0, gj=1.0, tj=1.0, dj=1.0)], delta=1.6, band=0.1),
}


def _baseline():
    spec = importlib.util.spec_from_file_location("bench_sos_builders", ROOT / "analysis" / "bench_sos_builders.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _problem(c, margin):
    return _exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"], c["band"], margin)


@pytest.mark.parametrize("name", sorted(CASES))
def test_single_builder_matches_the_direct_program(name):
    c = CASES[name]
    p0 = _problem(c, None)
    direct = _baseline().direct_max_t(p0)
    via = _exact_sos.max_t(p0)
    assert direct is not None and via is not None
    # both are Clarabel at its default 1e-8 tolerances on the same program: agree to 1e-6 relative
    assert abs(direct - via) <= 1e-6 * max(abs(direct), 1.0), (direct, via)
    unit = _exact_sos.to_float(_problem(c, 1.0).t)
    # at a margin below the optimum the Gram matrices are an exact proof
    p = _problem(c, 0.9 * direct / unit)
    ints, lam = _exact_sos.find(p)
    assert ints is not None and lam > 0
    ok, how = _exact_sos.check(p, ints)
    assert ok, how
    # and a margin above the optimum has none
    p_hi = _problem(c, 1.1 * direct / unit)
    ints, _ = _exact_sos.find(p_hi)
    assert ints is None or not _exact_sos.check(p_hi, ints)[0]


def test_resolving_a_structure_reuses_the_compiled_problem():
    # two edge problems of one shape (other band widths): the second is solved by the same
    # cvxpy problem with new parameter values, and gives the optimum of its own direct program
    c = CASES["triangle"]
    _programs._CACHE.clear()
    p1 = _problem(c, None)
    p2 = _exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"], 0.12, None)
    t1 = _exact_sos.max_t(p1)
    comp = next(iter(_programs._CACHE.values()))
    t2 = _exact_sos.max_t(p2)
    assert len(_programs._CACHE) == 1 and next(iter(_programs._CACHE.values())) is comp
    direct2 = _baseline().direct_max_t(p2)
    assert abs(t2 - direct2) <= 1e-6 * max(abs(direct2), 1.0) and abs(t1 - t2) > 1e-3, (t1, t2, direct2)


def test_concurrent_solves_of_one_structure_keep_their_values():
    # certify may be called from several threads: solves sharing one compiled problem must each
    # get their own optimum (reference: the same problems solved one after the other)
    from concurrent.futures import ThreadPoolExecutor

    c = CASES["triangle"]
    ps = [_exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"], band, None)
          for band in (0.1, 0.12, 0.14, 0.1, 0.12, 0.14)]
    seq = [_exact_sos.max_t(p) for p in ps]
    with ThreadPoolExecutor(3) as ex:
        par = list(ex.map(_exact_sos.max_t, ps))
    assert len({round(v, 6) for v in seq}) == 3  # three different optima, so a mix-up would show
    assert all(abs(a - b) <= 1e-9 * max(abs(a), 1.0) for a, b in zip(seq, par)), (seq, par)
