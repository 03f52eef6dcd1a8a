"""The linearised sampled loop (arcgen.sim.linear): it is the simulated loop's, it agrees with the
build-time loop check, and it tells the valve models apart."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.sim.loopcheck import pressure_loop
from arcgen.hydraulics.model import load_model
from arcgen.sim.linear import _Loop, linearise, loop_margins, operating_point
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig

ROOT = Path(__file__).resolve().parents[2]
SPEC = load_model(ROOT / "examples" / "swing_arm.yaml")
BUILD = ROOT / "generated" / "swing_arm"
STEP = arcgen.load(BUILD, backend="python")
DT = SPEC.controller.Ts
RIG = PlantConfig.realistic(SPEC, SPEC.plant.m)
SECOND_ORDER = dataclasses.replace(RIG, valve_order=2, valve_hz=15.0, valve_damping=1.0)


@pytest.mark.parametrize("speed, tolerance", [(0.0, 0.02), (0.1, 0.05)])
def test_linear_model_predicts_the_noiseless_loop_near_its_operating_point(speed: float, tolerance: float) -> None:
    """40 samples from a small pressure and velocity perturbation: the nonlinear loop (the
    simulator's own sensors, generated step and plant) and A + BC agree to 2 % of the largest
    deviation at rest, 5 % cruising (the law is not at its own equilibrium there: with θ̂2 = 0 and
    no friction in its model the nominal run drifts off the operating point)."""
    sensors = SensorConfig.rig()
    a, b, c = linearise(STEP, SPEC.plant, RIG, sensors, DT, speed)
    loop = _Loop(STEP, SPEC.plant, RIG, sensors, DT)
    state = operating_point(SPEC.plant, RIG, speed)
    x0 = np.concatenate((state, loop.settled_memory(state)))
    delta = np.zeros_like(x0)
    delta[1], delta[2] = 2.0e-5, 4.0e2
    nominal, perturbed = x0[:, None].copy(), (x0 + delta)[:, None].copy()
    closed = a + np.outer(b, c)
    linear = delta.copy()
    simulated, predicted = [], []
    for k in range(40):
        ref = np.array([state[0] + speed * k * DT, speed, 0.0, 0.0])
        both = np.hstack((nominal, perturbed))
        _, command = loop.sample(both, ref, np.zeros(2))
        both, _ = loop.sample(both, ref, command)
        nominal, perturbed = both[:, :1], both[:, 1:]
        linear = closed @ linear
        simulated.append(perturbed[:4, 0] - nominal[:4, 0])
        predicted.append(linear[:4])
    simulated, predicted = np.array(simulated), np.array(predicted)
    for i in (1, 2, 3):  # velocity, P1, P2 over the 40 samples
        assert np.abs(simulated[:, i] - predicted[:, i]).max() <= tolerance * np.abs(predicted[:, i]).max()


def test_with_an_ideal_valve_the_loop_crosses_over_at_the_loop_checks_gain() -> None:
    """The plant of the model's own structure, exact states, no valve: L ≈ K/s near the crossover,
    with K = θ3·|∂α3/∂PL| of `arcgen.sim.loopcheck` (an independent derivative of α3, in P1 alone:
    within 15 %, since the command moves both chambers and the load with them)."""
    gain = pressure_loop(SPEC, STEP).gain
    margins = loop_margins(STEP, SPEC.plant, PlantConfig.ideal(SPEC), SensorConfig.ideal(), DT)
    assert margins.crossover_hz == pytest.approx(gain / (2.0 * math.pi), rel=0.15)


@pytest.mark.parametrize("sensors", [SensorConfig.rig(), SensorConfig(), SensorConfig.ideal()],
                         ids=["observer", "difference", "exact"])
def test_the_second_order_valve_leaves_no_phase_margin_the_first_order_one_does(sensors: SensorConfig) -> None:
    """At rest with the paper's gains and the spec's revised bounds (βe ≥ 2e8 Pa), whatever the
    velocity estimate: the first-order 10 Hz valve keeps more than 15° and a damped loop mode; the
    15 Hz, ζ = 1 second-order valve sits at the limit, within 8° of none, its loop mode at 9–14 Hz
    with |ζ| < 0.06 (ARC_SPEC §4: "the paper's gains sit at the valve's limit")."""
    first = loop_margins(STEP, SPEC.plant, RIG, sensors, DT)
    second = loop_margins(STEP, SPEC.plant, SECOND_ORDER, sensors, DT)
    assert first.phase_margin_deg > 15.0 and first.stable
    assert abs(second.phase_margin_deg) < 8.0 and abs(second.mode_damping) < 0.06
    assert 9.0 < second.mode_hz < 14.0