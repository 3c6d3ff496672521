"""Stage reports of one certification request (the ``progress`` callback of :func:`certify`).

Contract
--------
:func:`certify` installs the caller's callback for the duration of one request
(:func:`reporting`); the stages call :func:`stage` at their boundaries and the interval
branch-and-bound calls :func:`edge_done` after each edge. Without a callback every call is
a no-op costing one context-variable lookup. The callback is called as
``progress(stage, done, total)``: ``stage`` is a :class:`Stage` (a ``str``, its value the
human-readable name), ``done``/``total`` are edge counts of the branch-and-bound and
``None`` for every other stage. It is called on entering a stage, and inside the
branch-and-bound after its first edge, its last, and otherwise at most every
:data:`EDGE_EVERY_S` seconds. The certifier never prints; the CLI decides what to show.

A context variable (not an argument threaded through every solver) keeps the solvers'
signatures free of reporting, and keeps concurrent requests in different threads apart.
"""

from __future__ import annotations

import contextlib
import contextvars
import enum
import functools
import time
from collections.abc import Callable

from hybridform.errors import CertificationError

__all__ = ["Stage", "ProgressCallback", "EDGE_EVERY_S", "reporting", "stage", "staged", "expect_edges", "edge_done"]


class Stage(enum.StrEnum):
    """The stages a request goes through; the value is what a user is shown."""

    BUILD = "building the formation functions"
    SOLVE_LP = "solving the LP"
    SOLVE_LMI = "solving the LMI"
    EXACT = "exact re-check"
    BNB = "interval branch-and-bound"
    SOS = "SOS re-check"
    COUNTEREXAMPLE = "counterexample search"


ProgressCallback = Callable[[Stage, int | None, int | None], None]

EDGE_EVERY_S = 0.5
"""Seconds between two edge-count reports of the branch-and-bound (first and last always)."""


class _Tracker:
    __slots__ = ("callback", "current", "done", "total", "last")

    def __init__(self, callback: ProgressCallback):
        self.callback = callback
        self.current: Stage | None = None
        self.done = 0
        self.total: int | None = None
        self.last = -float("inf")


_active: contextvars.ContextVar[_Tracker | None] = contextvars.ContextVar("hybridform_certify_progress", default=None)


@contextlib.contextmanager
def reporting(callback: ProgressCallback | None):
    """Route :func:`stage` calls to ``callback`` inside the block (nothing if None)."""
    if callback is None:
        yield
        return
    if not callable(callback):
        raise CertificationError(f"progress: expected a callable progress(stage, done, total), got {callback!r}; "
                                 "fix: pass a function or None")
    token = _active.set(_Tracker(callback))
    try:
        yield
    finally:
        _active.reset(token)


def stage(s: Stage) -> None:
    """Enter stage ``s`` (reported once per change of stage)."""
    t = _active.get()
    if t is None or t.current is s:
        return
    t.current = s
    t.callback(s, None, None)


def expect_edges(total: int) -> None:
    """The branch-and-bound will be run on (at most) ``total`` edges from here on."""
    t = _active.get()
    if t is not None:
        t.done, t.total = 0, int(total)


def edge_done() -> None:
    """One more edge bounded by the branch-and-bound."""
    t = _active.get()
    if t is None:
        return
    t.current = Stage.BNB
    t.done += 1
    now = time.perf_counter()
    if t.done == 1 or t.done == t.total or now - t.last >= EDGE_EVERY_S:
        t.last = now
        t.callback(Stage.BNB, t.done, t.total)


def staged(s: Stage, fn):
    """``fn`` wrapped to enter stage ``s`` before each call (for solvers that do not report)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        stage(s)
        return fn(*args, **kwargs)

    return wrapper
