"""``hybridform certify``: exit codes, JSON output, --verify, input errors."""

from __future__ import annotations

import json
import pathlib

import pytest
from cases import BAD_CHAIN  # recurring test models and oracles (tests/cases.py)

from hybridform.cli._program import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHAIN = str(ROOT / "models" / "chain3_limited_range.toml")
TRIANGLE = str(ROOT / "models" / "triangle_limited_range.toml")
FIG5 = str(ROOT / "models" / "fig5_line_triangle.toml")


NO_SENSING = """
name = "no-sensing"
[team]
robots = 3
dynamics = "single_integrator"
initial = [[0.0, 0.0], [1.2, 0.1], [2.1, 0.6]]
[formations.chain]
distances = [[1, 2, 1.0], [2, 3, 1.0]]
"""


@pytest.mark.parametrize("level", ["pointwise", "global", "band"])
def test_certified_exit_0_and_json(tmp_path, capsys, level):
    out = tmp_path / "cert.json"
    assert main(["certify", CHAIN, "--formation", "chain", "--level", level, "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["certified"] is True and data["level"] == level
    assert "CERTIFIED" in capsys.readouterr().out
    assert not list(tmp_path.glob(".cert-*"))  # the temporary file was renamed away
    assert main(["certify", "--verify", str(out), CHAIN]) == 0


def test_not_certified_exit_1_with_counterexample(tmp_path, capsys):
    model = tmp_path / "bad.toml"
    model.write_text(BAD_CHAIN)
    out = tmp_path / "c.json"
    assert main(["certify", str(model), "--level", "global", "--json", str(out)]) == 1
    data = json.loads(out.read_text())
    assert data["certified"] is False
    assert len(data["counterexample"]["positions"]) == 3
    assert "NOT CERTIFIED" in capsys.readouterr().out
    # the saved refutation re-checks (and is still "not certified": exit 1)
    assert main(["certify", "--verify", str(out), str(model)]) == 1
    assert capsys.readouterr().out.startswith("VERIFIED (not certified):")


def test_local_on_a_chain_is_a_verdict_not_an_error(tmp_path, capsys):
    """A 3-robot chain has 2 edges, fewer than 2N − 3 = 3: its target is not infinitesimally
    rigid (one flex, so V stays 0 along a bending), so no local certificate exists — a
    negative verdict that names the rigidity rank, not an error."""
    out = tmp_path / "local.json"
    assert main(["certify", CHAIN, "--level", "local", "--json", str(out)]) == 1
    cert = json.loads(out.read_text(encoding="utf-8"))
    assert cert["certified"] is False and cert["margin"] is None
    rigidity = next(c for c in cert["checks"] if c["name"] == "rigidity")
    assert rigidity["passed"] is False and rigidity["value"] == 2  # the rank, 2 < 2N - 3 = 3
    assert "rank 2 < 2N-3 = 3" in capsys.readouterr().out


def test_no_sensing_is_invalid_input(tmp_path, capsys):
    model = tmp_path / "ns.toml"
    model.write_text(NO_SENSING)
    assert main(["certify", str(model), "--level", "band"]) == 2
    err = capsys.readouterr().err
    assert "sensing" in err and "fix" in err and len(err.strip().splitlines()) == 1


def test_unknown_formation_is_invalid_input(capsys):
    assert main(["certify", FIG5, "--formation", "square", "--level", "band"]) == 2
    err = capsys.readouterr().err
    assert "square" in err and "triangle" in err


def test_ambiguous_formation_and_missing_level(capsys):
    assert main(["certify", FIG5, "--level", "band"]) == 2
    assert "--formation" in capsys.readouterr().err
    assert main(["certify", CHAIN]) == 2
    assert "--level" in capsys.readouterr().err


def test_bad_at_and_bad_level(capsys):
    assert main(["certify", CHAIN, "--level", "pointwise", "--at", "0", "0", "1"]) == 2
    assert "--at" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["certify", CHAIN, "--level", "everywhere"])
    assert e.value.code == 2


def test_verify_rejects_garbage(tmp_path, capsys):
    p = tmp_path / "x.json"
    p.write_text("{not json")
    assert main(["certify", "--verify", str(p), CHAIN]) == 2
    p.write_text(json.dumps({"level": "band"}))
    assert main(["certify", "--verify", str(p), CHAIN]) == 2
    assert main(["certify", "--verify", str(tmp_path / "missing.json"), CHAIN]) == 2


def test_pointwise_at(tmp_path, capsys):
    """The pointwise claim at --at, re-derived here in numpy from the certificate's gains:
    every sensed edge e = (i, k) has dW_e/dt = ⟨g_ik, ẋ_i − ẋ_k⟩ ≤ −margin ‖g_ik‖², with
    g_ik = ∂W_ik/∂x_i = 8 τ (‖x_i − x_k‖² − Δ²)(x_i − x_k) and the range-limited flow
    ẋ_i = −Σ_k γ_ik g_ik; the margin is the tightest edge's ratio (equality there)."""
    import numpy as np

    import hybridform as hf

    out = tmp_path / "pw.json"
    at = [0.0, 0.0, 1.2, 0.0, 0.5, 1.0]
    assert main(["certify", TRIANGLE, "--level", "pointwise", "--at", *map(str, at), "--json", str(out)]) == 0
    cert = json.loads(out.read_text(encoding="utf-8"))
    model = hf.load(TRIANGLE)
    f, delta = model.formations[0], model.sensing.range
    x = np.array(at).reshape(3, 2)
    gamma = np.zeros((3, 3))
    for g in cert["gains"]:
        gamma[g["robot"] - 1, g["neighbor"] - 1] = g["gamma"]
    grad = {}
    for (i, k), d, tau in zip(f.pairs, f.distances, f.weights, strict=True):
        if np.linalg.norm(x[i] - x[k]) <= delta:
            grad[(i, k)] = 8 * tau * (np.sum((x[i] - x[k]) ** 2) - d * d) * (x[i] - x[k])
            grad[(k, i)] = -grad[(i, k)]
    xdot = np.array([-sum(gamma[i, k] * grad[(i, k)] for k in range(3) if (i, k) in grad) for i in range(3)])
    ratios = [-(grad[(i, k)] @ (xdot[i] - xdot[k])) / (grad[(i, k)] @ grad[(i, k)]) for i, k in f.pairs]
    assert len(ratios) == 3  # every pair within δ = 1.6 m at these positions
    # the certifier's margin is the tightest ratio (float evaluation of the same sums: 1e-9 relative)
    assert cert["certified"] is True and cert["margin"] == pytest.approx(min(ratios), rel=1e-9)
    assert f"margin {cert['margin']:.6g}" in capsys.readouterr().out


def test_robot_gain_max_in_the_model_file(tmp_path, capsys):
    from hybridform import ModelError, load

    text = pathlib.Path(TRIANGLE).read_text().replace("[sensing]", "[certify]\nrobot_gain_max = [0.5, 0.8, 1.0]\n\n[sensing]")
    p = tmp_path / "rb.toml"
    p.write_text(text)
    m = load(p)
    assert m.certify.robot_gain_max == (0.5, 0.8, 1.0)
    assert main(["certify", str(p), "--level", "local"]) == 0
    out = capsys.readouterr().out
    assert "status optimal" in out and "robot_gain_max" in out
    p.write_text(text.replace("[0.5, 0.8, 1.0]", "[0.5, 0.01, 1.0]"))
    with pytest.raises(ModelError, match="robot_gain_max"):
        load(p)
    p.write_text(text.replace("[0.5, 0.8, 1.0]", "[0.5, 0.8]"))
    with pytest.raises(ModelError, match="expected 3"):
        load(p)


# -- progress on stderr ---------------------------------------------------------------------
def test_quick_run_prints_no_progress(capsys):
    # the chain certifies in well under the 2 s threshold: stderr stays empty
    assert main(["certify", CHAIN, "--formation", "chain", "--level", "band"]) == 0
    assert capsys.readouterr().err == ""


def test_slow_stage_prints_progress_lines(capsys, monkeypatch):
    # a fake slow stage: building the formation functions takes 0.5 s, above a threshold
    # lowered to 0.2 s (the 2 s default would make the test slow); later stages are shown too
    # (the chain declares its gains: no LP, the band level goes straight to the branch-and-bound)
    import time

    import hybridform.certification._context as context_mod
    import hybridform.cli._certify_verb as verb

    real = context_mod.build_formation

    def slow_build(*args, **kwargs):
        time.sleep(0.5)
        return real(*args, **kwargs)

    monkeypatch.setattr(context_mod, "build_formation", slow_build)
    monkeypatch.setattr(verb, "PROGRESS_AFTER_S", 0.2)
    assert main(["certify", CHAIN, "--formation", "chain", "--level", "band", "--no-sos"]) == 0
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    # the timer shows the stage still running at 0.2 s; then each new stage, with the elapsed time
    assert lines[0].startswith("certify: building the formation functions, ") and lines[0].endswith(" s elapsed")
    assert any(ln.startswith("certify: interval branch-and-bound (2/2 edges), ") for ln in lines)
    assert "certify:" not in cap.out  # progress never mixes into the result on stdout
