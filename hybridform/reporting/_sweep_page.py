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
from hybridform.reporting._outcomes import outcome_label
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


def _svg(fig) -> bytes:
    return plots.render(fig, "svg")


def _hist(values, xlabel: str, title: str, ylabel: str = "runs"):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 3.0))
    ax = fig.add_subplot(111)
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    if len(v):
        ax.hist(v, bins=min(40, max(5, int(math.sqrt(len(v))))), color="#4c72b0", edgecolor="white")
    else:
        ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return fig


def _num(x: float) -> str:
    """A grid value as people write it (0.15, not 0.15000000000000002)."""
    return f"{x:.6g}"


def _rounded(obj):
    """Floats at 12 significant digits (what a study's numbers mean; linspace adds the rest)."""
    if isinstance(obj, float):
        return float(f"{obj:.12g}") if math.isfinite(obj) else obj
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v) for v in obj]
    return obj


def _cell_id(a: int, b: int) -> str:
    return f"cell-{a + 1}-{b + 1}"


def _outcome_map(rows, grid, man, replay):
    """Most frequent outcome per cell of a two-parameter grid (rows: first parameter), named and
    coloured in the cell itself; each cell links to its entry of the cell table (``#cell-i-j``),
    which gives the replay command of the cell's runs. ``replay(run_id)`` is that command."""
    import textwrap

    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    p0, p1 = grid
    v0 = sorted({r[p0] for r in rows})
    v1 = sorted({r[p1] for r in rows})
    cells: dict = {}
    for r in rows:
        cells.setdefault((v0.index(r[p0]), v1.index(r[p1])), []).append(r)
    labels = sorted({outcome_label(r) for rs in cells.values() for r in rs})
    tops = {}
    for key, rs in cells.items():
        lab, c = Counter(outcome_label(r) for r in rs).most_common(1)[0]
        tops[key] = (lab, c, len(rs))
    shown = sorted({t[0] for t in tops.values()})
    colour = {lab: plots.mode_colour(j) for j, lab in enumerate(shown)}
    width = max(1.0, min(1.6, 0.06 * max(len(x) for x in shown) + 0.5))  # [in] per cell
    fig = Figure(figsize=(1.5 + width * len(v1), 1.2 + 0.62 * len(v0)))
    ax = fig.add_subplot(111)
    for (a, b), (lab, c, n) in tops.items():
        rect = Rectangle((b - 0.5, a - 0.5), 1, 1, facecolor=colour[lab], alpha=0.45, edgecolor="white", lw=1.5)
        rect.set_url(f"#{_cell_id(a, b)}")  # a link in the inline SVG of the page
        ax.add_patch(rect)
        name = "\n".join(textwrap.wrap(lab, width=max(8, int(width * 11)))) or lab
        ax.text(b, a, f"{name}\n{100 * c / n:.0f} % of {n}", ha="center", va="center", fontsize=7,
                url=f"#{_cell_id(a, b)}")  # the label is a link too (it lies on top of the cell)
    ax.set_xlim(-0.5, len(v1) - 0.5)
    ax.set_ylim(-0.5, len(v0) - 0.5)
    ax.set_xticks(range(len(v1)), [_num(x) for x in v1])
    ax.set_yticks(range(len(v0)), [_num(x) for x in v0])
    ax.set_xlabel(p1)
    ax.set_ylabel(p0)
    ax.set_title("most frequent outcome per cell (its share of the cell's runs); click a cell for its runs",
                 fontsize=8)
    fig.tight_layout()
    table = []
    for (a, b), (lab, c, n) in sorted(tops.items()):
        rs = sorted(cells[(a, b)], key=lambda r: r["run_id"])
        first = next(r for r in rs if outcome_label(r) == lab)
        fin = [r for r in rs if math.isfinite(r["min_clearance"])]
        worst = min(fin, key=lambda r: (r["min_clearance"], r["run_id"])) if fin else None
        table.append({"id": _cell_id(a, b), "cell": [_rounded(v0[a]), _rounded(v1[b])], "outcome": lab, "runs": n,
                      "share": c / n, "ci95": list(wilson(c, n)),
                      "outcomes": dict(Counter(outcome_label(r) for r in rs).most_common()),
                      "replay": replay(first["run_id"]), "run_id": first["run_id"],
                      "worst_run_id": worst["run_id"] if worst else None,
                      "worst_replay": replay(worst["run_id"]) if worst else None})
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
    cmd = lambda r: replay_command(man, sweep_dir, r["run_id"])
    varied = man.get("columns", [])
    worst_rows = [{"run_id": r["run_id"], "min_clearance": r["min_clearance"], "termination": r["termination"],
                   "mode_sequence": " → ".join(r["mode_sequence"]),
                   "parameters": {c: r[c] for c in varied if not c.startswith("team.initial")},
                   "replay": cmd(r)} for r in worst]
    errors = Counter(r["error"] for r in rows if r["termination"] == "error")
    return {"runs": len(rows), "of": man["runs"], "complete": bool(man.get("complete")), "outcomes": freqs,
            "terminations": terms, "mode_sequences": seq, "worst_by_clearance": worst_rows,
            "errors": [{"message": m, "runs": c} for m, c in errors.most_common(10)]}


def replay_command(man: dict, sweep_dir: str, run_id: int) -> str:
    """The command that simulates run ``run_id`` of the sweep in ``sweep_dir`` again."""
    study = os.path.join(sweep_dir, STUDY_FILE if os.path.exists(os.path.join(sweep_dir, STUDY_FILE))
                         else OLD_STUDY_FILE)
    return f"hybridform simulate {man.get('model', 'MODEL')} --study {study} --run {run_id}"


