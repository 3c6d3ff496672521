"""Exact rational arithmetic for the certificates (python-flint ``fmpq``).

Contract
--------
Floating-point tolerances cannot decide a *face* condition: on a graph with cycles the
``global`` claim ``dW_tot/dt ≤ −m‖∇W_tot‖²`` can only hold for gains with
``sym Q(γ) z = 0`` on every cycle vector z (``Bz = 0``), and gains off that face by a
relative 1e-11 already make ``W_tot`` grow next to an equilibrium of ``W_tot`` where
``∇W_tot = 0`` but the edge gradients ``g_e`` do not vanish (they lie in the cycle space).
So everything here is decided on the exact rational values of the floats involved
(every float is a dyadic rational; ``Fraction(x)`` is exact):

* :func:`face_residual` — the entries of ``sym Q(γ) Z`` (Z a fundamental cycle basis),
  exactly; the face condition holds iff all are zero.
* :func:`global_margin_holds` — ``sym Q(γ) − m BᵀB ⪰ 0`` exactly, by an LDLᵀ factorisation
  with diagonal pivoting over the rationals (PSD iff every pivot is ≥ 0 and a zero pivot
  has a zero row). With the face condition exact, both matrices vanish on the cycle space,
  so it suffices to factor the block of a spanning forest's edges (size N − components).
* :func:`face_basis` — an exact basis of the face (reduced row echelon form), so that a
  gain search can return gains that lie on it exactly.
* :func:`total_rate` — ``dW_tot/dt`` and ``‖∇W_tot‖²`` of the limited-range flow at given
  positions, from first principles (``W_e = 2τ(ρ² − Δ²)²``, ``ẋ_i = −Σ γ_ik ∂W_ik/∂x_i``
  over sensed pairs), in exact arithmetic: the confirmation of counterexamples whose
  violation is far below float resolution.

Nothing here calls a solver or CasADi.
"""

from __future__ import annotations

from fractions import Fraction

import flint
import numpy as np

__all__ = ["q", "to_float", "face_residual", "global_margin_holds", "face_basis", "face_matrix", "face_point", "total_rate",
           "LDL_MAX"]

#: Largest forest block factored exactly (an O(n³) loop over fmpq; ≈ 2 s at n = 200 here).
LDL_MAX = 400


def q(x) -> flint.fmpq:
    """The exact rational value of a float (or int / Fraction)."""
    f = Fraction(x)
    return flint.fmpq(f.numerator, f.denominator)


def to_float(a: flint.fmpq) -> float:
    """Nearest float of an exact rational (for messages; never for decisions)."""
    return float(Fraction(int(a.p), int(a.q)))


def _sym_q_exact(g, gvec) -> dict[tuple[int, int], flint.fmpq]:
    """Nonzero entries of sym Q(γ) as exact rationals (keys (f, e), both triangles).

    ``Q_{f,e} = Σ_{r ∈ f ∩ e} B_{r,f} B_{r,e} γ_{r,e}`` (γ_{r,e}: robot r's gain on edge e's
    other end), summed robot by robot over pairs of incident edges; ``sym Q = (Q + Qᵀ)/2``.
    """
    out: dict[tuple[int, int], flint.fmpq] = {}
    half = flint.fmpq(1, 2)
    idx = g.index()
    inc = g.incident()
    for r in range(g.n):
        for e in inc[r]:
            i, k = g.edges[e]
            gam = float(gvec[idx[(r, k if r == i else i)]])
            if gam == 0.0:
                continue
            w = half * q(gam)
            be = 1 if r == i else -1
            for f in inc[r]:
                bf = 1 if g.edges[f][0] == r else -1
                val = w if be * bf > 0 else -w
                out[(f, e)] = out.get((f, e), flint.fmpq(0)) + val
                out[(e, f)] = out.get((e, f), flint.fmpq(0)) + val
    return out


