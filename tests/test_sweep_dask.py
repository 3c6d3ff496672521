"""Sweeps on real Dask clusters (loopback only): a ``LocalCluster`` with two worker processes,
a ``dask scheduler`` and a ``dask worker`` started here as subprocesses — the worker with no C
compiler on its PATH and an empty cache, so it can only run the library the client ships —
and a worker process killed mid-sweep. The reference is the same study run in this process:
every column but ``wall_seconds`` must be identical.

Every cluster is bounded: subprocesses are killed in ``finally`` blocks, clients connect with
timeouts, and a SIGALRM guard fails a test that runs longer than ``_LIMIT`` seconds instead of
letting it hang the suite.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

import hybridform as hf  # noqa: E402
from hybridform.cli import main  # noqa: E402
from hybridform.simulation import _campaign as campaign  # noqa: E402
from hybridform.simulation import _engine as engine  # noqa: E402
from hybridform.simulation._study_reader import load_study  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"
VENV_BIN = Path(sys.executable).parent
_LIMIT = 120  # [s] per test: a cluster that does not answer fails the test, never hangs the suite

STUDY = """
[sweep]
seed = 11
runs = 6
jitter = { position = 0.05, heading = 0.05 }

[[sweep.vary]]
field = "formations.triangle.gain"
values = [0.1, 0.2]

[[sweep.vary]]
field = "avoidance.gain"
values = [0.5, 1.0]
"""


@pytest.fixture(autouse=True)
def _bounded():
    def fail(signum, frame):
        raise TimeoutError(f"cluster test exceeded {_LIMIT} s")

    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(_LIMIT)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def study_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("study") / "study.toml"
    p.write_text(STUDY)
    return p


@pytest.fixture(scope="module")
def reference(study_file, tmp_path_factory):
    """The study run in this process (24 runs)."""
    out = tmp_path_factory.mktemp("ref") / "out"
    campaign.run_study(load_study(FIG5, study_file), out, workers=0, chunk_size=3)
    return _rows(out)


def _rows(out):
    t = campaign.read_results(out).drop_columns(["wall_seconds"])
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in t.to_pylist()]


def _local_cluster():
    return distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    dashboard_address=":0", silence_logs=50)


def test_local_cluster_process_pools_and_in_process_give_identical_rows(study_file, reference, tmp_path):
    study = load_study(FIG5, study_file)
    assert len(reference) == 24 and len({r["first_switch_time"] for r in reference}) > 1
    campaign.run_study(study, tmp_path / "dask", workers=2, pool="dask", chunk_size=3)
    campaign.run_study(study, tmp_path / "pool", workers=2, pool="process", chunk_size=5)
    campaign.run_study(study, tmp_path / "pool1", workers=1, pool="process", chunk_size=7)
    assert _rows(tmp_path / "dask") == reference
    assert _rows(tmp_path / "pool") == reference
    assert _rows(tmp_path / "pool1") == reference


def test_killed_worker_chunks_are_rerun(study_file, reference, tmp_path):
    """SIGKILL one of two worker processes after the first chunk: the nanny restarts it (the
    library plugin loads the library into the new process), the scheduler reruns its chunks,
    and the dataset is the reference, no row lost or doubled."""
    study = load_study(FIG5, study_file)
    with _local_cluster() as cluster, distributed.Client(cluster, timeout=30) as client:
        pids = list(client.run(os.getpid).values())
        assert len(pids) == 2
        killed = []

        def progress(p):
            if p.session_runs and not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])

        campaign.run_study(study, tmp_path / "out", client=client, chunk_size=2, progress=progress)
        assert killed
        new = list(client.run(os.getpid).values())
        assert pids[0] not in new
        assert client.run(engine.compiler_runs) and all(v == 0 for v in client.run(engine.compiler_runs).values())
    assert _rows(tmp_path / "out") == reference


def test_python_api_sweep_accepts_a_dask_client():
    m = hf.load(FIG5)
    here = hf.sweep(m, range(6), t_final=6.0)
    with _local_cluster() as cluster, distributed.Client(cluster, timeout=30) as client:
        calls = []
        there = hf.sweep(m, range(6), t_final=6.0, executor=client, progress=lambda d, n: calls.append((d, n)))
    assert calls == [(k, 6) for k in range(1, 7)]  # one call per finished run, results in seed order
    assert [s.switch_times for s in there] == [s.switch_times for s in here]
    assert [s.termination for s in there] == [s.termination for s in here]


@contextlib.contextmanager
def _subprocess_cluster(tmp_path):
    """``dask scheduler`` + one ``dask worker`` on 127.0.0.1; the worker sees no C compiler
    (PATH holds only the venv, $CC names nothing) and an empty hybridform cache."""
    sched_file = tmp_path / "scheduler.json"
    cache = tmp_path / "worker-cache"
    cache.mkdir()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = []
    try:
        procs.append(subprocess.Popen([str(VENV_BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, "dask scheduler exited"
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        wenv = dict(env, PATH=str(VENV_BIN), CC="no-such-compiler", HYBRIDFORM_CACHE=str(cache))
        procs.append(subprocess.Popen([str(VENV_BIN / "dask"), "worker", address, "--host", "127.0.0.1",
                                       "--nworkers", "1", "--nthreads", "1", "--no-dashboard", "--no-nanny"],
                                      env=wenv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(address, timeout=30) as c:
            c.wait_for_workers(1, timeout=60)
        yield address, cache
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_scheduler_and_worker_subprocesses_without_a_compiler(study_file, reference, tmp_path, capsys):
    with _subprocess_cluster(tmp_path) as (address, cache):
        with distributed.Client(address, timeout=30) as c:
            # the worker really has no compiler: its toolchain finds none
            assert c.run(lambda: engine.toolchain().compiler) == {w: "" for w in c.scheduler_info()["workers"]}
        out = tmp_path / "out"
        assert main(["sweep", str(FIG5), "--study", str(study_file), "--out", str(out), "--scheduler", address,
                     "--chunk-size", "4"]) == 0
        err = capsys.readouterr().err
        assert "24/24 runs" in err and address in err
        man = json.loads((out / "_manifest.json").read_text())
        assert [p.name for p in cache.glob("*.so")] == [f"hf_{man['library_key']}.so"]  # shipped, not built
    assert _rows(out) == reference


def test_unreachable_scheduler_is_invalid_input(study_file, tmp_path, monkeypatch):
    import socket

    from hybridform.cli import _sweep_verb

    monkeypatch.setattr(_sweep_verb, "CONNECT_TIMEOUT", 2.0)
    with socket.socket() as s:  # a free loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    assert main(["sweep", str(FIG5), "--study", str(study_file), "--out", str(tmp_path / "o"), "--scheduler",
                 f"tcp://127.0.0.1:{port}", "--quiet"]) == 2
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize("pool", ["dask", "process"])
def test_ctrl_c_on_local_workers_is_one_line(tmp_path, pool):
    """Ctrl-C as a terminal sends it, to the whole process group (client, nannies, workers):
    exit 130 and, with --quiet, exactly one line on stderr — no traceback from a nanny or a
    worker (they ignore SIGINT; the client shuts them down)."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--runs", "2000", "--out",
                             str(out), "--workers", "2", "--pool", pool, "--chunk-size", "4", "--quiet"],
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # a suite started in the background ignores SIGINT; a terminal's child would not
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 90
        while len(list(out.glob("part-*.parquet"))) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before the signal"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, err[-3000:]
    assert err.strip().splitlines() == [f"sweep interrupted: the chunks written are kept; continue with --resume "
                                        f"--out {out}"], err[-3000:]


