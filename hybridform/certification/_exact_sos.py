"""Exact rational proofs of the band condition: Putinar SOS identities checked over ℚ.

Contract
--------
For one edge e = (i, j) in the band (the frame and notation of
:mod:`hybridform.certification.solvers._interval`, scaled by δ: ρ = δ r, x_k = δ y_k,
``f = δ³ f̃``), a band certificate with margin m claims ``f̃ ≤ −t_e`` on the domain, with
``t_e = m·a_e/δ³ = 8 m τ_e (r_lo² − D_e²) r_lo`` (``a_e`` the smallest ‖g_e‖ on the band,
``r_lo = (δ − ε)/δ``, ``D = Δ/δ``). The proof is a polynomial identity

    −f̃ − t_e = Σ_b  m_b(z)ᵀ X_b m_b(z) · h_b(z),     X_b ⪰ 0,

with the monomial bases m_b and multipliers h_b of :func:`edge_problem` (h = 1, the band
``(r − r_lo)(1 − r)``, the range constraints ``1 − ‖y_k‖²``, ``1 − ‖y_k − (r, 0)‖²`` and,
for two neighbours that are themselves a formation pair, ``1 − ‖y_k − y_l‖²``). Each h_b is
≥ 0 on the domain, so the identity proves the claim there. Every number in it is an exact
rational: gains, weights, distances, δ and ε at their float values (every float is a dyadic
rational), and the margin as written in the file.

A proof is stored as the Gram matrices rounded to multiples of ``2^-bits`` (integers).
:func:`check` decides it exactly (python-flint ``fmpq``): it computes the residual of the
identity, moves it into the blocks with h = 1 by the orthogonal projection of Peyrl and
Parrilo (each entry of such a block feeds exactly one monomial, so the projection adds
``R_α / n_α`` to the n_α entries that feed monomial α), confirms that the identity then
holds with zero residual, and factors every Gram matrix by LDLᵀ over the rationals (PSD iff
every pivot ≥ 0 and a zero pivot has a zero row). No float enters the decision.

:func:`find` produces the rounded matrices with cvxpy + Clarabel: at fixed ``t_e`` it
maximises the smallest eigenvalue λ (``X_b = Y_b + λI``, ``Y_b ⪰ 0``), so that rounding
and projection (perturbations ~1e-11) cannot leave the PSD cone when λ is not tiny;
:func:`max_t` gives the largest ``t_e`` the bases reach. Neither is trusted: only
:func:`check` decides.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import flint

from hybridform.certification._exact import _ldl_psd, q, to_float

__all__ = ["Block", "EdgeProblem", "edge_problem", "check", "find", "max_t", "malformed", "BITS"]

#: Gram entries are stored as integers times 2^-BITS: rounding moves them by ≤ 2^-37 ≈ 7e-12,
#: far below the smallest eigenvalue :func:`find` aims for at useful margins.
BITS = 36

Mono = tuple


def _add(p: dict, r: dict, s=1) -> dict:
    out = dict(p)
    for k, v in r.items():
        out[k] = out.get(k, flint.fmpq(0)) + s * v
    return {k: v for k, v in out.items() if v != 0}


def _mul(p: dict, r: dict) -> dict:
    out: dict = {}
    for (a, u), (b, v) in itertools.product(p.items(), r.items()):
        k = tuple(x + y for x, y in zip(a, b))
        out[k] = out.get(k, flint.fmpq(0)) + u * v
    return {k: v for k, v in out.items() if v != 0}


def _var(nv: int, j: int) -> dict:
    e = [0] * nv
    e[j] = 1
    return {tuple(e): flint.fmpq(1)}


def _c(nv: int, c) -> dict:
    c = c if isinstance(c, flint.fmpq) else q(c)
    return {(0,) * nv: c} if c != 0 else {}


def _basis(nv: int, idx, deg: int) -> tuple[Mono, ...]:
    out = []
    for d in range(deg + 1):
        for comb in itertools.combinations_with_replacement(idx, d):
            e = [0] * nv
            for j in comb:
                e[j] += 1
            out.append(tuple(e))
    return tuple(out)


@dataclass(frozen=True)
class Block:
    """One Gram block: ``m_bᵀ X_b m_b · h_b`` with ``basis`` = m_b and ``mult`` = h_b."""

    kind: str  # "1" (h = 1), "band", "range_i", "range_j", "mutual"
    basis: tuple[Mono, ...]
    mult: dict


@dataclass(frozen=True)
class EdgeProblem:
    """The identity of one edge: ``target`` = −f̃ − t_e (exact), the blocks, the variable count."""

    nv: int
    target: dict
    blocks: tuple[Block, ...]
    t: flint.fmpq


def edge_problem(S, tau, dist, neighbours, delta, band, margin, mutual=()) -> EdgeProblem:
    """The identity for edge e at gains ``S`` = γ_ij + γ_ji and ``neighbours``
    (:class:`~hybridform.certification.solvers._interval.Neighbour`), claimed margin
    ``margin`` (``None``: t = 0, the target −f̃ itself); ``mutual`` = pairs (c, d) of
    neighbour positions in ``neighbours`` that are a formation pair (in range of each other)."""
    K = len(neighbours)
    nv = 1 + 2 * K
    dq = q(delta)
    D = lambda x: q(x) / dq  # noqa: E731  (exact Δ/δ)
    r = _var(nv, 0)
    rlo = (dq - q(band)) / dq
    one = _c(nv, 1)
    # −f̃ = S·8τ(r² − D²) r + Σ γ_ik 8τ_ik (‖y‖² − D_ik²) y_1 + Σ γ_jk 8τ_jk (‖y − (r,0)‖² − D_jk²)(r − y_1)
    negf = _mul(_c(nv, q(S) * 8 * q(tau)), _mul(_add(_mul(r, r), _c(nv, -D(dist) ** 2)), r))
    g_band = _mul(_add(r, _c(nv, -rlo)), _add(one, r, -1))
    blocks = [Block("1", _basis(nv, [0], 2), one), Block("band", _basis(nv, [0], 1), g_band)]
    ys = []
    for k, nb in enumerate(neighbours):
        y1, y2 = _var(nv, 1 + 2 * k), _var(nv, 2 + 2 * k)
        ys.append((y1, y2))
        dx = _add(r, y1, -1)
        if nb.gi is not None and nb.gi != 0.0:
            s = _mul(_c(nv, 8 * q(nb.ti)), _add(_add(_mul(y1, y1), _mul(y2, y2)), _c(nv, -D(nb.di) ** 2)))
            negf = _add(negf, _mul(_c(nv, nb.gi), _mul(s, y1)))
        if nb.gj is not None and nb.gj != 0.0:
            s = _mul(_c(nv, 8 * q(nb.tj)), _add(_add(_mul(dx, dx), _mul(y2, y2)), _c(nv, -D(nb.dj) ** 2)))
            negf = _add(negf, _mul(_c(nv, nb.gj), _mul(s, dx)))
        idx = [0, 1 + 2 * k, 2 + 2 * k]
        blocks.append(Block("1", _basis(nv, idx, 2), one))
        blocks.append(Block("band", _basis(nv, idx, 1), g_band))
        if nb.gi is not None:
            blocks.append(Block("range_i", _basis(nv, idx, 1), _add(one, _add(_mul(y1, y1), _mul(y2, y2)), -1)))
        if nb.gj is not None:
            blocks.append(Block("range_j", _basis(nv, idx, 1), _add(one, _add(_mul(dx, dx), _mul(y2, y2)), -1)))
    for c, d in mutual:
        (a1, a2), (b1, b2) = ys[c], ys[d]
        u, w = _add(a1, b1, -1), _add(a2, b2, -1)
        idx = [0, 1 + 2 * c, 2 + 2 * c, 1 + 2 * d, 2 + 2 * d]
        blocks.append(Block("1", _basis(nv, idx, 2), one))
        blocks.append(Block("mutual", _basis(nv, idx, 1), _add(one, _add(_mul(u, u), _mul(w, w)), -1)))
    t = flint.fmpq(0)
    if margin is not None:
        t = q(margin) * 8 * q(tau) * (rlo * rlo - D(dist) ** 2) * rlo
    return EdgeProblem(nv, _add(negf, _c(nv, t), -1), tuple(blocks), t)


def malformed(data, graph) -> str | None:
    """Why a stored proof (``exact_proof`` of a certificate file) does not have the shape of
    one for ``graph``'s edges, or None. The numbers themselves are decided by :func:`check`."""
    if not isinstance(data, dict) or set(data) != {"method", "bits", "edges"}:
        return 'expected an object {"method", "bits", "edges"}'
    if data["method"] != "putinar-sos-rational":
        return f"method {data['method']!r} is not 'putinar-sos-rational'"
    if not isinstance(data["bits"], int) or isinstance(data["bits"], bool) or not 0 <= data["bits"] <= 200:
        return f"bits {data['bits']!r} is not an integer in 0..200"
    edges = data["edges"]
    if not isinstance(edges, list) or len(edges) != graph.E:
        return f"expected one entry per pair ({graph.E})"
    for n, (ent, (i, j)) in enumerate(zip(edges, graph.edges), start=1):
        if not isinstance(ent, dict) or set(ent) != {"pair", "blocks"} or ent["pair"] != [i + 1, j + 1]:
            return f"edges[{n}]: expected {{\"pair\": [{i + 1}, {j + 1}], \"blocks\": ...}}"
        bl = ent["blocks"]
        if not isinstance(bl, list) or not all(isinstance(b, list) and all(isinstance(v, int) and not isinstance(v, bool)
                                                                          for v in b) for b in bl):
            return f"edges[{n}].blocks: expected lists of integers"
    return None


