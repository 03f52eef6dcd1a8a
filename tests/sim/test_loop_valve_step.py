"""The loop check and the design of a law with a state of its own (the valve step's spool estimate,
docs/valve_step.md): the linearised loop is the simulated loop's, and the design chooses k4 too."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.sim.design import design, designed_model
from arcgen.sim.loopcheck import check_step, corner_rig, corners
from arcgen.hydraulics.model import ValveSpec, load_model, parse_model
from arcgen.sim.linear import MARGINAL, _Loop, law_linear, loop_plant, operating_point
from arcgen.sim.sensors import SensorConfig

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")
VALVE_STEP = EXAMPLE.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1)
SPEC = parse_model(VALVE_STEP, "valve_step.yaml")


@pytest.fixture(scope="module")
def step(tmp_path_factory):
    folder = tmp_path_factory.mktemp("valve_step")
    return arcgen.load(build(SPEC, folder).path, backend="python")


def test_the_linearised_loop_with_the_spool_estimate_is_the_simulated_loop(step):
    """From a small offset of the operating point, the nonlinear sampled loop (the rig's plant and
    sensors, the generated step with its spool estimate carried) follows (A + B·C)^k of the
    linearisation, the law's own state included: the difference of an offset run and a run from the
    operating point itself, over 300 samples, to 3 % of the offset. Cruising at 0.1 m/s (at rest
    the valve sits at the switch of the orifice law's branches, xv = 0, where the loop is only
    piecewise linear); the 3 % is the operating point's own drift, 3 cm in 300 samples."""
    speed = 0.1
    corner = corners(SPEC, (ValveSpec(1, 10.0),), speeds=(0.0,))[2]  # θ1 nominal, θ3 min
    rig, sensors, dt = corner_rig(SPEC, corner), SensorConfig.rig(), SPEC.controller.Ts
    plant = loop_plant(SPEC.plant, rig, sensors, dt, speed)
    law = law_linear(step, plant)
    assert law.ks.shape == (1,) and law.gs.shape == (1, 1)
    a, b, c = law.loop(plant)
    closed = a + np.outer(b, c)
    modes = np.linalg.eigvals(closed)
    assert np.all(np.abs(modes[np.abs(modes - 1.0) > MARGINAL]) < 1.0)  # z = 1: states no input reaches

    loop = _Loop(step, SPEC.plant, rig, sensors, dt)
    n = plant.a.shape[0]
    state = operating_point(SPEC.plant, rig, speed)
    x0 = np.concatenate((state, loop.settled_memory(state), [plant.spool]))  # the plant, estimator, xv_hat
    offset = np.zeros_like(x0)
    offset[0], offset[2] = 2e-6, 2e3  # 2 µm and 20 mbar
    x = np.stack((x0 + offset, x0), axis=1)
    dx_linear = offset.copy()
    worst = 0.0
    for k in range(300):
        ref = np.zeros((2, 5))
        ref[:, 0], ref[:, 1] = speed * k * dt, speed
        _, y = loop.plant_sample(x[:n], np.zeros(2))
        r = step.step_batch(ref=ref, y=y, theta_hat=np.tile(step.theta0, (2, 1)), xv_hat=x[n:].T)
        advanced, _ = loop.plant_sample(x[:n], np.asarray(r.xv_raw, dtype=float))
        x = np.vstack((advanced, np.asarray(r.xv_hat_next, dtype=float).reshape(1, 2)))
        dx_linear = closed @ dx_linear
        worst = max(worst, abs((x[0, 0] - x[0, 1]) - dx_linear[0]) / offset[0])
    assert worst < 0.03, worst


