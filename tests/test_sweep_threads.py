"""Run i of a study is a pure function of (study, i): the same draws from 8 threads at once as
one after another, bit for bit, for every sampler; and on a Dask worker running 4 threads.
The reference of the quasi-random samplers is scipy.stats.qmc itself, called afresh here."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from hybridform.simulation._study_reader import load_study

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

STUDY = """
[sweep]
seed = 5
runs = {runs}
sampler = "{sampler}"
jitter = {{ position = 0.05, heading = 0.05 }}

[[sweep.vary]]
field = "avoidance.gain"
uniform = [0.5, 1.5]

[[sweep.vary]]
field = "goal.position"
normal = [0.0, 0.2]
mode = "shift"
"""


def _study(tmp_path, sampler, runs):
    p = tmp_path / f"{sampler}.toml"
    p.write_text(STUDY.format(sampler=sampler, runs=runs))
    return load_study(FIG5, p)


def _draws(study, ids):
    return [tuple(study.run(i).params.values()) for i in ids]


@pytest.mark.parametrize("sampler", ["random", "sobol", "lhs"])
def test_draws_from_eight_threads_equal_the_serial_draws(tmp_path, sampler):
    """1,500 runs drawn in a shuffled order by 8 threads (each thread's first call races the
    others' on a fresh study) equal the serial draws exactly (== on floats: same bits)."""
    n = 1500
    serial = _draws(_study(tmp_path, sampler, n), range(n))
    study = _study(tmp_path, sampler, n)  # fresh: no cache warmed by the serial pass of this object
    order = np.random.default_rng(0).permutation(n).tolist()
    with ThreadPoolExecutor(8) as ex:
        got = dict(zip(order, ex.map(lambda i: _draws(study, [i])[0], order)))
    wrong = [i for i in range(n) if got[i] != serial[i]]
    assert not wrong, f"{len(wrong)} of {n} draws differ under threads, e.g. run {wrong[0]}"


def test_sobol_run_i_is_point_i_of_scipys_sequence(tmp_path):
    """Reference: qmc.Sobol(d, scramble=True, seed=study seed).random(n) computed here; the
    avoidance gain of run i is 0.5 + u[i, 0] (uniform on [0.5, 1.5]) up to one rounding."""
    import warnings

    from scipy.stats import qmc

    n = 1100  # crosses a block boundary of the precomputed points
    s = _study(tmp_path, "sobol", n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns that 1100 is not a power of 2 (balance)
        u = qmc.Sobol(s._dims(), scramble=True, seed=5).random(n)
    x = np.array([s.run(i).params["avoidance.gain"] for i in range(n)])
    assert np.max(np.abs(x - (0.5 + u[:, 0]))) <= 4 * math.ulp(1.5)


def test_draws_on_a_dask_worker_with_four_threads(tmp_path):
    """One in-process Dask worker running 4 threads draws every run as this thread does."""
    distributed = pytest.importorskip("distributed")
    n = 600
    study = _study(tmp_path, "sobol", n)
    serial = _draws(_study(tmp_path, "sobol", n), range(n))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=4, processes=False, dashboard_address=":0",
                                  silence_logs=50) as cluster, distributed.Client(cluster) as client:
        [remote] = client.scatter([study], broadcast=True)
        futs = [client.submit(_draws, remote, [i], pure=False) for i in range(n)]
        got = [f[0] for f in client.gather(futs)]
    wrong = [i for i in range(n) if got[i] != serial[i]]
    assert not wrong, f"{len(wrong)} of {n} draws differ on a 4-thread worker, e.g. run {wrong[0]}"
