"""The pointwise level decides "at rest" exactly: an edge a hair's breadth from rest that
grows is refused, an edge exactly at rest satisfies the claim with equality.

Reference: dW_12/dt and ‖g_12‖² computed here with :class:`fractions.Fraction` from the
closed form (W_e = 2τ(ρ² − Δ²)², g_e = ∂W_e/∂x_i = 8τ(ρ² − Δ²)(x_i − x_k),
ẋ_i = −Σ_k γ_ik ∂W_ik/∂x_i over the sensed pairs, dW_12/dt = ⟨g_12, ẋ_1 − ẋ_2⟩), independent
of the certifier's flint code.
"""

from __future__ import annotations

from fractions import Fraction as Q
from pathlib import Path

import numpy as np
import pytest
from cases import CHAIN, _exact_dw12  # recurring test models and oracles (tests/cases.py)

import hybridform
from hybridform.certification import certify, verify_certificate

ROOT = Path(__file__).resolve().parent.parent
#: robot 2 pulls hard on 3 (edge 2-3 stretched to δ = 1.5), so it drags away from robot 1
GAINS = [(0, 1, 1.0), (1, 0, 0.1), (1, 2, 1.0), (2, 1, 1.0)]


@pytest.fixture(scope="module")
def chain():
    return hybridform.load(CHAIN)


@pytest.mark.parametrize("eps", [1e-12, 5e-13, 1e-15])
def test_an_edge_next_to_rest_that_grows_is_refused(chain, eps):
    x = np.array([[0.0, 0.0], [1.0 + eps, 0.0], [2.5 + eps, 0.0]])
    dw, n2 = _exact_dw12(x.tolist(), GAINS)
    assert n2 > 0 and dw > 0  # not at rest, and it grows: the claim is false here
    c = certify(chain, formation="chain", level="pointwise", gains=GAINS, at=x)
    assert not c.certified, c.reason
    assert "1-2" in c.reason and c.counterexample is not None
    assert c.margin <= 0


def test_an_edge_exactly_at_rest_is_exempt(chain):
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.2, 0.0]])  # |x1 - x2| = 1 exactly: g_12 = 0 exactly
    dw, n2 = _exact_dw12(x.tolist(), [(0, 1, 1.0), (1, 0, 0.1), (1, 2, 0.1), (2, 1, 1.0)])
    assert n2 == 0 and dw == 0
    c = certify(chain, formation="chain", level="pointwise", at=x)  # the declared gains
    assert c.certified, c.reason
    assert "exactly at rest" in c.check("sensed_edges").detail and "1-2" in c.check("sensed_edges").detail
    # the margin is that of edge 2-3 alone, -(dW_23/dt)/|g_23|^2 over the rationals (a lower bound)
    assert c.margin > 0 and c.check("pointwise_exact").passed


def test_the_certified_margin_is_a_lower_bound_of_the_exact_one(chain):
    x = np.array([[0.0, 0.0], [1.2, 0.1], [2.1, 0.6]])
    c = certify(chain, formation="chain", level="pointwise", at=x)
    assert c.certified
    dw, n2 = _exact_dw12(x.tolist(), [(0, 1, 1.0), (1, 0, 0.1), (1, 2, 0.1), (2, 1, 1.0)])
    assert Q(c.margin) <= -dw / n2  # edge 1-2's exact ratio bounds the minimum from above


def test_verify_of_the_near_rest_refusal_agrees(chain):
    x = np.array([[0.0, 0.0], [1.0 + 1e-12, 0.0], [2.5 + 1e-12, 0.0]])
    model = hybridform.load(CHAIN)
    c = certify(model, formation="chain", level="pointwise", gains=GAINS, at=x)
    # the model declares other gains, so verify against a model without pair_gains
    from dataclasses import replace
    free = replace(model, formations=(replace(model.formations[0], pair_gains=()),))
    c = certify(free, formation="chain", level="pointwise", gains=GAINS, at=x)
    v = verify_certificate(free, c.to_json())
    assert v.agrees and not v.certified, v.differences
