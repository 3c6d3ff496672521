"""The process pool and the environment of a sweep: a SIGKILLed pool worker loses nothing
(its chunks rerun on a fresh pool; rows identical to the in-process sweep), a chunk that keeps
killing its worker stops the sweep resumably (exit 130), a SIGKILLed client leaves no worker
behind (checked by PID), workers and studies are bounded before anything is allocated, and a
read-only --out is invalid input (exit 2, one line). The reference of every row comparison is
the same study run with --workers 0 in this process."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybridform.cli import main
from hybridform.simulation import _campaign as campaign
from hybridform.simulation._study import MAX_CELLS, MAX_RUNS
from hybridform.simulation._study_reader import load_study

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))

STUDY = """
[sweep]
seed = 8
runs = {runs}
jitter = {{ position = 0.05, heading = 0.05 }}
[[sweep.vary]]
field = "avoidance.gain"
values = [0.5, 1.0]
"""

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for worker PIDs")


def _study(tmp_path, runs):
    p = tmp_path / "s.toml"
    p.write_text(STUDY.format(runs=runs))
    return p


def _rows(out):
    t = campaign.read_results(out).drop_columns(["wall_seconds"])
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in t.to_pylist()]


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            kids += [int(k) for k in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a parent that does not reap it is dead)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _start(args, **kw):
    return subprocess.Popen([sys.executable, "-m", "hybridform", *args], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _wait_for_parts(proc, out, n, limit=120):
    deadline = time.monotonic() + limit
    while len(list(out.glob("part-*.parquet"))) < n and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)


def _workers(proc, limit=60) -> list[int]:
    """The pool's worker PIDs (children of the client once it is past compiling)."""
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline and proc.poll() is None:
        kids = [k for k in _children(proc.pid) if "python" in Path(f"/proc/{k}/exe").resolve().name]
        if len(kids) >= 2:
            return kids
        time.sleep(0.02)
    raise AssertionError("no pool workers appeared")


def test_a_sigkilled_pool_worker_loses_nothing(tmp_path):
    """SIGKILL one worker of two mid-sweep: the sweep finishes (exit 0), says that it reran the
    lost chunks, and every row equals the in-process sweep's."""
    study = _study(tmp_path, 40)  # 80 runs, 20 chunks of 4
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(ref), "--workers", "0", "--quiet"]) == 0
    proc = _start(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "2", "--quiet",
                   "--chunk-size", "4"])
    try:
        victim = _workers(proc)[0]
        _wait_for_parts(proc, out, 2)
        assert proc.poll() is None, "the sweep ended before the kill: the test did not interrupt it"
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-2000:]
    assert "a worker process died" in err and "Traceback" not in err
    assert _rows(out) == _rows(ref)


def _suicidal_run_rows(study, lo, hi, *args):
    if lo <= 5 < hi:  # the chunk holding run 5 kills its worker, every time
        os.kill(os.getpid(), signal.SIGKILL)
    return campaign.__dict__["_real_run_rows"](study, lo, hi, *args)


def test_a_chunk_that_keeps_killing_its_worker_stops_resumably(tmp_path, monkeypatch):
    """After POOL_STRIKES deaths on one chunk the sweep stops with WorkersLost (the CLI exits 130,
    as for Ctrl-C); the other chunks are written and --resume would go on."""
    monkeypatch.setitem(campaign.__dict__, "_real_run_rows", campaign.run_rows)
    monkeypatch.setattr(campaign, "run_rows", _suicidal_run_rows)  # forked workers inherit it
    s = load_study(FIG5, _study(tmp_path, 6))  # 12 runs, chunks of 2: run 5 is in chunk 2
    lines = []
    with pytest.raises(campaign.WorkersLost, match=r"died 3 times running chunk 2 \(runs 4\.\.5\).*--resume"):
        campaign.run_study(s, tmp_path / "out", workers=1, chunk_size=2, notice=lines.append)
    assert sum("worker process died" in x for x in lines) == campaign.POOL_STRIKES - 1
    parts = sorted(p.name for p in (tmp_path / "out").glob("part-*.parquet"))
    assert "part-000002.parquet" not in parts and len(parts) >= 2


def test_a_sigkilled_client_leaves_no_worker_behind(tmp_path):
    """SIGKILL the client (as an OOM killer or a batch scheduler would): 5 s later none of its
    pool workers is running (checked by PID)."""
    study = _study(tmp_path, 200)
    out = tmp_path / "out"
    proc = _start(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "2", "--quiet",
                   "--chunk-size", "4"])
    try:
        workers = _workers(proc)
        _wait_for_parts(proc, out, 1)
        assert proc.poll() is None
        proc.kill()
        proc.communicate(timeout=30)
        time.sleep(5.0)
        alive = [w for w in workers if _alive(w)]
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
    assert not alive, f"pool workers {alive} outlived their client"


