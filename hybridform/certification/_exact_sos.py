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

:func:`find` produces the rounded matrices with Clarabel through cvxpy (the certifier's one
program builder, :mod:`hybridform.certification.solvers._programs`): at fixed ``t_e`` it
maximises the smallest eigenvalue λ (``X_b = Y_b + λI``, ``Y_b ⪰ 0``), so that rounding
and projection (perturbations ~1e-11) cannot leave the PSD cone when λ is not tiny;
:func:`max_t` gives the largest ``t_e`` the bases reach. Neither is trusted: only
:func:`check` decides.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import flint
import numpy as np

from hybridform.certification._exact import _ldl_psd, q, to_float
from hybridform.certification.solvers import _programs
from hybridform.certification.solvers._programs import OPTIMAL
from hybridform.certification.solvers._sos import _mono_basis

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
    return tuple(_mono_basis(nv, idx, deg))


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
    """The identity for edge e at gains ``S`` = (γ_ij, γ_ji) (summed exactly) and ``neighbours``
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
    Sq = sum((q(v) for v in S), flint.fmpq(0)) if isinstance(S, tuple) else q(S)  # a float sum would round
    negf = _mul(_c(nv, Sq * 8 * q(tau)), _mul(_add(_mul(r, r), _c(nv, -D(dist) ** 2)), r))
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
        if not isinstance(ent, dict) or set(ent) != {"pair", "mutual", "blocks"} or ent["pair"] != [i + 1, j + 1] \
                or not isinstance(ent["mutual"], bool):
            return f"edges[{n}]: expected {{\"pair\": [{i + 1}, {j + 1}], \"mutual\": true|false, \"blocks\": ...}}"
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


def _residual(p: EdgeProblem, Xs, feeds) -> dict:
    """Nonzero coefficients of ``target − Σ_b m_bᵀ X_b m_b h_b`` (exact, accumulated in place)."""
    out = dict(p.target)
    zero = flint.fmpq(0)
    for X, f in zip(Xs, feeds):
        for (a, c), poly in f.items():
            x = X[a][c]
            if x == 0:
                continue
            for m, v in poly.items():
                out[m] = out.get(m, zero) - x * v
    return {m: v for m, v in out.items() if v != 0}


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
    resid = _residual(p, Xs, feeds)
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
    if _residual(p, Xs, feeds):
        return False, "the identity does not hold after the projection"
    for nb, X in enumerate(Xs):
        ok, how = _ldl_psd([row[:] for row in X])
        if not ok:
            return False, f"Gram block {nb + 1} ({p.blocks[nb].kind}, {len(X)}x{len(X)}) is not PSD: {how}"
    return True, f"identity exact, {len(Xs)} Gram blocks PSD by LDL^T over the rationals"


# -- the float side: candidates only ------------------------------------------------------
def _program(p: EdgeProblem, free_t: bool):
    """The search program of ``p`` as an :class:`~hybridform.certification.solvers._programs.Identity`
    (solved through cvxpy + Clarabel by :func:`_solve`): Gram blocks ``Y_b ⪰ 0`` and one scalar
    s = λ (``X_b = Y_b + λI``, max λ ≤ 1) or s = t (``X_b = Y_b``, max t); one equality row per
    monomial of the identity. Returns ``(identity, offs)``: ``offs`` = (offset, n) of each
    block's svec in the vector ``x = [svec Y_1, ..., svec Y_B, s]`` that :func:`_solve` returns."""
    monos: dict = {(0,) * p.nv: 0}
    rows, cols, vals, diag, sizes, ns = _programs.gram_triplets([(b.basis, b.mult) for b in p.blocks], monos, to_float)
    for m in p.target:
        monos.setdefault(m, len(monos))
    nm = len(monos)
    if free_t:
        srow, sval = np.zeros(1, np.int64), np.ones(1)
    else:  # λ's column: Σ_b (identity's coefficients of the diagonal entries of X_b)
        lam = np.bincount(rows[diag], vals[diag], minlength=nm)
        srow = np.flatnonzero(lam)
        sval = lam[srow]
    target = np.zeros(nm)
    for m, v in p.target.items():
        target[monos[m]] = to_float(v)
    idn = _programs.Identity(sizes, 1, np.concatenate([rows, srow]), np.concatenate([cols, np.full(len(srow), ns)]),
                             np.concatenate([vals, sval]), target, 0, np.full(1, -np.inf),
                             np.full(1, np.inf if free_t else 1.0))
    offs, off = [], 0
    for n in sizes:
        offs.append((off, n))
        off += n * (n + 1) // 2
    return idn, offs


def _solve(p: EdgeProblem, free_t: bool):
    idn, offs = _program(p, free_t)
    sol = _programs.solve_identity(idn)
    if sol.result.status != OPTIMAL or sol.grams is None:
        return None, offs
    return np.concatenate([*(_programs.svec(Y) for Y in sol.grams), sol.u]), offs


def max_t(p: EdgeProblem) -> float | None:
    """Largest t with −f̃ − t = SOS in these bases (solver value, ``p`` built with margin None)."""
    x, _ = _solve(p, True)
    return None if x is None else float(x[-1])


def find_cheapest(problem, mutual: bool):
    """:func:`find` for ``problem(False)`` (without the mutual-range blocks: ≈ 10× faster to
    solve, and enough wherever the interval bounds, which drop them too, already prove the
    edge), then, when ``mutual`` and that found nothing, for ``problem(True)``. Returns
    ``(ints, λ, used_mutual, p)``: the rounded Gram matrices (None when neither program gave
    strictly feasible ones), the last solver's smallest eigenvalue, whether the mutual-range
    blocks were used, and the problem the matrices belong to."""
    ints = lam = p = None
    use = False
    for use in (False, True) if mutual else (False,):
        p = problem(use)
        ints, lam = find(p)
        if ints is not None:
            break
    return ints, lam, use, p


def find(p: EdgeProblem, bits: int = BITS) -> tuple[list[list[int]] | None, float | None]:
    """Rounded Gram matrices for ``p`` (upper triangles as integers ×2^-bits) and the
    solver's smallest eigenvalue λ; ``(None, λ)`` when λ ≤ 0 or the status is not optimal."""
    x, offs = _solve(p, False)
    if x is None:
        return None, None
    lv = float(x[-1])
    if lv <= 0:
        return None, lv
    out = []
    for off, n in offs:
        Y = np.zeros((n, n))
        for c in range(n):
            for r in range(c + 1):
                v = x[off + c * (c + 1) // 2 + r]
                Y[r, c] = Y[c, r] = v if r == c else v * 2.0 ** -0.5
        X = Y + lv * np.eye(n)
        iu = np.triu_indices(n)
        out.append([int(v) for v in np.rint(X[iu] * 2.0 ** bits)])
    return out, lv
