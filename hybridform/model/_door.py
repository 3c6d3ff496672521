"""Validation at the door: a model is checked once before it is simulated, swept or certified.

A model from :func:`hybridform.load` has passed every rule; one built in Python, or changed
with ``dataclasses.replace`` (``gain = -0.3`` in a parameter study), has not. The public
entry points (``hybridform.simulate``, ``hybridform.sweep``, ``hybridform.certify`` and
:meth:`Model.replace`) call :func:`ensure_valid`, which applies :func:`validate` once per
model *object* (a validated object is remembered by identity, weakly): a loop that
simulates one model a thousand times validates it once (≈0.4 ms for the Fig. 5 model).
"""

from __future__ import annotations

import threading
import weakref

from hybridform.errors import ModelError, Problem
from hybridform.model._reader import validate
from hybridform.model.spec import Model

__all__ = ["ensure_valid"]

_VALID: dict[int, weakref.ref] = {}
_LOCK = threading.Lock()


def _forget(key: int) -> None:
    with _LOCK:
        ref = _VALID.get(key)
        if ref is not None and ref() is None:
            del _VALID[key]


def ensure_valid(model) -> Model:
    """Return ``model`` once it passed :func:`validate` (checked at most once per object).

    Raises
    ------
    ModelError
        ``model`` is not a :class:`Model`, or breaks a rule (every problem at once).
    """
    if not isinstance(model, Model):
        raise ModelError([Problem("(model)", f"expected a hybridform Model, got {type(model).__name__}",
                                  "pass hybridform.load(path) or a hybridform.Model(...)")])
    key = id(model)
    ref = _VALID.get(key)
    if ref is not None and ref() is model:
        return model
    validate(model)
    with _LOCK:
        _VALID[key] = weakref.ref(model, lambda _r, key=key: _forget(key))
    return model
