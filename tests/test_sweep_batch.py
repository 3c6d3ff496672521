"""Sweeps on the engine's batch entry point: the outcome columns the batch reduces in C
(``hf_batch_geo``) equal, bit for bit, those the per-run path computes with numpy from the rows
``hf.simulate`` stores (the reference: ``_ensemble.outcome`` over the stored trajectory); the
batch makes its reductions over the same output rows with the same arithmetic, so equality is
exact, not within a tolerance. Chunks, not single runs, go to executors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

import hybridform as hf
from hybridform.model.spec import GoalTarget, Scope
from hybridform.simulation import _batch
from hybridform.simulation import _campaign as campaign
from hybridform.simulation import _ensemble as ensemble
from hybridform.simulation._study_reader import load_study

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
FIG5 = MODELS / "fig5_line_triangle.toml"
DEC = MODELS / "fig5_decentralised.toml"
GAINS = ROOT / "reports" / "sweep" / "fig5_gains.toml"


def _same(a, b) -> bool:
    """Equal, NaN equal to NaN (a column with nothing to measure), lists element by element."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def _assert_rows_equal(got: list[dict], want: list[dict], skip=("wall_seconds",)) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert set(g) == set(w)
        for k in w:
            if k not in skip:
                assert _same(g[k], w[k]), (k, g[k], w[k], w.get("run_id"))


def _slots(m):
    return dataclasses.replace(m, goal=dataclasses.replace(m.goal, target=GoalTarget.SLOTS))


def _wide_window(m):
    """A chatter window of 100 s (and a count the runs never reach): every second switch is
    "rapid", so the chattering column is True on runs that switch twice, False on others."""
    return dataclasses.replace(m, switching=dataclasses.replace(m.switching, chatter_window=100.0, chatter_count=60))


@pytest.mark.parametrize("name, edit, switches", [
    ("fig5_line_triangle.toml", None, True),      # unicycles, centroid goal, 5 obstacles, sampled sonar
    ("fig5_decentralised.toml", None, True),      # robot scope: majority initial mode, per-robot switches
    ("fig5_line_triangle_each.toml", None, True),  # goal target "each"
    ("fig5_line_triangle.toml", _slots, True),    # goal target "slots" (team scope: slot offsets by row mode)
    ("chain3_limited_range.toml", None, False),   # single integrators, sampled sensing range, no obstacles
    ("fig5_line_triangle.toml", _wide_window, True),  # the chattering column from the switch arrays
    ("fig1_triangle.toml", None, None),           # single integrators, no goal, no obstacles
    ("wedge7_column.toml", None, None),           # 7 unicycles under robot scope
    ("fig5_decentralised.toml", _wide_window, True),  # robot scope: chattering judged per robot (its own switches)
])
def test_batch_outcomes_equal_the_per_run_columns(name, edit, switches):
    """For perturbed models of each kind, every outcome column from the batch equals the per-run
    column (simulate + numpy over the stored rows), bit for bit; all are summarised by the
    batch (no per-run fallback hides a difference)."""
    base = hf.load(MODELS / name)
    base = edit(base) if edit else base
    models = [hf.perturb(base, s, hf.Perturbation()) for s in range(5)]
    got = _batch.batch_outcomes(models)
    want = [ensemble.outcome(m, hf.simulate(m)) for m in models]
    assert all(r is not None for r in got)
    keys = [n for n, _ in ensemble.OUTCOME_COLUMNS]
    _assert_rows_equal([{k: r[k] for k in keys} for r in got], want)
    if switches is not None:  # the runs of these models switch (or not): the switch columns are exercised
        assert any(r["n_switches"] for r in want) == switches


def test_runs_beyond_the_kept_switches_take_the_per_run_path(monkeypatch):
    """A run that switched more often than the batch keeps switches is run again per run: with
    one switch kept, the runs that switch twice are deferred (None) and hf.sweep's rows still
    equal the per-run rows."""
    monkeypatch.setattr(_batch, "OUTCOME_SWITCHES", 1)
    m = hf.load(FIG5)
    models = [hf.perturb(m, s, hf.Perturbation()) for s in range(4)]
    per_run = [ensemble.outcome(x, hf.simulate(x)) for x in models]
    got = _batch.batch_outcomes(models)
    assert [g is None for g in got] == [r["n_switches"] > 1 for r in per_run]
    assert any(g is None for g in got)
    _assert_rows_equal([s.row for s in hf.sweep(m, range(4))], per_run)


