"""Theorem 1 in closed loop: the generated controller on a plant with the model's exact structure.

The plant is `PlantConfig.ideal` (constant βe, the square-root orifice law, no valve dynamics,
no friction or leakage beyond the model's), the sensors are exact, θ̂ starts inside its bounds and
the true θ lies inside them too. The controller uses `gain_form: theorem` with both ε terms.

A. With a disturbance |d̃| ≤ δd, V = ½·w2·z2² + ½·w3·z3² stays under the bound (20),
   V(t) ≤ exp(−λV·t)·V(0) + εV/λV·(1 − exp(−λV·t)), λV = 2·min(k2, k3), εV = w2·ε2 + w3·ε3.
B. With parametric uncertainty only, the tracking error goes to zero (the DRC keeps an offset).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import ThetaSpec, load_model
from arcgen.sim.closed_loop import Run, simulate
from arcgen.sim.controllers import AdaptiveController, drc_variant, generated_step
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
DELTA_D = 0.2  # m/s²
# θ1 for m in [1778, 2846] kg, θ2 = dn in [-0.5, 0.5] m/s², θ3 for βe in [2.1e8, 2.9e8] Pa; the
# leakage parameters are 0 in the plant, inside their bounds. θ1, θ2 adapted.
THETA = (ThetaSpec(2.5874, 2.0, 3.2, 0.5), ThetaSpec(0.0, -0.5, 0.5, 0.5), ThetaSpec(0.65111, 0.55, 0.75, 0.0),
         ThetaSpec(0.0, -1e-3, 1e-2, 0.0), ThetaSpec(0.0, -1e-3, 1e-2, 0.0), ThetaSpec(0.0, -1e-3, 1e-2, 0.0))
MOVE = point_to_point("move", (-0.05, 0.0), vmax=0.05, amax=0.2, jmax=2.0, dwell=0.5, dwell_start=0.2)
# True mass, βe, dn; disturbance amplitude and frequency; initial position.
DISTURBED = [
    dict(mass=2500.0, beta_e=2.4e8, dn=0.3, disturbance=0.18, disturbance_hz=1.5, x0=-0.0496),
    dict(mass=1900.0, beta_e=2.9e8, dn=-0.4, disturbance=0.19, disturbance_hz=4.0, x0=-0.0504),
    dict(mass=2800.0, beta_e=2.3e8, dn=0.0, disturbance=0.20, disturbance_hz=0.7, x0=-0.0497),
]


@pytest.fixture(scope="module")
def theorem_spec():
    base = load_model(MODEL)
    controller = dataclasses.replace(base.controller, gain_form="theorem", eps2=0.02, eps3=5.0,
                                     delta_d=DELTA_D, theta=THETA)
    return dataclasses.replace(base, name="swing_arm_theorem", controller=controller)


@pytest.fixture(scope="module")
def arc(theorem_spec, tmp_path_factory):
    return generated_step(theorem_spec, tmp_path_factory.mktemp("theorem"), "python")


def _runs(spec, cases, controller="ARC", trajectory=MOVE):
    runs = []
    for case in cases:
        case = dict(case)
        x0 = case.pop("x0", None)
        runs.append(Run("theorem", controller, trajectory, PlantConfig.ideal(spec, substeps=2, **case), 0, x0=x0))
    return runs


def _check_preconditions(spec, logs) -> None:
    """What Theorem 1 assumes of the closed loop, so that a pass means something."""
    c, p = spec.controller, spec.plant
    lo, hi = np.array([t.min for t in c.theta]), np.array([t.max for t in c.theta])
    for log in logs:
        assert log.status == 0  # no saturation, no clamping, no fault
        pressures = log.state[:, 2:4]
        assert pressures.min() > p.Pr + c.dp_min and pressures.max() < p.Ps - c.dp_min  # (5) unfloored
        assert np.all(log.theta >= lo) and np.all(log.theta <= hi)
        assert abs(log.run.plant.disturbance) <= c.delta_d


def test_lyapunov_function_stays_under_bound_20(theorem_spec, arc) -> None:
    c = theorem_spec.controller
    logs = simulate(_runs(theorem_spec, DISTURBED), {"ARC": AdaptiveController(arc)}, theorem_spec.plant,
                    SensorConfig.ideal(), c.Ts)
    _check_preconditions(theorem_spec, logs)
    lam = 2.0 * min(c.k2, c.k3)
    eps_v = c.w2 * c.eps2 + c.w3 * c.eps3
    for log in logs:
        v = 0.5 * c.w2 * log.z[:, 0] ** 2 + 0.5 * c.w3 * log.z[:, 1] ** 2
        decay = np.exp(-lam * log.t)
        bound = decay * v[0] + eps_v / lam * (1.0 - decay)
        assert v[0] > 0.0
        worst = int(np.argmax(v - bound))
        assert np.all(v <= bound * (1 + 1e-12)), (
            f"V = {v[worst]:.4g} > bound {bound[worst]:.4g} at t = {log.t[worst]:.3f} s")


def test_parametric_uncertainty_only_gives_zero_final_error(theorem_spec, arc, tmp_path) -> None:
    """No disturbance, wrong mass, βe and dn: ARC's error dies out after the move; the DRC
    (same law, Γ = 0) keeps a static offset from the unknown dn, so the adaptation is what does it."""
    drc = generated_step(drc_variant(theorem_spec), tmp_path, "python")
    long_rest = point_to_point("move", (-0.05, 0.0), vmax=0.05, amax=0.2, jmax=2.0, dwell=2.5, dwell_start=0.2)
    cases = [dict(mass=2500.0, beta_e=2.4e8, dn=0.3), dict(mass=1900.0, beta_e=2.9e8, dn=-0.4)]
    runs = _runs(theorem_spec, cases, "ARC", long_rest) + _runs(theorem_spec, cases, "DRC", long_rest)
    logs = simulate(runs, {"ARC": AdaptiveController(arc), "DRC": AdaptiveController(drc)}, theorem_spec.plant,
                    SensorConfig.ideal(), theorem_spec.controller.Ts)
    _check_preconditions(theorem_spec, logs)
    last = round(0.2 / theorem_spec.controller.Ts)
    for log in logs:
        transient = np.abs(log.error).max()
        final = np.abs(log.error[-last:]).max()
        if log.run.controller == "ARC":
            assert final < 0.01 * transient, f"final {final * 1e3:.4f} mm, transient {transient * 1e3:.4f} mm"
        else:
            assert final > 0.5 * transient
