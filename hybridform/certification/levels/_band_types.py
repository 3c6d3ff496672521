"""The band level by neighbourhood type: one exact proof per type, referenced by every edge.

Contract
--------
Edges with equal keys (:mod:`~hybridform.certification._types`) have one band identity, so
one exact rational Putinar proof (:mod:`~hybridform.certification._exact_sos`) decides all
of them. The route, for formations with at most :data:`MAX_TYPES` types (the cost is per
type, not per edge):

* search (no fixed gains): gains shared per colour (a directed gain is a function of the
  structural type of its pair and of its end's role), one joint SOS program
  (:func:`~hybridform.certification.solvers._sos_search.search_band_sos`) with one
  constraint block per type, without and then with the neighbours' mutual range; the
  program only proposes: its gains and (1 − 10⁻³) × its margin are then decided exactly.
* fixed gains: the margin is (1 − 10⁻³) × the smallest per-type SOS optimum.
* a stored proof (``--verify``): decided as stored, no search: the colours and every edge's
  key are recomputed from the model and the file's gains (never read from the file), the
  gains must follow the colour rule, every edge must have the key of the type it references,
  and each type's identity is decided once over the rationals.

The file form (``exact_proof``)::

    {"method": "putinar-sos-rational-types", "bits": B,
     "types": [{"first": [i, j], "count": n, "mutual": bool, "blocks": [[int, ...], ...]}, ...],
     "edge_types": [t_1, ..., t_E]}          # 0-based type of each pair, in the formation's order

``first`` is the first pair of the type (1-based robots) and ``count`` its number of pairs:
both restate ``edge_types`` for a reader and are checked against it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hybridform.certification import _exact_sos, _progress, _types
from hybridform.certification._certificate import Check, Level, SolverInfo
from hybridform.certification.solvers._conic import INACCURATE, OPTIMAL
from hybridform.certification.solvers._sos_search import search_band_sos

__all__ = ["METHOD", "MAX_TYPES", "Typing", "typing", "is_typed", "malformed", "search", "fixed", "stored"]

METHOD = "putinar-sos-rational-types"
#: Above this many types the per-type route is not tried (its cost is per type).
MAX_TYPES = 64
#: The margin proven exactly is this fraction of the solver's (room for rounding).
SHRINK = 1.0 - 1e-3


@dataclass(frozen=True)
class Typing:
    """Colours (V,) of the directed gains, type (E,) of each edge, one edge per type."""

    colours: tuple[int, ...]
    edge_type: tuple[int, ...]
    reps: tuple[int, ...]

    @property
    def count(self) -> int:
        return len(self.reps)


def typing(graph) -> Typing:
    col = _types.arc_colours(graph)
    te, _ = _types.edge_types(graph, col)
    reps = [None] * (max(te) + 1 if te else 0)
    for e, t in enumerate(te):
        if reps[t] is None:
            reps[t] = e
    return Typing(tuple(col), tuple(te), tuple(reps))


def is_typed(data) -> bool:
    return isinstance(data, dict) and data.get("method") == METHOD


def malformed(data, graph) -> str | None:
    """Why a stored per-type proof does not have the shape of one for ``graph``, or None."""
    if set(data) != {"method", "bits", "types", "edge_types"}:
        return 'expected an object {"method", "bits", "types", "edge_types"}'
    if not isinstance(data["bits"], int) or isinstance(data["bits"], bool) or not 0 <= data["bits"] <= 200:
        return f"bits {data['bits']!r} is not an integer in 0..200"
    types, et = data["types"], data["edge_types"]
    if not isinstance(types, list) or not types:
        return "types: expected a non-empty list"
    if not isinstance(et, list) or len(et) != graph.E or not all(
            isinstance(t, int) and not isinstance(t, bool) and 0 <= t < len(types) for t in et):
        return f"edge_types: expected one type number in 0..{len(types) - 1} per pair ({graph.E})"
    for n, ty in enumerate(types):
        if not isinstance(ty, dict) or set(ty) != {"first", "count", "mutual", "blocks"}:
            return f'types[{n}]: expected {{"first", "count", "mutual", "blocks"}}'
        mine = [e for e, t in enumerate(et) if t == n]
        if not mine:
            return f"types[{n}]: no pair references it"
        i, j = graph.edges[mine[0]]
        if ty["first"] != [i + 1, j + 1] or ty["count"] != len(mine):
            return (f"types[{n}]: first/count {ty['first']!r}/{ty['count']!r} do not restate edge_types "
                    f"(first pair {i + 1}-{j + 1}, {len(mine)} pairs)")
        if not isinstance(ty["mutual"], bool):
            return f"types[{n}].mutual: expected true or false"
        bl = ty["blocks"]
        if not isinstance(bl, list) or not all(isinstance(b, list) and all(
                isinstance(v, int) and not isinstance(v, bool) for v in b) for b in bl):
            return f"types[{n}].blocks: expected lists of integers"
    return None


def _lens(ctx):
    g = ctx.graph
    a, _, lens = g.band_coefficients(ctx.delta, ctx.band)
    return a, Check("lens_bounds", None, float(sum(lens)), "neighbour terms bounded over the lens (adjacent to both ends)")


def _types_check(ctx, T: Typing, groups: int) -> Check:
    g = ctx.graph
    return Check("band_types", True, float(groups),
                 f"{g.E} pairs in {groups} neighbourhood types (keys recomputed from the model and the gains: "
                 "distances, weights, gains and mutual pairs of the edge's neighbours, exact, up to relabelling and "
                 f"exchanging the ends); the gains follow the per-type rule ({max(T.colours) + 1} colours: a directed "
                 "gain is a function of its pair's structural type and its end's role); one exact proof per type")


def _groups(keys) -> tuple[list[int], list[tuple]]:
    ids: dict = {}
    per = [ids.setdefault(k, len(ids)) for k in keys]
    return per, list(ids)


def _rule_breach(ctx, T: Typing, gvec) -> str | None:
    """The first pair of directed gains of one colour that differ, or None."""
    g = ctx.graph
    first: dict = {}
    names = [(int(r), int(k)) for r, k in zip(g.var_robot(), g.var_neighbor())]
    for v, c in enumerate(T.colours):
        if c in first and gvec[v] != gvec[first[c]]:
            (a, b), (p, q) = names[first[c]], names[v]
            return (f"gamma_{a + 1}{b + 1} = {gvec[first[c]]!r} and gamma_{p + 1}{q + 1} = {gvec[v]!r} differ, but their "
                    "pairs and ends have one neighbourhood type (the per-type rule shares them)")
        first.setdefault(c, v)
    return None


def _decide(ctx, gvec, margin, keys, per, stored=None):
    """Find (``stored`` None) or decide each type's proof: ``(check, data)``; data None on failure."""
    _progress.stage(_progress.Stage.EXACT)
    g = ctx.graph
    t0 = time.perf_counter()
    bits = stored["bits"] if stored else _exact_sos.BITS
    out, nmut = [], 0
    for t, key in enumerate(keys):
        mine = [e for e, s in enumerate(per) if s == t]
        i, j = g.edges[mine[0]]
        has_mut = bool(key[4])
        if stored is None:
            ints, lam, use, p = _exact_sos.find_cheapest(
                lambda use, key=key: _types.problem_of(key, ctx.delta, ctx.band, margin, mutual=use), has_mut)
            if ints is None:
                return Check("band_exact", None, None,
                             f"no exact proof at margin {margin:.6g}: type of pair {i + 1}-{j + 1} ({len(mine)} pairs): "
                             f"its SOS program found no strictly feasible Gram matrices (smallest eigenvalue {lam!r})"), None
        else:
            ty = stored["types"][t]
            use, ints = ty["mutual"], ty["blocks"]
            p = _types.problem_of(key, ctx.delta, ctx.band, margin, mutual=use)
        ok, how = _exact_sos.check(p, ints, bits)
        if not ok:
            return Check("band_exact", False if stored else None, None,
                         f"type of pair {i + 1}-{j + 1} ({len(mine)} pairs): the exact check refuses the proof: {how}"), None
        nmut += bool(use and has_mut)
        out.append({"first": [i + 1, j + 1], "count": len(mine), "mutual": bool(use and has_mut), "blocks": ints})
    data = {"method": METHOD, "bits": bits, "types": out, "edge_types": list(per)}
    return Check("band_exact", True, None,
                 f"{g.E}/{g.E} pairs proved exactly at margin {margin!r} by {len(keys)} identities, one per neighbourhood "
                 "type (every pair's key recomputed and equal to its type's): per type a Putinar identity "
                 "-f/delta^3 - margin*a_e/delta^3 = sum of (Gram-matrix squares) x (band, range and, for "
                 f"{nmut} types, mutual-range multipliers), Gram matrices stored as integers x 2^-{bits}; decided over the "
                 "rationals: residual projected into the h = 1 blocks (Peyrl-Parrilo), identity zero, every block PSD "
                 f"by LDL^T ({time.perf_counter() - t0:.2f} s)"), data


