"""Exit codes scripts can trust.

``simulate`` exits 0 only when the run ended as the model intends (goal, final time, at
rest); collision 4, chattering 5, integration failure 6, step or event limit 7. The
termination has one machine name everywhere: :attr:`Termination.key` in the JSON, in the
sweep summaries and in the CLI. A Ctrl-C at any moment, imports included, prints one line
and exits 130.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import synthetic

import hybridform as hf
from hybridform.cli import _simulate_verb
from hybridform.cli._common import TERMINATION_EXIT, ExitCode
from hybridform.cli._program import main
from hybridform.simulation import Termination

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

# two robots asked to stand 0.1 m apart with 0.1 m bodies: they must collide
TOO_CLOSE = """
name = "too-close"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.1
initial = [[0.0, 0.0], [1.0, 0.0]]
[formations.pair]
distances = [[1, 2, 0.1]]
gain = 1.0
[simulation]
t_final = 5.0
"""


def test_exit_code_table_is_documented_and_distinct():
    assert ExitCode.COLLISION == 4 and ExitCode.CHATTERING == 5
    assert ExitCode.INTEGRATION_FAILURE == 6 and ExitCode.STEP_LIMIT == 7
    assert len({int(c) for c in ExitCode}) == len(ExitCode)
    # every termination is mapped or intended; the intended ones are exactly these three
    intended = {t.key for t in Termination} - set(TERMINATION_EXIT)
    assert intended == {"goal_reached", "final_time", "converged"}
    help_text = subprocess.run([sys.executable, "-m", "hybridform", "simulate", "--help"], capture_output=True,
                               text=True, timeout=60, cwd=ROOT).stdout
    for key, code in TERMINATION_EXIT.items():
        assert f"{int(code)} {key}" in " ".join(help_text.split()), help_text


def test_a_real_collision_exits_4(tmp_path, capsys):
    model = tmp_path / "close.toml"
    model.write_text(TOO_CLOSE, encoding="utf-8")
    code = main(["simulate", str(model)])
    out, err = capsys.readouterr()
    assert code == ExitCode.COLLISION, (out, err)
    assert "collision" in out and "exit 4" in err


def test_a_real_step_limit_exits_7(tmp_path, capsys):
    model = tmp_path / "limit.toml"
    model.write_text(TOO_CLOSE.replace("t_final = 5.0", "t_final = 5.0\nmax_steps = 3")
                     .replace("0.1]]", "2.0]]"), encoding="utf-8")
    code = main(["simulate", str(model)])
    out, err = capsys.readouterr()
    assert code == ExitCode.STEP_LIMIT, (out, err)


@pytest.mark.parametrize("termination", list(Termination), ids=lambda t: t.key)
def test_every_termination_maps_to_its_code(monkeypatch, capsys, termination):
    def fake(model, *, t_final=None, progress=None):
        traj = synthetic.run(model, t_final=1.0)[1]
        return dataclasses.replace(traj, termination=termination)

    monkeypatch.setattr(_simulate_verb, "simulate", fake)
    code = main(["simulate", str(FIG5)])
    capsys.readouterr()
    assert code == TERMINATION_EXIT.get(termination.key, ExitCode.OK)


def test_one_termination_string_everywhere(tmp_path):
    model = hf.load(FIG5)
    summary = hf.run_sample(model, None, None, t_final=0.5)
    traj = hf.simulate(model, t_final=0.5)
    assert summary.termination == traj.termination.key == "final_time"
    import json

    assert json.loads(traj.to_json(samples=False))["termination"] == "final_time"


_INTERRUPT_AT_IMPORT = """
import sys
class Interrupt:
    def find_spec(self, name, path=None, target=None):
        if name == {module!r}:
            raise KeyboardInterrupt
        return None
sys.meta_path.insert(0, Interrupt())
"""


@pytest.mark.parametrize("module", ["numpy", "hybridform.model", "casadi"])
def test_ctrl_c_during_imports_is_one_line_and_130(tmp_path, module):
    """A KeyboardInterrupt raised when Python imports ``module`` (injected by an import hook
    in sitecustomize, which Python runs before the program): no traceback, exit 130."""
    (tmp_path / "sitecustomize.py").write_text(_INTERRUPT_AT_IMPORT.format(module=module), encoding="utf-8")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(ROOT)])
    env.pop("HYBRIDFORM_DEBUG", None)
    env.setdefault("HYBRIDFORM_CACHE", str(tmp_path / "cache"))
    verb = ["check", str(FIG5)] if module != "casadi" else ["simulate", str(FIG5), "--t-final", "0.1"]
    proc = subprocess.run([sys.executable, "-m", "hybridform", *verb], capture_output=True, text=True,
                          timeout=120, env=env, cwd=tmp_path)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == "error: interrupted", proc.stderr
