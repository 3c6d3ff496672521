"""The exact band proof's SOS program built twice — conic data handed to Clarabel directly
(:func:`_exact_sos._program`, the default: cheaper to compile) and through cvxpy
(:func:`_exact_sos._cvxpy_program`) — gives the same optimum, and both builders' Gram
matrices pass the exact check. Reference: the two builders share only the polynomial data
(:func:`edge_problem`); the svec scaling, column order and λI shift are written twice."""

from __future__ import annotations

import time

import pytest

from hybridform.certification import _exact_sos
from hybridform.certification.solvers._interval import Neighbour

# chain edge 1-2 with robot 3 on robot 2 (the chain model's gains, delta 1.5, band 0.1);
# triangle edge with one common neighbour (gains 1, delta 1.6, band 0.1), with its mutual range
CASES = {
    "chain": dict(S=(1.0, 0.1), tau=1.0, dist=1.0, neighbours=[Neighbour(gj=0.1, tj=1.0, dj=1.0)], delta=1.5, band=0.1),
    "triangle": dict(S=(1.0, 1.0), tau=1.0, dist=1.0,
                     neighbours=[Neighbour(gi=1.0, ti=1.0, di=1.0, gj=1.0, tj=1.0, dj=1.0)], delta=1.6, band=0.1),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_cvxpy_builder_matches_the_direct_program(name):
    c = CASES[name]
    p0 = _exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"], c["band"], None)
    t0 = time.perf_counter()
    direct = _exact_sos.max_t(p0)
    t1 = time.perf_counter()
    via = _exact_sos.max_t_cvxpy(p0)
    t2 = time.perf_counter()
    assert direct is not None and via is not None
    # both are Clarabel at its default 1e-8 tolerances on the same program: agree to 1e-6 relative
    assert abs(direct - via) <= 1e-6 * max(abs(direct), 1.0), (direct, via, t1 - t0, t2 - t1)
    # at a margin below the optimum both builders' Gram matrices are exact proofs
    unit = _exact_sos.to_float(_exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"],
                                                       c["band"], 1.0).t)
    margin = 0.9 * direct / unit
    p = _exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"], c["band"], margin)
    for finder in (_exact_sos.find, _exact_sos.find_cvxpy):
        ints, lam = finder(p)
        assert ints is not None and lam > 0
        ok, how = _exact_sos.check(p, ints)
        assert ok, how
    # and a margin above the optimum has no proof from either
    p_hi = _exact_sos.edge_problem(c["S"], c["tau"], c["dist"], c["neighbours"], c["delta"], c["band"],
                                   1.1 * direct / unit)
    for finder in (_exact_sos.find, _exact_sos.find_cvxpy):
        ints, _ = finder(p_hi)
        assert ints is None or not _exact_sos.check(p_hi, ints)[0]
