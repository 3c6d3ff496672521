"""Certificate pictures: 2-D slices of a certified gain set, a sweep's outcomes on the same axes, a pole map.

Contract
--------
:func:`slices` cuts a certificate's ``gain_set`` (box, face box or polyhedron) by planes through the
certified gains: two gains vary over ``[0, 2γ]``, the others stay at their values. Each slice is
shaded by the certifier's own evaluation of the claim at those gains
(:func:`hybridform.certification.gain_claim`: the formulas that decide the set, never one
re-derived here), and carries the set's own slice from the file: the box's two bounds, or the
polygon the polyhedron's inequalities cut out of the plane. Pairs are chosen by how strongly the
claim depends on each gain (:func:`rank_gains`): the margin's change when one gain moves by ±5 %,
largest first; at most :data:`MAX_SLICES` slices, disjoint pairs in that order, so a large
formation gets a few pictures, not V²/2.

:func:`sweep_points` matches a sweep's varied parameters (``formations.<f>.pair_gains[k][3]``:
the gain of the k-th declared pair) to directed gains; when two of them are gains of the slice's
coordinates, the slice for that pair shows every distinct gain pair the sweep ran with its most
frequent outcome (the study's outcome column: the mode sequence of a run that reached the goal,
else its termination) — simulated outcomes next to proven ones; a simulation from given starts
can refute a claim but never prove it, and the figure says so.

:func:`pole_figure` draws a ``local`` certificate's linearisation
(:func:`hybridform.certification.linearisation`, the ``control.StateSpace`` the level builds):
its poles in the complex plane, the slowest rate marked.

Everything returns plain data or a :class:`matplotlib.figure.Figure`; rendering is
:func:`hybridform.reporting._plots.render` (deterministic SVG and PNG).
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

import hybridform  # the certification stage, looked up at call time
from hybridform.errors import ReportError

__all__ = ["MAX_SLICES", "GRID", "Slice", "SweepPoints", "slices", "rank_gains", "slice_figure", "sweep_points",
           "pole_figure", "box_slice", "polygon_slice", "span", "sweep_gains"]

#: Most slices drawn per certificate (disjoint gain pairs, most constraining first).
MAX_SLICES = 3
#: Grid points per axis of a slice's shading.
GRID = 81
#: Most coordinates ranked by finite differences (above: the first gains, and the caption says so).
RANK_MAX = 2000
#: Largest formation (pairs) whose global-level set is sliced (each grid point is an eigenvalue problem).
EIG_PAIRS = 200
_STEP = 0.05  # relative step of the ranking
_SWEEP_FIELD = re.compile(r"formations\.(?:\"([^\"]+)\"|([^.\[\]\"]+))\.pair_gains\[(\d+)\]\[3\]")


@dataclass(frozen=True)
class Slice:
    """One 2-D slice: coordinates ``u``, ``w`` (indices into the claim's variables) vary over
    ``xs``, ``ys``; ``margin[b, a]`` is the claim's margin at ``(xs[a], ys[b])``."""

    u: int
    w: int
    names: tuple[str, str]
    xs: np.ndarray
    ys: np.ndarray
    margin: np.ndarray
    center: tuple[float, float]
    set_margin: float
    kind: str
    box: tuple[float, float, float, float] | None  # (x_lo, x_hi, y_lo, y_hi)
    polygon: np.ndarray | None  # (P, 2) vertices, or None (box kinds); empty: the plane misses the set
    rank: tuple[int, int]  # the two gains' places in the ranking (1-based)
    ranked: int  # how many coordinates were ranked (non-zero gains; on a face, its free gains)
    shading: str
    ranked_by: str


@dataclass(frozen=True)
class SweepPoints:
    """A sweep's runs on a slice's axes: ``points[k] = (x, y, outcome, share, runs)``."""

    columns: tuple[str, str]
    points: tuple[tuple[float, float, str, float, int], ...]
    runs: int


def _name(v: tuple[int, int]) -> str:
    return f"γ_{v[0] + 1},{v[1] + 1}"


def rank_gains(claim) -> tuple[list[int], str]:
    """Coordinates with a non-zero certified gain, most constraining first: ``|m(γ + h e_v) −
    m(γ − h e_v)|`` with ``h = 5 % γ_v`` (ties by index), and how they were ranked."""
    c = claim.center
    nz = [v for v in range(len(c)) if c[v] > 0]
    if len(nz) > RANK_MAX:
        return nz, (f"the formation has {len(nz)} non-zero gains, more than {RANK_MAX} to rank: the first gains "
                    "are shown")
    Y = np.repeat(c[None, :], 2 * len(nz), axis=0)
    for r, v in enumerate(nz):
        Y[2 * r, v] *= 1 + _STEP
        Y[2 * r + 1, v] *= 1 - _STEP
    m = claim.margins(Y)
    d = np.abs(m[0::2] - m[1::2])
    d = np.where(np.isfinite(d), d, 0.0)
    order = sorted(range(len(nz)), key=lambda r: (-round(float(d[r]), 12), nz[r]))
    return [nz[r] for r in order], "ranked by the margin's change when one gain moves by ±5 %, largest first"


def span(gain_set: dict, center: np.ndarray, u: int, w: int, variables) -> float:
    """The slice's relative half-width s (axes ``[(1 − s)γ, (1 + s)γ]``): 1 (``[0, 2γ]``), or for a
    box narrower than 10 % of the gains 8 × its relative half-width (at least 5 %), so a small set
    stays visible."""
    if gain_set["kind"] == "polyhedron":
        return 1.0
    x0, x1, y0, y1 = box_slice(gain_set, (variables[u], variables[w]))
    r = max((x1 - x0) / (2 * center[u]), (y1 - y0) / (2 * center[w]))
    return 1.0 if r >= 0.1 else float(min(1.0, max(8.0 * r, 0.05)))


def _grid(claim, u, w, n, s=1.0, extent=None):
    c = claim.center
    (x0, x1), (y0, y1) = ((1 - s) * c[u], (1 + s) * c[u]), ((1 - s) * c[w], (1 + s) * c[w])
    if extent is not None:  # a sweep's points stay inside the shaded grid
        (a0, a1), (b0, b1) = extent
        x0, x1, y0, y1 = min(x0, a0), max(x1, a1), min(y0, b0), max(y1, b1)
    xs = np.linspace(x0, x1, n)
    ys = np.linspace(y0, y1, n)
    X, Y = np.meshgrid(xs, ys)
    G = np.repeat(c[None, :], X.size, axis=0)
    G[:, u], G[:, w] = X.ravel(), Y.ravel()
    return xs, ys, claim.margins(G).reshape(X.shape)


def box_slice(gain_set: dict, names: tuple[tuple[int, int], tuple[int, int]]):
    """The box's slice ``(x_lo, x_hi, y_lo, y_hi)`` for two directed gains (0-based), read from the file."""
    lo = {(i - 1, k - 1): v for i, k, v in gain_set["lower"]}
    hi = {(i - 1, k - 1): v for i, k, v in gain_set["upper"]}
    a, b = names
    return float(lo[a]), float(hi[a]), float(lo[b]), float(hi[b])


def polygon_slice(gain_set: dict, variables, center, u: int, w: int) -> np.ndarray:
    """The polygon that the polyhedron's inequalities (from the file) cut out of the plane through
    ``center`` in which coordinates ``u``, ``w`` vary: a big square clipped by each half-plane
    (Sutherland–Hodgman), vertices in order; empty when the plane misses the set."""
    idx = {v: n for n, v in enumerate(variables)}
    span = 4.0 * max(float(center[u]), float(center[w]), 1e-12) + 1.0
    poly = [(-span, -span), (span, -span), (span, span), (-span, span)]
    for ineq in gain_set["inequalities"]:
        a = b = 0.0
        rest = float(ineq["bound"])
        for i, k, coef in ineq["coefficients"]:
            v = idx[(i - 1, k - 1)]
            if v == u:
                a += coef
            elif v == w:
                b += coef
            else:
                rest -= coef * float(center[v])
        if a == 0.0 and b == 0.0:
            if rest < 0:
                return np.zeros((0, 2))
            continue
        out = []
        f = [a * x + b * y - rest for x, y in poly]
        for n, (p, fp) in enumerate(zip(poly, f)):
            q, fq = poly[(n + 1) % len(poly)], f[(n + 1) % len(poly)]
            if fp <= 0:
                out.append(p)
            if (fp <= 0) != (fq <= 0):
                t = fp / (fp - fq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = out
        if not poly:
            return np.zeros((0, 2))
    return np.asarray(poly, dtype=float)


def slices(model, cert: dict, *, first=None, extent=None, max_slices: int = MAX_SLICES,
           grid: int = GRID) -> list[Slice]:
    """The slices of ``cert``'s gain set (module docstring); ``first`` puts one coordinate pair
    (indices into the claim's variables, e.g. the two gains a sweep varied) first, the ranked
    disjoint pairs of the other gains follow; ``extent`` ((x0, x1), (y0, y1)) widens the first
    slice's axes to cover it (a sweep's points). Axes: :func:`span`."""
    gs = cert["gain_set"]
    eig = gs["kind"] == "face_box" or cert.get("level") == "global"
    size = len(cert.get("gains") or [])  # directed gains: 2 per pair
    if eig and size > 2 * EIG_PAIRS:
        raise ReportError(f"the formation has {size // 2} pairs: a slice of the global level's set is a grid of "
                          f"eigenvalue problems of that size, drawn up to {EIG_PAIRS} pairs")
    claim = hybridform.certification.gain_claim(model, cert)
    order, how = rank_gains(claim)
    place = {v: r + 1 for r, v in enumerate(order)}
    pairs = [tuple(first)] if first is not None else []
    rest = [v for v in order if first is None or v not in first]
    pairs += [(rest[2 * k], rest[2 * k + 1]) for k in range(len(rest) // 2)]
    pairs = pairs[:max_slices]
    n = grid if (size <= 60 if eig else size <= 4000) else max(21, grid // 3)
    out = []
    for k, (u, w) in enumerate(pairs):
        xs, ys, M = _grid(claim, u, w, n, span(gs, claim.center, u, w, claim.variables), extent if k == 0 else None)
        nu, nw = claim.variables[u], claim.variables[w]
        box = poly = None
        if gs["kind"] == "polyhedron":
            poly = polygon_slice(gs, claim.variables, claim.center, u, w)
        else:
            box = box_slice(gs, (nu, nw))
        out.append(Slice(u=u, w=w, names=(_name(nu), _name(nw)), xs=xs, ys=ys, margin=M,
                         center=(float(claim.center[u]), float(claim.center[w])), set_margin=float(gs["margin"]),
                         kind=gs["kind"], box=box, polygon=poly, rank=(place.get(u, 0), place.get(w, 0)),
                         ranked=len(order), shading=claim.shading, ranked_by=how))
    return out


# -- a sweep on the slice's axes --------------------------------------------------------------------
def sweep_gains(model, cert: dict, manifest: dict) -> tuple[dict[str, int], list[str]]:
    """The sweep's varied columns that are directed gains of the certificate's claim
    (column → coordinate index), and the varied columns that are not."""
    claim_vars = hybridform.certification.gain_claim(model, cert).variables
    idx = {v: n for n, v in enumerate(claim_vars)}
    f = model.formation(cert["formation"])
    matched, other = {}, []
    for col in manifest.get("columns", []):
        if col.startswith("team.initial"):
            continue
        m = _SWEEP_FIELD.fullmatch(col)
        name = m and (m.group(1) or m.group(2))
        k = int(m.group(3)) if m else 0
        if m and name == cert["formation"] and 1 <= k <= len(f.pair_gains):
            i, j, _ = f.pair_gains[k - 1]
            if (i, j) in idx:
                matched[col] = idx[(i, j)]
                continue
        other.append(col)
    return matched, other


def sweep_points(rows: list[dict], columns: tuple[str, str], label) -> SweepPoints:
    """Every distinct (x, y) the sweep ran, its most frequent outcome (``label(row)``), its share and runs."""
    cells: dict = {}
    for r in rows:
        x, y = r[columns[0]], r[columns[1]]
        if isinstance(x, float) and isinstance(y, float) and math.isfinite(x) and math.isfinite(y):
            cells.setdefault((x, y), []).append(label(r))
    pts = []
    for (x, y), labs in sorted(cells.items()):
        lab, c = Counter(labs).most_common(1)[0]
        pts.append((float(x), float(y), lab, c / len(labs), len(labs)))
    return SweepPoints(columns, tuple(pts), sum(len(v) for v in cells.values()))


# -- figures ------------------------------------------------------------------------------------------
_SHADES = ("#f3d0d0", "#e3efdc", "#a9d39e")
_OUTCOME_STYLE = (("#1b7837", "o"), ("#b2182b", "X"), ("#2166ac", "s"), ("#e08214", "D"), ("#762a83", "^"),
                  ("#35978f", "v"), ("#8c510a", "P"), ("#4d4d4d", "*"))


def slice_figure(sl: Slice, *, title: str, sweep: SweepPoints | None = None) -> Figure:
    """One slice: shading by the claim's margin (≤ 0, between 0 and the set's margin, above), its
    zero contour, the set's own slice (box rectangle or polygon) and the certified gains; with
    ``sweep``, the sweep's outcomes as markers."""
    from matplotlib.patches import Polygon, Rectangle

    fig = Figure(figsize=(6.4, 4.6), layout="constrained")
    ax = fig.add_subplot(111)
    X, Y = np.meshgrid(sl.xs, sl.ys)
    M = np.where(np.isfinite(sl.margin), sl.margin, -1e300)
    big = float(np.nanmax(np.abs(M[np.abs(M) < 1e299]))) if np.any(np.abs(M) < 1e299) else 1.0
    levels = [-1e301, 0.0, sl.set_margin, max(big, sl.set_margin) * 10 + 1.0]
    ax.contourf(X, Y, M, levels=levels, colors=list(_SHADES))
    if M.min() < 0 < M.max():
        ax.contour(X, Y, M, levels=[0.0], colors="black", linewidths=0.8)
    handles = [Rectangle((0, 0), 1, 1, color=c) for c in _SHADES]
    labels = ["claim fails (margin ≤ 0)", f"0 < margin < {sl.set_margin:.3g}", f"margin ≥ {sl.set_margin:.3g} (the set's)"]
    if sl.box is not None:
        x0, x1, y0, y1 = sl.box
        r = Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="#1f4e9c", lw=2.0)
        ax.add_patch(r)
        handles.append(r)
        labels.append("certified face box (slice)" if sl.kind == "face_box" else "certified box (slice)")
    elif sl.polygon is not None and len(sl.polygon):
        p = Polygon(sl.polygon, closed=True, fill=False, ec="#1f4e9c", lw=2.0)
        ax.add_patch(p)
        handles.append(p)
        labels.append("certified polyhedron (slice)")
    (pt,) = ax.plot([sl.center[0]], [sl.center[1]], "o", color="#1f4e9c", ms=6)
    handles.append(pt)
    labels.append("certified gains")
    if sweep is not None:
        kinds = sorted({p[2] for p in sweep.points})
        style = {k: _OUTCOME_STYLE[n % len(_OUTCOME_STYLE)] for n, k in enumerate(kinds)}
        for k in kinds:
            P = np.array([(x, y) for x, y, lab, *_ in sweep.points if lab == k])
            c, mk = style[k]
            (h,) = ax.plot(P[:, 0], P[:, 1], mk, color=c, ms=5, mec="white", mew=0.5, ls="none")
            handles.append(h)
            labels.append(f"simulated: {k}")
    note = None if sweep is None else (f"shading: proven; markers: {sweep.runs} simulated runs\n"
                                       f"({len(sweep.points)} gain pairs, most frequent outcome):\n"
                                       "a simulation from given starts can\nrefute a claim, never prove it")
    dx, dy = 0.03 * (sl.xs[-1] - sl.xs[0]), 0.03 * (sl.ys[-1] - sl.ys[0])
    ax.set_xlim(sl.xs[0] - dx, sl.xs[-1] + dx)
    ax.set_ylim(sl.ys[0] - dy, sl.ys[-1] + dy)
    ax.set_xlabel(sl.names[0])
    ax.set_ylabel(sl.names[1])
    ax.set_title(title, fontsize=9)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.legend(handles, labels, loc="outside right upper", fontsize=7, title=note, title_fontsize=7,
               alignment="left")
    return fig


def pole_figure(lin, *, title: str) -> Figure:
    """The poles of the linearisation in the complex plane, the slowest rate −max Re marked."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot(111)
    p = np.asarray(lin.poles)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.axhline(0.0, color="black", lw=0.4)
    ax.plot(p.real, p.imag, "x", color="#b2182b", ms=8, mew=1.6, ls="none", label=f"poles ({len(p)})")
    scale = max(float(np.abs(p).max()) if p.size else 1.0, 1e-300)
    seen: list[list] = []  # repeated poles (within 1e-6 of the largest modulus): their multiplicity written
    for z in p:
        for s in seen:
            if abs(z - s[0]) <= 1e-6 * scale:
                s[1] += 1
                break
        else:
            seen.append([z, 1])
    for z, c in seen:
        if c > 1:
            ax.annotate(f"×{c}", (z.real, z.imag), xytext=(5, 5), textcoords="offset points", fontsize=8,
                        color="#b2182b")
    if lin.rate is not None:
        ax.axvline(-lin.rate, color="#1f4e9c", lw=1.2, ls="--",
                   label=f"slowest rate −max Re = {lin.rate:.4g} 1/s (τ = {lin.time_constant:.4g} s)")
    else:
        ax.axvline(lin.max_real_part, color="#b2182b", lw=1.2, ls="--",
                   label=f"max Re = {lin.max_real_part:.4g} ≥ 0: not exponentially stable")
    lo = min(float(p.real.min()) if p.size else -1.0, 0.0)
    ax.set_xlim(1.08 * lo - 0.05 * abs(lo) - 1e-9, 0.12 * abs(lo) + 1e-9)
    span = max(float(np.abs(p.imag).max()) if p.size else 0.0, 0.25 * abs(lo), 1e-9)
    ax.set_ylim(-1.2 * span, 1.2 * span)
    ax.set_xlabel("Re [1/s]")
    ax.set_ylabel("Im [1/s]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(fontsize=7, loc="upper left")
    return fig
