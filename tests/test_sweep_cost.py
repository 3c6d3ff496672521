"""What a sweep run does besides integrating: the checks and bookkeeping ``hybridform sweep``
and ``hf.sweep`` make per run give the same rows on every path. (Their cost is measured by
``analysis/bench_sweep.py``, not here.)"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import hybridform as hf
from hybridform.errors import ModelError
from hybridform.simulation import read_results, run_study
from hybridform.simulation._study_reader import load_study

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"


def _crowded(tmp_path: Path) -> Path:
    """Fig. 5 with robot 2 starting 0.21 m from robot 1 (bodies of radius 0.1: a 0.01 m gap):
    the default jitter of N(0, 0.05²) m per coordinate makes them overlap on many seeds."""
    text = FIG5.read_text(encoding="utf-8")
    old = "initial = [[1.0, 1.0, 0.785], [1.0, 0.0, 0.785]"
    assert old in text
    p = tmp_path / "crowded.toml"
    p.write_text(text.replace(old, "initial = [[1.0, 1.0, 0.785], [1.0, 0.79, 0.785]"), encoding="utf-8")
    return p


def _broken(model, seed) -> str:
    """The reference: the model rules applied to ``hf.perturb``'s model of ``seed`` directly."""
    try:
        hf.validate(hf.perturb(model, seed))
    except ModelError as exc:
        return "; ".join(str(p) for p in exc.problems)
    return ""


def test_default_perturbation_that_breaks_a_rule_is_an_error_row(tmp_path):
    path = _crowded(tmp_path)
    model = hf.load(path)
    study = load_study(path, None, runs=12, seed=0)
    run_study(study, tmp_path / "out", model_path=str(path), workers=0)
    rows = read_results(tmp_path / "out").to_pylist()
    why = [_broken(model, r["seed"]) for r in rows]
    assert any(why) and not all(why), "the model must give both kinds of seed for the test to mean anything"
    for r, w in zip(rows, why, strict=True):
        if w:
            assert r["termination"] == "error" and r["error"] == w, (r["run_id"], r["termination"], r["error"])
            assert "overlap" in w
            assert study.run(r["run_id"]).model is None
        else:
            assert r["termination"] != "error", (r["run_id"], r["error"])
    # one failure rule: hf.sweep gives the same seeds the same outcome columns
    sw = hf.sweep(model, [r["seed"] for r in rows])
    for r, s in zip(rows, sw, strict=True):
        for k, v in s.row.items():
            assert v == r[k] or (isinstance(v, float) and math.isnan(v) and math.isnan(r[k])), (k, v, r[k])


@pytest.mark.parametrize("workers", [0, 2])
def test_cli_sweep_rows_equal_on_any_worker_count(tmp_path, workers):
    """The CLI on a study file: the rows written with 0 and 2 workers equal ``run_study``'s in
    this process (the reference path), every column but wall time."""
    from hybridform.cli import main

    study_file = tmp_path / "study.toml"
    study_file.write_text('[sweep]\nseed = 3\nruns = 3\njitter = { position = 0.05 }\n'
                          '[[sweep.vary]]\nfield = "avoidance.gain"\nvalues = [0.5, 1.0]\n', encoding="utf-8")
    assert main(["sweep", str(FIG5), "--study", str(study_file), "--workers", str(workers), "--out",
                 str(tmp_path / "cli"), "--quiet"]) == 0
    run_study(load_study(FIG5, study_file), tmp_path / "ref", model_path=str(FIG5), workers=0)
    got = read_results(tmp_path / "cli").drop_columns(["wall_seconds"]).to_pylist()
    want = read_results(tmp_path / "ref").drop_columns(["wall_seconds"]).to_pylist()
    assert len(got) == 6
    for g, w in zip(got, want, strict=True):
        for k in w:
            assert g[k] == w[k] or (isinstance(w[k], float) and math.isnan(w[k]) and math.isnan(g[k])), k


def _plain(table) -> list[dict]:
    """Rows with NaN as None (Arrow's ``equals`` takes NaN != NaN; here NaN means "none")."""
    return [{k: None if isinstance(v, float) and math.isnan(v) else v for k, v in r.items()}
            for r in table.to_pylist()]


def test_read_results_equals_the_files_and_reads_chosen_columns():
    """The committed Fig. 5 dataset (720 rows in 15 files): ``read_results`` against an
    independent read of each file with ``pyarrow.parquet.read_table``, concatenated and sorted
    by ``run_id`` (exact: the same bytes decoded); ``columns`` gives those columns of it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = ROOT / "reports" / "sweep" / "fig5_gains"
    ref = pa.concat_tables([pq.read_table(f) for f in sorted(out.glob("part-*.parquet"))])
    ref = ref.sort_by("run_id")
    got = read_results(out)
    assert got.schema == ref.schema and _plain(got) == _plain(ref) and got.num_rows == 720
    cols = ["termination", "first_switch_time", "mode_sequence"]  # run_id not asked for: not returned
    sub = read_results(out, columns=cols)
    assert sub.column_names == cols and _plain(sub) == _plain(ref.select(cols))
    with pytest.raises(hf.errors.SimulationError, match="no column 'nope'"):
        read_results(out, columns=["nope"])
