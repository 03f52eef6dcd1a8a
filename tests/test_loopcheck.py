"""The build-time loop check (arcgen.loopcheck): the pressure loop's gain against the valve."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from arcgen.build import build
from arcgen.cli import main
from arcgen.loopcheck import pressure_loop
from arcgen.model import load_model, nominal_theta

MODEL = Path(__file__).resolve().parents[1] / "examples" / "swing_arm.yaml"


def _with_valve(tmp_path: Path, bandwidth: str) -> Path:
    text = MODEL.read_text().replace('  Pr: "0 psi"', f'  valve_bandwidth: "{bandwidth}"\n  Pr: "0 psi"', 1)
    assert "valve_bandwidth" in text
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    return path


def test_loop_gain_is_theta3_times_k3_over_theta3min_plus_the_alpha2_rate_term(tmp_path) -> None:
    """Constant gains at rest: ∂α3/∂PL = −k3/θ3min − θ̂1·(kp/θ̂1 + k2/θ1min)/θ̂3 (α3, α̇2c of ARC_SPEC §2)."""
    spec = load_model(MODEL)
    loop = pressure_loop(spec, build(spec, tmp_path).path)
    c = spec.controller
    th1, th3 = c.theta[0].init, c.theta[2].init
    rate = th1 * (c.kp / th1 + c.k2 / c.theta[0].min) / th3
    theta3 = nominal_theta(spec.plant, spec.scaling)[2]
    assert loop.from_k3 == pytest.approx(c.k3 / c.theta[2].min, rel=1e-12)
    assert loop.from_alpha2_rate == pytest.approx(rate, rel=1e-6)
    assert loop.gain == pytest.approx(theta3 * (c.k3 / c.theta[2].min + rate), rel=1e-6)


def test_build_warns_in_one_line_when_the_valve_is_far_too_slow(tmp_path, capsys) -> None:
    model = _with_valve(tmp_path, "3 Hz")
    assert main(["build", str(model), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("arcgen: warning: arm.yaml: ")
    for needle in ("valve_bandwidth = 3 Hz", "k3/θ3min = 19/0.24026", "k2/θ1min = 19/0.94873", "rad/s"):
        assert needle in err[0]
    assert (tmp_path / "out" / "swing_arm" / "manifest.json").is_file()  # it still builds


def test_build_is_silent_for_the_example_and_for_a_fast_enough_valve(tmp_path, capsys) -> None:
    assert main(["build", str(MODEL), "--out", str(tmp_path / "a")]) == 0
    assert capsys.readouterr().err == ""
    spec = load_model(MODEL)
    gain = pressure_loop(spec, tmp_path / "a" / spec.name).gain
    fast_enough = math.ceil(gain / (2 * math.pi)) + 1
    assert main(["build", str(_with_valve(tmp_path, f"{fast_enough} Hz")), "--out", str(tmp_path / "b")]) == 0
    assert capsys.readouterr().err == ""
