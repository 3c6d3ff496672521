"""The pointwise gain set (a polyhedron) keeps the inequality of an edge next to rest.

"At rest" is decided exactly (g_e = 0 exactly), as the pointwise level decides it: an edge
1e-12 from rest is not at rest, so the set must still make it shrink. Reference: the exact
dW_12/dt and ‖g_12‖² of the chain, from fractions (test_certify_pointwise_rest's closed form).
"""

from __future__ import annotations

from fractions import Fraction as Q

import numpy as np
import pytest
from cases import CHAIN, _exact_dw12  # recurring test models and oracles (tests/cases.py)

import hybridform
from hybridform.certification import certify

#: robot 2 ignores robot 3 (gamma_23 = 0), so edge 1-2 shrinks at rate gamma_12 + gamma_21
GAINS = [(0, 1, 1.0), (1, 0, 1.0), (1, 2, 0.0), (2, 1, 1.0)]


def _inside(gain_set, gains) -> bool:
    gam = {(i + 1, k + 1): v for i, k, v in gains}
    return all(sum(c * gam.get((i, k), 0.0) for i, k, c in q["coefficients"]) <= q["bound"]
               for q in gain_set["inequalities"])


@pytest.mark.parametrize("eps", [1e-13, 1e-12, 1e-9])
def test_the_polyhedron_keeps_an_edge_next_to_rest(eps):
    model = hybridform.load(CHAIN)
    x = np.array([[0.0, 0.0], [1.0 + eps, 0.0], [2.5, 0.0]])
    cert = certify(model, formation="chain", level="pointwise", gains=GAINS, at=x, gain_set=True)
    assert cert.certified and cert.gain_set is not None, cert.reason
    gs = cert.gain_set
    assert _inside(gs, GAINS)  # the certified point lies in its set
    # robots 1 and 2 stop pulling on each other: edge 1-2 no longer shrinks (exactly 0)
    off = [(0, 1, 0.0), (1, 0, 0.0), (1, 2, 0.0), (2, 1, 1.0)]
    dw, n2 = _exact_dw12(x, off)
    assert n2 > 0 and not dw <= -Q(gs["margin"]) * n2  # the set's claim is false at these gains ...
    assert not _inside(gs, off)  # ... so they are not in the set
