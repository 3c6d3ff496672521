"""The page of a sweep: outcome frequencies, distributions, the outcome map, the worst runs.

Contract: :func:`write_sweep_report` reads a sweep directory (the Parquet rows and
``_manifest.json`` that :func:`hybridform.simulation._campaign.run_study` wrote) and writes,
atomically (built next to ``RDIR``, swapped in when complete, as :func:`write_report`)::

    RDIR/index.html     self-contained page (inline CSS, figures as data: URIs, no scripts)
    RDIR/report.md      the same content in Markdown, figures linked from figures/
    RDIR/summary.json   every number on the page
    RDIR/figures/*.svg  histograms and, for a grid over two parameters, the outcome map
    RDIR/manifest.json  SHA-256 of every file; marks RDIR as a report

It reads results and never recomputes a run. Frequencies carry 95 % Wilson score
intervals (:func:`wilson`); the outcome map shows, in each cell of a two-parameter grid,
the most frequent outcome (the mode sequence of a run that reached the goal, else its
termination) and its share of the cell's runs; the ten runs with the smallest obstacle
clearance come with the command that replays each one.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import math
import os
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from hybridform.errors import ReportError, SimulationError
from hybridform.reporting import _plots as plots
from hybridform.reporting._provenance import _git_commit
from hybridform.reporting._writer import GENERATOR, _swap, _umask, check_target
from hybridform.simulation._campaign import OLD_STUDY_FILE, STUDY_FILE, read_manifest, read_results

__all__ = ["write_sweep_report", "wilson", "outcome_label", "Z95"]

Z95 = 1.959963984540054  # the 97.5 % quantile of N(0, 1)


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n`` (95 % by default); ``(nan, nan)`` for n = 0."""
    if n <= 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def outcome_label(row: dict) -> str:
    """What a run ended as: its mode sequence if it reached the goal, else its termination."""
    if row["termination"] == "goal_reached":
        return " → ".join(row["mode_sequence"])
    return row["termination"]


def _svg(fig) -> bytes:
    return plots.render(fig, "svg")


def _hist(values, xlabel: str, title: str):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 3.0))
    ax = fig.add_subplot(111)
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if len(v):
        ax.hist(v, bins=min(40, max(5, int(math.sqrt(len(v))))), color="#4c72b0", edgecolor="white")
    else:
        ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("runs")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def _outcome_map(rows, grid, man):
    """Most frequent outcome per cell of a two-parameter grid (rows: first parameter)."""
    from matplotlib.figure import Figure

    p0, p1 = grid
    v0 = sorted({r[p0] for r in rows})
    v1 = sorted({r[p1] for r in rows})
    cells: dict = {}
    for r in rows:
        cells.setdefault((v0.index(r[p0]), v1.index(r[p1])), []).append(outcome_label(r))
    labels = sorted({lab for labs in cells.values() for lab in labs})
    tops = {}
    for key, labs in cells.items():
        lab, c = Counter(labs).most_common(1)[0]
        tops[key] = (lab, c, len(labs))
    shown = sorted({t[0] for t in tops.values()})
    img = np.full((len(v0), len(v1)), np.nan)
    for (a, b), (lab, _, _) in tops.items():
        img[a, b] = shown.index(lab)
    fig = Figure(figsize=(1.2 + 1.05 * len(v1), 1.4 + 0.62 * len(v0) + 0.25 * len(shown)))
    ax = fig.add_subplot(111)
    from matplotlib.colors import ListedColormap

    cmap = ListedColormap([plots.mode_colour(j) for j in range(len(shown))])
    ax.imshow(img, cmap=cmap, vmin=-0.5, vmax=len(shown) - 0.5, aspect="auto", origin="lower", alpha=0.55)
    for (a, b), (lab, c, n) in tops.items():
        ax.text(b, a, f"{shown.index(lab) + 1}\n{100 * c / n:.0f}%", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(v1)), [f"{x:.3g}" for x in v1])
    ax.set_yticks(range(len(v0)), [f"{x:.3g}" for x in v0])
    ax.set_xlabel(p1)
    ax.set_ylabel(p0)
    ax.set_title("most frequent outcome per cell (share of its runs)", fontsize=9)
    for j, lab in enumerate(shown):
        ax.plot([], [], "s", color=plots.mode_colour(j), alpha=0.55, label=f"{j + 1}: {lab}")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), fontsize=7, frameon=False, ncol=1)
    fig.tight_layout()
    table = [{"cell": [v0[a], v1[b]], "outcome": lab, "runs": n, "share": c / n,
              "ci95": list(wilson(c, n))} for (a, b), (lab, c, n) in sorted(tops.items())]
    return fig, table, labels


def _rows(table) -> list[dict]:
    return table.to_pylist()


def _freq(rows, pred) -> dict:
    n = len(rows)
    k = sum(1 for r in rows if pred(r))
    lo, hi = wilson(k, n)
    return {"runs": k, "of": n, "share": k / n if n else float("nan"), "ci95": [lo, hi]}


