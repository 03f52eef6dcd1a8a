"""`arcgen design`: gains from the loop's margins, checked on the generated code of the file it writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.cli import main
from arcgen.sim.design import GAINS, ParametricLaw, design_valves, round_down
from arcgen.sim.loopcheck import check_build
from arcgen.hydraulics.model import ValveSpec, load_model

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)


def test_the_law_as_a_function_of_its_gains_is_the_generated_step() -> None:
    """ParametricLaw at the model's own gains equals the built step's xv_raw to 1e-12 (relative to
    max(1, |xv_raw|)) at 300 random points over the stroke, speeds, pressures and reference."""
    step = arcgen.load(ROOT / "generated" / "swing_arm", backend="python")
    law = ParametricLaw(SPEC).at({g: getattr(SPEC.controller, g) for g in GAINS})
    rng = np.random.default_rng(16)
    n = 300
    ref = rng.normal(size=(n, 4)) * [0.1, 0.3, 3.0, 30.0]
    y = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.normal(size=n) * 0.3,
                         rng.uniform(0.0, SPEC.plant.Ps, n), rng.uniform(0.0, SPEC.plant.Ps, n)])
    theta = np.tile(SPEC.theta0, (n, 1)) * rng.uniform(0.8, 1.2, (n, 6))
    expected = np.asarray(step.step_batch(ref, y, theta).xv_raw)
    got = law.step_batch(ref=ref, y=y, theta_hat=theta).xv_raw
    assert np.max(np.abs(got - expected) / np.maximum(1.0, np.abs(expected))) < 1e-12


def test_round_down_keeps_three_digits_towards_zero() -> None:
    assert [round_down(v) for v in (7.378, 19.0, 0.12349, 1234.9)] == pytest.approx([7.37, 19.0, 0.123, 1230.0])


def test_the_valves_of_a_design_are_every_combination_of_the_ranges_ends() -> None:
    valves, _ = design_valves(SPEC, (8.0, 25.0), [1, 2], (0.7, 1.0))
    assert set(valves) == {ValveSpec(1, 8.0), ValveSpec(1, 25.0), ValveSpec(2, 8.0, 0.7), ValveSpec(2, 8.0, 1.0),
                           ValveSpec(2, 25.0, 0.7), ValveSpec(2, 25.0, 1.0)}
    assert design_valves(SPEC, None, None, None)[0] == (SPEC.plant.valve,)


NARROW = (MODEL.read_text()
          .replace('theta1: {min: "0.94873 m/s^2", max: "5.6924 m/s^2", gamma: 0.01}   # m in [6000, 1000] kg',
                   'theta1: {min: "1.1385 m/s^2", max: "3.7949 m/s^2", gamma: 0.01}   # m in [5000, 1500] kg')
          .replace('theta3: {min: "0.48052 1/s", max: "1.2013 1/s"}                    # beta_e in [2e8, 5e8] Pa',
                   'theta3: {min: "0.48052 1/s", max: "0.84091 1/s"}                   # beta_e in [2e8, 3.5e8] Pa'))


def test_design_writes_gains_whose_generated_code_holds_the_margin_at_every_corner(tmp_path, capsys) -> None:
    """The swing arm with bounds m ∈ [1500, 5000] kg, βe ∈ [2e8, 3.5e8] Pa, its first-order 10 Hz valve
    and 40°: the written file changes only kp, k2, k3 (each with a comment) and a header; its
    generated step holds 40° and no growing mode at all 18 corners; the θ bounds are named as what
    limits (the light-arm corner)."""
    model = tmp_path / "narrow.yaml"
    model.write_text(NARROW)
    assert NARROW != MODEL.read_text()
    out = tmp_path / "designed.yaml"
    assert main(["design", str(model), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    designed = load_model(out)
    check = check_build(designed, arcgen.hydraulics.pipeline.build(designed, tmp_path / "build").path)
    assert check.passes(40.0), check.table()
    assert "θ bounds, not the gains, limit" in printed and "θ1max/θ1min = 3.33" in printed
    before = [x for x in NARROW.splitlines()]
    after = [x for x in out.read_text().splitlines() if not x.startswith("# ") or x in before]
    changed = [(a, b) for a, b in zip(before, after) if a != b]
    assert len(before) == len(after) and [a.split(":")[0].strip() for a, _ in changed] == ["kp", "k2", "k3"]
    assert all("# arcgen design: worst phase margin" in b for _, b in changed)
    gains = [getattr(designed.controller, g) for g in GAINS]
    assert all(1.0 < g < 19.0 for g in gains)  # the paper's 19 do not hold 40° at the light arm


@pytest.mark.parametrize("arguments, says", [
    (["--valve-order", "3"], "--valve-order '3': expected 1, 2 or 1,2"),
    (["--valve-bandwidth", "25..8"], "needs 0 < LO <= HI"),
    (["--valve-bandwidth", "10 m"], "expected a frequency"),
    (["--phase-margin", "95"], "must be between 0 and 90"),
])
def test_bad_design_options_are_one_line_and_write_nothing(tmp_path, capsys, arguments, says) -> None:
    out = tmp_path / "designed.yaml"
    assert main(["design", str(MODEL), "--out", str(out), "--quiet", *arguments]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and says in err
    assert not out.exists()


def test_the_spec_bounds_refuse_40_degrees_and_say_the_most_any_gain_reaches(tmp_path, capsys) -> None:
    """The example as shipped (m ∈ [1000, 6000] kg, βe ∈ [2e8, 5e8] Pa, first-order 10 Hz): no gains
    hold 40° at the light-arm, stiff-oil corner; asked for 40°, the line says the most reachable and
    what to ask."""
    out = tmp_path / "designed.yaml"
    assert main(["design", str(MODEL), "--out", str(out), "--quiet", "--phase-margin", "40"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the most is" in err and "ask for --phase-margin" in err
    assert "limited at θ1 max, θ3 max" in err and not out.exists()


def test_without_a_target_the_design_is_for_the_most_the_corners_hold_and_says_so(tmp_path, capsys) -> None:
    """No --phase-margin and the default 40° out of reach: the design is for the most reachable margin
    (rounded down), with one warning naming it and what would hold more; the file is written."""
    out = tmp_path / "designed.yaml"
    assert main(["design", str(MODEL), "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    warning, on_rig = [line for line in captured.err.splitlines() if "warning" in line]
    assert "40° is out of reach" in warning and "designed for 29°" in warning and "valve step" in warning
    # and at the gains 29° allows (kp 2.38 1/s) the moves do not settle on the simulated rig: said too
    assert "on the simulated rig the designed law ends the" in on_rig and "the tracking does not settle" in on_rig
    designed = load_model(out)
    assert "worst phase margin" in out.read_text() and designed.controller.kp < 19.0


def test_no_gains_for_a_valve_far_too_slow_is_one_line_naming_the_corner(tmp_path, capsys) -> None:
    out = tmp_path / "designed.yaml"
    assert main(["design", str(MODEL), "--out", str(out), "--quiet", "--valve-order", "2",
                 "--valve-bandwidth", "1.5", "--valve-damping", "0.2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no gains" in err and "limited at θ1" in err
    assert not out.exists()
