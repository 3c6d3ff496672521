"""The pictures of one certificate in a report: which are drawn, their captions, the sweep they show.

Contract
--------
:func:`figures` gives, for one re-checked certificate, the slices of its gain set
(:mod:`hybridform.reporting._gain_figures`) and, at the local level, the pole map of its
linearisation, each rendered (SVG, and PNG when asked) with a caption that says what varies,
what the shading is and how the pair was chosen; plus notes for what is not drawn and why.
:func:`read_sweep` reads a sweep directory for ``report --sweep`` (rows are read, never re-run),
refusing one of another model.
"""

from __future__ import annotations

import base64
import hashlib
import math
import os
from dataclasses import dataclass

import hybridform
from hybridform.errors import HybridformError, ReportError, SimulationError
from hybridform.reporting import _gain_figures as gf
from hybridform.reporting import _plots as plots
from hybridform.reporting._outcomes import outcome_label
from hybridform.simulation import read_manifest, read_results

__all__ = ["CertFigure", "Sweep", "read_sweep", "figures"]


@dataclass(frozen=True)
class CertFigure:
    stem: str
    alt: str
    caption: str
    svg: bytes
    png: bytes | None = None

    @property
    def uri(self) -> str:
        return "data:image/svg+xml;base64," + base64.b64encode(self.svg).decode("ascii")


@dataclass(frozen=True)
class Sweep:
    """A sweep directory's manifest and rows (as :func:`hybridform.simulation._campaign.read_results` gives them)."""

    path: str
    manifest: dict
    rows: tuple[dict, ...]


def read_sweep(path: str | os.PathLike, model) -> Sweep:
    """Read the sweep in ``path`` for drawing on ``model``'s certificates; ReportError (one line)
    when it is not a sweep, holds no rows, or was run on another model."""
    if not os.path.isdir(path):
        raise ReportError(f"--sweep {path}: no such directory; pass the directory `hybridform sweep MODEL --out DIR` "
                          "wrote")
    try:
        man = read_manifest(path)
        rows = read_results(path).to_pylist()
    except SimulationError as exc:
        raise ReportError(f"--sweep {exc}") from None
    name, sha = man.get("model_name"), man.get("model_sha256")
    own = None
    if model.source:
        try:
            with open(model.source, "rb") as fh:
                own = hashlib.sha256(fh.read()).hexdigest()  # as the sweep's manifest records its model file
        except OSError:
            own = None
    if name != model.name or (sha and own and sha != own):
        raise ReportError(f"--sweep {path}: the sweep ran model {name!r} ({man.get('model', '?')}), not this report's "
                          f"{model.name!r}" + (" (its file's SHA-256 differs)" if name == model.name else "")
                          + "; fix: pass a sweep of this model, or the sweep's model file as MODEL")
    return Sweep(os.fspath(path), man, tuple(rows))


def _render(fig, stem, alt, caption, formats) -> CertFigure:
    return CertFigure(stem, alt, caption, plots.render(fig, "svg"), plots.render(fig, "png") if "png" in formats else None)


_KIND_WORDS = {"box": "box", "face_box": "box of the face's free gains", "polyhedron": "polyhedron"}


def _slice_caption(sl: gf.Slice, n: int, count: int, cert: dict, sweep_text: str) -> str:
    where = {"box": "the blue rectangle is the certified box's slice (its bounds from the file)",
             "face_box": "the blue rectangle is the certified face box's slice (its bounds from the file); the gains "
                         "determined by the face follow the two free ones, gains off the face are not in the set",
             "polyhedron": "the blue polygon is the certified polyhedron's slice (cut from the file's inequalities); "
                           "outside [0, 2 γ] a gain is not in the set"}[sl.kind]
    return (f"Slice {n} of {count} of the certified gain set ({_KIND_WORDS[sl.kind]}, {cert.get('level')} level, "
            f"margin {sl.set_margin:.4g} over the set): {sl.names[0]} and {sl.names[1]} vary (axes: "
            f"[{sl.xs[0]:.4g}, {sl.xs[-1]:.4g}] × [{sl.ys[0]:.4g}, {sl.ys[-1]:.4g}]), every other "
            f"gain stays at its certified value (the dot). These two are the gains ranked {sl.rank[0]} and "
            f"{sl.rank[1]} of {sl.ranked}" + (" free gains of the face" if sl.kind == "face_box" else " non-zero gains")
            + f" ({sl.ranked_by})" + (" — the pair the sweep varied" if sweep_text
                                                                     else "") + ". "
            f"Shading: {sl.shading}, evaluated by the certifier at every grid point; {where}. "
            + ("The polyhedron is exact: inside [0, 2 γ] its slice is the darkest region." if sl.kind == "polyhedron"
               else "The set's slice is smaller than the darkest region because the set lets every other gain move "
                    "at the same time.") + sweep_text)