def _summary(rows, man, sweep_dir: str) -> dict:
    freqs = {
        "goal reached": _freq(rows, lambda r: r["termination"] == "goal_reached"),
        "chattering (flagged)": _freq(rows, lambda r: bool(r["chattering"])),
        "collision": _freq(rows, lambda r: r["termination"] == "collision"),
        "error": _freq(rows, lambda r: r["termination"] == "error"),
    }
    terms = {t: _freq(rows, lambda r, t=t: r["termination"] == t) for t in sorted({r["termination"] for r in rows})}
    seqs = Counter(" → ".join(r["mode_sequence"]) for r in rows if r["termination"] != "error")
    seq = {s: _freq(rows, lambda r, s=s: r["termination"] != "error" and " → ".join(r["mode_sequence"]) == s)
           for s, _ in seqs.most_common()}
    worst = sorted((r for r in rows if math.isfinite(r["min_clearance"])), key=lambda r: (r["min_clearance"], r["run_id"]))[:10]
    study = os.path.join(sweep_dir, STUDY_FILE if os.path.exists(os.path.join(sweep_dir, STUDY_FILE))
                         else OLD_STUDY_FILE)
    cmd = lambda r: f"hybridform simulate {man.get('model', 'MODEL')} --study {study} --run {r['run_id']}"
    varied = man.get("columns", [])
    worst_rows = [{"run_id": r["run_id"], "min_clearance": r["min_clearance"], "termination": r["termination"],
                   "mode_sequence": " → ".join(r["mode_sequence"]),
                   "parameters": {c: r[c] for c in varied if not c.startswith("team.initial")},
                   "replay": cmd(r)} for r in worst]
    errors = Counter(r["error"] for r in rows if r["termination"] == "error")
    return {"runs": len(rows), "of": man["runs"], "complete": bool(man.get("complete")), "outcomes": freqs,
            "terminations": terms, "mode_sequences": seq, "worst_by_clearance": worst_rows,
            "errors": [{"message": m, "runs": c} for m, c in errors.most_common(10)]}


def _fmt_ci(f: dict) -> str:
    lo, hi = f["ci95"]
    return f"{100 * f['share']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;
font-size:0.9em}th{background:#f3f3f3}code{font-size:0.85em}img{max-width:100%}.figs{display:flex;flex-wrap:wrap;
gap:1em}.muted{color:#666;font-size:0.9em}"""


def _table_html(head, rows) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in head)
    b = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{b}</table>"


def _md_table(head, rows) -> list[str]:
    esc = lambda s: str(s).replace("|", "\\|").replace("\n", " ")
    return ["| " + " | ".join(map(esc, head)) + " |", "|" + "---|" * len(head)] + \
        ["| " + " | ".join(map(esc, r)) + " |" for r in rows]


