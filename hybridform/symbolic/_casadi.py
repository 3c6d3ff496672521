"""CasADi for the symbolic layer, imported on first use.

``ca`` stands in for the ``casadi`` module: the first attribute looked up on it imports
CasADi. So importing the symbolic layer is cheap, and a run whose compiled library is
cached (it needs the structure of the model, not its formulas) never imports CasADi.
"""

from __future__ import annotations

__all__ = ["ca"]


class _LazyCasadi:
    """``ca.X`` is ``casadi.X``; CasADi is imported by the first lookup."""

    __slots__ = ()

    def __getattr__(self, name: str):
        import casadi

        return getattr(casadi, name)

    def __repr__(self) -> str:
        return "<casadi, imported on first use>"


ca = _LazyCasadi()
