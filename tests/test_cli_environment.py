"""Outputs are never lost, and problems of the environment are not bugs.

* A verb that writes a file writes it before it prints its summary, so a reader that goes
  away early (``| head -1``) never costs the file; the verb then exits 141 quietly.
  Reference: a real pipe whose read end is closed before the process starts writing (the
  worst case of ``| head``: every write to it fails with EPIPE).
* A full disk, a failing standard output (``/dev/full``, which fails every write with
  ENOSPC), a cache that cannot take a library, a model "file" that is a device, and a file
  nested too deeply to parse are each exit 2 with one line naming the cause — never exit 3
  "internal error … a bug in hybridform".
* An option that would be accepted and do nothing is refused (exit 2, with the fix) before
  any work.
"""

from __future__ import annotations

import errno
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import hybridform.cli._output as output
from hybridform import simulation
from hybridform.cli._program import ExitCode, main

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = str(ROOT / "models" / "fig1_triangle.toml")
CHAIN = str(ROOT / "models" / "chain3_limited_range.toml")
FIG5 = str(ROOT / "models" / "fig5_line_triangle.toml")


def _env(tmp_path=None) -> dict:
    env = dict(os.environ)
    env.pop("HYBRIDFORM_DEBUG", None)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    return env


def _closed_reader(args: list[str], *, stderr_too: bool = False) -> tuple[int, str]:
    """Run ``hybridform ARGS`` with stdout (and with ``stderr_too`` also stderr, as ``2>&1``)
    into a pipe whose read end is closed at once; return the exit code and stderr."""
    proc = subprocess.Popen([sys.executable, "-m", "hybridform", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT if stderr_too else subprocess.PIPE, env=_env(), cwd=ROOT)
    proc.stdout.close()
    err = ""
    if not stderr_too:
        with proc.stderr:
            err = proc.stderr.read().decode()
    return proc.wait(timeout=600), err


# Progress lines go to stderr once a stage has run for a while (2 s for certify), which a
# loaded machine reaches; they are not errors. Anything else on stderr is.
_PROGRESS = re.compile(r"^((certify|simulating): .*, [0-9.]+ s elapsed|compiling the simulator for .* \.\.\.|"
                       r"compiled in [0-9.]+ s.*)$")


def _quiet(err: str) -> bool:
    return all(_PROGRESS.match(line) for line in err.splitlines())


def test_simulate_json_survives_a_closed_stdout(tmp_path):
    out = tmp_path / "run.json"
    code, err = _closed_reader(["simulate", FIG5, "--json", str(out)])
    assert code == ExitCode.BROKEN_PIPE, err
    assert _quiet(err), err  # quietly: no error line, no traceback (progress lines allowed)
    data = json.loads(out.read_text(encoding="utf-8"))
    assert data["termination"] and data["events"]  # the whole trajectory, events included


def test_certify_json_survives_a_closed_stdout(tmp_path):
    out = tmp_path / "cert.json"
    code, err = _closed_reader(["certify", CHAIN, "--level", "band", "--json", str(out)])
    assert code == ExitCode.BROKEN_PIPE, err
    assert _quiet(err), err
    cert = json.loads(out.read_text(encoding="utf-8"))
    assert cert["formation"] == "chain" and cert["level"] == "band" and cert["certified"] is True


def test_report_survives_closed_stdout_and_stderr(tmp_path):
    out = tmp_path / "rep"
    code, _ = _closed_reader(["report", TRIANGLE, "--out", str(out), "--no-png", "--t-final", "2"], stderr_too=True)
    assert code == ExitCode.BROKEN_PIPE
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    assert {"index.html", "report.md", "events.json"} <= set(manifest["files"])


@pytest.mark.parametrize("args", [["check", TRIANGLE], ["simulate", TRIANGLE, "--json", "-"]],
                         ids=["check", "simulate-json-stdout"])
def test_a_full_standard_output_is_an_environment_error(args):
    with open("/dev/full", "wb") as full:
        proc = subprocess.run([sys.executable, "-m", "hybridform", *args], stdout=full, stderr=subprocess.PIPE,
                              env=_env(), cwd=ROOT, timeout=300, text=True)
    assert proc.returncode == ExitCode.INVALID_INPUT, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("error: writing to standard output: No space left on device"), proc.stderr
    assert "internal error" not in proc.stderr and "Traceback" not in proc.stderr


def test_a_full_disk_under_json_is_an_environment_error(tmp_path, capsys, monkeypatch):
    """ENOSPC while writing --json (injected where the atomic writer writes, as the file
    system would raise it); the old file is kept."""
    out = tmp_path / "run.json"
    out.write_text("old", encoding="utf-8")

    def full(path, data, **_kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(output, "write_atomic", full)
    assert main(["simulate", TRIANGLE, "--t-final", "0.5", "--json", str(out)]) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"error: --json {out}: writing it failed (No space left on device); an existing file there is "
                       f"unchanged; fix: free space or choose another path")
    assert out.read_text(encoding="utf-8") == "old"


def test_a_full_cache_while_compiling_is_an_environment_error(tmp_path, capsys, monkeypatch):
    """ENOSPC while the engine writes a new library into the cache (injected at the stage's
    compile entry point, as the engine's file writes would raise it)."""
    lib = tmp_path / "cache" / "hf_new.so"
    monkeypatch.setattr(simulation, "library_path", lambda model: lib)

    def full(model):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(simulation, "compile_model", full)
    assert main(["simulate", TRIANGLE]) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"error: {lib.parent}: compiling the simulator there failed (No space left on device); fix: "
                       f"free space there, or point HYBRIDFORM_CACHE at another directory")