def test_a_sigkilled_client_leaves_no_local_cluster_behind(tmp_path):
    """--pool dask: SIGKILL the client; 5 s later none of its nanny or worker processes runs
    (checked by PID: each process found under the client while it ran)."""
    psutil = pytest.importorskip("psutil")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hybridform", "sweep", str(FIG5), "--runs", "2000", "--out",
                             str(out), "--workers", "2", "--pool", "dask", "--quiet"],
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    kids = []
    try:
        deadline = time.monotonic() + 90
        while not list(out.glob("part-*.parquet")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before the kill"
        kids = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        assert len(kids) >= 2
        proc.kill()
        proc.wait(timeout=30)
        time.sleep(5.0)

        def running(pid):
            try:
                return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
            except psutil.NoSuchProcess:
                return False

        alive = [k for k in kids if running(k)]
    finally:
        for k in kids:
            with contextlib.suppress(psutil.Error):
                psutil.Process(k).kill()
    assert not alive, f"{alive} outlived their client"


def test_tasks_in_flight_are_bounded(study_file, reference, tmp_path, monkeypatch):
    """24 chunks of 1 run on a 1-thread cluster: never more than the window (16) submitted and
    unfinished at once; every row still equals the in-process sweep's."""
    import distributed.client as dc

    live, peak = set(), [0]
    real_submit = dc.Client.submit

    def counting_submit(self, *a, **kw):
        f = real_submit(self, *a, **kw)
        live.add(f.key)
        peak[0] = max(peak[0], len(live))
        return f

    real_finished = campaign._write_chunk

    def finished(out, chunk, rows, schema):
        live.difference_update({k for k in live if k.startswith(f"hybridform-chunk-{chunk:06d}-")})
        return real_finished(out, chunk, rows, schema)

    monkeypatch.setattr(dc.Client, "submit", counting_submit)
    monkeypatch.setattr(campaign, "_write_chunk", finished)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0",
                                  silence_logs=50) as cluster, distributed.Client(cluster) as client:
        campaign.run_study(load_study(FIG5, study_file), tmp_path / "out", client=client, chunk_size=1)
    assert 1 < peak[0] <= 16
    assert _rows(tmp_path / "out") == reference