def _fmt_ci(f: dict) -> str:
    lo, hi = f["ci95"]
    return f"{100 * f['share']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


_CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;
font-size:0.9em}th{background:#f3f3f3}code{font-size:0.85em}img{max-width:100%}.figs{display:flex;flex-wrap:wrap;
gap:1em}.muted{color:#666;font-size:0.9em}tr:target{background:#ffe9a8}figure svg{max-width:100%;height:auto}
figure svg a:hover path{stroke:#222;stroke-width:2}"""


def _table_html(head, rows, ids=None) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in head)
    ids = ids or [None] * len(rows)
    b = "".join((f'<tr id="{i}">' if i else "<tr>") + "".join(f"<td>{c}</td>" for c in r) + "</tr>"
                for r, i in zip(rows, ids))
    return f"<table><tr>{h}</tr>{b}</table>"


def _inline_svg(data: bytes) -> str:
    """An SVG figure for inline use (its links work there, not in an <img>)."""
    text = data.decode("utf-8")
    return text[text.index("<svg"):].replace(' target="_blank"', "")  # matplotlib's: links stay on the page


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
               "separation": "Minimum robot separation of each run: the smallest distance between the surfaces of "
                             "two robots over the output samples (centre distance − 2 × body radius; negative would "
                             "be an overlap)."}
    figs_html = "".join(
        (f"<figure id=outcome_map>{_inline_svg(data)}" if name == "outcome_map" else
         f'<figure><img alt="{e(name)}" src="data:image/svg+xml;base64,{base64.b64encode(data).decode()}">')
        + f"<figcaption class=muted>{e(caption[name])}</figcaption></figure>" for name, data in figures.items())
    grid = man.get("grid", [])
    cell_head = [*grid, "most frequent outcome", "its share [95 % Wilson interval]", "runs", "outcomes",
                 "replay (first run of that outcome)", "replay (smallest clearance)"]
    cells = outcome_cells or []
    cell_rows = [(*(_num(v) for v in c["cell"]), c["outcome"], _fmt_ci(c), c["runs"],
                  "; ".join(f"{k}: {v}" for k, v in c["outcomes"].items()), c["replay"], c["worst_replay"] or "")
                 for c in cells]
    cells_html = ("<h2>Cells of the outcome map</h2><p class=muted>Click a cell of the map to come here.</p>"
                  + _table_html(cell_head, [(*(e(str(x)) for x in r[:-2]), f"<code>{e(r[-2])}</code>",
                                             f"<code>{e(r[-1])}</code>") for r in cell_rows],
                                ids=[c["id"] for c in cells])) if cells else ""
    prov = [("model", man.get("model", "")), ("model SHA-256", man.get("model_sha256", "")),
            ("study digest", man.get("study_digest", "")), ("library key", man.get("library_key", "")),
            ("hybridform", man.get("hybridform", "")), ("git commit", _git_commit()),
            ("study", json.dumps(_rounded(man.get("study", {})), sort_keys=True))]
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
{cells_html}
<h2>Ten worst runs by clearance</h2>{_table_html(worst_head, [(f'<a href="#run-{w["run_id"]}">{w["run_id"]}</a>',
    f"{w['min_clearance']:.4f}", e(w["termination"]), e(w["mode_sequence"]), e(par(w)),
    f"<code>{e(w['replay'])}</code>") for w in worst], ids=[f"run-{w['run_id']}" for w in worst])}
{"<h2>Errors</h2>" + _table_html(["message", "runs"], [(e(x["message"]), x["runs"]) for x in summary["errors"]]) if summary["errors"] else ""}
<h2>Provenance</h2>{_table_html(["", ""], [(e(a), f"<code>{e(str(b))}</code>") for a, b in prov])}
</body></html>
"""
    (tmp / "index.html").write_text(page, encoding="utf-8")
    md = [f"# {title}", "", status + "; rows read from the sweep's Parquet dataset, nothing re-simulated.", "",
          "## Outcomes", ""] + _md_table(freq_head, freq_rows) + ["", "### Terminations", ""] + \
        _md_table(freq_head, term_rows) + ["", "### Mode sequences", ""] + _md_table(freq_head, seq_rows) + \
        ["", "## Figures", ""] + [f"![{caption[n]}](figures/{n}.svg)\n" for n in figures] + \
        ((["## Cells of the outcome map", ""] + _md_table(cell_head, [(*r[:-2], f"`{r[-2]}`", f"`{r[-1]}`")
                                                                     for r in cell_rows]) + [""]) if cells else []) + \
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
        fig, outcome_cells, _ = _outcome_map(ok, grid, man, lambda i: replay_command(man, os.fspath(sweep_dir), i))
        figures["outcome_map"] = _svg(fig)
    figures["switch_times"] = _svg(_hist([t for r in ok for t in r["switch_times"]], "switch time [s]",
                                         "switch times (all switches)", ylabel="switches"))
    figures["first_switch"] = _svg(_hist([r["first_switch_time"] for r in ok], "first switch time [s]",
                                         "first switch time"))
    figures["clearance"] = _svg(_hist([r["min_clearance"] for r in ok], "minimum obstacle clearance [m]",
                                      "minimum obstacle clearance per run"))
    figures["separation"] = _svg(_hist([r["min_separation"] for r in ok],
                                       "smallest distance between two robots' bodies [m]",
                                       "minimum robot separation per run (centre distance − 2 × radius)"))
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
