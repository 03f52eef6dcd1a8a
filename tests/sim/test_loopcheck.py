"""The loop check (arcgen.sim.loopcheck): the generated law's margins at every corner, in the build's
output and manifest, and in agreement with the simulated rig's linearised loop."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import arcgen
from arcgen.cli import main
from arcgen.sim.loopcheck import WARN_PHASE_MARGIN, check_step, pressure_loop
from arcgen.hydraulics.model import ValveSpec, load_model, nominal_theta
from arcgen.sim.linear import loop_margins
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
STEP = arcgen.load(ROOT / "generated" / "swing_arm", backend="python")
CHECK = check_step(SPEC, STEP)


def _variant(tmp_path: Path, old: str, new: str, name: str = "arm.yaml") -> Path:
    text = MODEL.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def test_loop_gain_is_theta3_times_k3_over_theta3min_plus_the_alpha2_rate_term() -> None:
    """Constant gains at rest: ∂α3/∂PL = −k3/θ3min − θ̂1·(kp/θ̂1 + k2/θ1min)/θ̂3 (α3, α̇2c of ARC_SPEC §2):
    which gains and bounds set the loop."""
    loop = pressure_loop(SPEC, STEP)
    c = SPEC.controller
    th1, th3 = c.theta[0].init, c.theta[2].init
    rate = th1 * (c.kp / th1 + c.k2 / c.theta[0].min) / th3
    theta3 = nominal_theta(SPEC.plant, SPEC.scaling)[2]
    assert loop.from_k3 == pytest.approx(c.k3 / c.theta[2].min, rel=1e-12)
    assert loop.from_alpha2_rate == pytest.approx(rate, rel=1e-6)
    assert loop.gain == pytest.approx(theta3 * (c.k3 / c.theta[2].min + rate), rel=1e-6)


def test_every_corner_is_checked_once() -> None:
    """3 θ1 × 2 θ3 × (rest, ±cruise) for the model's one valve."""
    labels = [r.corner.label() for r in CHECK.rows]
    assert len(labels) == 18 == len(set(labels))
    assert {r.corner.theta1 for r in CHECK.rows} == {"min", "nominal", "max"}
    assert {r.corner.theta3 for r in CHECK.rows} == {"min", "max"}
    assert {r.corner.speed for r in CHECK.rows} == {0.0, 0.3, -0.3}
    assert {r.corner.valve for r in CHECK.rows} == {SPEC.plant.valve}


def test_the_model_corner_nearest_the_rig_agrees_with_the_simulated_rigs_margin_within_10_degrees() -> None:
    """The check's nominal-θ1, θ3min corner at rest (the controller's own model (6), one sample of delay)
    and the simulated rig at rest (LuGre friction, air, leakage: βe 2.4e8 with 1 % air sits near the
    θ3min bound; no computation delay) differ by less than 10° of phase margin."""
    corner = next(r for r in CHECK.rows if (r.corner.theta1, r.corner.theta3, r.corner.speed) == ("nominal", "min", 0.0))
    rig = loop_margins(STEP, SPEC.plant, PlantConfig.realistic(SPEC, SPEC.plant.m), SensorConfig.rig(), SPEC.controller.Ts)
    assert corner.margins.phase_margin_deg == pytest.approx(rig.phase_margin_deg, abs=10.0)
    assert corner.margins.stable and rig.stable


def test_the_worst_corner_of_the_paper_gains_is_the_light_arm_and_the_build_warns(tmp_path, capsys) -> None:
    """The paper's gains with the spec's bounds: the light arm (θ1max) is below WARN_PHASE_MARGIN, so
    `arcgen build` prints the worst corner on stdout and one warning line on stderr, and still builds."""
    worst = CHECK.worst
    assert worst.corner.theta1 == "max" and worst.phase_margin < WARN_PHASE_MARGIN
    assert main(["build", str(MODEL), "--out", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    line = next(x for x in out.splitlines() if "loop check:" in x)
    assert "worst of 18 corners" in line and worst.corner.label() in line
    assert len(err.strip().splitlines()) == 1 and err.startswith("arcgen: swing_arm.yaml: warning: ")
    manifest = json.loads((tmp_path / "swing_arm" / "manifest.json").read_text())
    recorded = manifest["loop_check"]
    assert recorded["worst"] == worst.corner.label() and len(recorded["corners"]) == 18
    assert recorded["delay_samples"] == 1 and recorded["valve_declared"] is True


def test_margins_prints_the_whole_table(tmp_path, capsys) -> None:
    assert main(["build", str(MODEL), "--out", str(tmp_path), "--margins"]) == 0
    out = capsys.readouterr().out
    assert sum(1 for x in out.splitlines() if x.startswith("θ1 ")) == 18


def test_lower_gains_on_a_faster_valve_pass_silently_and_a_model_without_a_valve_says_what_it_assumed(
        tmp_path, capsys) -> None:
    """kp = k2 = k3 = 5 1/s on a first-order 30 Hz valve hold 30° at every corner: no warning. Without
    plant.valve the check assumes the paper's first-order 10 Hz valve and says so."""
    low = MODEL.read_text().replace('kp: "19 1/s"', 'kp: "5 1/s"').replace('k2: "19 1/s"', 'k2: "5 1/s"') \
        .replace('k3: "19 1/s"', 'k3: "5 1/s"')
    fast = tmp_path / "fast.yaml"
    fast.write_text(low.replace('valve: {order: 1, bandwidth: "10 Hz"}', 'valve: {order: 1, bandwidth: "30 Hz"}'))
    assert main(["build", str(fast), "--out", str(tmp_path / "a")]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "first-order 30 Hz" in out
    none = tmp_path / "none.yaml"
    none.write_text(low.replace('  valve: {order: 1, bandwidth: "10 Hz"}', "  # no valve"))
    assert main(["build", str(none), "--out", str(tmp_path / "b")]) == 0
    assert "assumed the paper's first-order 10 Hz" in capsys.readouterr().out


def test_a_second_order_valve_is_worse_than_a_first_order_one_at_the_same_bandwidth() -> None:
    first = check_step(SPEC, STEP, [ValveSpec(1, 15.0)]).worst
    second = check_step(SPEC, STEP, [ValveSpec(2, 15.0, 1.0)]).worst
    assert second.badness() > first.badness()
