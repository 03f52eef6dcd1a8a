"""One batch of (experiment, controller, rig) runs (arcgen.sim.experiments.simulate_cases)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from arcgen.hydraulics.model import load_model
from arcgen.sim.experiments import Case, Experiment, run_metrics, simulate_cases
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
PSI = 6894.757293168
MOVE = Experiment("nudge", point_to_point("nudge", (0.0, 0.02), 0.1, 0.2, 2.0, dwell=0.1), 2200.0, 3)
GAINS = (PIVFGains(135.0, 2000.0, 3.7, 30.0, 0.3), PIVFGains(60.0, 100.0, 2.0, 25.0, 0.1))


def _pid(gains):
    return lambda n: PIVF(list(gains[:n]), SPEC.controller.Ts, SPEC.controller.xv_max)


def test_rigs_and_gains_of_one_batch_give_the_runs_they_give_alone() -> None:
    base = PlantConfig.realistic(SPEC, 2200.0)
    rigs = (dataclasses.replace(base, Ps=1200 * PSI, load_force=150.0, kq1=0.95 * base.kq1),
            dataclasses.replace(base, mass=4000.0, Ps=2000 * PSI, b=3000.0, valve_hz=20.0))
    cases = [Case(MOVE, "PID", rig, seed=s) for rig, s in zip(rigs, (5, 6))]
    together = simulate_cases(SPEC, cases, {"PID": _pid(GAINS)}, SensorConfig())
    for i, case in enumerate(cases):
        alone = simulate_cases(SPEC, [case], {"PID": _pid(GAINS[i:])}, SensorConfig())[0]
        np.testing.assert_allclose(together[i].error, alone.error, rtol=0, atol=1e-12)
        assert together[i].run.plant == case.rig and together[i].run.seed == case.seed
    assert abs(together[0].error[-1] - together[1].error[-1]) > 1e-6


def test_saturated_fraction_counts_samples_at_the_command_limit() -> None:
    rig = dataclasses.replace(PlantConfig.realistic(SPEC, 2200.0), Ps=400 * PSI)  # too weak a supply
    fast = Experiment("dash", point_to_point("dash", (0.0, -0.05), 0.3, 3.0, 30.0, dwell=0.2), 2200.0, 3)
    log = simulate_cases(SPEC, [Case(fast, "PID", rig)], {"PID": _pid(GAINS)}, SensorConfig())[0]
    metrics = run_metrics(log, SPEC.controller.xv_max)
    expected = np.mean(np.abs(log.xv) >= SPEC.controller.xv_max * (1 - 1e-9))
    assert metrics["saturated_fraction"] == expected and 0.0 < expected < 1.0
