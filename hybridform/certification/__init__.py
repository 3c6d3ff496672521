"""Stage 3′: certified directed-gain sets under limited sensing (paper Sec. 5).

``symbolic → certify``, a sibling of the simulation stage (neither imports the other).
:func:`certify` verifies a formation's declared gains, or searches gains, at one of four
levels (``pointwise``, ``global``, ``band``, ``local``) and returns a :class:`Certificate`
with an independent re-check and, for failing gains, a confirmed counterexample;
:func:`verify_certificate` re-checks a saved one without a solver.

Inside: ``_certifier`` (requests and verdicts), ``levels/`` (the four levels, one module each),
``_gainsets`` (directed-gain algebra), ``_witness`` (counterexamples), ``_exact`` (exact
rational decisions), ``_refute`` (exact refutations of the band claim for every gain) and the solver family ``solvers/`` (Clarabel LP/LMI, interval
branch-and-bound, SOS).
"""

from hybridform.certification._certificate import claim_words
from hybridform.certification._certifier import (
    MARGIN_FLOOR,
    Certificate,
    Check,
    Level,
    SolverInfo,
    Stage,
    Verdict,
    Verification,
    certify,
    confirm_counterexample,
    verify_certificate,
)
from hybridform.certification._gain_set import GainClaim
from hybridform.certification._inspect import gain_claim, linearisation
from hybridform.certification._refute import Refutation, refute_band
from hybridform.certification.levels._local import Linearisation

__all__ = ["certify", "verify_certificate", "confirm_counterexample", "Certificate", "Level", "Check", "SolverInfo",
           "Verification", "Verdict", "MARGIN_FLOOR", "Stage", "claim_words", "gain_claim", "GainClaim",
           "linearisation", "Linearisation", "refute_band", "Refutation"]
