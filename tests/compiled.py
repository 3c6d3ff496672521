"""The compiled model evaluated at given states, for tests that compare it with the numpy
oracle of tests/reference.py.

Contract
--------
:class:`Compiled` loads the library of a model (as :func:`hybridform.simulate` does) and
evaluates the model functions of ``csrc/model.c`` — the loops over the generated kernels
— row by row in C, with the mode and held block a test chooses. Nothing here computes a
reference value.
"""

from __future__ import annotations

import numpy as np

from hybridform.model import Model
from hybridform.simulation import _dynamics as dynamics
from hybridform.simulation import _engine as engine

__all__ = ["Compiled"]


class Compiled:
    """The compiled model of ``model`` (use as a context manager, or call :meth:`close`)."""

    def __init__(self, model: Model):
        self.model = model
        self.layout = dynamics.param_layout(model)
        self.engine = engine.compile_model(model)
        self.ctx = self.engine.new(engine.run_options(model), dynamics.parameters(model).values)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self.ctx:
            self.engine.free(self.ctx)
            self.ctx = None

    def _eval(self, which: str, z, mode: int = 0, held=None) -> np.ndarray:
        if held is not None:
            self.engine.set_held(self.ctx, mode, held)
        return self.engine.eval(self.ctx, which, z)[0]

    def sample(self, z) -> np.ndarray:
        """The held sensor block ``[s (2N); mask (E)]`` sampled at z."""
        return self._eval("sample", z)

    def _full(self, held) -> np.ndarray:
        held = np.asarray(held, dtype=float)
        lay = self.layout
        return held if held.size == lay.np - lay.m else np.concatenate([held, np.zeros(2 * lay.n)])

    def rhs(self, z, mode: int, held) -> np.ndarray:
        """The flow in ``mode``; ``held`` is the sensor block, optionally followed by the held inputs."""
        return self._eval("rhs", z, mode, self._full(held))

    def control(self, z, mode: int, held) -> np.ndarray:
        return self._eval("control", z, mode, self._full(held))

    def gdot(self, z, mode: int, held) -> np.ndarray:
        return self._eval("gdot", z, mode, self._full(held))

    def costs(self, z) -> np.ndarray:
        return self._eval("costs", z)

    def clear(self, z) -> np.ndarray:
        return self._eval("clear", z)
