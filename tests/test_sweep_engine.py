"""One sweep engine: ``hf.sweep`` (perturbations) and ``run_study`` (studies) give the same
outcome columns under the same names and the same failure rule; a study can be built from a
``Model`` object; one parameter can be written to several fields (a gain two formations
share); ``hybridform check`` checks a model file's ``[sweep]`` table."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

import hybridform as hf
from hybridform.cli import main
from hybridform.simulation import _campaign as campaign
from hybridform.simulation import _ensemble as ensemble
from hybridform.simulation import study, summaries_table
from hybridform.simulation._study import run_seed
from hybridform.simulation._study_reader import load_study, study_toml

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"
OUTCOMES = [n for n, _ in ensemble.OUTCOME_COLUMNS]


def _nan_none(rows):
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]


def test_hf_sweep_and_run_study_give_the_same_rows(tmp_path):
    """The default-perturbation study's rows and hf.sweep over the same seeds (run_seed(7, i)):
    every outcome column equal, name for name (the dataset's schema and types)."""
    s = load_study(FIG5, None, runs=3, seed=7)
    campaign.run_study(s, tmp_path / "out", workers=0)
    t = campaign.read_results(tmp_path / "out")
    res = hf.sweep(hf.load(FIG5), [run_seed(7, i) for i in range(3)])
    table = summaries_table(res)
    assert table.schema.names == ["seed", *OUTCOMES, "wall_seconds", "library_key"]
    for n in OUTCOMES:
        assert table.schema.field(n).type == t.schema.field(n).type, n
    assert _nan_none(table.select(["seed", *OUTCOMES, "library_key"]).to_pylist()) == \
        _nan_none(t.select(["seed", *OUTCOMES, "library_key"]).to_pylist())
    # the Summary's own fields agree with its row
    for r in res:
        assert list(r.switch_times) == r.row["switch_times"] and r.termination == r.row["termination"]
        assert r.min_clearance == min(r.row["min_clearance"], r.row["min_separation"])


def _flaky_batch(monkeypatch, failing, how: str) -> None:
    """Make the batch path meet the failing runs: ``"defers"`` — the batch cannot summarise
    them (what it returns for a run whose compiled loop failed: None, so the run takes the
    per-run path, where simulate raises); ``"raises"`` — the whole batch call raises (every
    run of the chunk then takes the per-run path); ``"off"`` — the per-run path only."""
    import hybridform.simulation._batch as batch

    real = batch.batch_outcomes

    def flaky(models, **kw):
        if how == "raises" and any(failing(m) for m in models):
            raise RuntimeError("the batch failed on purpose")
        return [None if failing(m) else r for m, r in zip(models, real(models, **kw), strict=True)]

    monkeypatch.setattr(batch, "batch_outcomes", flaky)


@pytest.mark.parametrize("how", ["defers", "raises", "off"])
def test_one_failure_rule(tmp_path, monkeypatch, how):
    """A run whose simulation raises is termination "error" with "Type: message" in both
    engines (never the end of the sweep), on the batch path (a run it defers, or a batch call
    that raises) as on the per-run path; a perturbed model that breaks a model rule is an
    error naming the rule in hf.sweep as in a study."""
    real = ensemble.simulate

    def failing(model):
        return model.avoidance.gain > 0.75

    def flaky(model, **kw):
        if failing(model):
            raise hf.SimulationError("integration failed on purpose")
        return real(model, **kw)

    monkeypatch.setattr(ensemble, "simulate", flaky)
    monkeypatch.setattr(campaign, "simulate", flaky)
    _flaky_batch(monkeypatch, failing, how)
    seeds = [run_seed(7, i) for i in range(4)]
    res = hf.sweep(hf.load(FIG5), seeds, batch=how != "off")
    campaign.run_study(load_study(FIG5, None, runs=4, seed=7), tmp_path / "out", workers=0, batch=how != "off")
    rows = campaign.read_results(tmp_path / "out").to_pylist()
    for s, r in zip(res, rows):
        assert (s.termination, s.error) == (r["termination"], r["error"])
        assert (s.termination == "error") == (r["avoidance.gain"] > 0.75)
    assert any(s.termination == "error" for s in res) and any(s.termination != "error" for s in res)
    assert all(s.error == "SimulationError: integration failed on purpose" for s in res if s.termination == "error")


def test_a_draw_that_breaks_a_rule_is_an_error_summary():
    """Gains × U(−2, 4) (gain_spread 3) make some gain negative in most samples: those are
    termination "error" naming the field and the rule, the sweep goes on (as an invalid draw is
    an error row in a study); a sample whose gains all stay positive runs."""
    m = hf.load(FIG5)
    res = hf.sweep(m, range(6), hf.Perturbation(gain_spread=3.0))
    for r in res:
        p = hf.perturb(m, r.seed, hf.Perturbation(gain_spread=3.0))
        gains = [f.gain for f in p.formations] + [p.goal.gain, p.avoidance.gain, p.team.heading_gain]
        assert (r.termination == "error") == (min(gains) <= 0), r
        if r.termination == "error":
            assert re.search(r"\.gain: must be > 0, got -", r.error) and r.row["termination"] == "error"
    assert {r.termination == "error" for r in res} == {True, False}


TABLE = {"seed": 4, "runs": 3, "vary": [{"field": "avoidance.gain", "uniform": [0.5, 1.0]}],
         "jitter": {"position": 0.05}}


def test_study_from_a_model_object(tmp_path):
    """study(model, table) is the study load_study reads from the same table in a file."""
    p = tmp_path / "s.toml"
    p.write_text('[sweep]\nseed = 4\nruns = 3\njitter = { position = 0.05 }\n'
                 '[[sweep.vary]]\nfield = "avoidance.gain"\nuniform = [0.5, 1.0]\n')
    a, b = study(hf.load(FIG5), TABLE), load_study(FIG5, p)
    assert a.digest() == b.digest() and a.total == 3
    assert [a.run(i).params for i in range(3)] == [b.run(i).params for i in range(3)]
    assert study(hf.load(FIG5), p).digest() == b.digest()  # a study file's path works too
    # the default perturbation of a model changed in Python: hf.perturb of that model
    m = dataclasses.replace(hf.load(FIG5), name="changed")
    d = study(m, runs=2, seed=1)
    assert d.run(1).model == hf.perturb(m, run_seed(1, 1))
    with pytest.raises(hf.ModelError, match=r"sweep\.vary: field paths are paths of a model file.*built or changed"):
        study(m, TABLE)
    with pytest.raises(hf.ModelError, match=r"runs=N"):
        study(m)
    broken = dataclasses.replace(m, team=dataclasses.replace(m.team, radius=-1.0))
    with pytest.raises(hf.ModelError, match=r"team\.radius"):
        study(broken, runs=2)


def test_a_gain_two_formations_share_is_one_parameter(tmp_path):
    """field = [triangle gain, line gain], mode scale: each run writes one draw into both
    (each its file value 0.15 × the draw), one column named by `name`; the study reads back
    from its own TOML to the same digest."""
    p = tmp_path / "s.toml"
    p.write_text('[sweep]\nruns = 5\n[[sweep.vary]]\nfield = ["formations.triangle.gain", "formations.line.gain"]\n'
                 'name = "formation_gain"\nuniform = [0.8, 1.2]\nmode = "scale"\n')
    s = load_study(FIG5, p)
    assert s.columns == ("formation_gain",)
    for i in range(5):
        spec = s.run(i)
        tri, line = (f.gain for f in spec.model.formations)
        assert tri == line == spec.params["formation_gain"]
        assert 0.8 * 0.15 <= tri <= 1.2 * 0.15
    again = tmp_path / "again.toml"
    again.write_text(study_toml(s))
    assert load_study(FIG5, again).digest() == s.digest()
    bad = [
        ('field = ["formations.triangle.gain", "goal.position"]\nvalues = [0.1]', r"different shapes"),
        ('field = ["formations.triangle.gain"]\nvalues = [0.1]', r"two or more different field paths"),
        ('field = ["formations.triangle.gain", "formations.line.gian"]\nvalues = [0.1]', r"did you mean 'gain'"),
    ]
    for entry, pattern in bad:
        p.write_text(f"[sweep]\nruns = 1\n[[sweep.vary]]\n{entry}\n")
        with pytest.raises(hf.ModelError, match=pattern):
            load_study(FIG5, p)
    p.write_text('[sweep]\nruns = 1\n[[sweep.vary]]\nfield = ["formations.triangle.gain", "formations.line.gain"]\n'
                 'values = [0.1]\n[[sweep.vary]]\nfield = "formations.line.gain"\nvalues = [0.2]\n')
    with pytest.raises(hf.ModelError, match=r"sweep\.vary\[2\]\.field: formations\.line\.gain is varied twice"):
        load_study(FIG5, p)


def test_check_checks_the_sweep_table(tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text(FIG5.read_text() + '\n[sweep]\nruns = 4\n[[sweep.vary]]\nfield = "avoidance.gain"\n'
                    'uniform = [0.5, 1.0]\n')
    assert main(["check", str(good)]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(FIG5.read_text() + '\n[sweep]\nruns = 4\n[[sweep.vary]]\nfield = "avoidance.gian"\n'
                   'uniform = [0.5, 1.0]\n')
    capsys.readouterr()
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "sweep.vary[1].field" in err and "did you mean 'gain'" in err and str(bad) in err
    assert main(["check", str(FIG5)]) == 0
