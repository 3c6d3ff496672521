"""Studies (the ``[sweep]`` table) and the in-process sweep: every bad-study error before any
work, run i depending only on (study seed, i), error rows, resume, the dataset's columns, the
replay command and the report page's Wilson intervals. Cluster tests: test_sweep_dask.py."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import hybridform as hf
from hybridform.cli import main
from hybridform.simulation import _campaign as campaign
from hybridform.simulation._study import run_seed
from hybridform.simulation._study_reader import load_study

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

GRID = """
[sweep]
seed = 3
runs = 2
jitter = { position = 0.05, heading = 0.05 }

[[sweep.vary]]
field = "formations.triangle.gain"
values = [0.1, 0.2]

[[sweep.vary]]
field = "avoidance.gain"
linspace = [0.5, 1.0, 2]
"""


def _study_file(tmp_path, text, name="study.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _rows(out):
    """Rows without wall time (the one column that depends on who ran a run), NaN as None."""
    t = campaign.read_results(out).drop_columns(["wall_seconds"])
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in t.to_pylist()]


# -- bad studies: one clear error naming the field, before any work -------------------------

_BAD = [
    ('field = "formations.triangle.gian"\nvalues = [0.1]', r"sweep\.vary\[1\]\.field: formations\.triangle\.gian: no field 'gian'.*did you mean 'gain'"),
    ('field = "formations.square.gain"\nvalues = [0.1]', r"no field 'square' in formations"),
    ('field = "obstacles[9].center"\nvalues = [[1, 2]]', r"index \[9\] out of range \(obstacles has 5 entries"),
    ('field = "avoidance.gain"\nlinspace = [1.0, 0.5, 3]', r"sweep\.vary\[1\]\.linspace: avoidance\.gain: reversed range"),
    ('field = "avoidance.gain"\nlinspace = [1.0, 1.0, 3]', r"empty range"),
    ('field = "avoidance.gain"\nuniform = [2.0, 1.0]', r"sweep\.vary\[1\]\.uniform: avoidance\.gain: reversed range"),
    ('field = "avoidance.gain"\nvalues = []', r"is not a non-empty list"),
    ('field = "avoidance.gain"\nvalues = [1.0, "big"]', r"'big'|\"big\".*is not a number"),
    ('field = "team.law"\nvalues = [1.0]', r"team\.law = .*is not numeric"),
    ('field = "team.robots"\nvalues = [4]', r"team\.robots = 3 is a count"),
    ('field = "avoidance.sensors"\nvalues = [8, 16]', r"is a count"),
    ('field = "goal.position"\nvalues = [[1.0, 2.0, 3.0]]', r"is not a list of 2 numbers"),
    ('field = "avoidance.gain"\nnormal = [1.0, -0.1]', r"standard deviation -0\.1 is not positive"),
    ('field = "avoidance.gain"\nlog_uniform = [0.0, 1.0]', r"log_uniform needs positive bounds"),
    ('field = "avoidance.gain"', r"no way to vary it"),
    ('field = "avoidance.gain"\nvalues = [1.0]\nuniform = [1, 2]', r"more than one way"),
    ('field = "avoidance.gain"\nvalues = [-1.0]', r"avoidance\.gain = -1\.0 makes the model invalid \(avoidance\.gain"),
    ('field = "team.initial"\nvalues = [1.0]', r"varied by jitter"),
    ('field = "formations.triangle.distances[1][1]"\nvalues = [2]', r"robot number, not a parameter"),
    ('field = "goal.smoothing"\nvalues = [0.0, 0.05]', None),  # see below: absent from the file
    ('fild = "avoidance.gain"', r"sweep\.vary\[1\]\.fild: unknown key; fix: did you mean 'field'"),
]


@pytest.mark.parametrize("entry, pattern", _BAD)
def test_bad_study_is_one_error_naming_the_field(tmp_path, entry, pattern):
    study = _study_file(tmp_path, f"[sweep]\nruns = 2\n[[sweep.vary]]\n{entry}\n")
    if pattern is None:  # goal.smoothing is not set in the Fig. 5 file: no reference value
        pattern = r"no field 'smoothing' in goal.*write it into the model file first"
    out = tmp_path / "out"
    with pytest.raises(hf.ModelError, match=pattern) as exc:
        load_study(FIG5, study)
    assert str(study) in str(exc.value)
    # the CLI: exit 2, one message on stderr, nothing written
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    assert not out.exists()


def test_structure_change_is_refused_before_work(tmp_path):
    """Switching the goal smoothing on changes the compiled library (a structure field):
    a study must never need a second library."""
    model = tmp_path / "m.toml"
    model.write_text(FIG5.read_text().replace("[goal]\n", "[goal]\nsmoothing = 0.05\n", 1))
    assert "smoothing = 0.05" in model.read_text()
    study = _study_file(tmp_path, '[sweep]\n[[sweep.vary]]\nfield = "goal.smoothing"\nvalues = [0.05, 0.0]\n')
    with pytest.raises(hf.ModelError, match=r"goal\.smoothing = 0\.0 changes the model's structure"):
        load_study(model, study)


@pytest.mark.parametrize("table, pattern", [
    ("[sweep]\nruns = 0\njitter = { position = 0.1 }", r"sweep\.runs: 0 is not a positive integer"),
    ("[sweep]\nruns = 2\nsampler = \"halton\"", r"sweep\.sampler: 'halton'|\"halton\" is not a sampler"),
    ("[sweep]\nruns = 2\njitter = { position = -1.0 }", r"sweep\.jitter\.position"),
    ("[sweep]\nruns = 2\njiter = { position = 0.1 }", r"sweep\.jiter: unknown key; fix: did you mean 'jitter'"),
    ("[sweep]\nruns = 2", r"sweep: nothing varies"),
    ("[sweep]\njitter = { position = 0.1 }", r"sweep\.runs: missing"),
    ("[other]\nx = 1", r"unknown table in a study file"),
])
def test_bad_sweep_table(tmp_path, table, pattern):
    with pytest.raises(hf.ModelError, match=pattern):
        load_study(FIG5, _study_file(tmp_path, table))


def test_model_file_may_hold_its_study(tmp_path):
    model = tmp_path / "m.toml"
    model.write_text(FIG5.read_text() + GRID)
    assert hf.load(model).name == "fig5-line-triangle"  # the model reader accepts [sweep]
    s = load_study(model)
    assert (s.cells, s.runs, s.total) == (4, 2, 8)


# -- what a run draws ---------------------------------------------------------------------


def test_run_i_depends_only_on_seed_and_i(tmp_path):
    """Run i of a longer study is run i of a shorter one (whatever else runs), and the seed
    column is a function of (study seed, i)."""
    short = load_study(FIG5, _study_file(tmp_path, GRID), runs=2)
    long = load_study(FIG5, _study_file(tmp_path, GRID), runs=50)
    for i in range(short.total):
        a, b = short.run(i), long.run(i)
        assert a.seed == b.seed == run_seed(3, i)
        assert a.params == b.params and a.model == b.model
    other = load_study(FIG5, _study_file(tmp_path, GRID), seed=4)
    assert other.run(0).params != short.run(0).params
    # grid cells cycle fastest: run i is in cell i mod 4, C order of (triangle gain, avoidance gain)
    cells = [(short.run(i).params["formations.triangle.gain"], short.run(i).params["avoidance.gain"])
             for i in range(4)]
    assert cells == [(0.1, 0.5), (0.1, 1.0), (0.2, 0.5), (0.2, 1.0)]
    m = short.run(1).model
    assert m.formations[0].gain == 0.1 and m.avoidance.gain == 1.0


def test_random_parts_follow_their_distribution(tmp_path):
    """uniform, normal (shift mode) and log_uniform draws: sample moments against the
    distributions' closed forms, 4000 draws; tolerance 5 standard errors of each estimate."""
    study = _study_file(tmp_path, """
[sweep]
runs = 4000
[[sweep.vary]]
field = "avoidance.gain"
uniform = [0.5, 1.0]
[[sweep.vary]]
field = "goal.position"
normal = [0.0, 0.2]
mode = "shift"
[[sweep.vary]]
field = "formations.line.gain"
log_uniform = [0.05, 0.5]
""")
    s = load_study(FIG5, study)
    rows = [s._quantiles(i, run_seed(s.seed, i)) for i in range(s.total)]
    params = [s.run(i).params for i in range(200)]
    assert all(0.5 <= p["avoidance.gain"] <= 1.0 for p in params)
    u = np.array(rows)
    assert u.shape == (4000, 4)
    n = len(u)
    from hybridform.simulation._study import _transform

    av = np.array([_transform(s.random[0], r[:1]) for r in u])
    gx = np.array([_transform(s.random[1], r[1:3])[0] for r in u])
    lg = np.array([_transform(s.random[2], r[3:4]) for r in u])
    assert abs(av.mean() - 0.75) < 5 * (0.5 / math.sqrt(12)) / math.sqrt(n)
    assert abs(gx.mean()) < 5 * 0.2 / math.sqrt(n) and abs(gx.std() - 0.2) < 5 * 0.2 / math.sqrt(2 * n)
    # log-uniform: log x uniform on [log a, log b]
    la, lb = math.log(0.05), math.log(0.5)
    assert abs(np.log(lg).mean() - (la + lb) / 2) < 5 * ((lb - la) / math.sqrt(12)) / math.sqrt(n)
    assert params[0]["goal.position[1]"] != 9.0  # shift mode moved the base value