def test_robot_scope_slots_takes_the_per_run_path():
    """Robot scope with goal target "slots" needs the team's majority mode at every row: the
    batch does not summarise it (None) and the sweep's summaries still equal the per-run ones."""
    m = _slots(hf.load(DEC))
    assert m.switching.scope is Scope.ROBOT and _batch.per_run_needed(m)
    assert _batch.batch_outcomes([m]) == [None]
    a = hf.sweep(m, [1, 2], t_final=5.0)
    b = hf.sweep(m, [1, 2], t_final=5.0, batch=False)
    _assert_rows_equal([s.row for s in a], [s.row for s in b])


@pytest.mark.parametrize("model", [FIG5, DEC])
def test_hf_sweep_batch_equals_per_run(model):
    """hf.sweep on the batch path (chunks of 3) gives the per-run path's summaries: every field
    but wall_seconds / compile_seconds, and every outcome column."""
    m = hf.load(model)
    a = hf.sweep(m, range(7), chunk_size=3)
    b = hf.sweep(m, range(7), batch=False)
    for x, y in zip(a, b, strict=True):
        for f in ("seed", "initial_mode", "termination", "t_end", "switch_times", "switches", "min_clearance",
                  "structure_key", "build", "error"):
            assert _same(getattr(x, f), getattr(y, f)), (f, getattr(x, f), getattr(y, f))
    _assert_rows_equal([s.row for s in a], [s.row for s in b])


def test_study_rows_batch_equal_per_run():
    """The committed gain study (formation gain × avoidance gain grid, jittered starts):
    a chunk of its runs spread over the grid, batch rows equal per-run rows in every column
    of the dataset but wall_seconds."""
    s = load_study(FIG5, GAINS)
    lo, hi = 100, 118  # 18 consecutive runs: 18 different cells of the 36-cell grid
    got = campaign.run_rows(s, lo, hi, None, "key", "sha", True)
    want = campaign.run_rows(s, lo, hi, None, "key", "sha", False)
    _assert_rows_equal(got, want)
    assert len({r["cell"] for r in got}) == hi - lo


def test_executor_gets_chunks_not_runs():
    """With an executor hf.sweep maps one task per chunk (ceil(n / chunk_size) of them), and the
    summaries are those of this process."""
    from concurrent.futures import ThreadPoolExecutor

    class Counting(ThreadPoolExecutor):
        tasks = 0

        def map(self, fn, *its, **kw):
            items = list(its[0])
            Counting.tasks += len(items)
            return super().map(fn, items, **kw)

    m = hf.load(FIG5)
    with Counting(2) as ex:
        there = hf.sweep(m, range(10), t_final=6.0, executor=ex, chunk_size=4)
    assert Counting.tasks == 3
    here = hf.sweep(m, range(10), t_final=6.0)
    _assert_rows_equal([s.row for s in there], [s.row for s in here])


def test_the_committed_dataset_replays_on_the_batch():
    """The committed gain study's dataset (written by the per-run path before the batch existed)
    is what the batch computes now for a chunk of its runs: every column but wall_seconds, the
    library key and the version (the library was rebuilt for the batch's new columns)."""
    from hybridform.simulation._study_reader import load_study as load

    out = ROOT / "reports" / "sweep" / "fig5_gains"
    rows = campaign.read_results(out).to_pylist()
    s = load(FIG5, GAINS)
    got = campaign.run_rows(s, 300, 310, None, "", rows[0]["model_sha256"], True)
    for g in got:
        w = {k: (float("nan") if v is None else v) for k, v in rows[g["run_id"]].items()}
        _assert_rows_equal([g], [w], skip=("wall_seconds", "library_key", "hybridform_version"))
