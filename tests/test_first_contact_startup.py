"""Long work says what it is doing; short work starts fast.

What is imported is checked here (deterministic); how long it takes is measured by
``analysis/bench_cli.py`` against baselines of the same run, never by a timed test.
"""

from __future__ import annotations

import io
import subprocess
import sys
import time
from pathlib import Path

import pytest

import hybridform.cli._common as common
from hybridform import __version__
from hybridform.cli._program import main

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("casadi", "cvxpy", "clarabel", "matplotlib", "jinja2", "pyarrow", "dask", "distributed")

_PROBE = """
import sys
from hybridform.cli import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
heavy = sorted(m for m in sys.modules if m.split('.')[0] in {heavy!r} or m.startswith('scipy.optimize'))
print('HEAVY', heavy)
sys.exit(code)
"""


def _heavy_after(argv: list[str], env_cache: Path) -> str:
    import os

    env = dict(os.environ, HYBRIDFORM_CACHE=os.environ.get("HYBRIDFORM_CACHE", str(env_cache)))
    proc = subprocess.run([sys.executable, "-c", _PROBE.format(argv=argv, heavy=HEAVY)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1]


def test_version_and_check_import_nothing_heavy(tmp_path):
    assert _heavy_after(["--version"], tmp_path) == "HEAVY []"
    assert _heavy_after(["-V"], tmp_path) == "HEAVY []"
    for model in sorted((ROOT / "models").glob("*.toml")):
        if model.stat().st_size < 20_000:  # the 200- and 1000-robot files: same code, slower parse
            assert _heavy_after(["check", str(model)], tmp_path) == "HEAVY []", model.name


def test_simulate_imports_casadi_but_no_solver_and_no_plotting(tmp_path):
    line = _heavy_after(["simulate", "models/fig5_line_triangle.toml", "--t-final", "0.5", "--json",
                         str(tmp_path / "o.json")], tmp_path)
    heavy = eval(line.removeprefix("HEAVY "))
    assert not [m for m in heavy if not m.startswith("casadi")], heavy  # no cvxpy, matplotlib, scipy.optimize


def test_a_first_compile_is_announced_with_its_time(monkeypatch, tmp_path):
    from hybridform import simulation as engine  # the stage's public names, which the CLI uses

    calls = []
    monkeypatch.setattr(engine, "library_path", lambda model: tmp_path / "cache" / "hf_x.so")
    monkeypatch.setattr(engine, "compile_model", lambda model: calls.append(model.name) or time.sleep(0.05))
    import hybridform as hf

    model = hf.load(ROOT / "models" / "fig1_triangle.toml")
    out = io.StringIO()
    common.compile_announced(model, stream=out)
    lines = out.getvalue().splitlines()
    assert calls == ["fig1-triangle"]
    assert lines[0] == (f"compiling the simulator for 'fig1-triangle' (first run of this structure; cached in "
                        f"{tmp_path / 'cache'}) ...")
    assert lines[1].startswith("compiled in ") and lines[1].endswith(" s")
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "hf_x.so").write_bytes(b"")
    out = io.StringIO()
    common.compile_announced(model, stream=out)  # cached: silent, nothing compiled
    assert out.getvalue() == "" and calls == ["fig1-triangle"]


def test_a_slow_load_has_a_heartbeat(monkeypatch, capsys):
    def slow(path):
        time.sleep(0.35)
        return path

    monkeypatch.setattr(common, "load", slow)
    assert common.load_model("big.toml", heartbeat=0.1) == "big.toml"
    time.sleep(0.15)  # the heartbeat thread stopped with the load: no line after it
    lines = capsys.readouterr().err.splitlines()
    assert 2 <= len(lines) <= 4 and all(ln.startswith("reading and checking big.toml ... (") for ln in lines)


def test_a_long_certify_stage_has_a_heartbeat():
    out = io.StringIO()
    p = common.StageProgress(after=0.05, every=10.0, stream=out, heartbeat=0.1)
    p("solving the LMI")
    time.sleep(0.42)
    p.done()
    n = len(out.getvalue().splitlines())
    time.sleep(0.25)
    lines = out.getvalue().splitlines()
    assert len(lines) == n  # silent after done()
    assert lines[0].startswith("certify: solving the LMI, ")
    beats = [ln for ln in lines if "still running" in ln]
    assert 2 <= len(beats) <= 4, lines


def test_report_progress_names_its_stages(tmp_path, capsys, monkeypatch):
    import synthetic


    synthetic.stand_in_simulator(monkeypatch)
    assert main(["report", str(ROOT / "models" / "fig5_line_triangle.toml"), "--out", str(tmp_path / "r"),
                 "--no-png"]) == 0
    err = capsys.readouterr().err
    for stage in ("simulating fig5-line-triangle", "figure: costs", "events.json", "index.html", "done"):
        assert stage in err, err


def test_version_is_answered_before_numpy_loads():
    script = ("import sys\nfrom hybridform.cli import main\ncode = main(['-V'])\n"
              "print('NUMPY', 'numpy' in sys.modules)\nsys.exit(code)\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [f"hybridform {__version__}", "NUMPY False"], proc.stdout



_WARM_PROBE = """
import sys
from hybridform.cli import main
code = main({argv!r})
print('LOADED', sorted(m for m in sys.modules if m.split('.')[0] == 'casadi'
                       or m in ('subprocess', 'hybridform.simulation._campaign', 'hybridform.simulation._study')))
sys.exit(code)
"""


@pytest.mark.slow  # compiles into a fresh cache first
def test_a_warm_simulate_imports_no_casadi_and_runs_no_compiler(tmp_path):
    # the first run compiles (CasADi, gcc through subprocess); the second
    # finds the library from the structure alone, with the compiler's and CasADi's versions
    # remembered in the cache directory: none of them is loaded, nor the sweep machinery
    import os

    argv = ["simulate", "models/fig5_line_triangle.toml", "--t-final", "0.5", "--json", str(tmp_path / "o.json")]
    env = dict(os.environ, HYBRIDFORM_CACHE=str(tmp_path / "cache"))
    lines = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", _WARM_PROBE.format(argv=argv)], cwd=ROOT, capture_output=True,
                              text=True, timeout=600, env=env)
        assert proc.returncode == 0, proc.stderr
        lines.append(proc.stdout.strip().splitlines()[-1])
    assert "'casadi'" in lines[0] and "'subprocess'" in lines[0], lines[0]  # the cold run built the library
    assert lines[1] == "LOADED []", lines[1]