def test_sobol_and_lhs_samplers(tmp_path):
    """Sobol: run i is point i of the scrambled sequence (scipy.stats.qmc), so prefixes agree;
    its 2^k-point prefixes are balanced (one point per 1/2^k stratum of each coordinate).
    LHS: one point per stratum over all the study's runs."""
    text = '[sweep]\nruns = 64\nsampler = "{s}"\n[[sweep.vary]]\nfield = "avoidance.gain"\nuniform = [0.5, 1.0]\n'
    sob = load_study(FIG5, _study_file(tmp_path, text.format(s="sobol")))
    x = np.array([sob.run(i).params["avoidance.gain"] for i in range(64)])
    strata = np.floor((x - 0.5) / 0.5 * 64).astype(int)
    assert sorted(strata) == list(range(64))
    assert load_study(FIG5, _study_file(tmp_path, text.format(s="sobol")), runs=8).run(5).params == sob.run(5).params
    lhs = load_study(FIG5, _study_file(tmp_path, text.format(s="lhs")))
    y = np.array([lhs.run(i).params["avoidance.gain"] for i in range(64)])
    assert sorted(np.floor((y - 0.5) / 0.5 * 64).astype(int)) == list(range(64))


# -- the in-process sweep -------------------------------------------------------------------


def test_sweep_writes_one_row_per_run_with_the_documented_columns(tmp_path):
    study = _study_file(tmp_path, GRID)
    out = tmp_path / "out"
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    t = campaign.read_results(out)
    need = {"run_id", "seed", "formations.triangle.gain", "avoidance.gain", "team.initial[1][1]", "termination",
            "n_switches", "mode_sequence", "switch_times", "first_switch_time", "time_to_goal", "min_clearance",
            "min_separation", "chattering", "wall_seconds", "library_key", "hybridform_version", "model_sha256"}
    assert need <= set(t.column_names)
    rows = t.to_pylist()
    assert [r["run_id"] for r in rows] == list(range(8))
    man = json.loads((out / "_manifest.json").read_text())
    import hashlib

    assert {r["model_sha256"] for r in rows} == {hashlib.sha256(FIG5.read_bytes()).hexdigest()}
    assert {r["library_key"] for r in rows} == {man["library_key"]}
    assert man["complete"] and man["runs"] == 8
    # each row is that run's simulation: run 5 replayed directly
    spec = load_study(FIG5, study).run(5)
    tr = hf.simulate(spec.model)
    assert rows[5]["switch_times"] == [e.t for e in tr.events]
    assert rows[5]["termination"] == tr.termination.key
    assert rows[5]["n_switches"] == len(tr.events)
    assert rows[5]["mode_sequence"] == [tr.mode_names[tr.modes[0]], *(e.target for e in tr.events)]


