"""The certificate section of a report: what a reader needs, re-checked on embedding.

Contract
--------
:func:`views` turns the certificates given to :func:`~hybridform.reporting.write_report`
(dicts, as :meth:`~hybridform.certification.Certificate.to_json` writes them) into
:class:`CertificateView` records. A hybridform certificate file is **re-checked on
embedding** (:func:`hybridform.certification.verify_certificate` against the report's model:
digests, binding, every claim re-decided without a solver), and the view records when, how
long it took and what it gave; the verdict shown is that re-check's typed
:class:`~hybridform.certification.Verdict`, never a string parsed from the file. A dict that is
not a hybridform certificate file is shown as given and marked "not re-checked".

:func:`html` renders one view (escaped; the raw JSON folded away in ``<details>``) and
:func:`markdown` the Markdown lines (no raw JSON: the file is ``certificate.json``).
Shown: verdict, level, the claim in words and as a formula, the margin, the gains as a table
(robots numbered from 1, as in the file), each check with its result, the proof summarised
(kind, size, exact or floating point) and the re-check statement.
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

import hybridform  # the certification stage, looked up at call time (a report without certificates never loads it)
from hybridform.errors import HybridformError
from hybridform.reporting import _certificate_figures

__all__ = ["CertificateView", "Recheck", "views", "html", "markdown"]

#: Longest check detail shown in a table cell (characters); the file keeps the whole text.
DETAIL_CHARS = 400


@dataclass(frozen=True)
class Recheck:
    """One re-check on embedding: when (UTC), how long, and what it gave."""

    when_utc: str
    seconds: float
    verdict: object | None  # a Verdict, or None when the file could not be read
    differences: tuple[str, ...]
    error: str | None = None
    reason: str | None = None  # the re-check's own reason (the file's is the certifier's account)

    @property
    def statement(self) -> str:
        head = f"Re-checked on embedding ({self.when_utc}, {self.seconds:.2f} s) against this report's model"
        how = ("by hybridform.verify_certificate: digests, binding to the model, every claim decided again "
               "without a solver")
        if self.error is not None:
            return f"{head}: the file could not be read: {self.error}"
        if self.differences:
            return f"{head} {how}: the file does NOT agree: {self.differences[0]}"
        return f"{head} {how}: it agrees ({self.verdict.value})."


@dataclass(frozen=True)
class CertificateView:
    title: str
    formation: str | None
    verdict: object | None  # Verdict (re-checked or, not re-checked, the file's boolean); None: not stated
    level: str | None
    claim_words: str | None
    claim_formula: str | None
    margin: float | None
    reason: str | None
    gains: tuple[tuple[int, int, float], ...]  # robots numbered from 1
    checks: tuple[tuple[str, str, float | None, str], ...]  # name, "passed" / "failed" / "info", value, detail
    proof: tuple[tuple[str, str], ...]  # (item, text) rows
    recheck: Recheck | None
    counterexample: tuple[tuple[float, float], ...] | None
    raw_json: str
    figures: tuple = ()  # CertFigure: slices of the gain set, the pole map (re-checked certificates only)
    figure_notes: tuple[str, ...] = ()  # why a figure is not drawn (no sweep column is a gain, ...)

    @property
    def badge(self) -> tuple[str, str]:
        """(css class, text) of the verdict badge."""
        Verdict = hybridform.certification.Verdict
        return {Verdict.CERTIFIED: ("good", "certified"), Verdict.NOT_CERTIFIED: ("bad", "not certified"),
                Verdict.DISAGREES: ("bad", "does not agree")}.get(self.verdict, ("", "no verdict stated"))


def _num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _file_verdict(cert: dict):
    Verdict = hybridform.certification.Verdict
    v = cert.get("certified")
    return None if not isinstance(v, bool) else Verdict.CERTIFIED if v else Verdict.NOT_CERTIFIED


def _recheck(model, cert: dict) -> Recheck:
    when = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    t0 = time.perf_counter()
    try:
        v = hybridform.certification.verify_certificate(model, copy.deepcopy(cert))
    except HybridformError as exc:
        return Recheck(when, time.perf_counter() - t0, None, (), str(exc))
    return Recheck(when, time.perf_counter() - t0, v.verdict, v.differences,
                   reason=None if v.recomputed is None else v.recomputed.reason)


def _proof_rows(cert: dict) -> tuple[tuple[str, str], ...]:
    proof = cert.get("proof")
    rows = []
    if isinstance(proof, str) and proof:
        exact = proof.startswith("exact")
        rows.append(("arithmetic", "exact (rational numbers, decided without rounding)" if exact
                     else "floating point (with the independent re-checks listed under checks)"))
        rows.append(("kind", proof))
    ep = cert.get("exact_proof")
    if isinstance(ep, dict) and isinstance(ep.get("edges"), list):
        blocks = [b for e in ep["edges"] if isinstance(e, dict) for b in (e.get("blocks") or [])]
        entries = sum(len(b) for b in blocks if isinstance(b, list))
        size = len(json.dumps(ep, separators=(",", ":")))
        rows.append(("size", f"{len(ep['edges'])} edge identities ({ep.get('method')}), {len(blocks)} Gram blocks, "
                             f"{entries} integer entries at scale 2^-{ep.get('bits')}; {size:,} characters of JSON"))
    elif isinstance(ep, dict) and isinstance(ep.get("types"), list) and isinstance(ep.get("edge_types"), list):
        blocks = [b for t in ep["types"] if isinstance(t, dict) for b in (t.get("blocks") or [])]
        size = len(json.dumps(ep, separators=(",", ":")))
        rows.append(("size", f"{len(ep['types'])} identities, one per neighbourhood type, for {len(ep['edge_types'])} "
                             f"edges ({ep.get('method')}), {len(blocks)} Gram blocks at scale 2^-{ep.get('bits')}; "
                             f"{size:,} characters of JSON"))
    else:
        rows.append(("size", "no stored proof: every number is derived from the model again on each re-check"))
    sol = cert.get("solver")
    if isinstance(sol, dict):
        t = sol.get("time_s")
        rows.append(("solver", f"{sol.get('name')}, status {sol.get('status')}"
                     + (f", {t:.3g} s" if _num(t) and math.isfinite(t) else "")))
    return tuple(rows)


def _gains(cert: dict) -> tuple[tuple[int, int, float], ...]:
    out = []
    for g in cert.get("gains") or []:
        if isinstance(g, dict) and _num(g.get("robot")) and _num(g.get("neighbor")) and _num(g.get("gamma")):
            out.append((int(g["robot"]), int(g["neighbor"]), float(g["gamma"])))
    return tuple(out)


def _checks(cert: dict) -> tuple[tuple[str, str, float | None, str], ...]:
    out = []
    for c in cert.get("checks") or []:
        if not isinstance(c, dict):
            continue
        p = c.get("passed")
        result = "passed" if p is True else "failed" if p is False else "info"
        value = float(c["value"]) if _num(c.get("value")) else None
        detail = str(c.get("detail", ""))
        if len(detail) > DETAIL_CHARS:
            detail = detail[:DETAIL_CHARS - 1] + "…"
        out.append((str(c.get("name", "?")), result, value, detail))
    return tuple(out)


def views(model, certificates: list[dict], *, titles: list[str], recheck: bool = True, sweep=None,
          formats: tuple[str, ...] = ("svg",)) -> list[CertificateView]:
    """One view per certificate; hybridform certificate files are re-checked against
    ``model`` (``recheck``) and shown with that re-check's verdict. A re-checked certificate
    that agrees gets its pictures (:func:`hybridform.reporting._certificate_figures.figures`:
    slices of its gain set, with ``sweep`` — a :class:`~hybridform.reporting._certificate_figures.Sweep`
    — on the slices whose axes it varied; a local certificate's pole map), rendered in ``formats``."""
    Level = hybridform.certification.Level
    claim_words = hybridform.certification.claim_words
    out = []
    for cert, title in zip(certificates, titles, strict=True):
        ours = "hybridform_certificate" in cert
        rc = _recheck(model, cert) if ours and recheck else None
        if rc is not None:
            verdict = hybridform.certification.Verdict.DISAGREES if rc.verdict is None else rc.verdict
        else:
            verdict = _file_verdict(cert)
        try:
            lev = Level(cert.get("level"))
        except (ValueError, TypeError):  # not a level name (a foreign dict may hold anything)
            lev = None
        figs, notes = (), ()
        if rc is not None and rc.error is None and not rc.differences:
            figs, notes = _certificate_figures.figures(model, cert, len(out) + 1, title, sweep=sweep, formats=formats)
        cx = cert.get("counterexample")
        pos = cx.get("positions") if isinstance(cx, dict) else None
        out.append(CertificateView(
            title=title, formation=str(cert["formation"]) if isinstance(cert.get("formation"), str) else None,
            verdict=verdict, level=None if lev is None else lev.value,
            claim_words=None if lev is None else claim_words(lev),
            claim_formula=cert.get("claim") if isinstance(cert.get("claim"), str) else None if lev is None else lev.claim,
            margin=float(cert["margin"]) if _num(cert.get("margin")) else None,
            # what the re-check says, where there is one (the file's reason is not re-decided word for word)
            reason=(rc.reason if rc is not None and rc.reason is not None
                    else str(cert["reason"]) if cert.get("reason") is not None else None),
            gains=_gains(cert), checks=_checks(cert), proof=_proof_rows(cert) if ours else (),
            recheck=rc,
            counterexample=tuple(tuple(map(float, p)) for p in pos) if isinstance(pos, list) else None,
            raw_json=json.dumps(cert, indent=1, ensure_ascii=False, default=str), figures=tuple(figs),
            figure_notes=tuple(notes)))
    return out


def html(view: CertificateView, k: int, fmt: Callable[[object], str]):
    """The view as escaped HTML (``markupsafe.Markup``); ``k`` numbers the verdict badge's id
    (``cert-verdict-k``), ``fmt`` formats numbers as the rest of the page does."""
    from markupsafe import Markup

    cls, text = view.badge
    h = [Markup('<p>verdict: <span class="badge {} cert-verdict" id="cert-verdict-{}">{}</span>').format(cls, k, text)]
    if view.recheck is not None:
        bad = view.recheck.error is not None or bool(view.recheck.differences)
        h.append(Markup('<p class="cert-recheck{}">{}</p>').format(" warn" if bad else "", view.recheck.statement))
    else:
        h.append(Markup('<p class="cert-recheck muted">Not re-checked: this is not a hybridform certificate file '
                        '(it is shown as given).</p>'))
    rows = []
    if view.level is not None:
        rows.append(("level", view.level))
    if view.claim_words is not None:
        rows.append(("claim", view.claim_words))
    if view.claim_formula is not None:
        rows.append(("formula", Markup("<code>{}</code>").format(view.claim_formula)))
    rows.append(("margin", fmt(view.margin)))
    if view.reason is not None:
        rows.append(("reason", view.reason))
    if view.counterexample is not None:
        rows.append(("counterexample", "; ".join(f"robot {n}: ({fmt(x)}, {fmt(y)})"
                                                 for n, (x, y) in enumerate(view.counterexample, start=1))))
    rows += list(view.proof)
    h.append(Markup('<table class="kv cert-summary">'))
    h += [Markup("<tr><th>{}</th><td>{}</td></tr>").format(a, b) for a, b in rows]
    h.append(Markup("</table>"))
    h += _figures_html(view)
    if view.gains:
        h.append(Markup('<table class="cert-gains"><caption>gains γ (robot i\'s gain on neighbour k; robots numbered '
                        'from 1)</caption><thead><tr><th>robot</th><th>neighbor</th><th>gamma</th></tr></thead><tbody>'))
        h += [Markup("<tr><td>{}</td><td>{}</td><td>{}</td></tr>").format(i, j, fmt(g)) for i, j, g in view.gains]
        h.append(Markup("</tbody></table>"))
    if view.checks:
        h.append(Markup('<table class="cert-checks"><thead><tr><th>check</th><th>result</th><th>value</th>'
                        '<th>detail</th></tr></thead><tbody>'))
        h += [Markup('<tr><td>{}</td><td><span class="badge {}">{}</span></td><td>{}</td><td>{}</td></tr>').format(
            n, {"passed": "good", "failed": "bad"}.get(r, ""), r, fmt(v), d) for n, r, v, d in view.checks]
        h.append(Markup("</tbody></table>"))
    h.append(Markup("<details><summary>the whole certificate (JSON, {:,} characters; also in certificate.json)"
                    "</summary><pre>{}</pre></details>").format(len(view.raw_json), view.raw_json))
    return Markup("\n").join(h)


def _figures_html(view: CertificateView) -> list:
    """The pictures: the first shown, the rest folded in one ``<details>`` (the page stays short)."""
    from markupsafe import Markup

    out = [Markup('<p class="cert-figure-note muted">{}</p>').format(n) for n in view.figure_notes]
    figs = [Markup('<figure class="cert-figure" id="{}"><img alt="{}" src="{}"><figcaption>{}</figcaption>'
                   '</figure>').format(f.stem, f.alt, f.uri, f.caption) for f in view.figures]
    if figs:
        out.append(figs[0])
    if len(figs) > 1:
        out.append(Markup("<details><summary>{} more figure{} of this certificate</summary>").format(
            len(figs) - 1, "s" if len(figs) > 2 else ""))
        out += figs[1:]
        out.append(Markup("</details>"))
    return out


def markdown(view: CertificateView, md: Callable[[str], str], table: Callable[[list, list], list[str]],
             fmt: Callable[[object], str]) -> list[str]:
    """Markdown lines for one view (``md`` escapes text, ``table`` makes a table); no raw JSON."""
    _, text = view.badge
    lines = [f"Verdict: **{text}**.", ""]
    if view.recheck is not None:
        lines += [md(view.recheck.statement), ""]
    else:
        lines += ["Not re-checked: this is not a hybridform certificate file (it is shown as given).", ""]
    rows = []
    if view.formation is not None:  # verbatim in a code span where it can be (the title is escaped)
        f = view.formation
        rows.append(["formation", f"`{f}`" if not any(c in f for c in "`|<>&\r\n") and f.strip() == f and f else md(f)])
    rows += [[a, md(b)] for a, b in (("level", view.level), ("claim", view.claim_words), ("formula", view.claim_formula))
             if b is not None]
    rows.append(["margin", fmt(view.margin)])
    if view.reason is not None:
        rows.append(["reason", md(view.reason)])
    rows += [[a, md(b)] for a, b in view.proof]
    lines += table(["item", "value"], rows)
    for n in view.figure_notes:
        lines += [md(n), ""]
    for f in view.figures:
        lines += [f"![{md(f.alt)}](figures/{f.stem}.{'png' if f.png is not None else 'svg'})", "", md(f.caption), ""]
    if view.gains:
        lines += table(["robot", "neighbour", "γ"], [[str(i), str(j), fmt(g)] for i, j, g in view.gains])
    if view.checks:
        lines += table(["check", "result", "value", "detail"], [[md(n), r, fmt(v), md(d)] for n, r, v, d in view.checks])
    lines += ["The whole certificate is in `certificate.json`.", ""]
    return lines
