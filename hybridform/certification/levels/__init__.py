"""The four certificate levels, one module each (see :mod:`hybridform.certification._certifier` for the claims).

Each level: (1) fixed gains are evaluated directly, or gains are searched by an LP/LMI
(:mod:`hybridform.certification.solvers._conic`); (2) an independent re-check recomputes the
margin by another route (pointwise: exact rational arithmetic, cross-checked with CasADi AD;
dense eigenvalues and exact LDLᵀ; interval branch-and-bound and exact SOS identities);
(3) failing gains get a counterexample configuration, confirmed with the CasADi functions
of :mod:`hybridform.symbolic` at the real range δ.
"""

from hybridform.certification._witness import confirm
from hybridform.certification.levels._band import Stored, band
from hybridform.certification.levels._common import connectivity
from hybridform.certification.levels._global import global_
from hybridform.certification.levels._local import local
from hybridform.certification.levels._pointwise import pointwise

__all__ = ["pointwise", "global_", "band", "Stored", "local", "connectivity", "confirm"]
