"""Reports of a run: ``index.html``, ``report.md``, ``events.json`` and figures, written atomically.

Contract: :func:`write_report` takes a :class:`~hybridform.model.spec.Model`, the
:class:`~hybridform.simulation._trajectory.Trajectory` of a run (whoever produced it) and optionally
certificates (JSON-like dicts, or objects with ``to_json()``), and writes a directory::

    DIR/index.html      self-contained page (inline CSS/JS, figures as data: URIs, animation)
    DIR/report.md       the same content for a repository or a lab notebook
    DIR/events.json     every switching event, the run statistics and the provenance
    DIR/figures/        shapes, trajectory, costs, timeline — each as .svg (and .png by default)
    DIR/certificate.json   when a certificate was given
    DIR/manifest.json   SHA-256 of every file above; marks the directory as a report

Reports read results and never recompute them: statistics are reductions over the
stored samples (:mod:`hybridform.simulation._runstats`), figures draw the stored arrays
(:mod:`hybridform.reporting._plots`). A certificate's pictures (gain-set slices, a pole map) are
evaluated by the certification stage's own public functions (``gain_claim``, ``linearisation``:
closed forms and eigenvalues, no solver), never re-derived here; a sweep's outcomes are read from
its rows. Nothing here prints; progress goes to an optional callback.

Atomicity: everything is built in a fresh temporary directory next to ``DIR`` and
swapped in only when complete: on Linux by one atomic ``renameat2(RENAME_EXCHANGE)``,
elsewhere (or on file systems without it) by renaming ``DIR`` aside and the new one in,
between which ``DIR`` is briefly absent — never half-written. If building fails at any
point — an exception, a failing figure, a progress callback raising
``KeyboardInterrupt`` — the temporary directory is removed and an existing ``DIR`` is
left exactly as it was. An existing ``DIR``
is only replaced when it is empty or was written by this function (has our
``manifest.json``), so ``--out ~`` cannot wipe a home directory.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import shutil
import sys
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hybridform._files import new_dir_mode
from hybridform._files import umask as _umask  # noqa: F401  (read, never set; the sweep page uses it)
from hybridform._version import __version__
from hybridform.errors import ReportError
from hybridform.model.spec import Model
from hybridform.model.summary import summarise
from hybridform.reporting import _certificate_view
from hybridform.reporting import _plots as plots
from hybridform.reporting._certificate_figures import read_sweep
from hybridform.reporting._html import (
    GAINS_NOT_RECORDED,
    LAW_TEXT,
    FigureFile,
    cert_title,
    event_rows,
    fmt,
    outcome,
    render_html,
    stat_rows,
)
from hybridform.reporting._provenance import collect
from hybridform.simulation import Trajectory, run_stats

__all__ = ["write_report", "report_events", "GENERATOR", "ProgressFn"]

#: ``manifest.json["generator"]`` of every report; its presence allows overwriting DIR.
GENERATOR = "hybridform report"

ProgressFn = Callable[[float, str], None]
"""``progress(fraction, message)``: fraction in [0, 1] done, then what starts next."""

_FIGURES = (
    ("shapes", "Target shape of each formation (centred); edge labels are the desired distances Δ [m]."),
    ("trajectory", "Output points of the robots; obstacles grey (O1, O2, …), goal ★ with its stop radius; "
                   "numbered markers: the team at each switch, with the edges of the formation it switches to."),
    ("costs", "Why each switch happened. Top: the formation error V_j of every formation (log scale); "
              "background: the active formation; dotted lines: the switches, numbered as in the event table. "
              "Bottom, for the first switches: the guard each one crossed, G_to − G_from, on a linear axis "
              "around the switch; it falls through 0 (−hysteresis when there is one, dashed) at the dotted line."),
    ("timeline", "Active formation over time; dotted lines: switches."),
)

# robot scope (one automaton per robot): what differs in the figures
def _figure_list(model: Model, traj: Trajectory) -> tuple[tuple[str, str], ...]:
    """The report's figures: under robot scope also each robot's local errors V_j^i."""
    if traj.robot_modes is None or traj.robot_costs is None:
        return _FIGURES
    n, shown = model.team.robots, min(model.team.robots, plots.ROBOT_COST_PANELS)
    left = f" (the first {shown} of {n} robots)" if shown < n else ""
    return _FIGURES + (("robot_costs", "What each robot switches on" + left + ": its local formation errors V_j^i "
                        f"({model.switching.local_cost.value} pairs, log scale; values below {plots.LOG_FLOOR:g} drawn at "
                        f"{plots.LOG_FLOOR:g}); background: the robot's own formation; dotted lines: its own "
                        "switches."),)


_ROBOT_CAPTIONS = {
    "costs": "Top: the team's formation errors V_j (log scale; a team view: each robot switches on its own local "
             "costs G_j(V_j^i), given with its events); background: the formation most robots hold; dotted lines: the "
             "robots' switches, numbered as in the event table. Bottom, for the first switches: the switching "
             "robot's own local guard G_to(V_to^i) − G_from(V_from^i) around its switch; it falls through 0 "
             "(−hysteresis when there is one, dashed) at the dotted line.",
    "timeline": "Each robot's formation over time (robot scope: one automaton per robot); shaded: intervals in "
                "which the robots are in different formations.",
}


def _finite(obj):
    """JSON-safe copy: non-finite floats become None (events.json is strict JSON)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def report_events(model: Model, traj: Trajectory, stats, prov) -> dict:
    """The content of ``events.json`` (events numbered 1.. as in the tables, with flags)."""

    out = traj.to_dict(samples=False)
    for k, (ev, flags) in enumerate(zip(out["events"], stats.event_flags, strict=True)):
        ev["number"] = k + 1
        ev["flags"] = list(flags.words())
    head = {"generator": GENERATOR, "hybridform": __version__, "model": model.name,
            "model_sha256": prov.model_sha256, "formations": list(model.formation_names),
            "robots": [model.team.robot_name(i) for i in range(model.team.robots)]}
    return _finite({**head, **out, "statistics": stats.to_dict(), "provenance": prov.to_dict()})