def face_residual(g, gvec, Z) -> tuple[int, float]:
    """Exact ``sym Q(γ) Z``: (number of nonzero entries, largest |entry| rounded to float).

    ``Z`` is a sparse (E, c) cycle basis with integer entries.
    """
    M = _sym_q_exact(g, gvec)
    Zc = Z.tocsr()
    rows: dict[int, list[tuple[int, int]]] = {}
    for (r, c), val in M.items():
        rows.setdefault(r, []).append((c, val))
    nonzero, worst = 0, 0.0
    for entries in rows.values():
        acc: dict[int, flint.fmpq] = {}
        for c, val in entries:
            lo, hi = Zc.indptr[c], Zc.indptr[c + 1]
            for j, z in zip(Zc.indices[lo:hi], Zc.data[lo:hi]):
                acc[int(j)] = acc.get(int(j), flint.fmpq(0)) + val * int(round(z))
        for a in acc.values():
            if a != 0:
                nonzero += 1
                worst = max(worst, abs(to_float(a)))
    return nonzero, worst


def _ldl_psd(A: list[list[flint.fmpq]]) -> tuple[bool, str]:
    """Exact PSD test of a symmetric rational matrix (list of rows), destroyed in place."""
    n = len(A)
    alive = list(range(n))
    smallest = None
    while alive:
        p = max(alive, key=lambda i: A[i][i])
        d = A[p][p]
        if d < 0:
            return False, f"negative pivot {to_float(d):.3g}"
        if d == 0:
            # every remaining diagonal is ≤ 0, hence 0: PSD iff the remaining block is zero
            for i in alive:
                for j in alive:
                    if A[i][j] != 0:
                        return False, "zero pivot with a nonzero off-diagonal entry"
            return True, "singular PSD"
        smallest = d if smallest is None or d < smallest else smallest
        alive.remove(p)
        row = [(j, A[p][j]) for j in alive if A[p][j] != 0]
        inv = 1 / d
        for a, (i, ai) in enumerate(row):
            f = ai * inv
            Ai = A[i]
            for j, aj in row[a:]:
                Ai[j] -= f * aj
                if j != i:
                    A[j][i] = Ai[j]
    return True, "positive definite" if smallest is not None else "empty"


def global_margin_holds(g, gvec, m: float) -> tuple[bool | None, str]:
    """Whether ``sym Q(γ) − m BᵀB ⪰ 0`` exactly, given the face condition holds exactly.

    Returns ``(None, why)`` when the forest block is larger than :data:`LDL_MAX`.
    """
    tree, _ = g.spanning_forest()
    n = len(tree)
    if n > LDL_MAX:
        return None, f"forest block {n} > {LDL_MAX}: exact factorisation not attempted"
    pos = {e: a for a, e in enumerate(tree)}
    A = [[flint.fmpq(0) for _ in range(n)] for _ in range(n)]
    for (r, c), val in _sym_q_exact(g, gvec).items():
        if r in pos and c in pos:
            A[pos[r]][pos[c]] += val
    mq = q(m)
    B = g.incidence().toarray()
    BtB = np.rint(B.T @ B).astype(int)  # integer entries: edge Laplacian
    for r in tree:
        for c in tree:
            if BtB[r, c]:
                A[pos[r]][pos[c]] -= mq * int(BtB[r, c])
    ok, how = _ldl_psd(A)
    return ok, f"LDL^T over the rationals of the {n}x{n} spanning-forest block: {how}"


def face_basis(g) -> tuple[list[int], list[int], list[list[flint.fmpq]]]:
    """Exact parametrisation of the face {γ : sym Q(γ) Z = 0}: ``(pivots, free, R)`` with
    γ[pivots[a]] = −Σ_b R[a][b] γ[free[b]] (reduced row echelon form)."""
    Z = g.cycle_basis()
    terms = g.sym_q_terms()
    cols = []
    for S in terms:
        col = (S @ Z).toarray().ravel()  # entries in ½ℤ, exact in floats
        cols.append([flint.fmpq(int(round(2 * v)), 2) for v in col])
    nr = len(cols[0]) if cols else 0
    M = flint.fmpq_mat(nr, g.V, [cols[v][r] for r in range(nr) for v in range(g.V)])
    R, rank = M.rref()
    pivots, free = [], []
    r = 0
    for c in range(g.V):
        if r < rank and R[r, c] == 1 and all(R[rr, c] == 0 for rr in range(rank) if rr != r):
            pivots.append(c)
            r += 1
        else:
            free.append(c)
    Rf = [[R[a, c] for c in free] for a in range(rank)]
    return pivots, free, Rf