def test_a_device_is_refused_before_reading():
    # /dev/zero would be read to exhaustion (MemoryError) by a reader that tries
    proc = subprocess.run([sys.executable, "-m", "hybridform", "check", "/dev/zero"], capture_output=True, text=True,
                          env=_env(), cwd=ROOT, timeout=60)
    assert proc.returncode == ExitCode.INVALID_INPUT
    assert proc.stderr.strip() == "error: /dev/zero: (file): is a device, not a regular file; fix: give a model file (TOML)"


def test_a_deeply_nested_file_is_a_model_error(tmp_path, capsys):
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    assert main(["check", str(deep)]) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {deep}: (file): nested too deeply to read"), err


@pytest.mark.parametrize(("args", "needle"), [
    (["simulate", TRIANGLE, "--no-samples"], "--no-samples: leaves the sampled states out of the JSON"),
    (["simulate", TRIANGLE, "--json", ""], "--json '': an empty path"),
    (["certify", CHAIN, "--json", "", "--level", "band"], "--json '': an empty path"),
    (["certify", CHAIN, "--level", "band", "--at", "0", "0", "1", "0", "2", "0"], "--at: positions of the pointwise"),
    (["certify", CHAIN, "--verify", "c.json", "--level", "band"], "so --level would do nothing"),
    (["certify", CHAIN, "--level", "global", "--no-sos"], "--no-sos: applies to --level band only"),
    (["report", TRIANGLE, "--sweep", "somewhere", "--out", "x"], "is not used for a sweep's page"),
    (["report", TRIANGLE, "--certify", "", "--out", "x"], "--certify '': no level given"),
    (["report", TRIANGLE, "--certify", "band,wrong", "--out", "x"], "unknown level 'wrong'"),
], ids=["no-samples", "simulate-json-empty", "certify-json-empty", "band-at", "verify-level", "global-no-sos",
        "report-model-sweep", "certify-empty", "certify-wrong"])
def test_options_that_would_do_nothing_are_refused(args, needle, capsys, monkeypatch):
    calls = []
    for module in ("hybridform.cli._simulate_verb", "hybridform.cli._report_verb"):
        monkeypatch.setattr(sys.modules.get(module) or __import__(module, fromlist=["x"]), "simulate",
                            lambda *a, **k: calls.append(a))
    assert main(args) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "fix:" in err[0], err
    assert calls == []  # refused before any work


def test_a_repeated_formation_is_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["certify", CHAIN, "--level", "band", "--formation", "chain", "--formation", "other"])
    assert stop.value.code == ExitCode.INVALID_INPUT
    assert "--formation given twice ('chain' and 'other')" in capsys.readouterr().err


def test_a_missing_compiler_named_by_cc_is_refused(capsys, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/gcc")
    assert main(["simulate", TRIANGLE]) == ExitCode.INVALID_INPUT
    err = capsys.readouterr().err.strip()
    assert err == ("error: CC=/nonexistent/gcc: no such compiler (not found); fix: point CC at a C compiler, e.g. "
                   "CC=gcc, or unset it (default gcc, else cc)")


def test_terminal_controls_are_written_escaped(tmp_path):
    """A file name holding ESC[31m (quoted raw in every message about the file) and a value
    holding ESC and a carriage return reach stderr escaped: they cannot colour or rewrite the
    terminal. Reference: the bytes 0x1b and 0x0d never appear in the output."""
    bad = tmp_path / "bad\x1b[31m.toml"
    bad.write_text(Path(TRIANGLE).read_text(encoding="utf-8").replace(
        'dynamics = "single_integrator"', 'dynamics = "\\u001b[31mred\\r"', 1), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "hybridform", "check", str(bad)], capture_output=True, env=_env(),
                          cwd=ROOT, timeout=60)
    assert proc.returncode == ExitCode.INVALID_INPUT
    assert b"\x1b" not in proc.stderr and b"\r" not in proc.stderr and b"team.dynamics" in proc.stderr


def test_emit_escapes_controls_and_keeps_tabs():
    import io

    from hybridform.cli._progress import emit

    out = io.StringIO()
    emit("a\x1b[31mb\x00c\rd\te", out)
    assert out.getvalue() == "a\\x1b[31mb\\x00c\\x0dd\te\n"
