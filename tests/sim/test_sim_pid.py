"""The PIV&F motion controller and its tuning (arcgen.sim.pid, arcgen.sim.tuning)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.sim.experiments import slow_move
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.sim.pid_start import coarse_substeps
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point
from arcgen.sim import vendor_tuning
from arcgen.sim.tuning import TuningSettings, cached_or_tuned, committed_results, rms_errors, tune_pid, tuning_key
from arcgen.sim.vendor_tuning import VendorSettings

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
DT = SPEC.controller.Ts
GAINS = PIVFGains(SGP=100.0, SGI=50.0, SGV=2.0, SGVF=25.0, SGAF=0.5)


def test_pivf_law() -> None:
    """u = SGP·e + SGI·∫e − SGV·ẋ + SGVF·ẋd + SGAF·ẍd with e = x1d − x1, ∫ by rectangles of Ts."""
    pid = PIVF([GAINS], DT)
    pid.reset(1)
    ref = np.array([[0.01, 0.1, 0.2, 0.0]])
    y = np.array([[0.008, 0.09, 0.0, 0.0]])
    e = 0.002
    u1 = pid.command(ref, y)[0]
    assert u1 == pytest.approx(100 * e + 50 * DT * e - 2 * 0.09 + 25 * 0.1 + 0.5 * 0.2)
    u2 = pid.command(ref, y)[0]
    assert u2 - u1 == pytest.approx(50 * DT * e)


def test_output_saturates_and_the_integrator_does_not_wind_up() -> None:
    pid = PIVF([GAINS], DT)
    pid.reset(1)
    far = np.array([[1.0, 0.0, 0.0, 0.0]])
    y = np.zeros((1, 4))
    for _ in range(1000):
        u = pid.command(far, y)[0]
    assert u == 10.0
    assert pid.integral[0] == 0.0  # held while saturated in the direction of e
    back = np.array([[-0.001, 0.0, 0.0, 0.0]])
    assert pid.command(back, y)[0] == pytest.approx(100 * -0.001 + 50 * DT * -0.001)


def test_each_row_has_its_own_gains() -> None:
    pid = PIVF([GAINS, dataclasses.replace(GAINS, SGP=200.0)], DT)
    pid.reset(2)
    u = pid.command(np.array([[0.01, 0, 0, 0]] * 2), np.zeros((2, 4)))
    assert u[1] - u[0] == pytest.approx(100 * 0.01)
    with pytest.raises(ValueError):
        pid.reset(3)


SHORT = point_to_point("short", (-0.01, 0.01), 0.1, 0.2, 2.0, dwell=0.1)
SMALL = TuningSettings(seed=3, population=5, elite=5, generations=1, fine_generations=0)


def test_tuning_is_reproducible_cached_and_keeps_its_best_candidate(tmp_path) -> None:
    plant = PlantConfig.realistic(SPEC, SPEC.plant.m)
    args = (SPEC.plant, plant, SensorConfig.rig(), SHORT, DT, SPEC.controller.xv_max, SMALL, 5)
    cached, source = cached_or_tuned(tmp_path, *args)
    assert source == "tuned"
    again, source = cached_or_tuned(tmp_path, *args)
    assert source == "cache" and again == cached
    fresh = tune_pid(*args)
    assert fresh == cached  # the same inputs give the same search and the same gains
    assert fresh.evaluations == 2 * 5 + 5 and len(fresh.history_mm) == 3
    assert fresh.history_mm[1] <= fresh.history_mm[0] and fresh.history_mm[-1] == fresh.rms_mm
    tuned_on = dataclasses.replace(plant, substeps=coarse_substeps(SPEC.plant, plant, DT, 0.1))  # its integration
    rms = rms_errors(SPEC.plant, tuned_on, SensorConfig.rig(), SHORT, DT, SPEC.controller.xv_max, [fresh.gains], 5)
    assert rms[0] * 1e3 == pytest.approx(fresh.rms_mm, rel=1e-12)
    assert tuning_key(*args[:6], dataclasses.replace(SMALL, seed=4), 5) != fresh.key


def test_shipped_gains_are_for_the_shipped_plant_and_reproduce_their_error() -> None:
    """pid_tuned.json holds the tuning of the paper study's exact inputs (key), and its gains
    give the stored RMS error on the slow move when simulated again (with the tuning's integration,
    pid_start.coarse_substeps; `arcgen sim` integrates with the rig's own and agrees to 1e-4)."""
    plant = PlantConfig.realistic(SPEC, SPEC.plant.m)
    key = tuning_key(SPEC.plant, plant, SensorConfig.rig(), slow_move(), DT, SPEC.controller.xv_max,
                     TuningSettings(), 1)
    shipped = committed_results()
    assert key in shipped, "retune: arcgen sim examples/swing_arm.yaml --retune, then ship the cache file"
    record = shipped[key]
    gains = PIVFGains(**record["gains"])
    tuned_on = dataclasses.replace(plant, substeps=coarse_substeps(SPEC.plant, plant, DT, 0.1))
    rms = rms_errors(SPEC.plant, tuned_on, SensorConfig.rig(), slow_move(), DT, SPEC.controller.xv_max, [gains], 1)
    assert rms[0] * 1e3 == pytest.approx(record["rms_mm"], rel=1e-9)


QUICK = VendorSettings(sgp_start=40.0, sgp_steps=10, sgv_steps=6, sgi_steps=6, feedforward_grid=5,
                       move=(-0.05, 0.05))


def test_vendor_procedure_gives_a_clean_step_and_stops_where_the_next_rung_is_not(tmp_path) -> None:
    """Steps 3 and 4 of the procedure: the final SGP, SGV, SGI settle a step with ≤ 10 % overshoot
    and no ringing; one more ×1.25 of SGP (with SGI = 0) overshoots more than 5 % or rings."""
    plant = PlantConfig.realistic(SPEC, SPEC.plant.m)
    args = (SPEC.plant, plant, SensorConfig.rig(), DT, SPEC.controller.xv_max, QUICK)
    tuned, source = vendor_tuning.cached_or_tuned(tmp_path, *args)
    assert source == "tuned" and len(tuned.log) == 7
    again, source = vendor_tuning.cached_or_tuned(tmp_path, *args)
    assert source == "cache" and again == tuned
    g = tuned.gains
    assert min(g.SGP, g.SGV, g.SGVF) > 0 and g.SGI >= 0 and g.SGAF >= 0
    rig = vendor_tuning._Rig(*args)
    final, pd_next = rig.steps([g, PIVFGains(g.SGP * QUICK.sgp_ratio, 0.0, g.SGV, 0.0, 0.0)])
    assert final[0] <= QUICK.overshoot_pid and not final[1]
    assert pd_next[0] > QUICK.overshoot_pd or pd_next[1]


def test_shipped_vendor_gains_are_for_the_shipped_rig() -> None:
    key = vendor_tuning.vendor_key(SPEC.plant, PlantConfig.realistic(SPEC, SPEC.plant.m), SensorConfig.rig(), DT,
                                   SPEC.controller.xv_max, VendorSettings())
    assert key in vendor_tuning.committed_results(), "retune: arcgen sim examples/swing_arm.yaml --retune"