def face_matrix(V: int, piv, free, R) -> np.ndarray:
    """The face of :func:`face_basis` as a float matrix P (V × len(free)), γ = P y for the
    free gains y (each exact entry rounded once)."""
    P = np.zeros((V, len(free)))
    for b, v in enumerate(free):
        P[v, b] = 1.0
    for a, v in enumerate(piv):
        for b in range(len(free)):
            P[v, b] = -to_float(R[a][b])
    return P

def face_point(pivots, free, R, y, nvars: int, *, bits: int = 40) -> np.ndarray:
    """Gains exactly on the face: the free gains ``y`` rounded to multiples of 2^-bits, the
    pivot gains computed from them exactly and rounded to floats. The result is on the face
    exactly when every pivot gain is a float (it is whenever R has small denominators and
    the gains are O(1)); :func:`face_residual` decides it either way."""
    scale = 2 ** bits
    yq = [flint.fmpq(int(round(float(v) * scale)), scale) for v in y]
    out = np.zeros(nvars)
    for b, v in enumerate(free):
        out[v] = to_float(yq[b])
    for a, v in enumerate(pivots):
        val = -sum((R[a][b] * yq[b] for b in range(len(free))), flint.fmpq(0))
        out[v] = to_float(val)
    return out


def total_rate(g, x, gvec, delta: float) -> tuple[Fraction, Fraction, bool]:
    """Exact ``(dW_tot/dt, ‖∇W_tot‖², every edge in range)`` at positions ``x`` (N, 2).

    From first principles: ``s_e = 8τ_e(ρ_e² − Δ_e²)``, ``∂W_e/∂x_i = s_e (x_i − x_k)``;
    robot i moves with ``ẋ_i = −Σ_{k sensed} γ_ik ∂W_ik/∂x_i`` (sensed: ρ² ≤ δ²);
    ``dW_tot/dt = Σ_i ⟨∂W_tot/∂x_i, ẋ_i⟩``. Inputs are taken at their exact float values.
    """
    X = [(Fraction(float(a)), Fraction(float(b))) for a, b in np.asarray(x, float)]
    d2 = Fraction(float(delta)) ** 2
    idx = g.index()
    n = g.n
    grad = [[Fraction(0), Fraction(0)] for _ in range(n)]
    vel = [[Fraction(0), Fraction(0)] for _ in range(n)]
    inrange = True
    for e, (i, k) in enumerate(g.edges):
        dx, dy = X[i][0] - X[k][0], X[i][1] - X[k][1]
        r2 = dx * dx + dy * dy
        s = 8 * Fraction(float(g.tau[e])) * (r2 - Fraction(float(g.dist[e])) ** 2)
        gi = (s * dx, s * dy)
        grad[i][0] += gi[0]
        grad[i][1] += gi[1]
        grad[k][0] -= gi[0]
        grad[k][1] -= gi[1]
        if r2 <= d2:
            gik = Fraction(float(gvec[idx[(i, k)]]))
            gki = Fraction(float(gvec[idx[(k, i)]]))
            vel[i][0] -= gik * gi[0]
            vel[i][1] -= gik * gi[1]
            vel[k][0] += gki * gi[0]  # ∂W_e/∂x_k = −g_e
            vel[k][1] += gki * gi[1]
        else:
            inrange = False
    rate = sum(grad[i][0] * vel[i][0] + grad[i][1] * vel[i][1] for i in range(n))
    norm2 = sum(grad[i][0] ** 2 + grad[i][1] ** 2 for i in range(n))
    return rate, norm2, inrange