def _feeds(p: EdgeProblem):
    """Per block: {(a, c): {monomial: coefficient}} of ``m_a m_c h_b`` (ordered pairs)."""
    out = []
    for b in p.blocks:
        f = {}
        for a, c in itertools.product(range(len(b.basis)), repeat=2):
            base = tuple(x + y for x, y in zip(b.basis[a], b.basis[c]))
            f[(a, c)] = {tuple(x + y for x, y in zip(base, ge)): gv for ge, gv in b.mult.items()}
        out.append(f)
    return out


def _unpack(ints, n: int, bits: int):
    """Upper triangle (row-major) of integers → symmetric n×n list of fmpq."""
    X = [[flint.fmpq(0)] * n for _ in range(n)]
    scale = flint.fmpz(2) ** bits
    it = iter(ints)
    for a in range(n):
        for c in range(a, n):
            X[a][c] = X[c][a] = flint.fmpq(int(next(it)), scale)
    return X


def check(p: EdgeProblem, blocks_ints, bits: int = BITS) -> tuple[bool, str]:
    """Decide a stored proof exactly (see the module docstring): ``(proved, how)``."""
    if len(blocks_ints) != len(p.blocks):
        return False, f"{len(blocks_ints)} Gram blocks stored, the identity has {len(p.blocks)}"
    Xs = []
    for n_b, (b, ints) in enumerate(zip(p.blocks, blocks_ints)):
        n = len(b.basis)
        if len(ints) != n * (n + 1) // 2:
            return False, f"Gram block {n_b + 1}: {len(ints)} entries stored, a {n}x{n} block has {n * (n + 1) // 2}"
        Xs.append(_unpack(ints, n, bits))
    feeds = _feeds(p)
    resid = dict(p.target)
    for X, f in zip(Xs, feeds):
        for (a, c), poly in f.items():
            if X[a][c] != 0:
                resid = _add(resid, poly, -X[a][c])
    # Peyrl–Parrilo: in a block with h = 1 the entry (a, c) feeds monomial m_a m_c alone
    who: dict = {}
    for nb, (b, f) in enumerate(zip(p.blocks, feeds)):
        if b.kind == "1":
            for (a, c), poly in f.items():
                (mono,) = poly
                who.setdefault(mono, []).append((nb, a, c))
    for mono, val in resid.items():
        ent = who.get(mono)
        if not ent:
            return False, f"the identity's residual has monomial {mono}, which no h = 1 block can absorb"
        share = val / len(ent)
        for nb, a, c in ent:
            Xs[nb][a][c] += share
    left = dict(p.target)
    for X, f in zip(Xs, feeds):
        for (a, c), poly in f.items():
            if X[a][c] != 0:
                left = _add(left, poly, -X[a][c])
    if left:
        return False, "the identity does not hold after the projection"
    for nb, X in enumerate(Xs):
        ok, how = _ldl_psd([row[:] for row in X])
        if not ok:
            return False, f"Gram block {nb + 1} ({p.blocks[nb].kind}, {len(X)}x{len(X)}) is not PSD: {how}"
    return True, f"identity exact, {len(Xs)} Gram blocks PSD by LDL^T over the rationals"


