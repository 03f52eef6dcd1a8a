"""The controller-independent feasibility bound (arcgen.sim.feasibility): its steady opening is the plant's
own steady state, it is zero where the valve keeps up, and it stays below what real closed loops reach."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.plant import Plant, PlantConfig
from arcgen.sim import feasibility
from arcgen.sim.experiments import fast_move, paper_experiments, slow_move
from arcgen.sim.sensors import SensorConfig
from arcgen.sweep.batch import BatchTask, run_batch
from arcgen.sweep.draws import draws, parse_varies
from arcgen.sweep.feasibility import SWEEP_VARIES
from arcgen.sweep.plan import base_plant
from arcgen.sweep.robustness import SURVIVAL_LIMIT_MM

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)


@pytest.mark.parametrize(("opening", "load_force"), [(6.0, -3000.0), (-4.0, 2500.0)])
def test_the_needed_opening_is_the_plants_own_steady_state(opening: float, load_force: float) -> None:
    """The numpy plant held at a constant opening against a constant load settles to a speed; the formula's
    opening for that speed and the force it then makes (friction less the load) is the one held."""
    config = PlantConfig(mass=500.0, friction="smooth", b=3000.0, Fc=300.0, Fs=300.0, v_smooth=1e-3,
                         kq1=SPEC.plant.kq1, kq2=SPEC.plant.kq2, beta_e=SPEC.plant.beta_e,
                         xv_limit=10.0, load_force=load_force, Pr=3.0e5, substeps=4)
    plant = Plant(SPEC.plant, [config])
    state = plant.initial_state(np.array([0.0]))
    u = np.array([opening])
    dt = 1e-3
    for k in range(3000):
        state = plant.advance(k * dt, state, u, dt)
    speed = state[1].copy()
    assert abs(float(plant.derivative(0.0, state, u)[1, 0])) < 1e-6  # settled: no acceleration left
    assert np.sign(speed[0]) == np.sign(opening) and abs(speed[0]) > 0.05
    rigs = feasibility.Rigs.of(SPEC.plant, [config], 10.0)
    force = rigs.friction(speed) - rigs.external(np.array(0.0))
    assert force == pytest.approx(SPEC.plant.A1 * state[2] - SPEC.plant.A2 * state[3], rel=1e-6)
    assert float(rigs.opening_needed(speed, force)[0]) == pytest.approx(opening, rel=1e-6)
    # the fully open valve's speed limit under that force is the opening's speed scaled up
    direction = np.sign(speed)
    assert float(rigs.speed_limit(force, direction)[0]) == pytest.approx(abs(speed[0]) * 10.0 / abs(opening), rel=1e-6)


def test_a_slow_move_on_a_light_rig_needs_no_more_than_the_valve_has() -> None:
    rigs = feasibility.Rigs.of(SPEC.plant, [PlantConfig.realistic(SPEC, 1500.0)], SPEC.controller.xv_max)
    b = feasibility.bound(rigs, slow_move(SPEC), SPEC.controller.Ts)
    assert not b.infeasible.any()
    assert np.abs(b.opening).max() < 0.5 * SPEC.controller.xv_max
    assert b.rms_mm[0] == 0.0 and b.max_mm[0] == 0.0


def test_the_fast_move_outruns_the_valve_of_a_heavy_rig_only() -> None:
    configs = [PlantConfig.realistic(SPEC, m) for m in (2200.0, 5000.0)]
    b = feasibility.bound(feasibility.Rigs.of(SPEC.plant, configs, SPEC.controller.xv_max), fast_move(SPEC),
                          SPEC.controller.Ts)
    assert list(b.infeasible.any(axis=0)) == [False, True]
    assert b.rms_mm[0] == 0.0 and b.rms_mm[1] > 0.1
    threshold = feasibility.threshold_mass(SPEC, configs[0], fast_move(SPEC))
    assert 2200.0 < threshold < 5000.0


def test_the_bound_stays_below_what_the_closed_loops_reach_on_heavy_draws() -> None:
    """Two of the sweep's heaviest draws (ARC and DRC fail their fast move there): the bound on the RMS error
    and on the peak error is below each law's measured one, and not trivially zero."""
    all_draws = draws(1, 256, parse_varies(SWEEP_VARIES))
    masses = np.array([d.as_dict()["m"] for d in all_draws])
    picked = tuple(all_draws[i] for i in np.argsort(masses)[::-1][[0, 60]])
    fast = paper_experiments(SPEC, 0)[2]
    base = base_plant(SPEC, None)
    task = BatchTask(spec=SPEC, experiments=(fast,), draws=picked, controllers=("ARC", "DRC"), backend="c",
                     base_plant=base, sensors=SensorConfig.rig(SPEC), pid_gains=None)
    records = run_batch(task).records
    from arcgen.sim.rig import true_rig

    configs = [true_rig(base, SPEC.plant, d.as_dict(), fast.mass) for d in picked]
    rigs = feasibility.Rigs.of(SPEC.plant, configs, SPEC.controller.xv_max)
    b = feasibility.bound(rigs, fast.trajectory, SPEC.controller.Ts)
    lagged = feasibility.bound(rigs, fast.trajectory, SPEC.controller.Ts, valve_lag=True)
    assert np.all(lagged.rms_mm >= b.rms_mm) and np.all(lagged.max_mm >= b.max_mm)  # the valve's lag only adds
    for r in records:
        i = [d.index for d in picked].index(r.draw)
        assert r.metric("rms_error_mm") > SURVIVAL_LIMIT_MM  # the law fails this draw
        assert 0.1 < b.rms_mm[i] <= lagged.rms_mm[i] <= r.metric("rms_error_mm")
        assert lagged.max_mm[i] <= r.metric("max_abs_error_mm")


def test_the_full_opening_is_the_command_limit_unless_a_second_order_spool_overshoots_it() -> None:
    config = PlantConfig.realistic(SPEC, 2200.0).replace(xv_limit=12.0)
    assert feasibility.full_opening(config, 10.0) == 10.0
    assert feasibility.full_opening(config.replace(valve_order=2), 10.0) == 12.0
    assert feasibility.full_opening(config.replace(xv_limit=8.0), 10.0) == 8.0
