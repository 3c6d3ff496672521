"""Stage 2: the symbolic layer — CasADi functions derived from the declared formations.

``spec → symbolic``. Per formation: ``V``, ``grad``, the pair terms ``W`` and
``dW = ∂W_ik/∂x_i``, the cost ``G``, the limited-range error ``V_local``, the
directed-gain ``flow`` and the exact temporal differences ``dWdt``; model-wide ``costs`` and
``guards`` (``h_jk = G_k − G_j``). Everything is derived by algorithmic differentiation,
never hand-written; names given by users reach CasADi only through
:func:`hybridform.symbolic._names.identifier`.

Contract: knows nothing of integration, solvers or reports; imports only the model stage.

>>> import hybridform as hf
>>> from hybridform import symbolic
>>> sm = symbolic.build(hf.load("models/fig5_line_triangle.toml"))   # doctest: +SKIP
>>> sm["triangle"].V([[0, 0], [1, 0], [0, 1]])                         # doctest: +SKIP
"""

from hybridform.symbolic._formation import (
    FormationFunctions,
    ParametricFormation,
    SymbolicModel,
    build,
    build_formation,
    parametric_formation,
    positions_symbol,
)

__all__ = ["FormationFunctions", "ParametricFormation", "SymbolicModel", "build", "build_formation",
           "parametric_formation", "positions_symbol"]
