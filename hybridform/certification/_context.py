"""One certification request, resolved: the formation's graph, range, bounds and gains.

Contract
--------
:class:`Context` is what every level works on: the model and formation, the directed-gain
:class:`~hybridform.certification._gainsets.Graph`, δ and the band, the gain bounds, the
fixed gains (verify) or ``None`` (search), notes for the certificate, and the CasADi
formation functions, built once per request (:meth:`Context.functions`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from hybridform.certification import _progress, _schema
from hybridform.certification._certificate import MARGIN_FLOOR, Certificate, Check, Level
from hybridform.certification._gainsets import Graph
from hybridform.model.spec import Model
from hybridform.symbolic import build_formation

__all__ = ["Context"]


@dataclass(frozen=True)
class Context:
    model: Model
    name: str
    graph: Graph
    delta: float
    band: float
    lo: float
    hi: float
    gains: np.ndarray | None  # fixed gains (verify) or None (search)
    source: str
    notes: tuple[Check, ...]
    seed: int
    robot_max: np.ndarray | None = None  # per-robot upper gain bounds (None: uniform hi)

    @property
    def uniform(self) -> bool:
        return self.robot_max is None

    @property
    def hi_vec(self) -> np.ndarray:
        """Upper bound of each directed gain variable."""
        if self.robot_max is None:
            return np.full(self.graph.V, self.hi)
        return self.robot_max[self.graph.var_robot()]

    def floor(self, gvec: np.ndarray | None = None) -> float:
        scale = self.hi if gvec is None or gvec.size == 0 else max(float(np.max(np.abs(gvec))), 1e-300)
        return MARGIN_FLOOR * scale

    def functions(self):
        """The formation's CasADi functions, built on first use and kept for this request."""
        return self._functions

    @cached_property
    def _functions(self):
        _progress.stage(_progress.Stage.BUILD)
        return build_formation(self.model.formation(self.name), self.model.team.robots)

    def base(self, level: Level, **kw) -> Certificate:
        kw.setdefault("checks", ())
        kw["checks"] = self.notes + tuple(kw["checks"])
        bound = _schema.binding(self.model, self.name, searched=self.source == "search",
                                robot_gain_max=None if self.robot_max is None else self.robot_max.tolist())
        return Certificate(model=self.model.name, formation=self.name, level=level, gains_source=self.source,
                           delta=self.delta, band=self.band, gain_bounds=(self.lo, self.hi), binding=bound, **kw)