def test_replay_command_simulates_that_run(tmp_path, capsys):
    study = _study_file(tmp_path, GRID)
    out = tmp_path / "out"
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    row = campaign.read_results(out).to_pylist()[6]
    js = tmp_path / "run6.json"
    capsys.readouterr()
    assert main(["simulate", str(FIG5), "--study", str(out / "_study.toml"), "--run", "6", "--json", str(js),
                 "--no-samples"]) == 0
    assert "run 6 of the study" in capsys.readouterr().out
    data = json.loads(js.read_text())
    assert [e["t"] for e in data["events"]] == row["switch_times"]
    assert main(["simulate", str(FIG5), "--study", str(study), "--run", "99"]) == 2


def test_default_perturbation_is_hf_perturb(tmp_path):
    """Without a study, --runs N runs hf.perturb(model, seed of run i)."""
    out = tmp_path / "out"
    assert main(["sweep", str(FIG5), "--runs", "3", "--seed", "7", "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = campaign.read_results(out).to_pylist()
    for r in rows:
        assert r["seed"] == run_seed(7, r["run_id"])
        m = hf.perturb(hf.load(FIG5), r["seed"])
        assert r["avoidance.gain"] == m.avoidance.gain
        assert r["switch_times"] == [e.t for e in hf.simulate(m).events]


def test_an_invalid_draw_is_an_error_row(tmp_path):
    """Each field is valid alone at its bounds (checked before work), but some combinations put
    robots 1 and 2 on top of each other: those runs are rows with termination 'error' naming
    the rule, and the sweep goes on."""
    study = _study_file(tmp_path, """
[sweep]
runs = 12
seed = 1
[[sweep.vary]]
field = "team.initial[1][2]"
uniform = [-0.6, 0.0]
mode = "shift"
[[sweep.vary]]
field = "team.initial[2][2]"
uniform = [0.0, 0.6]
mode = "shift"
""")
    out = tmp_path / "out"
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = campaign.read_results(out).to_pylist()
    assert len(rows) == 12
    bad = [r for r in rows if r["termination"] == "error"]
    gap = [abs(r["team.initial[1][2]"] - r["team.initial[2][2]"]) for r in rows]  # robots 1, 2 share x = 1
    expect = [g < 2 * 0.1 for g in gap]  # bodies of radius 0.1 overlap
    assert [r["termination"] == "error" for r in rows] == expect
    assert bad, "the seed gives at least one overlapping draw"
    assert all("robots 1 and 2 overlap" in r["error"] for r in bad)


def test_a_run_that_raises_is_an_error_row(tmp_path, monkeypatch):
    """A run whose simulation raises is its own error row, the others run: the batch defers
    the run (as it does a run whose compiled loop failed) to the per-run path, which raises."""
    import hybridform.simulation._batch as batch
    import hybridform.simulation._campaign as c

    real = c.simulate
    real_batch = batch.batch_outcomes
    monkeypatch.setattr(batch, "batch_outcomes", lambda models, **kw: [
        None if abs(m.avoidance.gain - 1.0) < 1e-12 else r for m, r in zip(models, real_batch(models, **kw))])

    def flaky(model, **kw):
        if abs(model.avoidance.gain - 1.0) < 1e-12:
            raise hf.SimulationError("integration failed on purpose")
        return real(model, **kw)

    monkeypatch.setattr(c, "simulate", flaky)
    s = load_study(FIG5, _study_file(tmp_path, GRID))
    c.run_study(s, tmp_path / "out", workers=0)
    rows = c.read_results(tmp_path / "out").to_pylist()
    assert [r["termination"] == "error" for r in rows] == [r["avoidance.gain"] == 1.0 for r in rows]
    assert all(r["error"] == "SimulationError: integration failed on purpose" for r in rows if r["termination"] == "error")


def test_resume_refuses_another_study_or_model(tmp_path):
    study = _study_file(tmp_path, GRID)
    out = tmp_path / "out"
    args = ["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet"]
    assert main(args) == 0
    assert main(args) == 2  # exists: needs --resume
    assert main(args + ["--resume"]) == 0  # nothing missing: nothing to do
    assert main(args + ["--resume", "--seed", "4"]) == 2
    assert main(args + ["--resume", "--runs", "3"]) == 2
    other = tmp_path / "m.toml"
    other.write_text(FIG5.read_text().replace("t_final = 30.0", "t_final = 29.0"))
    assert main(["sweep", str(other), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet",
                 "--resume"]) == 2
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(tmp_path / "new"), "--workers", "0",
                 "--quiet", "--resume"]) == 2  # nothing to resume