def test_workers_are_capped_by_cores_with_a_message(tmp_path):
    study = _study(tmp_path, 1)
    want, why = campaign.worker_cap(100_000)
    assert want <= (len(os.sched_getaffinity(0))) and "--workers 100000: starting" in why
    r = subprocess.run([sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--study", str(study), "--out",
                        str(tmp_path / "out"), "--workers", "100000", "--quiet"], env=ENV, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"--workers 100000: starting {want} ({len(os.sched_getaffinity(0))} usable core" in r.stderr


def test_workers_are_capped_by_memory(monkeypatch):
    monkeypatch.setattr(campaign, "_available_memory", lambda: 3 * campaign.WORKER_MEMORY + 1)
    monkeypatch.setattr(campaign, "_usable_cores", lambda: 64)
    n, why = campaign.worker_cap(100)
    assert n == 3 and "GiB available memory" in why
    assert campaign.worker_cap(2) == (2, "")


@pytest.mark.parametrize("text, pattern", [
    ('[sweep]\nruns = 1000000000000\njitter = { position = 0.05 }\n',
     rf"sweep\.runs: 1000000000000 runs × 1 cell = 1000000000000 runs; at most {MAX_RUNS}.*fix: give runs ≤"),
    ('[sweep]\nruns = 1\n[[sweep.vary]]\nfield = "avoidance.gain"\nlinspace = [0.5, 1.0, 10000000000]\n',
     r"sweep\.vary\[1\]\.linspace: avoidance\.gain: 10000000000 points; at most 1000 per grid axis"),
    ('[sweep]\nruns = 1\n' + ''.join(f'[[sweep.vary]]\nfield = "{f}"\nlinspace = [0.5, 1.0, 1000]\n'
                                     for f in ("avoidance.gain", "goal.gain", "formations.line.gain")),
     rf"sweep\.vary: the grid has 1000000000 cells \(1000 × 1000 × 1000\); at most {MAX_CELLS}"),
    ('[sweep]\nruns = 3000000\nsampler = "lhs"\njitter = { position = 0.05 }\n',
     r"sweep\.sampler: lhs over 3000000 runs × 9 dimensions .*sobol"),
])
def test_studies_are_bounded_before_anything_is_allocated(tmp_path, text, pattern):
    """Refused with one line naming the field, the limit and the fix; DIR is never created (the
    subprocess timeout guards against a hang)."""
    study = tmp_path / "s.toml"
    study.write_text(text)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--study", str(study), "--out",
                        str(out), "--workers", "0", "--quiet"], env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    import re

    assert re.search(pattern, r.stderr), r.stderr
    assert not out.exists()


def test_runs_option_is_bounded(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--runs", "1000000000000", "--out",
                        str(tmp_path / "out"), "--workers", "0", "--quiet"], env=ENV, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "--runs: 1000000000000 runs" in r.stderr and not (tmp_path / "out").exists()


def test_chunk_size_is_bounded(tmp_path):
    s = load_study(FIG5, _study(tmp_path, 1))
    with pytest.raises(campaign.SimulationError, match=r"--chunk-size 100000: must be 1\.\.10000"):
        campaign.run_study(s, tmp_path / "out", chunk_size=100_000)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("where", ["inside", "itself"])
def test_read_only_out_is_invalid_input(tmp_path, where):
    """--out inside a read-only directory, or a read-only empty directory itself: exit 2, one
    line naming --out and the fix (not exit 3, "a bug"). Permissions do not bind root, so as
    root the directory is a read-only bind mount in a private mount namespace (unshare -m)."""
    import shutil

    ro = tmp_path / "ro"
    ro.mkdir()
    study = _study(tmp_path, 1)
    out = ro / "out" if where == "inside" else ro
    cmd = [sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--study", str(study), "--out", str(out),
           "--workers", "0", "--quiet"]
    if os.geteuid() == 0:
        if shutil.which("unshare") is None or subprocess.run(["unshare", "-m", "true"]).returncode != 0:
            pytest.skip("root without mount namespaces: no way to make a directory read-only")
        import shlex

        cmd = ["unshare", "-m", "sh", "-c", f"mount --bind {shlex.quote(str(ro))} {shlex.quote(str(ro))} && "
               f"mount -o remount,bind,ro {shlex.quote(str(ro))} && exec {shlex.join(cmd)}"]
        reason = "Read-only file system"
    else:
        ro.chmod(0o555)
        reason = "Permission denied"
    try:
        r = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=120)
    finally:
        ro.chmod(0o755)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("error: ") and f"--out {out}:" in r.stderr and reason in r.stderr, r.stderr
