"""What a certificate is: the level it claims, its checks, and its JSON form.

Contract
--------
Plain data for the certifier and its readers (reports, ``--verify``): :class:`Level` (the
claim of each level, whose value is the CLI spelling), :class:`SolverInfo`, :class:`Check`,
:class:`Certificate` (robots 0-based here, 1-based in JSON) and :data:`MARGIN_FLOOR`.
No solver, no CasADi.
"""

from __future__ import annotations

import enum
import json
import math
import os
import tempfile
from dataclasses import dataclass, field

from hybridform._files import new_file_mode
from hybridform.certification import _schema

__all__ = ["Level", "Verdict", "claim_words", "SolverInfo", "Check", "Certificate", "CONVENTIONS", "MARGIN_FLOOR", "write_json_atomic"]

#: Certified iff re-checked margin > MARGIN_FLOOR · max gain. Float evaluation of the margins
#: has relative error ~1e-13; 1e-8 sits far above that and far below any useful margin.
MARGIN_FLOOR = 1e-8

CONVENTIONS = {
    "robots": "1-based in this file, as in the paper and the model file",
    "gains": "gamma = gain robot uses on neighbor (directed; gamma_ik != gamma_ki allowed); undeclared directed gains are 0",
    "W_e": "W_e = 2 tau_e (rho_e^2 - Delta_e^2)^2, one term per unordered pair; W_tot = sum over the formation's pairs (= the paper's double sum V)",
    "sensing": "robot i senses k iff |x_i - x_k| <= delta; pairs out of range contribute nothing to the flow",
    "dynamics": "the certified flow is xdot_i = -sum_k gamma_ik dW_ik/dx_i of the output points (single integrators, "
                "or unicycles' offset points under the offset law) without saturation, goal or obstacle inputs",
    "dWdt": "exact dW_e/dt by the chain rule, not the printed paper formula",
    "bodies": "the certified flow has no bodies; a counterexample where bodies of radius team.radius would overlap "
              "is flagged by the check counterexample_bodies",
    "connectivity": "W_tot(0) < min_e 2 tau_e (delta^2 - Delta_e^2)^2 with all edges in range at t = 0: "
                    "then no edge reaches delta while W_tot is non-increasing (first exit); breaks at switches, new neighbours, obstacle inputs",
}


class Level(enum.Enum):
    """What a certificate claims; the value is the CLI spelling."""

    POINTWISE = "pointwise"
    GLOBAL = "global"
    BAND = "band"
    LOCAL = "local"

    @property
    def claim(self) -> str:
        return {
            "pointwise": "dW_e/dt <= -margin*|dW_e/dx_i|^2 for every sensed edge at the configuration, decided over the rationals at its floats (an edge exactly at rest, g_e = 0, has dW_e/dt = 0)",
            "global": "dW_tot/dt <= -margin*|grad W_tot|^2 for every state with the formation's edges in range",
            "band": "dW_e/dt <= -margin*a_e*|dW_e/dx_i| < 0 whenever edge e is within the band below delta and the others are in range",
            "local": "dW_tot/dt <= -margin*|grad W_tot|^2 near the target shape (second order); W_tot is a local Lyapunov function",
        }[self.value]


class Verdict(enum.Enum):
    """What a certificate (or the re-check of a file) comes to, for readers that must not parse
    text: :attr:`Certificate.verdict`, :attr:`~hybridform.certification.Verification.verdict`."""

    CERTIFIED = "certified"
    """The claim is proven (a file: it is this model's and re-checks as certified)."""
    NOT_CERTIFIED = "not certified"
    """A negative verdict (a file: it is this model's, untampered, and its negative verdict re-checks)."""
    DISAGREES = "does not agree"
    """A file only: it is not the one the certifier wrote, not this model's, or a claim does not re-check."""


_WORDS = {
    "pointwise": "At this one configuration, every sensed edge's cost W_e decreases along the flow, at least in "
                 "proportion to the squared length of its gradient.",
    "global": "For every state with the formation's edges in range, the total cost W_tot decreases, at least in "
              "proportion to the squared length of its gradient: W_tot is a Lyapunov function wherever the edges "
              "are in range.",
    "band": "Whenever an edge is in the band just below the sensing range (and the other edges are in range), it "
            "shrinks: from a start with every edge in range, no edge ever leaves the range.",
    "local": "Near the target shape the total cost W_tot decreases (to second order): W_tot is a local Lyapunov "
             "function, so the target shape is locally stable.",
}


def claim_words(level: Level) -> str:
    """The claim of ``level`` in words (its formula is :attr:`Level.claim`)."""
    return _WORDS[level.value]


@dataclass(frozen=True)
class SolverInfo:
    name: str
    status: str
    time_s: float
    options: tuple[tuple[str, object], ...] = ()  # the solver options set (Clarabel: CLARABEL_OPTIONS)


@dataclass(frozen=True)
class Check:
    """One named check; ``passed`` None = informational."""

    name: str
    passed: bool | None
    value: float | None = None
    detail: str = ""