def _certificate(ctx, gvec, margin, checks, solver, data, src):
    reason = (f"every edge shrinks in the band: dW_e/dt <= -{margin:.4g}*a_e*|g_e|, proved exactly per neighbourhood "
              f"type ({len(data['types'])} rational Putinar SOS identities for {ctx.graph.E} pairs; {src})")
    return ctx.base(Level.BAND, certified=True, margin=float(margin), gains=ctx.graph.gain_list(gvec), reason=reason,
                    solver=solver, checks=checks, exact_proof=data)


def _prove(ctx, T, gvec, margin, checks, solver, src):
    keys_e = _types.edge_keys(ctx.graph, gvec)
    per, keys = _groups(keys_e)
    if margin is None:  # fixed gains: the smallest per-type SOS optimum, shrunk
        best = []
        for key in keys:
            # the plain identity's optimum, and with mutual pairs the (larger) one with their range
            ts = [_exact_sos.max_t(_types.problem_of(key, ctx.delta, ctx.band, None, mutual=use))
                  for use in ((False, True) if key[4] else (False,))]
            ts = [t for t in ts if t is not None]
            if not ts:
                return None
            t = max(ts)
            unit = _types.problem_of(key, ctx.delta, ctx.band, 1.0, mutual=False).t
            best.append(t / _exact_sos.to_float(unit))
        margin = SHRINK * min(best)
    if margin <= ctx.floor(gvec):
        return None
    chk, data = _decide(ctx, gvec, margin, keys, per)
    checks = list(checks) + [_types_check(ctx, T, len(keys)), chk]
    if data is None:
        return None
    return _certificate(ctx, gvec, margin, checks, solver, data, src)


