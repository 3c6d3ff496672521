"""The solver vocabulary and the gain programs under the names the levels import.

Every program is formulated in :mod:`hybridform.certification.solvers._programs` (cvxpy,
Clarabel underneath, options recorded); this module re-exports its statuses, its result
type and the LP and LMI (:func:`max_lp`, :func:`max_lmi`). There is no second builder.
"""

from __future__ import annotations

from hybridform.certification.solvers._programs import (
    CLARABEL_OPTIONS,
    INACCURATE,
    LMI_TOL,
    NOT_NEEDED,
    OPTIMAL,
    ConicResult,
    max_lmi,
    max_lp,
    solve,
)

__all__ = ["OPTIMAL", "INACCURATE", "NOT_NEEDED", "LMI_TOL", "CLARABEL_OPTIONS", "ConicResult", "solve", "max_lp",
           "max_lmi"]
