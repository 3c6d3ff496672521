"""Certified directed-gain sets under limited sensing (paper Sec. 5).

Contract
--------
``certify(model, formation=..., level=...) -> Certificate``. The robots use the limited-range
flow ``ẋ_i = −Σ_{k in range} γ_ik ∂W_ik/∂x_i`` (:mod:`hybridform.symbolic`). A level names an
inequality; the certificate says whether given gains (``pair_gains`` in the formation, or
``gains=``) satisfy it, or searches gains in ``[certify] gain_bounds`` maximising its margin.
Margins are always in gain units (1/s·m⁻⁴ like γ):

``pointwise``  at one configuration, every sensed edge has
               ``dW_e/dt ≤ −margin·‖∂W_e/∂x_i‖²`` (LP over γ); decided over the rationals at
               the stored floats (sensing, rest ``g_e = 0`` exactly, dW_e/dt, ‖g_e‖²), the
               margin is the exact minimum rounded down.
``global``     for all states with the formation's edges in range,
               ``dW_tot/dt ≤ −margin·‖∇W_tot‖²`` (LMI ``sym Q(γ) ⪰ μ BᵀB`` after facial
               reduction; on graphs with cycles only gains exactly in the face
               ``sym Q(γ) Z = 0`` can pass, decided in exact rational arithmetic, and the
               margin is proven by an exact LDLᵀ of ``sym Q(γ) − margin·BᵀB``).
``band``       every edge with length in ``[δ − band, δ]`` (others in range) has
               ``dW_e/dt ≤ −margin·a_e·‖∂W_e/∂x_i‖ < 0`` (LP with closed-form bounds, sound for
               every graph, exact for trees; re-checked by interval branch-and-bound with
               outward rounding and, for small formations, an SOS certificate). Where those
               bounds fail (graphs with cycles), small formations get a second route: gains
               from one joint SOS program, certified only if interval branch-and-bound (and
               the fixed-gain SOS bound) prove every edge; the margin then comes from the
               interval bounds. For ≤ 30 pairs the certified margin is also proven exactly
               (one rational Putinar identity per edge, stored in the certificate and decided
               over ℚ; :mod:`~hybridform.certification._exact_sos`), and where the interval
               bounds cannot prove an edge an exact proof alone certifies (it uses the range
               between neighbours that are a pair; solver output is only its proposal). With a
               fixed graph this keeps every edge in range from any in-range start.
``local``      near the target shape, ``dW_tot/dt ≤ −margin·‖∇W_tot‖²`` to second order
               (LMI; every desired distance strictly below δ); the linearisation's
               eigenvalues (python-control) are reported too.

Verdicts: certified only if the solver status is ``optimal`` (or no solver was needed) and
an independent floating-point re-check gives a margin above :data:`MARGIN_FLOOR` times the
largest gain. A negative verdict is a result, not an error; it carries a counterexample
(positions, edges in range, confirmed by evaluating the CasADi functions) when one is found.
Invalid requests raise :class:`~hybridform.errors.CertificationError`.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, replace

import numpy as np

from hybridform.certification import _gain_set, _progress, _schema, levels
from hybridform.certification._certificate import (
    CONVENTIONS,
    MARGIN_FLOOR,
    Certificate,
    Check,
    Level,
    SolverInfo,
    Verdict,
    write_json_atomic,
)
from hybridform.certification._context import Context
from hybridform.certification._gainsets import Graph
from hybridform.certification._progress import ProgressCallback, Stage
from hybridform.errors import CertificationError
from hybridform.model.spec import Dynamics, Model

__all__ = ["Level", "Verdict", "SolverInfo", "Check", "Certificate", "certify", "verify_certificate", "confirm_counterexample",
           "Verification", "MARGIN_FLOOR", "CONVENTIONS", "write_json_atomic", "Stage", "ProgressCallback"]


def _context(model: Model, formation: str, level, gains, seed: int, robot_gain_max=None) -> tuple[Context, Level]:
    try:
        lev = Level(level) if not isinstance(level, Level) else level
    except ValueError:
        raise CertificationError(f"unknown level {level!r}; use one of {', '.join(x.value for x in Level)}") from None
    src = model.source or "<model>"
    if model.sensing is None:
        raise CertificationError(f"{src}: sensing: the model has no [sensing] table, so there is no range δ to certify "
                                 "against; fix: add [sensing] with range = <δ> (and band = <ε>)")
    try:
        f = model.formation(formation)
    except KeyError:
        raise CertificationError(f"{src}: formations: no formation {formation!r}; fix: use --formation with one of "
                                 f"{', '.join(model.formation_names)}") from None
    g = Graph.of(f, model.team.robots)
    if g.E == 0:
        raise CertificationError(f"{src}: formations.{formation}.weights: every pair has weight 0, nothing to certify; "
                                 "fix: give some pair a positive weight")
    lo, hi = model.certify.gain_bounds
    notes = []
    if g.dropped:
        notes.append(Check("zero_weight_pairs", None, detail="pairs with tau = 0 are not constrained: "
                           + ", ".join(f"{i + 1}-{k + 1}" for i, k in g.dropped)))
    gvec, source = None, "search"
    if gains is None and f.pair_gains:
        gains, source = f.pair_gains, "declared"
    elif gains is not None:
        source = "given"
    if gains is not None:
        gvec, missing = g.gain_vector(gains)
        if np.any(gvec < 0) or not np.all(np.isfinite(gvec)) or np.any(gvec > _schema.GAIN_MAX):
            raise CertificationError(f"{src}: gains must be finite, ≥ 0 and at most {_schema.GAIN_MAX:g}; fix: rescale "
                                     "the gains (the margins scale with them)")
        if missing:
            notes.append(Check("undeclared_gains", None, float(len(missing)),
                               "taken as 0: " + ", ".join(f"gamma_{i + 1}{k + 1}" for i, k in missing[:20])
                               + (" ..." if len(missing) > 20 else "")))
    rmax = None
    if robot_gain_max is None and model.certify.robot_gain_max is not None:
        robot_gain_max = model.certify.robot_gain_max
    if robot_gain_max is not None:
        rmax = np.asarray(robot_gain_max, dtype=float)
        if rmax.shape != (model.team.robots,) or not np.all(np.isfinite(rmax)) or np.any(rmax <= lo):
            raise CertificationError(f"robot_gain_max: expected {model.team.robots} finite bounds above the lower gain "
                                     f"bound {lo:g}, got {robot_gain_max!r}; fix: one upper bound per robot")
        hi = float(rmax.max())
        notes.append(Check("robot_gain_max", None, hi, "per-robot upper gain bounds: " +
                           ", ".join(f"{i + 1}: {v:g}" for i, v in enumerate(rmax[:20]))))
    ctx = Context(model, formation, g, model.sensing.range, model.sensing.band, lo, hi, gvec, source, tuple(notes), seed,
               rmax)
    return ctx, lev


def certify(model: Model, *, formation: str | None = None, level: Level | str, gains=None, at=None, sos: bool | None = None,
            seed: int = 0, robot_gain_max=None, sos_search: bool | None = None, exact: bool | None = None,
            progress: ProgressCallback | None = None, gain_set: bool = False) -> Certificate:
    """Certify (or refute) a directed-gain set for one formation at one level.

    Parameters
    ----------
    model : Model
        Must have ``[sensing]`` (δ and the band width).
    formation : str, optional
        Formation name. Default: the model's only formation (a model with several must name one).
    level : Level or {"pointwise", "global", "band", "local"}
    gains : sequence of (i, k, γ_ik), 0-based, optional
        Gains to verify. Default: the formation's ``pair_gains`` if declared (verified,
        never replaced), else search within ``model.certify.gain_bounds``.
    at : array (N, 2), optional
        Configuration for ``pointwise`` (default: the model's initial positions).
    sos : bool, optional
        ``band`` only: also run the SOS re-check (default: when the formation has ≤ 30 pairs).
    sos_search : bool, optional
        ``band`` only, used only where the closed-form bounds fail (graphs with cycles):
        search gains by one joint SOS program (or, for fixed gains, bound every edge by
        interval branch-and-bound) and certify if every edge is proved at those gains.
        Default: when the formation has ≤ 30 pairs (the program grows with the pairs'
        neighbourhoods).
    exact : bool, optional
        ``band`` only: prove the certified margin exactly (one Putinar SOS identity per edge,
        Gram matrices found by cvxpy + Clarabel, rounded to rationals and decided over ℚ by
        :mod:`~hybridform.certification._exact_sos`), store the proof in the certificate
        (``exact_proof``; ``--verify`` decides it again), and certify by it where the interval
        bounds cannot. Default: when the formation has ≤ 30 pairs.
    seed : int
        Seed of the counterexample searches (random starts).
    robot_gain_max : sequence of N floats, optional
        Search only: robot i's gains on its neighbours are at most ``robot_gain_max[i]``
        (robots with different actuation). Default: ``[certify] robot_gain_max``. With the uniform bounds of the model file the
        global and local searches have a closed-form optimum (uniform maximal gains); with
        per-robot bounds they solve the LMI.
    progress : callable, optional
        Called as ``progress(stage, done, total)`` on entering each stage (:class:`Stage`, a
        ``str``: building the formation functions, solving the LP or LMI, exact re-check,
        interval branch-and-bound, SOS re-check, counterexample search); ``done``/``total`` count the
        edges of the branch-and-bound (reported after its first edge, its last and at most
        every 0.5 s) and are None otherwise. Called from the certifying thread; it must not
        raise. Default None: no reports. The result does not depend on it.
    gain_set : bool
        Also certify a *set* of gains around the certified ones (``Certificate.gain_set``,
        :mod:`~hybridform.certification._gain_set`): band and global a box of one
        relative radius r, every gain in ``[(1 − r)γ, (1 + r)γ]``, with r the largest radius
        whose worst-case margin over the box is half the point margin (global on graphs with
        cycles: inside the face ``sym Q(γ) Z = 0``, ``kind`` "face_box"); pointwise the exact
        polyhedron of gains (within ``[0, 2γ]``) that keep half the margin. Default False.

    Returns
    -------
    Certificate

    Raises
    ------
    CertificationError
        No ``[sensing]``, unknown formation or level, malformed ``at`` or gains.
    """
    if not isinstance(gain_set, bool):
        raise CertificationError(f"gain_set: expected True or False, got {gain_set!r}; fix: pass gain_set=True to "
                                 "certify a set of gains around the certified ones")
    with _progress.reporting(progress):
        ctx, lev = _context(model, _only_formation(model) if formation is None else formation, level, gains, seed,
                            robot_gain_max)
        with _single_thread_blas():
            return _certify(ctx, lev, model, at, sos, sos_search, exact, gain_set)


def _only_formation(model: Model) -> str:
    """``certify``'s default formation, as the CLI's: the model's only one."""
    if len(model.formations) == 1:
        return model.formations[0].name
    raise CertificationError(f"certify: the model has {len(model.formations)} formations; choose one with "
                             f"formation= ({', '.join(repr(n) for n in model.formation_names)})")


def _single_thread_blas():
    """BLAS on one thread while certifying: the matrices are at most a few hundred wide,
    and on this 2-core shared machine OpenBLAS's threads measured 10–70× slower eigh
    (oversubscription). threadpoolctl switches it at run time."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: results are identical, only slower
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def _certify(ctx, lev, model, at, sos, sos_search=None, exact=None, gain_set=None):
    ctx.functions()  # every level's connectivity check needs them: build them first, as a stage of its own
    if lev is Level.POINTWISE:
        x = _initial(model) if at is None else np.asarray(at, dtype=float)
        if x.shape != (model.team.robots, 2) or not np.all(np.isfinite(x)):
            raise CertificationError(f"--at: expected {model.team.robots} finite (x, y) positions, got shape {x.shape}; "
                                     "fix: give x1 y1 x2 y2 ... (one pair per robot)")
        if np.max(np.abs(x)) > _schema.POSITION_MAX:
            raise CertificationError(f"--at: a coordinate of magnitude {float(np.max(np.abs(x))):.3g} m, above the "
                                     f"{_schema.POSITION_MAX:g} m a configuration may have; fix: give positions in metres "
                                     "near the formation")
        cert = levels.pointwise(ctx, x)
    elif lev is Level.GLOBAL:
        cert = levels.global_(ctx)
    elif lev is Level.BAND:
        small = ctx.graph.E <= 30
        # above 30 pairs: the per-type route (one exact proof per neighbourhood type) where the formation has few types
        cert = levels.band(ctx, sos=small if sos is None else sos, sos_search=small if sos_search is None else sos_search,
                           exact=small if exact is None else exact, types=not small and (exact is None or exact is True))
    else:
        cert = levels.local(ctx)
    cert = _above_floor(ctx, cert)
    cert = _gain_set.attach(ctx, cert, gain_set)  # True: certify a set; a file's set (dict): re-decide it
    # the sublevel test is about a state: the pointwise level's configuration, else the initial state
    with np.errstate(all="ignore"):
        conn = (levels.connectivity(ctx, x, at_start=False) if lev is Level.POINTWISE
                else levels.connectivity(ctx, _initial(model)))
    extra = (conn,) if cert.counterexample is None else (conn, _bodies(model, cert.counterexample))
    return replace(cert, checks=cert.checks + extra)


def _above_floor(ctx, cert: Certificate) -> Certificate:
    """The last word of every level, on every path (search, verify, a stored proof): a
    certified verdict needs a margin above the floor. Each level decides this already; this
    guard keeps a route that forgets it (or trusts a number read from a file) from ever
    issuing a certificate whose margin says nothing (at or below the floor, a claim of the form
    ``... <= -margin·(...)`` no longer says that anything decreases)."""
    if not cert.certified:
        return cert
    gvec, _ = ctx.graph.gain_vector(cert.gains)
    floor = ctx.floor(gvec)
    if cert.margin is not None and math.isfinite(cert.margin) and cert.margin > floor:
        return cert
    chk = Check("margin_floor", False, cert.margin,
                f"margin {cert.margin!r} is not above the floor {floor:.3g} (the smallest margin that proves the claim)")
    return replace(cert, certified=False, checks=cert.checks + (chk,),
                   reason=f"margin {cert.margin!r} is not above the floor {floor:.3g}: the claim is not proven")


def _bodies(model: Model, positions) -> Check:
    """Whether a counterexample's robots could be there without their bodies overlapping.

    The certified flow has no bodies, so a refutation holds either way; but positions where
    bodies (radius ``team.radius``) must overlap are unreachable by real robots, and the
    certificate says so. Output points of unicycles sit ``offset`` ahead of the body centre,
    so with suitable headings bodies can be up to 2·offset farther apart than the points.
    """
    x = np.asarray(positions, float)
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    d = d[np.triu_indices(len(x), 1)]
    closest = float(d.min()) if d.size else math.inf
    slack = 0.0 if model.team.dynamics is Dynamics.SINGLE_INTEGRATOR else 2.0 * model.team.offset
    need = 2.0 * model.team.radius - slack
    ok = closest >= need
    return Check("counterexample_bodies", ok, closest,
                 f"closest pair of robots in the counterexample {closest:.4g} m; bodies of radius "
                 f"{model.team.radius:g} m need {need:.4g} m" + ("" if ok else
                 ": the bodies would overlap there, so the refutation is of the flow (which has no bodies), at "
                 "positions real robots cannot reach"))


def _initial(model: Model) -> np.ndarray:
    return np.array([row[:2] for row in model.team.initial], dtype=float)


def confirm_counterexample(model: Model, cert: Certificate, x) -> tuple[bool, str]:
    """Whether positions ``x`` (N, 2) violate ``cert``'s claim for its gains (CasADi evaluation)."""
    ctx, _ = _context(model, cert.formation, cert.level, cert.gains, 0)
    return levels.confirm(ctx, cert, x)


# -- re-checking a saved certificate ----------------------------------------------------
@dataclass(frozen=True)
class Verification:
    """Outcome of :func:`verify_certificate`.

    ``agrees`` is True only if the file is the one the certifier wrote (digests), it is this
    model's certificate (binding, declared gains) and every claim re-checks (verdict, margin
    within ``rtol``, every check, the counterexample). ``recomputed`` is None when the
    certificate is not this model's (nothing to recompute against). ``differences`` names
    every disagreement, the most basic first. ``proven`` is what the model alone proves for
    the file's gains at the file's level (the band level re-checked without the file's stored
    proof when that proof does not hold): when the file does not agree, it says what does.
    """

    recomputed: Certificate | None
    agrees: bool
    differences: tuple[str, ...]
    proven: Certificate | None = None

    @property
    def certified(self) -> bool:
        """The file's claim is this model's and re-checks as certified."""
        return self.agrees and self.recomputed is not None and self.recomputed.certified

    @property
    def verdict(self) -> Verdict:
        """:attr:`Verdict.CERTIFIED`, :attr:`Verdict.NOT_CERTIFIED` (an honest negative
        verdict that re-checks) or :attr:`Verdict.DISAGREES` (the file does not agree)."""
        if not self.agrees:
            return Verdict.DISAGREES
        return Verdict.CERTIFIED if self.certified else Verdict.NOT_CERTIFIED


# checks not compared by --verify: those only a gain search produces (a re-check verifies
# fixed gains, without a solver), and the connectivity check, which is about the model's
# initial state (not bound: moving the start does not change what the gains guarantee)
_SEARCH_ONLY = frozenset({"lp_margin", "lmi_structure", "face_point_bounds", "sos_putinar", "sos_search",
                          "sos_search_mutual", "band_types_search",
                          "robot_gain_max", "connectivity_sublevel", "gain_box"})  # gain_box: see gain_set


def _fix(what: str) -> str:
    return f"{what}; fix: use the file exactly as `hybridform certify --json` wrote it (re-run certify to get a new one)"


def verify_certificate(model: Model, data: dict | str | os.PathLike, *, rtol: float = 1e-6,
                       progress: ProgressCallback | None = None) -> Verification:
    """Re-check a certificate file (as written by :meth:`Certificate.to_json`) without a solver.

    The file is read strictly (:func:`hybridform.certification._schema.read`: a malformed file,
    a field that restates the binding differently, an oversize or exotic value raise
    :class:`CertificationError` naming the field). Then, in this order: its digests (any edit
    after writing is evident), its binding against ``model`` (a different model, formation,
    distance, range, ... is "not this model's certificate", naming the first field that
    differs), its gains (every one on a constrained pair of the formation, else
    :class:`CertificationError`), the model's declared ``pair_gains`` against the
    certificate's gains, and finally every claim decided again from the model at the stored
    gains and level (direct evaluation, eigenvalues, exact factorisation, interval
    branch-and-bound; no LP/SDP): verdict, margin (``rtol``: both come from the same formulas,
    so 1e-6 only absorbs eigen-solver noise), each check's verdict and value, the
    counterexample, and the fields derived from the model (conventions, a ``local``
    certificate's target configuration; a differing one raises :class:`CertificationError`).
    ``progress`` as for :func:`certify` (the re-check's stages). ``data`` may also be a path:
    the file is then read by :func:`hybridform.certification._schema.load` (at most
    32 MiB, duplicate keys, NaN and overflowing numbers refused), as ``--verify`` reads it.
    """
    if isinstance(data, str | os.PathLike):
        data = _schema.load(data)
    data = _schema.read(data)
    diffs: list[str] = []
    body = {k: v for k, v in data.items() if k != "digest"}
    if _schema.sha256(body) != data["digest"]:
        diffs.append("digest: the file was changed after the certifier wrote it (its SHA-256 does not match)")
    if _schema.sha256(data["binding"]) != data["model_digest"]:
        diffs.append("model_digest: does not match the file's own binding")
    if data["conventions"] != CONVENTIONS:
        key = next(k for k in sorted(set(data["conventions"]) | set(CONVENTIONS))
                   if data["conventions"].get(k) != CONVENTIONS.get(k))
        raise CertificationError(_fix(f"certificate: conventions.{key}: not this version's convention "
                                      f"({CONVENTIONS.get(key, 'no such convention')[:60]!r}); the numbers in the file "
                                      "mean what the certifier's conventions say"))
    formation = data["formation"]
    if formation not in model.formation_names:
        diffs.append(f"not this model's certificate: formation {formation!r} is not in model {model.name!r} "
                     f"(it has {', '.join(model.formation_names)})")
        return Verification(None, False, tuple(diffs))
    searched = data["gains_source"] == "search"
    rgm = data["binding"].get("robot_gain_max") if isinstance(data["binding"], dict) else None
    current = _schema.binding(model, formation, searched=searched,
                              robot_gain_max=rgm if rgm is not None and model.certify.robot_gain_max is None
                              else model.certify.robot_gain_max)
    d = _schema.first_difference(data["binding"], current)
    if d is not None:
        diffs.append(f"not this model's certificate: {d}")
        return Verification(None, False, tuple(diffs))
    lev = Level(data["level"])
    if data["claim"] != lev.claim:
        diffs.append(f"claim: the file's claim text is not the {lev.value} level's claim")
    n = model.team.robots
    graph = Graph.of(model.formation(formation), n)
    idx = graph.index()
    for m, g in enumerate(data["gains"], start=1):
        if g["robot"] > n or g["neighbor"] > n:
            diffs.append(f"gains: gamma_{g['robot']}{g['neighbor']} names a robot outside 1..{n}")
            return Verification(None, False, tuple(diffs))
        if (g["robot"] - 1, g["neighbor"] - 1) not in idx:
            dropped = (min(g["robot"], g["neighbor"]) - 1, max(g["robot"], g["neighbor"]) - 1) in graph.dropped
            raise CertificationError(_fix(
                f"certificate: gains[{m}]: gamma_{g['robot']}{g['neighbor']} is a gain on robots that are not a "
                f"constrained pair of formation {formation!r}" + (" (their weight is 0)" if dropped else "")
                + "; the certifier writes gains on the formation's pairs only, and a gain elsewhere is in no claim"))
    gains = [(g["robot"] - 1, g["neighbor"] - 1, float(g["gamma"])) for g in data["gains"]]
    declared = model.formation(formation).pair_gains
    if data["gains_source"] == "declared" and not declared:
        diffs.append(f"gains_source: the file says the gains are the model's declared pair_gains, but formation "
                     f"{formation!r} declares none")
    if declared:
        want = {(i, k): float(v) for i, k, v in declared}
        have = {(i, k): v for i, k, v in gains if v != 0.0 or (i, k) in want}
        if want != have:
            key = next(iter(sorted(set(want) ^ set(have)) or
                            [k for k in sorted(want) if want[k] != have.get(k)]))
            diffs.append(f"gains: the model declares pair_gains that are not the certificate's (gamma_{key[0] + 1}"
                         f"{key[1] + 1}: model {want.get(key)}, certificate {have.get(key)}); the certificate does "
                         "not describe the gains this model runs")
    at = None
    if data["configuration"] is not None and lev is Level.POINTWISE:
        at = np.array(data["configuration"]["positions"], dtype=float)
        if at.shape != (n, 2):
            raise CertificationError(_fix(f"certificate: configuration.positions: {at.shape[0]} positions for {n} robots"))
    bnb = next((c["passed"] for c in data["checks"] if c["name"] == "interval_bnb"), False)
    stored = levels.Stored(data["margin"], data["exact_proof"], bnb) if lev is Level.BAND else False
    if data["exact_proof"] is not None and lev is not Level.BAND:
        diffs.append("exact_proof: only band certificates carry one")
    with _progress.reporting(progress):
        ctx, _ = _context(model, formation, lev, gains, 0)
        with _single_thread_blas():
            rec = _certify(ctx, lev, model, at, False, None, stored, data.get("gain_set"))
            proven = rec
            if lev is Level.BAND and data["certified"] and not rec.certified and data["exact_proof"] is not None:
                proven = _certify(ctx, lev, model, at, False, None, False)  # what holds without the file's proof
    _derived(data, rec, lev)
    diffs.extend(_gain_set.differences(data.get("gain_set"), rec, rtol))
    if rec.certified != data["certified"]:
        diffs.append(f"verdict: the file says certified={data['certified']}, the re-check gives {rec.certified}")
    m = data["margin"]
    if (m is None) != (rec.margin is None) or (
            m is not None and abs(rec.margin - m) > rtol * max(abs(m), rec.gain_bounds[1] * 1e-6)):
        diffs.append(f"margin: the file says {m!r}, the re-check gives {rec.margin!r}")
    mine = {c.name: c for c in rec.checks}
    for c in data["checks"]:
        if c["name"] in _SEARCH_ONLY or (c["name"] == "band_exact" and c["passed"] is None):
            continue  # (an exact proof not found at certification: informational, needs a solver)
        r = mine.get(c["name"])
        if r is None:
            diffs.append(f"checks: {c['name']!r} is not a check of this level at these gains")
            continue
        if c["passed"] != r.passed:
            diffs.append(f"checks: {c['name']} passed={c['passed']} in the file, {r.passed} in the re-check")
        elif c["value"] is not None and r.value is not None and \
                abs(c["value"] - r.value) > rtol * max(abs(c["value"]), abs(r.value)) + 1e-9:
            diffs.append(f"checks: {c['name']} value {c['value']!r} in the file, {r.value!r} in the re-check")
    if data["certified"] and rec.certified and _headline(data["reason"]) != _headline(rec.reason):
        # a certified file's reason opens with the claim at its margin, as the re-check words it
        # (what follows is the certifier's account of how it was found: not re-decided)
        diffs.append(f"reason: the file opens with {_headline(data['reason'])[:80]!r}, the re-check with "
                     f"{_headline(rec.reason)[:80]!r}")
    if data["gains_source"] != "search":
        # fixed gains: certifying and re-checking run the same evaluation (no solver, no search),
        # so the solver record, and (but for the band level's margin steps) the reason, are reproduced
        if (data["solver"]["name"], data["solver"]["status"]) != (rec.solver.name, rec.solver.status):
            diffs.append(f"solver: the file says {data['solver']['name']!r} ({data['solver']['status']}), the "
                         f"re-check of fixed gains uses {rec.solver.name!r} ({rec.solver.status})")
        if lev is not Level.BAND and data["reason"] != rec.reason:
            diffs.append(f"reason: the file says {data['reason'][:80]!r}, the re-check {rec.reason[:80]!r}")
    if data["proof"] != rec.proof:
        diffs.append(f"proof: the file says {data['proof']!r}, the re-check rests on {rec.proof!r}")
    stored_names = {c["name"] for c in data["checks"]}
    for name in mine:
        if name not in stored_names and name not in _SEARCH_ONLY:
            diffs.append(f"checks: {name!r} is missing from the file")
    if data["counterexample"] is None and rec.counterexample is not None and not data["certified"]:
        # (the search is seeded: the re-check runs the certifier's default seed 0)
        diffs.append("counterexample: the re-check finds one at these gains and the file has none (the certifier "
                     "writes the counterexample of every negative verdict it finds one for)")
    if data["counterexample"] is not None:
        x = np.array(data["counterexample"]["positions"], dtype=float)
        if x.shape != (n, 2):
            raise CertificationError(_fix(f"certificate: counterexample.positions: {x.shape[0]} positions for {n} robots"))
        ok, why = confirm_counterexample(model, rec, x)
        if not ok:
            diffs.append(f"counterexample not confirmed: {why}")
    return Verification(rec, not diffs, tuple(diffs), proven)


def _headline(reason: str) -> str:
    """The opening clause of a verdict's reason (up to the first " (", "; " or ", ")."""
    return re.split(r" \(|; |, ", reason, maxsplit=1)[0]


def _derived(data: dict, rec: Certificate, lev: Level) -> None:
    """Fields the certifier derives from the model (not inputs) must be what the model gives:
    the stored configuration of every level but pointwise (where it is the input)."""
    if lev is Level.POINTWISE:
        return
    want = rec.to_json()["configuration"]
    have = data["configuration"]
    if (want is None) != (have is None):
        raise CertificationError(_fix(f"certificate: configuration: the {lev.value} level "
                                      + ("stores none" if want is None else "stores the model's target shape")
                                      + f", the file {'has one' if have is not None else 'has none'}"))
    if want is None:
        return
    a, b = np.array(have["positions"], float), np.array(want["positions"], float)
    scale = max(1.0, float(np.max(np.abs(b))))
    if a.shape != b.shape or float(np.max(np.abs(a - b))) > 1e-9 * scale:
        raise CertificationError(_fix("certificate: configuration: not the target shape the model gives for formation "
                                      f"{rec.formation!r} (the {lev.value} level's claim is about the model's target)"))
