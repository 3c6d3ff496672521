"""Numeric-friendly views of the derived CasADi functions (what :func:`~hybridform.symbolic.build`
hands to users).

A :class:`Port` wraps one ``casadi.Function``. Called with array-likes (lists, tuples,
numpy arrays, numbers, ``casadi.DM``) it checks each input's shape against the function's
port, evaluates, and returns numpy: a float for a 1×1 output, a 1-D array for a column,
the matrix otherwise. Called with CasADi symbols (``SX``/``MX``) it is the function itself,
so the result inlines into a larger expression. Every other attribute (``name_in()``,
``size_in()``, ``expand()``, ...) is the function's; :attr:`Port.function` is the function.
"""

from __future__ import annotations

import numpy as np

from hybridform.symbolic._casadi import ca

__all__ = ["Port", "FormationPorts"]


def _numeric(value, fn: ca.Function, i: int) -> ca.DM:
    want = fn.size_in(i)
    try:
        arr = np.asarray(value.full() if isinstance(value, ca.DM) else value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{fn.name()}: input {fn.name_in(i)!r} must be numbers (an array-like of shape {want}), "
                        f"got {type(value).__name__} ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    if arr.shape != tuple(want):
        raise ValueError(f"{fn.name()}: input {fn.name_in(i)!r} must have shape {tuple(want)}, got "
                         f"{np.shape(value)}")
    return ca.DM(arr)


def _out(dm) -> float | np.ndarray:
    arr = np.array(dm, dtype=float)
    if arr.shape == (1, 1):
        return float(arr[0, 0])
    if arr.ndim == 2 and arr.shape[1] == 1:
        return arr[:, 0]
    return arr


class Port:
    """One derived function, callable with numbers (numpy out) or symbols (CasADi out)."""

    __slots__ = ("function",)

    def __init__(self, function: ca.Function):
        self.function = function

    def __call__(self, *args):
        fn = self.function
        if any(isinstance(a, ca.SX | ca.MX) for a in args):
            return fn(*args)
        if len(args) != fn.n_in():
            raise TypeError(f"{fn.name()}: takes {fn.n_in()} input(s) ({', '.join(fn.name_in())}), got {len(args)}")
        res = fn(*[_numeric(a, fn, i) for i, a in enumerate(args)])
        if isinstance(res, tuple | list):
            return tuple(_out(r) for r in res)
        return _out(res)

    def __getattr__(self, name: str):
        return getattr(self.function, name)

    def __repr__(self) -> str:
        return f"Port({self.function.name()}: {', '.join(self.function.name_in())} -> " \
               f"{', '.join(self.function.name_out())})"


class FormationPorts:
    """A formation's derived functions (:class:`~hybridform.symbolic.FormationFunctions`),
    each as a :class:`Port`; ``name``, ``n``, ``pairs`` and ``raw`` (the functions) as given."""

    def __init__(self, raw):
        self.raw = raw

    def __getattr__(self, name: str):
        value = getattr(self.raw, name)
        return Port(value) if isinstance(value, ca.Function) else value

    def functions(self) -> dict[str, Port]:
        return {k: Port(v) for k, v in self.raw.functions().items()}

    def __repr__(self) -> str:
        return f"FormationPorts({self.raw.name!r}, n={self.raw.n}, {len(self.raw.pairs)} pairs)"