# -- the float side: candidates only ------------------------------------------------------
def _program(p: EdgeProblem, free_t: bool):
    import cvxpy as cp  # heavy: only when a proof is searched
    import numpy as np
    import scipy.sparse as sp

    feeds = _feeds(p)
    monos: dict = {(0,) * p.nv: 0}

    def row(m):
        if m not in monos:
            monos[m] = len(monos)
        return monos[m]

    mats = []
    for b, f in zip(p.blocks, feeds):
        n = len(b.basis)
        rr, cc, vv = [], [], []
        for (a, c), poly in f.items():
            for m, v in poly.items():
                rr.append(row(m))
                cc.append(c * n + a)
                vv.append(to_float(v))
        mats.append((rr, cc, vv, n))
    for m in p.target:
        row(m)
    nm = len(monos)
    target = np.zeros(nm)
    for m, v in p.target.items():
        target[monos[m]] = to_float(v)
    lam, t = cp.Variable(), cp.Variable()
    Ys = [cp.Variable((n, n), PSD=True) for *_, n in mats]
    lhs = 0
    for (rr, cc, vv, n), Y in zip(mats, Ys):
        M = sp.csr_matrix((vv, (rr, cc)), shape=(nm, n * n))
        X = Y if free_t else Y + lam * np.eye(n)
        lhs = lhs + M @ cp.vec(X, order="F")
    e0 = np.zeros(nm)
    e0[0] = 1.0
    if free_t:
        prob = cp.Problem(cp.Maximize(t), [lhs + t * e0 == target])
    else:
        prob = cp.Problem(cp.Maximize(lam), [lhs == target, lam <= 1.0])
    return cp, prob, Ys, lam, t


