"""Models that cannot work are caught; models that can are accepted.

An absurd pair count is refused by the loader before any pair exists (with the estimate
and the fix); ``check`` truncates long pair lists; ``team.radius = 0`` gives point robots;
warnings name what will go wrong (bodies larger than a desired distance, a goal inside an
obstacle, two formations that always tie, pairs beyond the sensing range); a UTF-8 BOM and
a misspelt ``robots`` get one clear message each.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import hybridform as hf
from hybridform.cli._program import main
from hybridform.model import geometry, model_warnings, summarise

ROOT = Path(__file__).resolve().parents[1]


def _grid_model(n: int, edges: str | None = None, cols: int = 40) -> str:
    rows = ", ".join(f"[{(i % cols) * 1.0}, {(i // cols) * 1.0}]" for i in range(n))
    rule = f'edges = "{edges}"\n' if edges else ""
    return (f'name = "grid{n}"\n[team]\nrobots = {n}\ndynamics = "single_integrator"\ninitial = [{rows}]\n'
            f'[formations.grid]\nshape = "grid"\nspacing = 1.0\n{rule}')


PAIR = """
name = "pair"
[team]
robots = 2
dynamics = "single_integrator"
radius = {radius}
initial = [[0.0, 0.0], [{x2}, 0.0]]
[formations.a]
distances = [[1, 2, {d}]]
gain = 1.0
{extra}
[simulation]
t_final = 3.0
"""


def _pair(radius=0.1, x2=1.0, d=1.0, extra="") -> str:
    return PAIR.format(radius=radius, x2=x2, d=d, extra=extra)


def test_every_pair_of_a_thousand_robots_is_refused_with_the_estimate_and_the_fix():
    n = 1000
    assert n * (n - 1) // 2 > geometry.MAX_PAIRS
    with pytest.raises(hf.ModelError) as err:
        hf.loads(_grid_model(n))
    (p,) = err.value.problems
    assert p.field == "formations.grid.edges"
    assert "499,500 pairs" in p.message and "MiB" in p.message and 'edges = "delaunay"' in p.fix
    model = hf.loads(_grid_model(n, "delaunay"))  # the fix works
    assert 2 * n <= len(model.formations[0].pairs) <= 3 * n


def test_check_truncates_long_pair_lists(tmp_path, capsys):
    path = tmp_path / "g60.toml"
    path.write_text(_grid_model(60), encoding="utf-8")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "1770 constrained pairs" in out and "… 1,730 more" in out
    assert max(len(line) for line in out.splitlines()) < 1000


def test_point_robots_are_allowed_and_never_collide(tmp_path, capsys):
    model = hf.loads(_pair(radius=0.0, x2=0.05, d=0.02))  # 5 cm apart, asked for 2 cm: fine without bodies
    assert model.team.radius == 0.0
    traj = hf.simulate(model)
    assert traj.termination.key in ("final_time", "converged")
    with pytest.raises(hf.ModelError, match="must be ≥ 0"):
        hf.loads(_pair(radius=-0.1))
    with pytest.raises(hf.ModelError, match="overlap"):  # with bodies, the same start is refused
        hf.loads(_pair(radius=0.1, x2=0.05, d=0.02))


def test_warning_for_a_distance_below_the_body_diameter(tmp_path, capsys):
    path = tmp_path / "close.toml"
    path.write_text(_pair(radius=0.1, d=0.1), encoding="utf-8")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "formation a: desired distance below the body diameter 2·team.radius = 0.2 m (1-2: 0.1 m)" in out
    code = main(["simulate", str(path)])
    err = capsys.readouterr().err
    assert code == 4 and "below the body diameter" in err  # simulate repeats the warning, then collides


def test_warning_for_a_goal_inside_an_obstacle():
    extra = "[goal]\nposition = [5.0, 5.0]\n[[obstacles]]\ncenter = [5.2, 5.0]\nradius = 0.5\n"
    (w,) = [w for w in model_warnings(hf.loads(_pair(extra=extra))) if "goal" in w]
    assert "inside obstacle 1" in w and "fix:" in w
    far = "[goal]\nposition = [5.0, 5.0]\n[[obstacles]]\ncenter = [6.0, 5.0]\nradius = 0.5\n"
    assert not [w for w in model_warnings(hf.loads(_pair(extra=far))) if "goal" in w]


def test_warning_for_identical_formations_and_pairs_beyond_sensing():
    text = _pair(d=1.0).replace("[simulation]", "[formations.b]\ndistances = [[1, 2, 1.0]]\ngain = 0.5\n"
                                               "[sensing]\nrange = 0.8\n[simulation]")
    ws = model_warnings(hf.loads(text))
    assert any("formations a and b have the same pairs" in w and "b is never entered" in w for w in ws)
    assert any("formation a: desired distance above the sensing range δ = 0.8 m (1-2: 1 m)" in w for w in ws)
    differ = text.replace("distances = [[1, 2, 1.0]]\ngain = 0.5", "distances = [[1, 2, 1.0]]\ncost_offset = 1.0")
    assert not any("same pairs" in w for w in model_warnings(hf.loads(differ)))


def test_summarise_keeps_the_model_warnings():
    model = hf.loads(_pair(d=0.1))
    assert set(model_warnings(model)) <= set(summarise(model).warnings)


def test_a_byte_order_mark_is_named(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + _pair().encode())
    with pytest.raises(hf.ModelError) as err:
        hf.load(path)
    (p,) = err.value.problems
    assert "byte-order mark" in p.message and "without BOM" in p.fix


def test_a_misspelt_robots_is_one_problem_and_the_rest_is_still_checked():
    text = _pair().replace("robots = 2", "robts = 2").replace("gain = 1.0", "gain = -1.0")
    with pytest.raises(hf.ModelError) as err:
        hf.loads(text)
    fields = [p.field for p in err.value.problems]
    assert "team.robts" in fields and "team.robots" not in fields
    assert "formations.a.gain" in fields  # checked although robots was misspelt


def test_a_tree_is_realised_without_the_least_squares_search():
    script = ("import sys, hybridform as hf\n"
              "s = hf.model.summarise(hf.load('models/chain3_limited_range.toml'))\n"
              "print('METHOD', s.formations[0].realisation_method)\n"
              "print('OPT', any(m.startswith('scipy.optimize') for m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "OPT False" in proc.stdout and "forest" in proc.stdout, proc.stdout