def test_resume_after_a_killed_sweep_gives_the_uninterrupted_rows(tmp_path):
    """SIGKILL the client mid-way (no chance to clean up), resume: exactly the rows of an
    uninterrupted sweep, none lost, none twice."""
    study = _study_file(tmp_path, GRID.replace("runs = 2", "runs = 25"))  # 100 runs, 25 chunks of 4
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    base = ["sweep", str(FIG5), "--study", str(study), "--workers", "0", "--quiet", "--chunk-size", "4"]
    assert main(base + ["--out", str(whole)]) == 0
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "hybridform", *base, "--out", str(cut)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(list(cut.glob("part-*.parquet"))) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    written = len(list(cut.glob("part-*.parquet")))
    assert 3 <= written < 25, f"{written} chunks before the kill: the test did not interrupt mid-way"
    assert main(base + ["--out", str(cut), "--resume"]) == 0
    assert _rows(cut) == _rows(whole)
    assert not list(cut.glob(".*tmp"))


def test_ctrl_c_exits_130_and_keeps_the_chunks(tmp_path):
    study = _study_file(tmp_path, GRID.replace("runs = 2", "runs = 100"))  # 400 runs: never done before the signal
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--study", str(study), "--out",
                             str(out), "--workers", "0", "--chunk-size", "4"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a suite started in the background (`pytest &`) ignores SIGINT, and children
                            # inherit that: give the child the default, as an interactive shell would
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while len(list(out.glob("part-*.parquet"))) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err and "Traceback" not in err
    n = len(list(out.glob("part-*.parquet")))
    assert 2 <= n < 100
    man = json.loads((out / "_manifest.json").read_text())
    assert len(man["chunks"]) == n and not man["complete"]