# -- Markdown ------------------------------------------------------------------------
_MD_SPECIAL = str.maketrans({c: "\\" + c for c in "\\`*_[]|#"})
#: what could start raw HTML, an autolink or an entity in CommonMark: ``<`` before a letter,
#: ``/``, ``!`` or ``?``; ``&`` before a letter or ``#``
_MD_HTML = re.compile(r"[<&](?=[A-Za-z/!?#])")


def _md(s) -> str:
    """A user string safe inside Markdown text and tables: markup and HTML inert by
    backslash escapes (CommonMark: ``\\<`` is a literal ``<``), and only where needed, so
    the raw file reads as the rendered one (``rank 2 < 3``, not ``rank 2 &lt; 3``)."""
    text = re.sub(r"[\r\n]+", " ", str(s)).translate(_MD_SPECIAL)
    return _MD_HTML.sub(lambda m: "\\" + m.group(0), text)


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


def _markdown(model: Model, traj: Trajectory, stats, summary, prov, certificates, ext: str) -> str:

    t = model.team
    lines = [f"# {_md(model.name)} — hybridform report", "",
             f"{t.robots} robots, {len(model.formations)} formations, {stats.switches} switches; "
             f"termination: **{_md(stats.termination)}**. Generated {prov.generated_utc} by hybridform "
             f"{prov.hybridform} (commit `{prov.git_commit}`).", "",
             "## Scenario", ""]
    law = LAW_TEXT[t.law] if t.dynamics.value == "unicycle" else "single integrator"
    lines += _md_table(["item", "value"], [
        ["robots", f"{t.robots} × {t.dynamics.value}, radius {fmt(t.radius)} m, offset l = {fmt(t.offset)} m"],
        ["input law", _md(law)],
        ["speed v0", "unsaturated" if t.speed is None else f"{fmt(t.speed)} m/s"],
        ["goal", "none" if model.goal is None else
         f"({fmt(model.goal.position[0])}, {fmt(model.goal.position[1])}), C_AT = {fmt(model.goal.gain)}, "
         f"target \"{model.goal.target.value}\"; stops with {_md(model.goal.stop_rule())}"],
        ["obstacles", "; ".join(f"O{k + 1}: ({fmt(o.center[0])}, {fmt(o.center[1])}) r {fmt(o.radius)}"
                                for k, o in enumerate(model.obstacles)) or "none"],
        ["sensing", "full information" if model.sensing is None else f"range δ = {fmt(model.sensing.range)} m"],
        ["switching scope", "team: one team-wide formation" if model.switching.scope.value == "team" else
         f"**robot (decentralised)**: one automaton per robot, local_cost \"{model.switching.local_cost.value}\"; "
         "hysteresis, min dwell and chattering act per robot"],
        ["switching", f"hysteresis {fmt(model.switching.hysteresis)}, min dwell {fmt(model.switching.min_dwell)} s"],
    ])
    lines += ["### Formations", "", f"![target shapes](figures/shapes.{ext})", ""]
    ran = dict(traj.gains)
    lines += _md_table(["formation", "pairs Δ [m]", "gains that ran", "target"], [
        [_md(f.name), ", ".join(f"{i}–{k}: {fmt(d)}" for i, k, d, _ in fs.pairs),
         _md(ran.get(f.name, GAINS_NOT_RECORDED)),
         _md(fs.rigidity.explain()) + "".join(f"<br>warning: {_md(w)}" for w in fs.warnings)]
        for f, fs in zip(model.formations, summary.formations, strict=True)])
    for stem, caption in _figure_list(model, traj)[1:]:
        lines += [f"## {stem.capitalize()}", "", f"![{stem}](figures/{stem}.{ext})", "", caption, ""]
    lines += ["## Switching events", ""]
    rows = event_rows(model, traj, stats)
    if rows:
        lines += _md_table(
            ["#", "t [s]", "from → to"] + [f"G[{_md(f.name)}]" for f in model.formations]
            + ["dh/dt", "positions", "cause", "flags"],
            [[str(r["number"]), r["t"], f"{_md(r['source'])} → {_md(r['target'])}", *r["costs"], r["rate"],
              "<br>".join(_md(p) for p in r["positions"]), _md(r["cause"]), r["flags"]] for r in rows])
    else:
        lines += [f"No switches: the run stayed in {_md(stats.final_mode)}.", ""]
    lines += ["## Statistics", "", f"From the {stats.samples} stored samples (nothing re-simulated).", ""]
    lines += _md_table(["statistic", "value"], [[_md(a), _md(b)] for a, b in stat_rows(model, stats)])
    lines += [f"**Outcome.** {_md(outcome(model, traj, stats))}", ""]
    if stats.scope == "robot":
        lines += ["### Dwell times of each robot", "", "A robot's own stays between its own switches.", ""]
        lines += _md_table(["robot", "mode", "from [s]", "to [s]", "dwell [s]"],
                           [[_md(t.robot_name(d.robot)), _md(d.mode), fmt(d.start), fmt(d.end),
                             fmt(d.duration) + (" (run ended)" if d.censored else "")]
                            for d in stats.robot_dwells])
        lines += ["### Team view", "", "The formation most robots hold (not what any robot switches on).", ""]
    lines += _md_table(["mode", "from [s]", "to [s]", "dwell [s]"],
                       [[_md(d.mode), fmt(d.start), fmt(d.end),
                         fmt(d.duration) + (" (run ended)" if d.censored else "")]
                        for d in stats.dwells])
    if certificates:
        lines += ["## Certificates" if len(certificates) > 1 else "## Certificate", ""]
        for view in certificates:  # CertificateView (reporting._certificate_view)
            lines += [f"### {_md(view.title)}", ""] + _certificate_view.markdown(view, _md, _md_table, fmt)
    lines += ["## Provenance", ""]
    lines += _md_table(["item", "value"], [
        ["hybridform", prov.hybridform], ["git commit", f"`{prov.git_commit}`"],
        ["python", _md(f"{prov.python} on {prov.platform}")],
        *[[name, ver] for name, ver in prov.packages],
        ["model file", _md(prov.model_file)], ["model file SHA-256", f"`{prov.model_sha256}`"],
        ["parameter digest", f"`{prov.model_digest}`"], ["generated (UTC)", prov.generated_utc],
        *[[_md(name.replace("_", " ")), _md(val)] for name, val in prov.build],
        *[[f"gains ran: {_md(name)}", _md(val)] for name, val in prov.gains]])
    lines += ["### Parameters", "", "Robots numbered from 1 and beam angles in degrees, as in a model file.", ""]
    lines += _md_table(["parameter", "value"], [[_md(k), _md(v)] for k, v in prov.parameters])
    return "\n".join(lines)