def _solve(cp, prob) -> bool:
    """Solve with Clarabel; False on a solver error. cvxpy's "may be inaccurate" warning is
    dropped: the status is read instead, and nothing here is trusted anyway."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        try:
            prob.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return False
    return True


def max_t(p: EdgeProblem) -> float | None:
    """Largest t with −f̃ − t = SOS in these bases (solver value, ``p`` built with margin None)."""
    cp, prob, _, _, t = _program(p, True)
    if not _solve(cp, prob):
        return None
    return float(t.value) if prob.status == "optimal" and t.value is not None else None


def find(p: EdgeProblem, bits: int = BITS) -> tuple[list[list[int]] | None, float | None]:
    """Rounded Gram matrices for ``p`` (upper triangles as integers ×2^-bits) and the
    solver's smallest eigenvalue λ; ``(None, λ)`` when λ ≤ 0 or the status is not optimal."""
    import numpy as np

    cp, prob, Ys, lam, _ = _program(p, False)
    if not _solve(cp, prob):
        return None, None
    if prob.status != "optimal" or lam.value is None:
        return None, None
    lv = float(lam.value)
    if lv <= 0:
        return None, lv
    out = []
    for Y in Ys:
        X = np.asarray(Y.value, float)
        X = 0.5 * (X + X.T) + lv * np.eye(X.shape[0])
        iu = np.triu_indices(X.shape[0])
        out.append([int(v) for v in np.rint(X[iu] * 2.0 ** bits)])
    return out, lv