@dataclass(frozen=True)
class Certificate:
    """The verdict of one level for one formation. Robots 0-based here, 1-based in JSON."""

    model: str
    formation: str
    level: Level
    certified: bool
    margin: float | None
    gains: tuple[tuple[int, int, float], ...]
    gains_source: str
    reason: str
    solver: SolverInfo
    checks: tuple[Check, ...] = ()
    counterexample: tuple[tuple[float, float], ...] | None = None
    configuration: tuple[tuple[float, float], ...] | None = None
    delta: float | None = None
    band: float | None = None
    gain_bounds: tuple[float, float] | None = None
    conventions: tuple[tuple[str, str], ...] = field(default_factory=lambda: tuple(CONVENTIONS.items()))
    binding: dict | None = None  # the certificate-relevant part of the model (see _schema.binding)
    exact_proof: dict | None = None  # band: the stored exact proof (see levels._band, _exact_sos)
    gain_set: dict | None = None  # the certified gain set in its file form (see _gain_set), None: none asked

    @property
    def proof(self) -> str:
        """Which proof the verdict rests on (recorded in the file)."""
        if self.level is Level.GLOBAL:
            ex = self.check("margin_exact")
            if ex is not None and ex.passed:
                return ("exact: face condition and margin decided over the rationals (LDL^T of sym Q - m B^T B); "
                        "float: CasADi cross-check of the Q form")
            return "float: generalized eigenvalues"
        if self.level is Level.BAND:
            ex = self.check("band_exact")
            if ex is not None and ex.passed and self.exact_proof is not None and \
                    self.exact_proof.get("method") == "putinar-sos-rational-types":
                return ("exact: one Putinar SOS identity per neighbourhood type with rational Gram matrices "
                        "(exact_proof.types), every pair's type recomputed from the model and the gains "
                        "(exact_proof.edge_types), decided over the rationals (residual projected into the h = 1 "
                        "blocks, LDL^T of every block); float: none (the closed-form bounds fail here)")
            if ex is not None and ex.passed and self.exact_proof is not None:
                return ("exact: one Putinar SOS identity per edge with rational Gram matrices (exact_proof), decided over "
                        "the rationals (residual projected into the h = 1 blocks, LDL^T of every block); float: "
                        + ("closed-form bounds and interval branch-and-bound" if (self.check("interval_bnb") or Check("", None)).passed
                           else "the interval bounds cannot show it (they drop the neighbours' mutual range)"))
            return "float closed-form bounds, re-checked by interval branch-and-bound with outward rounding"
        if self.level is Level.LOCAL:
            return "float: eigenvalues of the normalised second-order LMI"
        return ("exact: sensing, rest (g_e = 0), dW_e/dt and |g_e|^2 over the rationals at the stored floats; "
                "float: direct evaluation, cross-checked with CasADi AD")

    @property
    def verdict(self) -> Verdict:
        return Verdict.CERTIFIED if self.certified else Verdict.NOT_CERTIFIED

    def check(self, name: str) -> Check | None:
        return next((c for c in self.checks if c.name == name), None)

    def __repr__(self) -> str:  # the dataclass repr of every check and gain runs to kilobytes
        margin = "n/a" if self.margin is None else f"{self.margin:.6g}"
        return (f"Certificate({self.model!r}, formation={self.formation!r}, level={self.level.value!r}, "
                f"{'certified' if self.certified else 'not certified'}, margin {margin}, {len(self.gains)} gains, "
                f"{len(self.checks)} checks)")

    def to_json(self) -> dict:
        """The file form (schema :data:`~hybridform.certification._schema.SCHEMA_VERSION`):
        bound to the model by ``binding``/``model_digest``, sealed by ``digest``."""
        pos = lambda p: None if p is None else {"positions": [list(map(float, r)) for r in p]}  # noqa: E731
        body = {
            "hybridform_certificate": _schema.SCHEMA_VERSION,
            "model": self.model,
            "model_digest": None if self.binding is None else _schema.sha256(self.binding),
            "binding": self.binding,
            "formation": self.formation,
            "level": self.level.value,
            "claim": self.level.claim,
            "certified": bool(self.certified),
            "margin": None if self.margin is None or not math.isfinite(self.margin) else float(self.margin),
            "reason": self.reason,
            "gains": [{"robot": i + 1, "neighbor": k + 1, "gamma": float(g)} for i, k, g in self.gains],
            "gains_source": self.gains_source,
            "counterexample": pos(self.counterexample),
            "configuration": pos(self.configuration),
            "solver": {"name": self.solver.name, "status": self.solver.status, "time_s": float(self.solver.time_s),
                       "options": dict(self.solver.options)},
            "checks": [{"name": c.name, "passed": None if c.passed is None else bool(c.passed),
                        "value": None if c.value is None or not math.isfinite(c.value) else float(c.value),
                        "detail": c.detail} for c in self.checks],
            "sensing": {"range": self.delta, "band": self.band},
            # the bounds the gains were searched in, as bound (null when the gains were not searched)
            "gain_bounds": (self.binding.get("gain_bounds") if self.binding is not None
                            else None if self.gain_bounds is None else list(self.gain_bounds)),
            "conventions": dict(self.conventions),
            "proof": self.proof,
            "exact_proof": self.exact_proof,
            "gain_set": self.gain_set,
        }
        body["digest"] = _schema.sha256(body)
        return body

    def write_json(self, path: str | os.PathLike) -> None:
        """Write atomically (temporary file in the same directory, then ``os.replace``)."""
        write_json_atomic(path, self.to_json())


def write_json_atomic(path, data: dict) -> None:
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".cert-", suffix=".json", dir=d)
    try:
        os.fchmod(fd, new_file_mode())  # a new file's permissions, not mkstemp's 0600 (umask read, never set)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=2, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# -------------------------------------------------------------------------------------
