"""``hybridform report``: a slow stage says it is still running (stderr, not with --quiet).

The heartbeat interval is shortened to 0.05 s and one stage is made slow (0.4 s) by
wrapping the writer's progress callback; the simulator is the synthetic run.
"""

from __future__ import annotations

import io
import re
import time
from pathlib import Path

import pytest
import synthetic

import hybridform.cli._common as common
import hybridform.cli._progress as progress_module
import hybridform.cli._report_verb as report_verb
from hybridform.cli._program import main

MODEL = Path(__file__).resolve().parent.parent / "models" / "fig5_line_triangle.toml"
BEAT = 0.05  # s: the shortened heartbeat
SLOW = 0.4  # s: how long the slow stage runs (8 heartbeats; at least 2 lines even on a loaded machine)


@pytest.fixture
def slow_stage(monkeypatch):
    """The synthetic simulator, a 0.05 s heartbeat, and a writer whose first stage takes 0.4 s."""
    synthetic.stand_in_simulator(monkeypatch, lambda model, *, t_final=None, progress=None:
                                 synthetic.run(model, t_final=t_final or 4.0)[1])
    monkeypatch.setattr(progress_module, "REPORT_HEARTBEAT_S", BEAT)
    real = report_verb.write_report
    slowed = []

    def write_report(*args, progress=None, **kw):
        def wrapped(fraction, message):
            if progress is not None:
                progress(fraction, message)
            if not slowed:  # the first stage is the slow one
                slowed.append(message)
                time.sleep(SLOW)

        return real(*args, progress=wrapped, **kw)

    monkeypatch.setattr(report_verb, "write_report", write_report)
    return slowed


def test_a_slow_stage_prints_a_heartbeat(slow_stage, tmp_path, capsys):
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "rep"), "--t-final", "3", "--no-png"])
    err = capsys.readouterr().err
    assert rc == 0, err
    stage = slow_stage[0]
    beats = [ln for ln in err.splitlines() if ln.endswith("s elapsed") and f"{stage} still running" in ln]
    # 0.4 s of a 0.05 s heartbeat: at least 2 lines (8 on an idle machine); each names the stage
    assert len(beats) >= 2, err
    assert all(re.match(r"^\[\s*\d+%\] .+ still running, \d+ s elapsed$", ln) for ln in beats), beats
    # the first beat follows the slow stage's own line (nothing else prints while it runs)
    lines = err.splitlines()
    assert re.match(rf"^\[\s*\d+%\] {re.escape(stage)}$", lines[lines.index(beats[0]) - 1]), err
    assert "[100%] done" in err


def test_quiet_report_has_no_heartbeat(slow_stage, tmp_path, capsys):
    rc = main(["report", str(MODEL), "--out", str(tmp_path / "rep"), "--t-final", "3", "--no-png", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert slow_stage  # the slow stage did run
    assert "still running" not in err and "%]" not in err


def test_stage_printer_stops_on_done():
    out = io.StringIO()
    printer = common.StagePrinter(stream=out, heartbeat=BEAT)
    printer(0.25, "figure x")
    time.sleep(3 * BEAT)
    printer.done()
    text = out.getvalue()
    assert text.startswith("[ 25%] figure x\n") and "[ 25%] figure x still running" in text
    time.sleep(3 * BEAT)
    assert out.getvalue() == text  # nothing after done()
    printer(0.5, "late")  # a call after done() prints nothing either
    assert out.getvalue() == text
    assert not printer.thread.is_alive()


def test_fast_stages_print_no_heartbeat():
    out = io.StringIO()
    printer = common.StagePrinter(stream=out, heartbeat=10.0)
    for k in range(4):
        printer(k / 4, f"stage {k}")
    printer.done()
    assert "still running" not in out.getvalue() and out.getvalue().count("\n") == 4