# -- the directory ---------------------------------------------------------------------
def _is_report_dir(path: Path) -> bool:
    try:
        with open(path / "manifest.json", encoding="utf-8") as fh:
            return json.load(fh).get("generator") == GENERATOR
    except (OSError, ValueError, AttributeError):
        return False


def _foreign_files(out: Path) -> list[str]:
    """Files under an earlier report ``out`` that its ``manifest.json`` does not list (the
    user's own notes, a copied figure): replacing the report would delete them."""
    try:
        with open(out / "manifest.json", encoding="utf-8") as fh:
            listed = set(json.load(fh).get("files", {})) | {"manifest.json"}
    except (OSError, ValueError, AttributeError):
        return []
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*")
                  if not p.is_dir() and p.relative_to(out).as_posix() not in listed)


def check_target(out: Path) -> None:
    """Raise ReportError unless ``out`` may receive a report: absent, empty, or an earlier
    report holding only the files its ``manifest.json`` lists (anything else there would be
    deleted by the replacement, so it is refused and named)."""
    if out.is_symlink():
        raise ReportError(f"{out}: is a symbolic link; pass the directory it points to ({os.path.realpath(out)}) "
                          f"or another --out (a link would be replaced, not followed)")
    if out.exists():
        if not out.is_dir():
            raise ReportError(f"{out}: exists and is not a directory; choose another --out or remove it")
        if any(out.iterdir()) and not _is_report_dir(out):
            raise ReportError(f"{out}: exists, is not empty and is not a hybridform report (no manifest.json "
                              f"of ours); refusing to replace it — choose a new or empty --out directory")
        foreign = _foreign_files(out) if out.is_dir() else []
        if foreign:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5:,} more" if len(foreign) > 5 else "")
            raise ReportError(f"{out}: an earlier report that also holds files it did not write ({shown}); "
                              f"replacing it would delete them — move them out or choose another --out")
    parent = Path(os.path.abspath(out)).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ReportError(f"{out}: cannot create the parent directory: {parent} is not a directory; choose another "
                          f"--out")
    try:  # the report is built next to out, then renamed: the parent must take new files
        fd, probe = tempfile.mkstemp(prefix=f".{out.name}.probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ReportError(f"{out}: cannot write in {parent} ({exc.strerror or exc}); choose another --out") from None


_RENAME_EXCHANGE = 2  # linux/fs.h


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two directories (Linux ``renameat2(RENAME_EXCHANGE)``); False if
    the platform or file system cannot, so the caller falls back to two renames."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap(tmp: Path, out: Path) -> None:
    """Put ``tmp`` at ``out``. With an existing ``out``: one atomic exchange where the
    kernel offers it (readers see the old report or the new one, never neither), else
    rename the old one aside, rename the new one in (restoring the old one on failure)."""
    if not out.exists():
        os.rename(tmp, out)
        return
    if _exchange(tmp, out):
        shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the old report
        return
    old = out.with_name(f".{out.name}.old-{uuid.uuid4().hex[:8]}")
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _as_dict(cert) -> dict:
    for method in ("to_json", "to_dict"):
        if callable(getattr(cert, method, None)):
            cert = getattr(cert, method)()
            break
    if not isinstance(cert, dict):
        raise TypeError(f"a certificate must be a dict or have to_json()/to_dict(), got {type(cert).__name__}")
    return cert


def _certificates(certificate) -> list[dict] | None:
    """Normalise ``write_report(certificate=...)`` to a list of dicts (None: no section)."""
    if certificate is None:
        return None
    if isinstance(certificate, list | tuple):
        return [_as_dict(c) for c in certificate]
    return [_as_dict(certificate)]


def _build(tmp: Path, model: Model, traj: Trajectory, certificate, formats: tuple[str, ...],
           step: Callable[[str], None], sweep=None) -> None:

    step("statistics from the samples")
    stats = run_stats(model, traj)
    summary = summarise(model)
    prov = collect(model, build=traj.build, gains=traj.gains)
    model_text = None
    if model.source:
        try:
            model_text = Path(model.source).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            model_text = None

    makers = {
        "shapes": lambda: plots.formation_shapes(model, [fs.target for fs in summary.formations]),
        "trajectory": lambda: plots.trajectory_plot(model, traj),
        "costs": lambda: plots.cost_plot(model, traj),
        "timeline": lambda: plots.mode_timeline(model, traj),
        "robot_costs": lambda: plots.robot_cost_plot(model, traj),
    }
    (tmp / "figures").mkdir()
    figures = {}
    replaced = plots.figure_names(model)  # CJK, emoji: written in the captions, not drawn as boxes
    for stem, caption in _figure_list(model, traj):
        step(f"figure: {stem}")
        fig = makers[stem]()
        svg = plots.render(fig, "svg")  # always: the page embeds it
        (tmp / "figures" / f"{stem}.svg").write_bytes(svg)
        if "png" in formats:
            (tmp / "figures" / f"{stem}.png").write_bytes(plots.render(fig, "png"))
        if traj.robot_modes is not None and stem in _ROBOT_CAPTIONS:
            caption = _ROBOT_CAPTIONS[stem]
        if replaced:
            caption += " Names the figure font cannot draw are shown as " + ", ".join(
                f"{label} = {name}" for label, name in replaced) + "."
        figures[stem] = FigureFile(stem, caption, svg)

    step("events.json")
    events = report_events(model, traj, stats, prov)
    (tmp / "events.json").write_text(json.dumps(events, indent=1, allow_nan=False, ensure_ascii=False) + "\n",
                                     encoding="utf-8")
    certificates = _certificates(certificate)
    if certificates is not None:
        (tmp / "certificate.json").write_text(
            json.dumps(_finite(certificates if isinstance(certificate, list | tuple) else certificates[0]), indent=1,
                       allow_nan=False, ensure_ascii=False, default=str) + "\n", encoding="utf-8")

    if certificates is not None:
        step("certificates: re-check and figures")
    views = None if certificates is None else _certificate_view.views(
        model, certificates, titles=[cert_title(c, k) for k, c in enumerate(certificates)], sweep=sweep,
        formats=formats)  # re-checked here
    for f in (f for v in views or () for f in v.figures):
        (tmp / "figures" / f"{f.stem}.svg").write_bytes(f.svg)
        if f.png is not None:
            (tmp / "figures" / f"{f.stem}.png").write_bytes(f.png)
    step("report.md")
    md = _markdown(model, traj, stats, summary, prov, views, "png" if "png" in formats else "svg")
    (tmp / "report.md").write_text(md + "\n", encoding="utf-8")

    step("index.html")
    page = render_html(model, traj, stats=stats, summary=summary, prov=prov, figures=figures,
                       certificates=certificates, model_text=model_text, certificate_views=views)
    (tmp / "index.html").write_text(page, encoding="utf-8")

    step("manifest.json")
    files = sorted(p for p in tmp.rglob("*") if p.is_file())
    manifest = {"generator": GENERATOR, "hybridform": prov.hybridform, "model": model.name,
                "files": {p.relative_to(tmp).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}}
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def write_report(model: Model, trajectory: Trajectory, out_dir: str | os.PathLike, *,
                 certificate=None, progress: ProgressFn | None = None,
                 figure_formats: tuple[str, ...] = ("svg", "png"), sweep: str | os.PathLike | None = None) -> Path:
    """Write the report of one run to ``out_dir``, atomically; returns the path of ``index.html``.

    Parameters
    ----------
    model : Model
        The scenario the run simulated (for drawing, names and parameters).
    trajectory : Trajectory
        The run, from :func:`hybridform.simulate` or anything honouring its contract.
    out_dir : path
        The report directory. Created (with parents) if missing; an existing one is
        replaced only if empty or a previous report (see the module docstring).
    certificate : dict, list of dict, or objects with ``to_json()``/``to_dict()``, optional
        One certificate or several (e.g. one per formation and level); adds a section and
        ``certificate.json`` (the same shape as given). A boolean ``certified`` (or a
        ``verdict`` string) is shown as a badge, ``formation``/``level`` as the title;
        everything else is rendered as nested tables. A hybridform certificate that agrees with
        its re-check gets pictures: 2-D slices of its ``gain_set`` (two gains varying, shaded by
        the certifier's own margin of the claim, the set's slice drawn on top) and, at the
        ``local`` level, the pole map of its linearisation (``figures/cert<k>_*.svg``).
    sweep : path, optional
        A sweep directory (``hybridform sweep --out``) of the same model: where it varied two
        directed gains of a certificate's gain set (``formations.<f>.pair_gains[k][3]``), its
        outcomes are drawn on that slice; otherwise the report says what it varied instead.
    figure_formats : tuple of str
        Files written to ``figures/``: ``"svg"`` always (the page embeds it), ``"png"``
        too by default (for slides and Markdown viewers without SVG; it doubles the
        rendering time, which tests avoid).
    progress : callable, optional
        ``progress(fraction, message)`` before each stage and ``progress(1.0, "done")``.
        It may raise (e.g. ``KeyboardInterrupt``) to abandon the report; ``out_dir``
        is then untouched.

    Raises
    ------
    ReportError
        ``out_dir`` exists but is a file, a symbolic link, or a non-empty directory that is
        not a report; or it cannot be written (disk full, permissions).
        Also: ``sweep`` is not a sweep directory or ran another model.
    ValueError
        The trajectory is empty or its arrays disagree in length.
    TypeError
        A certificate is neither a dict nor has ``to_json()``/``to_dict()``.
    """
    bad = set(figure_formats) - {"svg", "png"}
    if bad or "svg" not in figure_formats:
        raise ValueError(f"figure_formats must contain 'svg' and may add 'png', got {tuple(figure_formats)!r}")
    _certificates(certificate)  # a malformed certificate fails before anything is written
    if sweep is not None:
        if certificate is None:
            raise ReportError(f"sweep {sweep}: a sweep is drawn on a certificate's gain-set slices; give a certificate "
                              "too (or write the sweep's own page with write_sweep_report)")
        sweep = read_sweep(sweep, model)
    out = Path(os.path.abspath(os.fspath(out_dir)))
    check_target(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"{out}: cannot create the parent directory ({exc.strerror or exc}); choose another "
                          f"--out") from None
    stages = 1 + len(_FIGURES) + 4 + (certificate is not None)
    done = [0]

    def step(message: str) -> None:
        if progress is not None:
            progress(done[0] / stages, message)
        done[0] += 1

    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    except OSError as exc:
        raise ReportError(f"{out.parent}: cannot write there ({exc.strerror or exc}); choose another --out") from None
    try:
        os.chmod(tmp, new_dir_mode())  # a new directory's mode, not mkdtemp's 0700
        _build(tmp, model, trajectory, certificate, tuple(figure_formats), step, sweep)
        _swap(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ReportError(f"{out}: writing the report failed ({exc.strerror or exc}); an existing report there "
                          f"is unchanged") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if progress is not None:
        progress(1.0, "done")
    return out / "index.html"
