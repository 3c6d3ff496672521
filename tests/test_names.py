"""Any name a valid model file allows works in every verb, and is shown as the user wrote it.

Names reach CasADi ``Function`` names (and, through them, generated C); those must be
ASCII identifiers, so :func:`hybridform.symbolic._names.identifier` maps user names to identifiers.
The unit tests check that mapping (valid, injective, deterministic); the CLI tests run
``check``, ``simulate``, ``certify`` and ``report`` on models whose formations, robots and
model name use ``-``, spaces, non-ASCII letters and ``__``, and two formations that differ
only by ``-`` versus ``_``.

The models are tiny: three single integrators in a chain under limited sensing, with
directed gains that satisfy the chain's band condition, so ``certify --level band``
certifies them (exit 0) in well under a second.
"""

from __future__ import annotations

import json

import casadi as ca
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybridform.cli._program import main
from hybridform.symbolic._names import function_name, identifier

# Formation names a TOML file can declare (quoted keys allow any string).
# the empty name is refused by validation (tests/test_validate.py), so it is not among them
NAMES = ["line-1", "line_1", "dreieck-ä", "线", "a__b", "two words", "_lead", "1st", "null", "x-"]
MODEL_NAME = "klein modell-ä 线"
ROBOT_NAMES = ["a-1", "b 2", "机器人"]


def _formation_table(name: str, d12: float = 1.0) -> str:
    return (f"[formations.{json.dumps(name, ensure_ascii=False)}]\n"
            f"distances = [[1, 2, {d12}], [2, 3, 1.0]]\n"
            "gain = 0.5\n"
            "pair_gains = [[1, 2, 1.0], [2, 1, 0.1], [2, 3, 0.1], [3, 2, 1.0]]\n\n")


def _model(tmp_path, formations: list[str], *, name: str = MODEL_NAME, robots: list[str] | None = None):
    robots = ROBOT_NAMES if robots is None else robots
    text = (f"name = {json.dumps(name, ensure_ascii=False)}\n\n"
            "[team]\nrobots = 3\ndynamics = \"single_integrator\"\nradius = 0.1\n"
            "initial = [[0.0, 0.0], [1.2, 0.1], [2.1, 0.6]]\n"
            f"names = {json.dumps(robots, ensure_ascii=False)}\n\n"
            # distinct Δ_12 per formation, so the costs differ and the automaton can switch
            + "".join(_formation_table(f, 1.0 + 0.05 * j) for j, f in enumerate(formations))
            + "[sensing]\nrange = 1.5\nband = 0.1\n\n[simulation]\nt_final = 0.5\n")
    path = tmp_path / "model.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return int(code), out, err


# -- the mapping ----------------------------------------------------------------------------


def _decode(ident: str) -> str:
    """Invert :func:`identifier` (test-only): plain names are themselves; otherwise the
    hex after the last ``_x`` is the UTF-8 of the name. Inverting proves injectivity."""
    if "_" not in ident:
        return ident
    return bytes.fromhex(ident.rsplit("_x", 1)[1]).decode("utf-8")


@pytest.mark.parametrize("name", NAMES + ["triangle", "Fig5", "jac", "hess", "ä", "-", "__", "a_", "😀"])
def test_identifier_is_a_valid_casadi_function_name(name):
    ident = identifier(name)
    x = ca.SX.sym("x")
    for fname in (ident, function_name("V", name), function_name("h", name, name)):
        assert ca.Function(fname, [x], [x]).name() == fname  # CasADi itself is the reference check
    assert ident.isascii() and ident[0].isalpha() and "__" not in ident and not ident.endswith("_")
    assert _decode(ident) == name


def test_identifier_keeps_plain_names_and_is_deterministic():
    # Fixed expected strings: the mapping must not depend on the process (no seeded hashing).
    assert identifier("triangle") == "triangle"
    assert identifier("line-1") == "line_1_x6c696e652d31"
    assert identifier("line_1") == "line_1_x6c696e655f31"
    assert identifier("线") == "n_xe7babf"
    assert function_name("V", "line-1") == "V_line_1_x6c696e652d31"


def test_identifier_separates_names_that_differ_by_dash_or_underscore():
    assert identifier("line-1") != identifier("line_1")
    assert identifier("a__b") != identifier("a_b") != identifier("a b")
    idents = [identifier(n) for n in NAMES]
    assert len(set(idents)) == len(NAMES)


@given(st.text(max_size=12))
def test_identifier_is_injective_and_valid(name):
    ident = identifier(name)
    assert _decode(ident) == name
    assert ca.Function(function_name("G", name), [ca.SX.sym("x")], [ca.SX(1.0)]).name().startswith("G_")


# -- every verb, through the CLI ---------------------------------------------------------------


@pytest.mark.parametrize("fname", NAMES)
def test_check_and_certify_a_single_formation_with_any_name(tmp_path, capsys, fname):
    path = _model(tmp_path, [fname])
    code, out, _ = _run(capsys, ["check", path])
    assert code == 0 and fname in out and MODEL_NAME in out
    cert = tmp_path / "cert.json"
    code, out, _ = _run(capsys, ["certify", path, "--level", "band", "--json", str(cert)])
    assert code == 0, out
    assert f"formation {fname!r}" in out
    data = json.loads(cert.read_text(encoding="utf-8"))
    assert data["formation"] == fname and data["model"] == MODEL_NAME
    code, out, _ = _run(capsys, ["certify", "--verify", str(cert), path])
    assert code == 0 and f"formation {fname!r}" in out