def _pick_sweep(model, cert, sweep: Sweep):
    """(coordinate pair, the two columns) of the sweep's first two varied gains, or a note."""
    matched, other = gf.sweep_gains(model, cert, sweep.manifest)
    grid = [c for c in sweep.manifest.get("grid", []) if c in matched]
    cols = grid + [c for c in matched if c not in grid]
    if len(cols) >= 2:
        also = [c for c in cols[2:]] + other
        note = None if not also else (f"The sweep {sweep.path} also varies {', '.join(also)}: its outcomes on the "
                                      f"slice of {cols[0]} and {cols[1]} mix those values (and the other gains are "
                                      "not at their certified values in every run).")
        return (matched[cols[0]], matched[cols[1]]), (cols[0], cols[1]), note
    what = ", ".join(other) if other else "no parameter but the starts"
    if len(cols) == 1:
        return None, None, (f"The sweep {sweep.path} varies one directed gain of this certificate ({cols[0]}) and "
                            f"{what}: a slice needs two, so its outcomes are not drawn on the slices.")
    return None, None, (f"The sweep {sweep.path} varies {what}; none of it is a directed gain of formation "
                        f"{cert.get('formation')!r} (a sweep column formations.<name>.pair_gains[k][3] is the gain of "
                        "the k-th declared pair), so its outcomes are not drawn on the slices.")


def figures(model, cert: dict, k: int, title: str, *, sweep: Sweep | None = None,
            formats: tuple[str, ...] = ("svg",)) -> tuple[list[CertFigure], list[str]]:
    """The pictures of certificate number ``k`` (module docstring) and notes on what is not drawn."""
    out, notes = [], []
    gs = cert.get("gain_set")
    if isinstance(gs, dict) and cert.get("certified"):
        first = cols = None
        if sweep is not None:
            first, cols, note = _pick_sweep(model, cert, sweep)
            if note:
                notes.append(note)
        extent = None
        if cols:
            xy = [(r[cols[0]], r[cols[1]]) for r in sweep.rows]
            xy = [(x, y) for x, y in xy if isinstance(x, float) and isinstance(y, float)
                  and math.isfinite(x) and math.isfinite(y)]
            if xy:
                extent = ((min(x for x, _ in xy), max(x for x, _ in xy)), (min(y for _, y in xy), max(y for _, y in xy)))
        try:
            sls = gf.slices(model, cert, first=first, extent=extent)
        except HybridformError as exc:
            sls = []
            notes.append(f"The gain set's slices are not drawn: {exc}")
        for n, sl in enumerate(sls, start=1):
            pts = gf.sweep_points(list(sweep.rows), cols, outcome_label) if cols and n == 1 else None
            text = ""
            if pts is not None:
                text = (f" Markers: the sweep {sweep.path} ({pts.runs} runs with these two gains, columns {cols[0]} and "
                        f"{cols[1]}), at each gain pair its most frequent outcome (the study's outcome column: the mode "
                        "sequence of a run that reached the goal, else its termination). Simulated outcomes next to "
                        "proven ones: a simulation from given starts can refute a claim but never prove it.")
            fig = gf.slice_figure(sl, title=f"{title}: {sl.names[0]} × {sl.names[1]}", sweep=pts)
            out.append(_render(fig, f"cert{k}_slice{n}", f"slice {n} of the certified gain set",
                               _slice_caption(sl, n, len(sls), cert, text), formats))
    elif sweep is not None:
        notes.append(f"The sweep {sweep.path} is drawn on gain-set slices only, and this certificate has no certified "
                     "gain set (certify with --gain-set).")
    if cert.get("level") == "local":
        try:
            lin = hybridform.certification.linearisation(model, cert)
        except HybridformError as exc:
            notes.append(f"The pole map is not drawn: {exc}")
        else:
            fig = gf.pole_figure(lin, title=f"{title}: poles of the linearisation at the target")
            tc = ("not exponentially stable: no time constant" if lin.rate is None else
                  f"slowest rate −max Re = {lin.rate:.4g} 1/s, time constant {lin.time_constant:.4g} s: shape errors "
                  f"decay like exp(−{lin.rate:.4g} t) near the target")
            out.append(_render(fig, f"cert{k}_poles", "pole map of the linearisation",
                               f"Pole map: the {len(lin.poles)} poles of the linearisation of the limited-range flow at "
                               f"the target (control.StateSpace, rigid motions quotiented out, the certificate's "
                               f"gains); {tc} (dashed line).", formats))
    return out, notes