def search(ctx, T: Typing, checks: list):
    """Per-type gain search and exact proof (no fixed gains): a certificate or None (what was
    tried is appended to ``checks``)."""
    g = ctx.graph
    a, _, _ = g.band_coefficients(ctx.delta, ctx.band)
    for mutual, name in ((False, "sos_search"), (True, "sos_search_mutual")):
        res = search_band_sos(g, ctx.delta, ctx.band, a, np.full(g.V, ctx.lo), ctx.hi_vec, mutual=mutual,
                              edges=list(T.reps), share=list(T.colours))
        checks.append(Check(name, None, res.margin,
                            f"per-type SOS gain search ({T.count} type blocks for {g.E} pairs, gains shared over "
                            f"{max(T.colours) + 1} colours{', with the neighbours mutual range' if mutual else ''}; "
                            f"{res.time_s:.2f} s): status {res.status!r}; a proposal, decided exactly"))
        if res.status not in (OPTIMAL, INACCURATE) or res.gains is None or res.margin is None:
            continue
        cert = _prove(ctx, T, res.gains, SHRINK * res.margin, checks,
                      SolverInfo("cvxpy+clarabel (per-type SOS gain search)", res.status, res.time_s),
                      "gains from the per-type SOS search")
        if cert is not None:
            return cert
    return None


def fixed(ctx, T: Typing, gvec, checks: list, solver):
    """Fixed gains: the per-type exact proof at the largest margin the types' SOS programs reach
    (``solver``: the record a re-check of the file reproduces)."""
    if _rule_breach(ctx, T, gvec) is not None:
        return None  # gains off the rule still have keys, but rarely repeats: the per-edge route decides them
    return _prove(ctx, T, gvec, None, checks, solver, "the given gains")


def stored(ctx, exact, base_solver):
    """Decide a file's per-type proof (:class:`~hybridform.certification.levels._band.Stored`)
    without a solver: a certificate, certified or not, with the reason."""
    g = ctx.graph
    gvec = ctx.gains
    _, lens = _lens(ctx)
    checks = [lens]
    gl = g.gain_list(gvec)

    def refuse(why, chk=None):
        out = checks + [chk or Check("band_types", False, None, why)]
        return ctx.base(Level.BAND, certified=False, margin=None, gains=gl, solver=base_solver, checks=out,
                        reason=f"the stored per-type exact proof is refused: {why}")

    bad = malformed(exact.data, g)
    if bad:
        return refuse(f"malformed: {bad}")
    m = exact.margin
    if m is None or m <= ctx.floor(gvec):
        return refuse(f"the file's margin {m!r} is not above the floor {ctx.floor(gvec):.3g}")
    T = typing(g)
    breach = _rule_breach(ctx, T, gvec)
    if breach:
        return refuse(f"the gains do not follow the per-type rule: {breach}")
    keys_e = _types.edge_keys(g, gvec)
    et = exact.data["edge_types"]
    keys: list = [None] * len(exact.data["types"])
    for e, t in enumerate(et):
        if keys[t] is None:
            keys[t] = keys_e[e]
        elif keys_e[e] != keys[t]:
            i, j = g.edges[e]
            p, q = g.edges[et.index(t)]
            return refuse(f"pair {i + 1}-{j + 1} is stored as type {t}, but its neighbourhood (recomputed from the "
                          f"model and the gains) is not that of pair {p + 1}-{q + 1}, the type's first")
    groups = len(set(keys_e))
    checks.append(_types_check(ctx, T, groups))
    chk, data = _decide(ctx, gvec, m, keys, et, stored=exact.data)
    if data is None:
        return refuse(chk.detail, chk)
    checks.append(chk)
    return _certificate(ctx, gvec, m, checks, base_solver, data, "the file's gains")
