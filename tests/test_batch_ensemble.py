"""Ensembles on the batch entry point: one model from many starts (``initial_states``),
models that share their numbers, and the compiled batch's fast paths, each against the
general path it shortcuts.

Reference everywhere: :func:`hybridform.simulate` of the same model and start (the batch
runs the same loop with the same arithmetic, so terminations, end times, switch times and
step counts are equal bitwise), or a batch of one run (a fresh context per run).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import hybridform as hf
from hybridform.simulation._batch import simulate_batch

SWITCH = "models/line_to_triangle.toml"


def _starts(model: hf.Model, runs: int, seed: int) -> np.ndarray:
    x0 = np.asarray(model.team.initial, dtype=float)
    return x0[None] + 0.1 * np.random.default_rng(seed).standard_normal((runs, *x0.shape))


def _with_start(model: hf.Model, y) -> hf.Model:
    return replace(model, team=replace(model.team, initial=tuple(map(tuple, y))))


def _assert_run_is_simulate(got, i: int, model: hf.Model) -> None:
    tr = hf.simulate(model)
    assert got.termination[i] is tr.termination
    assert got.t_end[i] == tr.t[-1]
    assert got.steps[i] == tr.stats.steps and got.rhs_evaluations[i] == tr.stats.rhs_evaluations
    assert got.switches[i] == len(tr.events)
    np.testing.assert_array_equal(got.switch_times[i, :len(tr.events)], [e.t for e in tr.events])
    assert list(got.targets[i, :len(tr.events)]) == [e.target_index for e in tr.events]


def test_one_model_from_many_starts_is_the_runs_of_simulate():
    """simulate_batch([model], initial_states=Y) is, run by run, hf.simulate of the model
    started at Y[i] (bitwise), and the batch of the K built models. Premise: every run of
    the one-switch model switches once (line -> triangle), so switch times are compared."""
    base = hf.load(SWITCH)
    Y = _starts(base, 5, seed=3)
    got = simulate_batch([base], initial_states=Y)
    built = [_with_start(base, y) for y in Y]
    listed = simulate_batch(built)
    assert list(got.switches) == [1] * 5
    np.testing.assert_array_equal(got.switch_times, listed.switch_times)
    np.testing.assert_array_equal(got.steps, listed.steps)
    for i, m in enumerate(built):
        _assert_run_is_simulate(got, i, m)


def test_models_that_share_numbers_reuse_them_and_others_do_not():
    """A list whose models differ only in their starts reuses the first's run-time data;
    a model with other numbers in the middle of it (a formation gain doubled) gets its own:
    every run equals hf.simulate of its own model (with the previous model's data reused
    for the changed one its steps and switch time would differ)."""
    base = hf.load(SWITCH)
    Y = _starts(base, 4, seed=5)
    models = [_with_start(base, y) for y in Y]
    f = models[2].formations
    models[2] = replace(models[2], formations=(replace(f[0], gain=2 * f[0].gain), *f[1:]))
    got = simulate_batch(models)
    for i, m in enumerate(models):
        _assert_run_is_simulate(got, i, m)
    alone = simulate_batch([_with_start(base, Y[2])])
    assert got.switch_times[2, 0] != alone.switch_times[0, 0]  # the changed gain mattered


@pytest.mark.parametrize("shape, match", [((4, 3, 3), r"shape \(4, 3, 3\); give \(runs, 3, 2\)"),
                                          ((4, 6), r"shape \(4, 6\); give \(runs, 3, 2\)")])
def test_initial_states_of_the_wrong_shape_are_refused(shape, match):
    with pytest.raises(hf.SimulationError, match=match):
        simulate_batch([hf.load(SWITCH)], initial_states=np.zeros(shape))


def test_non_finite_initial_states_and_a_count_mismatch_are_refused():
    base = hf.load(SWITCH)
    Y = _starts(base, 3, seed=1)
    Y[1, 2, 0] = np.nan
    with pytest.raises(hf.SimulationError, match=r"initial_states\[1\]\[2\]\[0\] = nan is not finite"):
        simulate_batch([base], initial_states=Y)
    with pytest.raises(hf.SimulationError, match="2 models for 3 initial states"):
        simulate_batch([base, base], initial_states=_starts(base, 3, seed=1))


# --- the compiled fast paths against the general path --------------------------------------

ONE_FORMATION = ["models/fig1_triangle.toml", "models/fig1_triangle_unicycle.toml", "models/fig3_wall.toml",
                 "models/chain3_limited_range.toml"]


def _runs(paths, seed: int):
    """For each model: a batch from 4 jittered starts and hf.simulate of the first of them
    (rows, events, counters), on the library the environment selects now."""
    out = []
    for path in paths:
        m = hf.load(path)
        x0 = np.asarray(m.team.initial, dtype=float)
        Y = np.repeat(x0[None], 4, axis=0)
        Y[:, :, :2] += 0.05 * np.random.default_rng(seed).standard_normal((4, m.team.robots, 2))
        b = simulate_batch([m], initial_states=Y)
        tr = hf.simulate(_with_start(m, Y[0]))
        out.append((b, tr))
    return out


def _assert_same_runs(fast, general) -> None:
    for (bf, tf), (bg, tg) in zip(fast, general, strict=True):
        for name in ("t_end", "switches", "switch_times", "sources", "targets", "steps", "rejected_steps",
                     "rhs_evaluations"):
            np.testing.assert_array_equal(getattr(bf, name), getattr(bg, name), err_msg=name)
        assert bf.termination == bg.termination and bf.fail_kind == bg.fail_kind
        np.testing.assert_array_equal(tf.t, tg.t)
        np.testing.assert_array_equal(tf.states, tg.states)
        assert tf.events == tg.events and tf.termination is tg.termination
        for name in ("steps", "rejected_steps", "rhs_evaluations", "switches", "samples", "root_iterations",
                     "event_evaluations", "neighbour_rebuilds"):
            assert getattr(tf.stats, name) == getattr(tg.stats, name), name


@pytest.mark.slow  # compiles the general-path libraries (-DHF_NO_FAST_PATHS)
def test_fast_paths_give_the_general_paths_results_bit_for_bit(monkeypatch):
    """The library's fast paths — one formation in team scope: no costs and no cost rates
    in the event search; one context for consecutive batch runs with equal run-time data —
    against the same library compiled with -DHF_NO_FAST_PATHS (a context per run, every
    cost and rate evaluated, the guards evaluated with every finite-difference rate of the
    clearances and the goal): every batch summary, row, event and counter is equal
    bitwise, on one-formation models (single integrators, unicycles, a wall with sonar
    and a goal, limited sensing), on the two-formation switch model and on Fig. 5 (sonar,
    obstacles, goal, switches). Premise: the fast path was taken (fewer cost-rate
    evaluations with one formation)."""
    paths = [*ONE_FORMATION, SWITCH, "models/fig5_line_triangle.toml"]
    fast = _runs(paths, seed=11)
    monkeypatch.setenv("HF_EXTRA_CFLAGS", "-DHF_NO_FAST_PATHS")
    general = _runs(paths, seed=11)
    _assert_same_runs(fast, general)
    for path, (_, tf), (_, tg) in zip(paths, fast, general, strict=True):
        if path in ONE_FORMATION:
            assert tf.stats.rate_evaluations < tg.stats.rate_evaluations, path
        else:
            assert tf.stats.rate_evaluations == tg.stats.rate_evaluations, path
    assert any(b.switches.sum() for b, _ in fast)  # switch times are really compared (the switch model)
