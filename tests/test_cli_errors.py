"""Exit codes of the CLI: an unexpected exception is a bug (exit 3, one line), never a verdict.

Exit 1 means "not certified" and 2 "invalid input"; an internal error must not be
mistaken for either. The internal errors here are injected by monkeypatching the function
a verb calls, so the tests do not depend on any particular bug existing.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import synthetic

from hybridform.cli._program import ExitCode, main
from hybridform.errors import CertificationError

ROOT = Path(__file__).resolve().parents[1]
CHAIN = str(ROOT / "models" / "chain3_limited_range.toml")


def _boom(exc: BaseException):
    def fail(*_args, **_kwargs):
        raise exc

    return fail


def _assert_one_line_bug(err: str, kind: str, message: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    line = lines[0]
    assert kind in line and message in line and "this is a bug" in line and "HYBRIDFORM_DEBUG=1" in line


def test_exit_codes_are_one_enum():
    assert [int(c) for c in ExitCode] == [0, 1, 2, 3, 4, 5, 6, 7, 8, 130, 141]
    assert ExitCode.NOT_CERTIFIED == 1 and ExitCode.INVALID_INPUT == 2 and ExitCode.INTERNAL_ERROR == 3


@pytest.mark.parametrize(("verb", "module", "attr", "exc"), [
    (["check", CHAIN], "hybridform.cli._program", "summarise", RuntimeError("boom in summarise\nsecond line")),
    (["certify", CHAIN, "--level", "band"], "hybridform.cli._certify_verb", "certify", ZeroDivisionError("float division by zero")),
    (["simulate", CHAIN], "hybridform.cli._simulate_verb", "simulate", RuntimeError("boom in simulate")),
], ids=["check", "certify", "simulate"])
def test_internal_error_exits_3_with_one_line(capsys, monkeypatch, verb, module, attr, exc):
    monkeypatch.delenv("HYBRIDFORM_DEBUG", raising=False)
    monkeypatch.setattr(importlib.import_module(module), attr, _boom(exc))
    code = main(verb)
    out, err = capsys.readouterr()
    assert code == ExitCode.INTERNAL_ERROR
    _assert_one_line_bug(err, type(exc).__name__, str(exc).splitlines()[0])


def test_internal_error_in_report_exits_3(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HYBRIDFORM_DEBUG", raising=False)
    synthetic.stand_in_simulator(monkeypatch, _boom(ZeroDivisionError("division by zero")))
    code = main(["report", CHAIN, "--out", str(tmp_path / "rep"), "--quiet"])
    _, err = capsys.readouterr()
    assert code == ExitCode.INTERNAL_ERROR
    _assert_one_line_bug(err, "ZeroDivisionError", "division by zero")
    assert not (tmp_path / "rep" / "index.html").exists()


def test_debug_variable_reraises(monkeypatch):
    monkeypatch.setenv("HYBRIDFORM_DEBUG", "1")
    monkeypatch.setattr(importlib.import_module("hybridform.cli._program"), "summarise", _boom(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        main(["check", CHAIN])


def test_keyboard_interrupt_exits_130(capsys, monkeypatch):
    monkeypatch.delenv("HYBRIDFORM_DEBUG", raising=False)
    monkeypatch.setattr(importlib.import_module("hybridform.cli._program"), "summarise", _boom(KeyboardInterrupt()))
    code = main(["check", CHAIN])
    _, err = capsys.readouterr()
    assert code == ExitCode.INTERRUPTED == 130
    assert err.strip() == "error: interrupted"


def test_invalid_input_still_exits_2(capsys, monkeypatch):
    monkeypatch.setattr(importlib.import_module("hybridform.cli._certify_verb"), "certify",
                        _boom(CertificationError("certify: something the user can fix")))
    assert main(["certify", CHAIN, "--level", "band"]) == ExitCode.INVALID_INPUT
    assert "something the user can fix" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # argparse usage errors exit through SystemExit
        main(["certify", CHAIN, "--level", "nonsense"])
    assert info.value.code == ExitCode.INVALID_INPUT


def _env(tmp_path) -> dict:
    env = dict(os.environ)
    env.pop("HYBRIDFORM_DEBUG", None)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.setdefault("HYBRIDFORM_CACHE", str(tmp_path / "cache"))
    return env


def test_internal_error_in_a_real_process_exits_3(tmp_path):
    script = ("import sys, hybridform.cli._program as c\n"
              "def fail(*a, **k): raise RuntimeError('injected')\n"
              "c.summarise = fail\n"
              "from hybridform.cli import main\n"
              f"sys.exit(main(['check', {CHAIN!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=_env(tmp_path),
                          timeout=120)
    assert proc.returncode == 3, proc.stderr
    _assert_one_line_bug(proc.stderr, "RuntimeError", "injected")


def test_certify_with_a_dashed_formation_name_is_a_verdict_not_a_crash(tmp_path):
    text = Path(CHAIN).read_text(encoding="utf-8").replace("[formations.chain]", "[formations.line-1]")
    model = tmp_path / "line1.toml"
    model.write_text(text, encoding="utf-8")
    out = tmp_path / "cert.json"
    proc = subprocess.run([sys.executable, "-m", "hybridform", "certify", str(model), "--level", "band",
                           "--json", str(out)], capture_output=True, text=True, env=_env(tmp_path), timeout=300)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode in (0, 1), proc.stderr
    assert "formation 'line-1'" in proc.stdout
    assert json.loads(out.read_text(encoding="utf-8"))["formation"] == "line-1"


def test_a_closed_output_pipe_is_not_a_bug(tmp_path):
    # `hybridform check MODEL | head -1`: the reader goes away; exit 141 (as for SIGPIPE),
    # no "internal error" line. Reference: a real pipe whose read end is closed at once.
    proc = subprocess.Popen([sys.executable, "-m", "hybridform", "check", CHAIN], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=_env(tmp_path))
    proc.stdout.close()
    with proc.stderr:
        err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert code in (ExitCode.BROKEN_PIPE, ExitCode.OK), err  # OK if everything fit in the pipe before it closed
    assert "internal error" not in err and "Traceback" not in err
