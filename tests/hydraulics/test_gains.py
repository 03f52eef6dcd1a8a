"""A gain by name (arcgen.hydraulics.gains), as design and tune use it: the file's key at `path` is the
gain `value` reads, and `with_values` gives the model that writing the file there gives."""

from __future__ import annotations

from pathlib import Path

import pytest

from arcgen.hydraulics.gains import path, value, with_values
from arcgen.hydraulics.model import parse_model
from arcgen.hydraulics.model_text import replace

ROOT = Path(__file__).resolve().parents[2]
TEXT = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8").replace(
    '  kp: "19 1/s"', '  valve_step: {k4: "60 1/s"}\n  kp: "19 1/s"', 1)


@pytest.mark.parametrize(("name", "written", "si"), [
    ("kp", '"23.5 1/s"', 23.5), ("k3", "7.25", 7.25), ("k4", '"81 1/s"', 81.0),
    ("gamma1", "0.0169", 0.0169), ("gamma2", "0.5", 0.5),
])
def test_a_gain_written_at_its_path_is_the_gain_with_values_sets(name: str, written: str, si: float) -> None:
    spec = parse_model(TEXT, "arm.yaml")
    edited = parse_model(replace(TEXT, {path(name): (written, "")}, source="arm.yaml"), "arm.yaml")
    assert value(edited, name) == pytest.approx(si, rel=1e-15)
    assert value(spec, name) != pytest.approx(si)
    assert with_values(spec, {name: value(edited, name)}).controller == edited.controller


def test_several_gains_at_once_touch_nothing_else() -> None:
    spec = parse_model(TEXT, "arm.yaml")
    changed = with_values(spec, {"kp": 30.0, "k4": 90.0, "gamma2": 0.02})
    assert (value(changed, "kp"), value(changed, "k4"), value(changed, "gamma2")) == (30.0, 90.0, 0.02)
    assert changed.controller.theta[0] == spec.controller.theta[0] and changed.plant == spec.plant
    assert (changed.controller.k2, changed.controller.valve_step.w4) == (spec.controller.k2, spec.controller.valve_step.w4)
