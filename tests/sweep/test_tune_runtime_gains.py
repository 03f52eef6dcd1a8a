"""`arcgen tune`'s run-time gains: in the compiled loop the tuned gains are inputs of ARC's step,
derived and compiled once for the whole search; a candidate's records equal those of the step built
with its gains as constants (the model file's way) to rounding: the RMS and largest errors to
RELATIVE, the final-window mean error (a mean of small errors of both signs) to FINAL_MM, the
saturated fraction, divergence and status bits exactly."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from arcgen.hydraulics.gains import with_values
from arcgen.hydraulics.model import load_model, parse_model
from arcgen.sweep import batch
from arcgen.sweep.draws import parse_varies
from arcgen.sweep.plan import sweep_spec
from arcgen.sweep.sweep import tasks_of
from arcgen.sweep.tune import score

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
EXAMPLE = MODEL.read_text(encoding="utf-8")
VALVE_STEP = parse_model(EXAMPLE.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1),
                         "valve_step.yaml")
THEOREM = parse_model(EXAMPLE.replace("gain_form: constant", "gain_form: theorem", 1), "theorem.yaml")
VARIES = parse_varies(["m=uniform(1500,5000)", "valve_hz=uniform(8,25)", "kq_scale=uniform(0.95,1.05)"])
NAMES = ("kp", "k2", "k3", "gamma1", "gamma2")
# the README example's tuned gains, and others a decade and more away from the model file's
CANDIDATES = ({"kp": 14.71, "k2": 34.62, "k3": 27.61, "gamma1": 0.0169, "gamma2": 0.01392},
              {"kp": 41.3, "k2": 7.7, "k3": 55.0, "gamma1": 0.12, "gamma2": 0.0031})
RELATIVE = 1e-12
VALVE_RELATIVE, VALVE_FINAL_MM = 1e-8, 1e-8  # k4 (test_the_valve_steps_k4_as_a_run_time_gain_runs_as_...)
FINAL_MM = 1e-12


def records(sweep, gains: dict[str, float], runtime: tuple[str, ...]):
    candidate = dataclasses.replace(sweep, spec=with_values(sweep.spec, gains), runtime_gains=runtime)
    return [r for task in tasks_of(candidate, sweep.n_draws) for r in batch.run_batch(task).records]


def assert_same_records(built, runtime, relative: float = RELATIVE, final_mm: float = FINAL_MM) -> None:
    assert len(built) == len(runtime) > 0
    for a, b in zip(built, runtime, strict=True):
        where = f"draw {a.draw} {a.experiment}"
        assert (a.draw, a.experiment, a.controller, a.values) == (b.draw, b.experiment, b.controller, b.values)
        for name in ("rms_error_mm", "max_abs_error_mm"):
            assert b.metric(name) == pytest.approx(a.metric(name), rel=relative, abs=0.0), f"{where} {name}"
        assert abs(b.metric("final_error_mm") - a.metric("final_error_mm")) <= final_mm, where
        for name in ("saturated_fraction", "diverged", "status_bits"):
            assert b.metric(name) == a.metric(name), f"{where} {name}"


@pytest.mark.parametrize("spec", [load_model(MODEL), VALVE_STEP, THEOREM], ids=["paper", "valve_step", "theorem"])
def test_a_candidate_with_run_time_gains_runs_as_the_built_controller(spec) -> None:
    sweep = sweep_spec(spec, "paper", None, VARIES, 3, 1, ("ARC",), "c", None, None, None)
    for gains in CANDIDATES:
        built, runtime = records(sweep, gains, ()), records(sweep, gains, NAMES)
        assert_same_records(built, runtime)
        assert dataclasses.astuple(score(runtime, 5.0)) == pytest.approx(dataclasses.astuple(score(built, 5.0)),
                                                                         rel=RELATIVE, abs=0.0)
    # one controller code for every candidate: derived and compiled once
    codes = {id(batch.runtime_code(with_values(spec, g), NAMES)) for g in CANDIDATES}
    assert len(codes) == 1
    code = batch.runtime_code(spec, NAMES)
    assert code.gains == NAMES and "const swing_arm_real gains[5]" in dict(code.sources)["swing_arm.h"]


def test_the_built_step_is_unchanged_by_the_run_time_path() -> None:
    """The step of a build takes no gains: `controller_code` (a build's C) has none, the run-time one has
    the tuned gains as its last input array."""
    spec = load_model(MODEL)
    built = batch.controller_code(spec)
    assert built.gains == () and "gains" not in dict(built.sources)["swing_arm.h"]
    law = batch.runtime_law(spec, ("kp", "gamma2"))
    assert [a.name for a in law.inputs] == ["ref", "y", "theta_hat", "gains"]
    assert [s.name for s in law.inputs[-1].symbols] == ["kp", "gamma2"]


def test_the_valve_steps_k4_as_a_run_time_gain_runs_as_the_built_controller() -> None:
    """`arcgen tune --tune kp,k4`: the valve step's k4 an input of the compiled step like the others. The
    built step folds k4 into its constants (the command's 1/(2π·k4·τv)-like factors), the run-time one
    divides by it: a few ulp a step, which 15 000 samples of closed loop carry to VALVE_RELATIVE (and the
    final-window mean to VALVE_FINAL_MM)."""
    sweep = sweep_spec(VALVE_STEP, "paper", None, VARIES, 2, 1, ("ARC",), "c", None, None, None)
    names = ("kp", "k4")
    for gains in ({"kp": 14.71, "k4": 28.2}, {"kp": 24.0, "k4": 60.0}):
        assert_same_records(records(sweep, gains, ()), records(sweep, gains, names), VALVE_RELATIVE, VALVE_FINAL_MM)
