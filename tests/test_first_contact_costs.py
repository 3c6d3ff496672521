"""The report's costs figure shows why a switch happened: the guard ``G_to − G_from`` each
switch crossed, on a linear axis around it (not V and G again on a 13-decade log axis).

References: the costs the simulator stored at each event (``Event.costs``), and the sign
change the argmin rule implies (``G_to > G_from`` before the switch, ``<`` after).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import synthetic

import hybridform as hf
from hybridform.reporting import _plots as plots

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fig5():
    model = hf.load(ROOT / "models" / "fig5_line_triangle.toml")
    return model, hf.simulate(model)


def test_guard_series_crosses_zero_at_each_switch(fig5):
    model, traj = fig5
    assert len(traj.events) >= 2
    g = np.asarray(traj.costs)
    for k, ev in enumerate(traj.events):
        t, h = plots.guard_series(traj, k)
        lo, hi = plots.guard_window(traj, k)
        assert t[0] >= lo and t[-1] <= hi and lo < ev.t < hi and hi - lo <= 2.0 + 1e-12
        src, dst = ev.source_index, ev.target_index
        on = (traj.t >= lo) & (traj.t <= hi)
        np.testing.assert_array_equal(h, g[on, dst] - g[on, src])  # read from the stored costs
        assert np.all(h[t < ev.t] > 0) and np.all(h[t > ev.t] < 0)  # argmin rule, no hysteresis
        # at the event: the stored costs tie; the switch is located to ~1e-12 s and the guard
        # moves at |guard_rate| ~ 3 /s, so the tie holds to far better than 1e-9
        assert abs(ev.costs[dst] - ev.costs[src]) < 1e-9


def test_cost_plot_has_a_linear_guard_panel_per_switch(fig5):
    model, traj = fig5
    fig = plots.cost_plot(model, traj)
    axes = fig.get_axes()
    assert len(axes) == 1 + min(len(traj.events), plots.GUARD_PANELS)
    assert axes[0].get_yscale() == "log"
    for k, ax in enumerate(axes[1:]):
        ev = traj.events[k]
        assert ax.get_yscale() == "linear"
        assert ax.get_title() == f"{k + 1}: {ev.source} → {ev.target}"
        ylo, yhi = ax.get_ylim()
        assert ylo < 0 < yhi  # the crossing is in view
        (line,) = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]
        np.testing.assert_array_equal(line.get_ydata(), plots.guard_series(traj, k)[1])
    plots.render(fig, "svg")


def test_cost_plot_without_switches_says_so():
    model, traj = synthetic.run(t_final=1.0)
    no_events = __import__("dataclasses").replace(traj, events=())
    fig = plots.cost_plot(model, no_events)
    texts = [t.get_text() for ax in fig.get_axes() for t in ax.texts]
    assert any("no switch" in t for t in texts)


def test_many_switches_show_the_first_panels_only():
    import dataclasses

    model, traj = synthetic.run(t_final=10.0)
    ev = traj.events[0]
    many = dataclasses.replace(traj, events=tuple(dataclasses.replace(ev, t=1.0 + 1.3 * k) for k in range(7)))
    fig = plots.cost_plot(model, many)
    assert len(many.events) > plots.GUARD_PANELS and len(fig.get_axes()) == 1 + plots.GUARD_PANELS
    assert [ax.get_title() for ax in fig.get_axes()[1:]][-1].startswith(f"{plots.GUARD_PANELS}: ")
