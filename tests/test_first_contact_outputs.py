"""Outputs never destroy anything: every output target is checked before the work starts.

``--json`` writes *to* a path: a regular file is replaced atomically with normal
permissions (0666 under the umask, not mkstemp's 0600), a symbolic link is written through
(the link stays, its target changes), FIFOs, devices and directories are refused with exit
2 before any work, ``-`` is standard output. ``report --out`` over an earlier report that
holds files of the user's refuses and names them. An unwritable ``$HYBRIDFORM_CACHE`` is an
input error (exit 2), not a traceback.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest
import synthetic

import hybridform
from hybridform.cli import _certify_verb, _simulate_verb
from hybridform.cli._program import main

ROOT = Path(__file__).resolve().parents[1]
CHAIN = ROOT / "models" / "chain3_limited_range.toml"
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

TWO = """
name = "two"
[team]
robots = 2
dynamics = "single_integrator"
radius = 0.05
initial = [[0.0, 0.0], [0.5, 0.0]]
[formations.a]
distances = [[1, 2, 1.0]]
[simulation]
t_final = 0.5
"""


@pytest.fixture
def two(tmp_path) -> Path:
    path = tmp_path / "two.toml"
    path.write_text(TWO, encoding="utf-8")
    return path


@pytest.fixture
def no_work(monkeypatch):
    """Simulating or certifying fails the test: a refused target must be refused first."""

    def fail(*_a, **_k):
        raise AssertionError("the verb started working before checking its output target")

    monkeypatch.setattr(_simulate_verb, "simulate", fail)
    monkeypatch.setattr(_certify_verb, "certify", fail)
    synthetic.stand_in_simulator(monkeypatch, fail)


def _refused(capsys, argv, *needles):
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2, (code, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def _fifo(tmp_path) -> Path:
    p = tmp_path / "fifo"
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("verb", ["simulate", "certify"])
@pytest.mark.parametrize(("target", "needle"), [
    ("fifo", "FIFO"), ("/dev/null", "device"), ("dir", "is a directory"),
    ("missing/x.json", "does not exist"), ("/proc/x.json", "cannot write in /proc"),
])
def test_bad_json_targets_are_refused_before_any_work(tmp_path, capsys, no_work, two, verb, target, needle):
    path = {"fifo": lambda: str(_fifo(tmp_path)), "dir": lambda: str(tmp_path),
            "missing/x.json": lambda: str(tmp_path / "missing" / "x.json")}.get(target, lambda: target)()
    model = str(two) if verb == "simulate" else str(CHAIN)
    extra = ["--level", "band"] if verb == "certify" else []
    _refused(capsys, [verb, model, *extra, "--json", path], "--json", needle)
    if target == "fifo":
        assert stat.S_ISFIFO(os.stat(path).st_mode)  # still a FIFO: nothing was renamed over it


def test_json_is_written_through_a_symlink_with_normal_permissions(tmp_path, capsys, two):
    real = tmp_path / "real.json"
    real.write_text("old", encoding="utf-8")
    os.chmod(real, 0o600)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert main(["simulate", str(two), "--json", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(real)  # the link stays a link
    assert json.loads(real.read_text(encoding="utf-8"))["termination"] == "final_time"
    fresh = tmp_path / "fresh.json"
    assert main(["simulate", str(two), "--json", str(fresh)]) == 0
    capsys.readouterr()
    mask = os.umask(0)
    os.umask(mask)
    # the permissions a new file gets (open(..., "w")), the reference for "normal"
    assert stat.S_IMODE(os.stat(fresh).st_mode) == 0o666 & ~mask
    assert stat.S_IMODE(os.stat(real).st_mode) == 0o666 & ~mask


def test_json_dash_is_standard_output(capsys, two):
    assert main(["simulate", str(two), "--json", "-"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)  # stdout holds the JSON alone; the summary went to stderr
    assert doc["termination"] == "final_time" and "two: final time reached" in err


def test_certify_json_dash_and_permissions(tmp_path, capsys):
    assert main(["certify", str(CHAIN), "--level", "pointwise", "--json", "-"]) in (0, 1)
    out, err = capsys.readouterr()
    assert json.loads(out)["formation"] == "chain" and "formation 'chain'" in err
    target = tmp_path / "c.json"
    assert main(["certify", str(CHAIN), "--level", "pointwise", "--json", str(target)]) in (0, 1)
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o666 & ~mask


@pytest.mark.parametrize("verb", ["simulate", "report"])
def test_an_unwritable_cache_is_invalid_input_before_any_work(tmp_path, capsys, monkeypatch, no_work, two, verb):
    monkeypatch.setenv("HYBRIDFORM_CACHE", "/proc/hybridform-cache")
    extra = ["--out", str(tmp_path / "rep")] if verb == "report" else []
    _refused(capsys, [verb, str(two), *extra], "HYBRIDFORM_CACHE=/proc/hybridform-cache", "fix:")
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    monkeypatch.setenv("HYBRIDFORM_CACHE", str(blocker))
    _refused(capsys, [verb, str(two), *extra], "not a directory")


def test_report_out_in_an_unwritable_place_fails_before_simulating(capsys, no_work):
    _refused(capsys, ["report", str(FIG5), "--out", "/proc/hybridform-report"], "cannot write in /proc")


def test_report_over_an_earlier_report_with_foreign_files_refuses_and_names_them(tmp_path, capsys, monkeypatch):
    synthetic.stand_in_simulator(monkeypatch)
    out = tmp_path / "rep"
    assert main(["report", str(FIG5), "--out", str(out), "--no-png", "--quiet"]) == 0
    (out / "my-notes.txt").write_text("mine", encoding="utf-8")
    (out / "figures" / "extra.svg").write_text("<svg/>", encoding="utf-8")
    capsys.readouterr()
    _refused(capsys, ["report", str(FIG5), "--out", str(out), "--no-png", "--quiet"],
             "my-notes.txt", "figures/extra.svg", "would delete them")
    assert (out / "my-notes.txt").read_text(encoding="utf-8") == "mine"
    (out / "my-notes.txt").unlink()
    (out / "figures" / "extra.svg").unlink()
    assert main(["report", str(FIG5), "--out", str(out), "--no-png", "--quiet"]) == 0  # its own files: replaced


def test_quick_start_writes_to_an_ignored_untracked_path():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "report models/fig5_line_triangle.toml --out out/fig5" in readme
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    assert "/out/" in ignored


def test_python_api_with_an_unwritable_cache_raises_a_simulation_error(monkeypatch, two):
    from hybridform.simulation import _engine

    model = hybridform.load(two)
    monkeypatch.setenv("HYBRIDFORM_CACHE", "/proc/hybridform-cache")
    _engine.clear_memo()  # a memo hit would never look at the directory
    try:
        with pytest.raises(hybridform.SimulationError, match="cache directory /proc/hybridform-cache"):
            hybridform.simulate(model)
    finally:
        _engine.clear_memo()