# -- the page ---------------------------------------------------------------------------------


def test_wilson_interval_closed_forms():
    """k = 0: upper bound z²/(n + z²) (closed form of the Wilson bound at p̂ = 0); symmetric in
    k ↔ n − k; k = n/2: centred on 1/2 with half-width z/(2 sqrt(n + z²)). Tolerance 1e-12."""
    from hybridform.reporting._sweep_page import Z95, wilson

    z2 = Z95 * Z95
    for n in (1, 10, 200, 10_000):
        lo, hi = wilson(0, n)
        assert abs(lo) < 1e-12 and abs(hi - z2 / (n + z2)) < 1e-12
        lo2, hi2 = wilson(n, n)
        assert abs(lo2 - (1 - hi)) < 1e-12 and abs(hi2 - 1.0) < 1e-12
    lo, hi = wilson(50, 100)
    assert abs((lo + hi) / 2 - 0.5) < 1e-12 and abs((hi - lo) / 2 - Z95 / (2 * math.sqrt(100 + z2))) < 1e-12


def test_report_page_of_a_sweep(tmp_path, capsys):
    study = _study_file(tmp_path, GRID)
    out, page = tmp_path / "out", tmp_path / "page"
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert main(["report", "--sweep", str(out), "--out", str(page)]) == 0
    rows = campaign.read_results(out).to_pylist()
    summ = json.loads((page / "summary.json").read_text())
    goal = sum(r["termination"] == "goal_reached" for r in rows)
    assert summ["outcomes"]["goal reached"]["runs"] == goal and summ["runs"] == len(rows)
    # the outcome map: one entry per grid cell, counting that cell's runs
    assert len(summ["outcome_map"]) == 4 and sum(c["runs"] for c in summ["outcome_map"]) == len(rows)
    worst = summ["worst_by_clearance"]
    assert [w["run_id"] for w in worst] == [r["run_id"] for r in sorted(rows, key=lambda r: (r["min_clearance"],
                                                                                              r["run_id"]))][:10]
    assert all(re.fullmatch(rf"hybridform simulate {re.escape(str(FIG5))} --study {re.escape(str(out))}/_study.toml "
                            r"--run \d+", w["replay"]) for w in worst)
    html = (page / "index.html").read_text()
    assert "Content-Security-Policy" in html and "outcome_map" in html and "src=\"http" not in html
    # the page's directory is a report: it may be replaced, the sweep directory may not be its target
    assert main(["report", "--sweep", str(out), "--out", str(page)]) == 0
    assert main(["report", "--sweep", str(out), "--out", str(out)]) == 2
    assert main(["report", "--sweep", str(tmp_path / "nothing"), "--out", str(tmp_path / "p2")]) == 2


def test_readme_study_example_is_a_valid_study(tmp_path):
    """The [sweep] table the README shows is read as written: 6 × 4 cells × 20 runs."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Robustness sweeps"):]
    toml = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    s = load_study(FIG5, _study_file(tmp_path, toml))
    assert (s.cells, s.runs, s.total) == (24, 20, 480)
    assert all(s.run(i).model is not None for i in range(3))


def test_committed_fig5_study_is_current():
    """reports/sweep/fig5_gains was written from the committed study and the bundled model as
    they are now (digests), complete, one row per run; its page counts the same rows.
    Regenerate with `python analysis/sweep_fig5.py` when the model or the study changes."""
    out = ROOT / "reports" / "sweep" / "fig5_gains"
    man = campaign.read_manifest(out)
    study = load_study(FIG5, ROOT / "reports" / "sweep" / "fig5_gains.toml")
    assert man["study_digest"] == study.digest(), "the study changed: regenerate reports/sweep"
    import hashlib

    assert man["model_sha256"] == hashlib.sha256(FIG5.read_bytes()).hexdigest(), "the model changed: regenerate"
    assert man["complete"] and man["runs"] == study.total == 720
    rows = campaign.read_results(out).to_pylist()
    assert [r["run_id"] for r in rows] == list(range(720))
    summ = json.loads((ROOT / "reports" / "sweep" / "fig5_gains_page" / "summary.json").read_text())
    assert summ["runs"] == 720
    assert summ["outcomes"]["goal reached"]["runs"] == sum(r["termination"] == "goal_reached" for r in rows)