@pytest.mark.slow  # compiles into a fresh cache
def test_simulate_keeps_the_users_names(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HYBRIDFORM_CACHE", str(tmp_path / "cache"))
    path = _model(tmp_path, ["line-1", "line_1", "dreieck-ä", "线", "a__b"])
    out_json = tmp_path / "run.json"
    code, out, _ = _run(capsys, ["simulate", path, "--json", str(out_json)])
    assert code == 0
    assert out.startswith(f"{MODEL_NAME}: ")
    data = json.loads(out_json.read_text(encoding="utf-8"))
    known = {"line-1", "line_1", "dreieck-ä", "线", "a__b"}
    for e in data["events"]:
        assert e["from"] in known and e["to"] in known


@pytest.mark.parametrize("fname", ["line-1", "line_1", "dreieck-ä", "线", "a__b", "two words"])
def test_certify_chooses_between_names_that_look_alike(tmp_path, capsys, fname):
    path = _model(tmp_path, ["line-1", "line_1", "dreieck-ä", "线", "a__b", "two words"])
    code, out, _ = _run(capsys, ["certify", path, "--formation", fname, "--level", "global"])
    assert code in (0, 1)
    assert f"formation {fname!r}" in out


# The CJK name has no glyph in matplotlib's default font: the figures label it F4 and the
# captions say so, so matplotlib never warns "Glyph … missing" (pytest makes warnings errors).
@pytest.mark.slow  # compiles into a fresh cache
def test_report_with_certificates_keeps_the_users_names(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HYBRIDFORM_CACHE", str(tmp_path / "cache"))
    forms = ["line-1", "line_1", "dreieck-ä", "线", "a__b"]
    path = _model(tmp_path, forms)
    out_dir = tmp_path / "rep"
    code, out, _ = _run(capsys, ["report", path, "--out", str(out_dir), "--certify", "band", "--no-png", "--quiet"])
    assert code == 0
    assert out.strip().endswith("index.html")
    md = (out_dir / "report.md").read_text(encoding="utf-8")
    html = (out_dir / "index.html").read_text(encoding="utf-8")
    for name in forms + ROBOT_NAMES:
        assert name in md
    assert "dreieck-ä" in html and "线" in html
    certs = json.loads((out_dir / "certificate.json").read_text(encoding="utf-8"))
    assert sorted(c["formation"] for c in certs) == sorted(forms)


def test_undrawable_names_are_labelled_in_figures_and_written_in_captions(tmp_path):
    """A formation and a robot named in CJK and emoji: figures use F2 / #3 (no boxes, no
    glyph warning — pytest turns warnings into errors), captions map them to the names."""
    import dataclasses
    import re

    import synthetic

    from hybridform.reporting import _plots as plots
    from hybridform.reporting._writer import write_report

    model, traj = synthetic.run(synthetic.model(line_name="ライン🚀"), t_final=4.0)
    model = dataclasses.replace(model, team=dataclasses.replace(model.team, names=("a", "b", "ロボ")))
    traj = dataclasses.replace(traj, mode_names=tuple(f.name for f in model.formations))
    assert plots.figure_names(model) == [("F2", "ライン🚀"), ("#3", "ロボ")]
    assert plots.formation_label(model, 0) == "triangle" and plots.robot_label(model, 0) == "a"
    index = write_report(model, traj, tmp_path / "r", figure_formats=("svg", "png"))
    page = index.read_text(encoding="utf-8")
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page, re.S)
    assert captions and all("shown as F2 = ライン🚀, #3 = ロボ." in c for c in captions)


def test_a_dollar_in_a_name_is_drawn_not_typeset():
    import synthetic

    from hybridform.reporting import _plots as plots

    model = synthetic.model(triangle_name="cost $x$")
    assert plots.formation_label(model, 0) == r"cost \$x\$"  # matplotlib's escape: drawn as "cost $x$"


@pytest.mark.parametrize(("name", "why"), [
    ("", "an empty name"), ("   ", "an empty name"), ("a\nb", "control character '\\n'"),
    ("red\x1b[31m", "control character '\\x1b'"), ("nul\x00", "control character '\\x00'"),
    ("x" * 101, "101 characters long, more than 100"),
])
def test_names_that_break_output_are_refused(name, why):
    import dataclasses

    import synthetic

    import hybridform as hf

    base = synthetic.model()
    for bad, field in ((dataclasses.replace(base, name=name), "name"),
                       (dataclasses.replace(base, formations=(dataclasses.replace(base.formations[0], name=name),)
                                            + base.formations[1:]), "formations."),
                       (dataclasses.replace(base, team=dataclasses.replace(base.team, names=("a", name, "c"))),
                        "team.names[2]")):
        with pytest.raises(hf.ModelError) as err:
            hf.validate(bad)
        # "" itself was refused before, by the older non-empty rules of formations and robot names
        assert any(p.field.startswith(field.split("[")[0]) and (why in p.message or (not name and "non-empty" in
                                                                                      p.message))
                   for p in err.value.problems), str(err.value)


def test_cjk_and_emoji_names_are_accepted():
    import dataclasses

    import synthetic

    import hybridform as hf

    base = synthetic.model()
    ok = dataclasses.replace(base, name="ロボット🤖", team=dataclasses.replace(base.team, names=("α", "线", "🚀")))
    assert hf.validate(ok) is ok
