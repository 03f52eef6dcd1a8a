"""controller.velocity_cutoff and controller.velocity_observer: the velocity estimate the step is fed
(the DAQ's filtered difference of the position, or its pressure-aided observer) is a setting of the
model file that the loop check, design and the simulated rig all assume; it is not part of the law,
so a build with it generates the same step."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import arcgen
from arcgen.hydraulics.arc import arc_law
from arcgen.hydraulics.model import ModelError, parse_model
from arcgen.sim.loopcheck import check_step
from arcgen.sim.sensors import RIG_CUTOFF_HZ, SensorConfig

ROOT = Path(__file__).resolve().parents[2]
SWING_ARM = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")


def with_cutoff(value: str, key: str = "velocity_cutoff", text: str = SWING_ARM) -> str:
    return text.replace('  kp: "19 1/s"', f"  {key}: {value}\n  kp: \"19 1/s\"", 1)


def with_observer(value: str, text: str = SWING_ARM) -> str:
    return with_cutoff(value, "velocity_observer", text)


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


def test_the_observer_key_makes_the_rigs_estimate_the_pressure_aided_observer_and_not_the_law() -> None:
    base = parse_model(SWING_ARM, "swing_arm.yaml")
    spec = parse_model(with_observer('"40 Hz"'), "swing_arm.yaml")
    assert spec.controller.velocity_observer == 40.0 and spec.controller.velocity_cutoff is None
    sensors = SensorConfig.rig(spec)
    assert (sensors.velocity, sensors.observer_hz) == ("observer", 40.0)
    assert sensors == dataclasses.replace(SensorConfig.rig(base), velocity="observer", observer_hz=40.0)
    assert arc_law(spec).step.outputs == arc_law(base).step.outputs


def test_the_loop_check_assumes_the_observer_the_file_gives() -> None:
    """The same built step checked against the 15 Hz filter and the 40 Hz observer: the observer carries
    the acceleration without the filter's lag, so the worst corner's loop crosses over well above the
    filtered loop's (its margins in the design test below)."""
    step = arcgen.load(ROOT / "generated" / "swing_arm", backend="python")
    difference = check_step(parse_model(SWING_ARM, "swing_arm.yaml"), step).worst.margins
    observer = check_step(parse_model(with_observer('"40 Hz"'), "swing_arm.yaml"), step).worst.margins
    assert observer.crossover_hz is not None and difference.crossover_hz is not None
    assert observer.crossover_hz > 1.5 * difference.crossover_hz, (difference, observer)


@pytest.mark.parametrize(("text", "problem"), [
    (with_observer('"40 Hz"', with_cutoff('"20 Hz"')), "give velocity_cutoff (a filtered difference) or "
                                                       "velocity_observer (a pressure-aided observer), not both"),
    (with_observer('"200 Hz"'), "must be below 1/(2π Ts) = 159.2 Hz"),
    (with_observer('"40 m"'), "controller.velocity_observer"),
    (with_observer("0"), "controller.velocity_observer"),
])
def test_a_bad_observer_is_one_line_naming_the_key(text: str, problem: str) -> None:
    with pytest.raises(ModelError) as error:
        parse_model(text, "arm.yaml")
    message = str(error.value)
    assert "\n" not in message and "controller.velocity_observer" in message and problem in message, message


def second_order(text: str, valve_step: bool) -> str:
    """The swing arm with the second-order 15 Hz, ζ 1 valve and the 40 Hz observer (with the valve step)."""
    line = next(x for x in text.splitlines() if x.lstrip().startswith("valve:"))
    text = text.replace(line, line.split("valve:")[0] + 'valve: {order: 2, bandwidth: "15 Hz", damping: 1}', 1)
    if valve_step:
        text = text.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s", k5: "150 1/s"}\n', 1)
    return with_observer('"40 Hz"', text)


def test_with_the_observer_the_valve_step_holds_40_degrees_on_the_second_order_valve_at_higher_gains() -> None:
    """beyond-the-paper.md: a second-order 15 Hz valve; the DAQ's 40 Hz pressure-aided observer. Both laws
    are designed for 40° at every corner; the valve step's outer gains are several times the paper law's."""
    from arcgen.sim.design import design, design_valves

    gains = {}
    for valve_step in (False, True):
        spec = parse_model(second_order(SWING_ARM, valve_step), "swing_arm.yaml")
        result = design(spec, design_valves(spec, None, None, None)[0], 40.0)
        assert result.check.worst.phase_margin >= 40.0 and result.check.worst.margins.stable
        gains[valve_step] = result.gains
    assert min(gains[True][k] for k in ("kp", "k2", "k3")) > 4.0 * max(gains[False][k] for k in ("kp", "k2", "k3"))
