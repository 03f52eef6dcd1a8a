"""controller.velocity_cutoff: the velocity estimate the step is fed (the DAQ's filtered difference of
the position) is a setting of the model file that the loop check, design and the simulated rig all
assume; it is not part of the law, so a build with it generates the same step."""

from __future__ import annotations

from pathlib import Path

import pytest

import arcgen
from arcgen.hydraulics.arc import arc_law
from arcgen.hydraulics.model import ModelError, parse_model
from arcgen.sim.loopcheck import check_step
from arcgen.sim.sensors import RIG_CUTOFF_HZ, SensorConfig

ROOT = Path(__file__).resolve().parents[2]
SWING_ARM = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")


def with_cutoff(value: str) -> str:
    return SWING_ARM.replace('  kp: "19 1/s"', f"  velocity_cutoff: {value}\n  kp: \"19 1/s\"", 1)


def test_without_the_key_the_rig_keeps_its_own_estimate() -> None:
    spec = parse_model(SWING_ARM, "swing_arm.yaml")
    assert spec.controller.velocity_cutoff is None
    assert SensorConfig.rig(spec).velocity_cutoff_hz == RIG_CUTOFF_HZ == SensorConfig.rig().velocity_cutoff_hz


def test_the_key_sets_the_simulated_rigs_estimate_and_not_the_law() -> None:
    base = parse_model(SWING_ARM, "swing_arm.yaml")
    spec = parse_model(with_cutoff('"60 Hz"'), "swing_arm.yaml")
    assert spec.controller.velocity_cutoff == 60.0
    assert SensorConfig.rig(spec).velocity_cutoff_hz == 60.0
    assert arc_law(spec).step.outputs == arc_law(base).step.outputs


def test_the_loop_check_assumes_the_estimate_the_file_gives() -> None:
    """A faster estimate lags less at the crossover: the worst corner's phase margin grows (the same
    built step, the paper's gains, checked against both files)."""
    step = arcgen.load(ROOT / "generated" / "swing_arm", backend="python")
    margins = {}
    for text in (SWING_ARM, with_cutoff('"60 Hz"')):
        spec = parse_model(text, "swing_arm.yaml")
        margins[spec.controller.velocity_cutoff] = check_step(spec, step).worst.margins
    slow, fast = margins[None], margins[60.0]
    assert slow.phase_margin_deg is not None and fast.phase_margin_deg is not None
    assert fast.phase_margin_deg > slow.phase_margin_deg + 1.0, (slow, fast)


@pytest.mark.parametrize(("value", "problem"), [
    ('"600 Hz"', "must be below the sampling's Nyquist frequency 1/(2 Ts) = 500 Hz, got 600 Hz"),
    ('"60 m"', "controller.velocity_cutoff"),
    ("-5", "controller.velocity_cutoff"),
])
def test_a_bad_cutoff_is_one_line_naming_the_key(value: str, problem: str) -> None:
    with pytest.raises(ModelError) as error:
        parse_model(with_cutoff(value), "arm.yaml")
    message = str(error.value)
    assert "\n" not in message and "controller.velocity_cutoff" in message and problem in message, message