def _build(tmp: Path, summary: dict, figures: dict, man: dict, outcome_cells) -> None:
    (tmp / "figures").mkdir()
    for name, data in figures.items():
        (tmp / "figures" / f"{name}.svg").write_bytes(data)
    e = html.escape
    freq_head = ["outcome", "runs", "share [95 % Wilson interval]"]
    freq_rows = [(k, f["runs"], _fmt_ci(f)) for k, f in summary["outcomes"].items()]
    term_rows = [(k, f["runs"], _fmt_ci(f)) for k, f in summary["terminations"].items()]
    seq_rows = [(k, f["runs"], _fmt_ci(f)) for k, f in summary["mode_sequences"].items()]
    worst_head = ["run", "min clearance [m]", "termination", "mode sequence", "parameters", "replay"]
    worst = summary["worst_by_clearance"]
    par = lambda w: ", ".join(f"{k} = {v:.4g}" for k, v in w["parameters"].items())
    title = f"Sweep of {man.get('model_name', '')}: {summary['runs']} runs"
    caption = {"outcome_map": "Outcome map: the most frequent outcome in each cell of the grid and its share of the "
                              "cell's runs (the mode sequence for runs that reached the goal, else the termination).",
               "switch_times": "Every switch time of every run.",
               "first_switch": "First switch time of each run that switched.",
               "clearance": "Minimum obstacle clearance of each run (body surface to obstacle surface, over the samples).",
               "separation": "Minimum robot separation of each run (body gap, over the samples)."}
    figs_html = "".join(
        f'<figure><img alt="{e(name)}" src="data:image/svg+xml;base64,{base64.b64encode(data).decode()}">'
        f"<figcaption class=muted>{e(caption[name])}</figcaption></figure>" for name, data in figures.items())
    prov = [("model", man.get("model", "")), ("model SHA-256", man.get("model_sha256", "")),
            ("study digest", man.get("study_digest", "")), ("library key", man.get("library_key", "")),
            ("hybridform", man.get("hybridform", "")), ("git commit", _git_commit()),
            ("study", json.dumps(man.get("study", {}), sort_keys=True))]
    status = "complete" if summary["complete"] else f"incomplete: {summary['runs']} of {summary['of']} runs written"
    page = f"""<!DOCTYPE html><html lang=en><head><meta charset=utf-8>
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; img-src data:; style-src 'unsafe-inline'">
<title>{e(title)}</title><style>{_CSS}</style></head><body>
<h1>{e(title)}</h1><p class=muted>{e(status)}; rows read from the sweep's Parquet dataset, nothing re-simulated.</p>
<h2>Outcomes</h2>{_table_html(freq_head, [(e(a), b, c) for a, b, c in freq_rows])}
<h3>Terminations</h3>{_table_html(freq_head, [(e(a), b, c) for a, b, c in term_rows])}
<h3>Mode sequences</h3>{_table_html(["mode sequence", "runs", "share [95 % Wilson interval]"],
                                  [(e(a), b, c) for a, b, c in seq_rows])}
<h2>Figures</h2><div class=figs>{figs_html}</div>
<h2>Ten worst runs by clearance</h2>{_table_html(worst_head, [(w["run_id"], f"{w['min_clearance']:.4f}", e(w["termination"]),
    e(w["mode_sequence"]), e(par(w)), f"<code>{e(w['replay'])}</code>") for w in worst])}
{"<h2>Errors</h2>" + _table_html(["message", "runs"], [(e(x["message"]), x["runs"]) for x in summary["errors"]]) if summary["errors"] else ""}
<h2>Provenance</h2>{_table_html(["", ""], [(e(a), f"<code>{e(str(b))}</code>") for a, b in prov])}
</body></html>
"""
    (tmp / "index.html").write_text(page, encoding="utf-8")
    md = [f"# {title}", "", status + "; rows read from the sweep's Parquet dataset, nothing re-simulated.", "",
          "## Outcomes", ""] + _md_table(freq_head, freq_rows) + ["", "### Terminations", ""] + \
        _md_table(freq_head, term_rows) + ["", "### Mode sequences", ""] + _md_table(freq_head, seq_rows) + \
        ["", "## Figures", ""] + [f"![{caption[n]}](figures/{n}.svg)\n" for n in figures] + \
        ["## Ten worst runs by clearance", ""] + \
        _md_table(worst_head, [(w["run_id"], f"{w['min_clearance']:.4f}", w["termination"], w["mode_sequence"],
                                par(w), f"`{w['replay']}`") for w in worst])
    if summary["errors"]:
        md += ["", "## Errors", ""] + _md_table(["message", "runs"], [(x["message"], x["runs"]) for x in summary["errors"]])
    md += ["", "## Provenance", ""] + _md_table(["", ""], [(a, f"`{b}`") for a, b in prov])
    (tmp / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    out = dict(summary, outcome_map=outcome_cells, provenance=dict(prov))
    (tmp / "summary.json").write_text(json.dumps(_finite(out), indent=1, ensure_ascii=False), encoding="utf-8")
    files = sorted(p for p in tmp.rglob("*") if p.is_file())
    digests = {str(p.relative_to(tmp)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}
    (tmp / "manifest.json").write_text(json.dumps({"generator": GENERATOR, "kind": "sweep", "files": digests},
                                                  indent=1), encoding="utf-8")


def _finite(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_sweep_report(sweep_dir: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Write the page of the sweep in ``sweep_dir`` to ``out_dir`` (module docstring);
    returns the path of ``index.html``.

    Raises
    ------
    ReportError
        ``sweep_dir`` is not a sweep (or holds no rows yet), or ``out_dir`` may not be replaced.
    """
    try:
        man = read_manifest(sweep_dir)
        rows = _rows(read_results(sweep_dir))
    except SimulationError as exc:
        raise ReportError(f"--sweep {exc}") from None
    out = Path(os.path.abspath(os.fspath(out_dir)))
    if out == Path(os.path.abspath(os.fspath(sweep_dir))):
        raise ReportError(f"--out {out_dir}: is the sweep directory itself; choose another directory for the page")
    check_target(out)
    summary = _summary(rows, man, os.fspath(sweep_dir))
    ok = [r for r in rows if r["termination"] != "error"]
    figures = {}
    outcome_cells = None
    grid = man.get("grid", [])
    if len(grid) == 2 and ok:
        fig, outcome_cells, _ = _outcome_map(ok, grid, man)
        figures["outcome_map"] = _svg(fig)
    figures["switch_times"] = _svg(_hist([t for r in ok for t in r["switch_times"]], "switch time [s]",
                                         "switch times (all switches)"))
    figures["first_switch"] = _svg(_hist([r["first_switch_time"] for r in ok], "first switch time [s]",
                                         "first switch time"))
    figures["clearance"] = _svg(_hist([r["min_clearance"] for r in ok], "minimum obstacle clearance [m]",
                                      "minimum obstacle clearance per run"))
    figures["separation"] = _svg(_hist([r["min_separation"] for r in ok], "minimum robot body gap [m]",
                                       "minimum robot separation per run"))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        _build(tmp, summary, figures, man, outcome_cells)
        _swap(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out / "index.html"
