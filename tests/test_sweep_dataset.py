"""A sweep directory is a Parquet dataset every reader opens with no options, its files get
the umask's mode, an earlier layout is still read and moved on --resume, and the README's
read-back line works as written. The reference of every reader is
``hybridform.simulation.read_results`` (the part files read one by one)."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
from pathlib import Path

import pytest

from hybridform.cli import main
from hybridform.simulation import _campaign as campaign

ROOT = Path(__file__).resolve().parents[1]
FIG5 = ROOT / "models" / "fig5_line_triangle.toml"

STUDY = """
[sweep]
seed = 3
runs = 3
[[sweep.vary]]
field = "avoidance.gain"
values = [0.5, 1.0]
[[sweep.vary]]
field = "goal.position"
normal = [0.0, 0.1]
mode = "shift"
"""


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """6 runs in 3 chunks of 2, in this process."""
    tmp = tmp_path_factory.mktemp("dataset")
    study = tmp / "s.toml"
    study.write_text(STUDY)
    out = tmp / "out"
    assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet",
                 "--chunk-size", "2"]) == 0
    return out


def _reference(out):
    return campaign.read_results(out).to_pylist()


def _by_run(rows):
    return sorted(rows, key=lambda r: r["run_id"])


def test_layout_metadata_is_underscored(sweep_dir):
    names = sorted(os.listdir(sweep_dir))
    assert names == ["_manifest.json", "_study.toml", "part-000000.parquet", "part-000001.parquet",
                     "part-000002.parquet"]


def test_pyarrow_read_table_and_dataset(sweep_dir):
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    ref = _reference(sweep_dir)
    assert len(ref) == 6
    assert _by_run(pq.read_table(sweep_dir).to_pylist()) == ref
    assert _by_run(ds.dataset(sweep_dir).to_table().to_pylist()) == ref
    assert _by_run(ds.dataset(sweep_dir, format="parquet").to_table().to_pylist()) == ref


def _frame_rows(df):
    """pandas rows as plain Python values (lists, not arrays), for comparison with pyarrow's."""
    import pyarrow as pa

    return pa.Table.from_pandas(df, preserve_index=False).to_pylist()


def test_pandas_read_parquet(sweep_dir):
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(sweep_dir)
    assert _by_run(_frame_rows(df)) == _reference(sweep_dir)


def test_dask_dataframe_read_parquet(sweep_dir):
    dd = pytest.importorskip("dask.dataframe")
    pytest.importorskip("pandas")
    df = dd.read_parquet(sweep_dir).compute(scheduler="synchronous")
    assert _by_run(_frame_rows(df)) == _reference(sweep_dir)


def test_polars_read_parquet(sweep_dir):
    """polars reads the part files by glob (it refuses a directory holding any file that is not
    Parquet, even a hidden one, so no layout with metadata inside DIR opens as a bare directory)."""
    pl = pytest.importorskip("polars")
    ref = _reference(sweep_dir)
    assert _by_run(pl.read_parquet(f"{sweep_dir}/*.parquet").to_arrow().to_pylist()) == ref


def test_duckdb_read_parquet(sweep_dir):
    duckdb = pytest.importorskip("duckdb")
    ref = _reference(sweep_dir)
    con = duckdb.connect()
    for target in (f"{sweep_dir}/*.parquet", str(sweep_dir)):
        got = con.sql(f"SELECT * FROM read_parquet('{target}') ORDER BY run_id").to_arrow_table()
        assert got.to_pylist() == ref, target


def test_readme_read_back_line_works_verbatim(sweep_dir, monkeypatch):
    """Every Python read-back call the README's Results paragraph shows, with DIR bound to a sweep."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Robustness sweeps"):]
    section = section[section.index("- **Results.**"):]
    section = section[:section.index("\n- **", 3)]
    calls = re.findall(r"`((?:pandas|pyarrow|dask|polars|duckdb|hf)[\w.]*\([^`]*DIR[^`]*\))`", section)
    assert any(c.startswith("pandas.read_parquet") for c in calls) and any(c.startswith("pyarrow.") for c in calls)
    import importlib

    import hybridform as hf

    ns = {"DIR": str(sweep_dir), "hf": hf}
    ref = _reference(sweep_dir)
    ran = []
    for call in calls:
        module = call[:call.index("(")].rsplit(".", 1)[0]  # e.g. pyarrow.parquet
        if module.split(".")[0] != "hf":
            try:
                importlib.import_module(module)
            except ImportError:
                assert module.split(".")[0] in ("polars", "duckdb"), f"{module}: a dependency is missing"
                continue  # an optional reader that is not installed
            ns[module.split(".")[0]] = importlib.import_module(module.split(".")[0])
        code = call.replace("'DIR", repr(str(sweep_dir))[:-1])  # DIR inside a string literal ('DIR/*.parquet')
        got = eval(code, ns)  # the README's own text
        ran.append(call)
        if hasattr(got, "compute"):
            got = got.compute(scheduler="synchronous")
        if hasattr(got, "iloc"):  # pandas
            rows = _frame_rows(got)
        elif hasattr(got, "to_arrow"):  # polars
            rows = got.to_arrow().to_pylist()
        else:  # a pyarrow.Table
            rows = got.to_pylist()
        assert _by_run(rows) == ref, call
    assert len(ran) >= 4, ran


def test_files_get_the_umask_mode(tmp_path):
    """Under umask 022 every file of the sweep is 0644 (as --json and reports), not mkstemp's 0600."""
    old = os.umask(0o022)
    try:
        study = tmp_path / "s.toml"
        study.write_text(STUDY)
        out = tmp_path / "out"
        assert main(["sweep", str(FIG5), "--study", str(study), "--out", str(out), "--workers", "0", "--quiet",
                     "--chunk-size", "3"]) == 0
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in out.iterdir()}
    assert modes and set(modes.values()) == {0o644}, modes


def test_old_layout_is_read_and_moved_on_resume(sweep_dir, tmp_path, capsys):
    """A directory with manifest.json and study.toml (the layout before the `_` names): read as
    it is; --resume moves both files, says so, and finishes the sweep."""
    old = tmp_path / "old"
    shutil.copytree(sweep_dir, old)
    (old / "_manifest.json").rename(old / "manifest.json")
    (old / "_study.toml").rename(old / "study.toml")
    (old / "part-000002.parquet").unlink()  # the last chunk was not written
    man = json.loads((old / "manifest.json").read_text())
    man["chunks"], man["complete"] = [0, 1], False
    (old / "manifest.json").write_text(json.dumps(man))
    assert len(campaign.read_results(old)) == 4
    study = tmp_path / "s.toml"
    study.write_text(STUDY)
    args = ["sweep", str(FIG5), "--study", str(study), "--out", str(old), "--workers", "0", "--quiet"]
    capsys.readouterr()
    assert main(args) == 2  # a sweep is there: needs --resume
    assert main(args + ["--resume"]) == 0
    err = capsys.readouterr().err
    assert "moved manifest.json and study.toml to _manifest.json and _study.toml" in err
    assert sorted(os.listdir(old)) == sorted(os.listdir(sweep_dir))
    drop = lambda rows: [{k: v for k, v in r.items() if k != "wall_seconds"} for r in rows]
    assert drop(_reference(old)) == drop(_reference(sweep_dir))
    import pyarrow.parquet as pq

    assert pq.read_table(old).num_rows == 6