def test_the_loop_check_of_the_valve_step_holds_where_the_papers_law_does_not(step):
    """The paper's gains, the paper's 10 Hz first-order valve: the valve step's worst corner keeps
    a margin (> 35°) where the paper's law has none (a growing mode or < 0°)."""
    ours = check_step(SPEC, step).worst
    paper = check_step(load_model(ROOT / "examples" / "swing_arm.yaml"),
                       arcgen.load(ROOT / "generated" / "swing_arm", backend="python")).worst
    assert ours.margins.stable and ours.phase_margin > 35.0, ours
    assert not paper.margins.stable or paper.phase_margin < 0.0, paper


def test_design_chooses_k4_and_writes_it_into_the_valve_step_mapping():
    valves = (ValveSpec(1, 10.0),)
    result = design(SPEC, valves, 40.0)
    assert set(result.gains) == {"kp", "k2", "k3", "k4"}
    assert result.check.worst.phase_margin >= 40.0 and result.check.worst.margins.stable
    text = designed_model(VALVE_STEP, "valve_step.yaml", result, valves)
    designed = parse_model(text, "designed.yaml")
    assert designed.controller.valve_step.k4 == pytest.approx(result.gains["k4"], rel=1e-12)
    assert designed.controller.kp == pytest.approx(result.gains["kp"], rel=1e-12)
    # higher gains than the paper's law reaches at the same corners and target (it reaches none)
    assert min(result.gains.values()) > 19.0


def test_the_law_as_a_function_of_its_gains_is_the_generated_valve_step(step):
    """ParametricLaw of the valve step at the model's own gains (k4 among them) equals the built
    step's xv_raw and xv_hat_next to 1e-12 (relative to max(1, |value|)) at 300 random points."""
    from arcgen.sim.design import ParametricLaw

    c = SPEC.controller
    law = ParametricLaw(SPEC).at({"kp": c.kp, "k2": c.k2, "k3": c.k3, "k4": c.valve_step.k4})
    rng = np.random.default_rng(19)
    n = 300
    arrays = {"ref": rng.normal(size=(n, 5)) * [0.1, 0.3, 3.0, 30.0, 300.0],
              "y": np.column_stack([rng.uniform(-0.2, 0.2, n), rng.normal(size=n) * 0.3,
                                    rng.uniform(0.0, SPEC.plant.Ps, n), rng.uniform(0.0, SPEC.plant.Ps, n)]),
              "theta_hat": np.tile(SPEC.theta0, (n, 1)) * rng.uniform(0.8, 1.2, (n, 6)),
              "xv_hat": rng.uniform(-10.0, 10.0, (n, 1))}
    expected, got = step.step_batch(**arrays), law.step_batch(**arrays)
    for name in ("xv_raw", "xv_hat_next"):
        e, g = np.asarray(getattr(expected, name), dtype=float).ravel(), np.asarray(getattr(got, name)).ravel()
        assert np.max(np.abs(g - e) / np.maximum(1.0, np.abs(e))) < 1e-12, name


def test_with_a_second_order_valve_the_valve_step_has_a_design_where_the_papers_law_has_none():
    """The second-order 15 Hz valve (ζ 1): every gain of the paper's law leaves a growing mode at some
    corner; the valve step (steps 3 and 4) holds every corner, its inner gains on a faster ray."""
    from arcgen.sim.design import DesignError

    second = 'valve: {order: 2, bandwidth: "15 Hz", damping: 1.0}'
    paper_text = EXAMPLE.replace('valve: {order: 1, bandwidth: "10 Hz"}', second, 1)
    assert paper_text != EXAMPLE
    valves = (ValveSpec(2, 15.0, 1.0),)
    with pytest.raises(DesignError, match="every gain leaves a growing mode"):
        design(parse_model(paper_text, "paper2.yaml"), valves, 15.0)
    ours = parse_model(paper_text.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s", k5: "150 1/s"}\n',
                                          1), "valve2.yaml")
    result = design(ours, valves, 15.0)
    assert set(result.gains) == {"kp", "k2", "k3", "k4", "k5"}
    worst = result.check.worst
    assert worst.margins.stable and worst.phase_margin >= 15.0
    assert result.gains["k5"] > result.gains["k4"] > result.gains["kp"]
