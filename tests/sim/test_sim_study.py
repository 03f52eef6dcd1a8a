"""`arcgen sim` end to end on the paper's study (C backend, shipped PID gains, the default rig),
and the orderings the paper reports."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import arcgen.cli.sim as sim_cli
from arcgen.cli import main
from arcgen.hydraulics.model import load_model
from arcgen.sim.controllers import AdaptiveController, drc_variant, generated_step
from arcgen.sim.experiments import Experiment, run_experiments, slow_move
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.sim.rig import valve_option
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point
from arcgen.sim.tuning import TuningSettings, committed_results, tuning_key
from arcgen.sim.vendor_tuning import VendorSettings, vendor_key
from arcgen.sim.vendor_tuning import committed_results as vendor_results

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
EXPERIMENTS = ("slow", "slow_loaded", "fast")
CONTROLLERS = ("ARC", "DRC", "PID", "PID_best")


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    rig = PlantConfig.realistic(SPEC, SPEC.plant.m)
    key = tuning_key(SPEC.plant, rig, SensorConfig.rig(), slow_move(), SPEC.controller.Ts, SPEC.controller.xv_max,
                     TuningSettings(), 1)
    vendor = vendor_key(SPEC.plant, rig, SensorConfig.rig(), SPEC.controller.Ts, SPEC.controller.xv_max, VendorSettings())
    if key not in committed_results() or vendor not in vendor_results():
        pytest.fail("no shipped PID gains for this rig: the study would have to tune them first")
    out = tmp_path_factory.mktemp("study")
    assert main(["sim", str(MODEL), "--experiment", "paper", "--backend", "c", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def metrics(study: Path) -> dict:
    return json.loads((study / "metrics.json").read_text())


def test_metrics_file_has_every_experiment_controller_and_figure(metrics: dict) -> None:
    keys = {"max_abs_error_mm", "cruise_max_error_mm", "final_error_mm", "rms_error_mm", "saturated_fraction",
            "theta1_initial", "theta1_final", "diverged"}
    assert list(metrics) == list(EXPERIMENTS)
    for row in metrics.values():
        assert list(row) == list(CONTROLLERS)
        for name, values in row.items():
            assert set(values) == keys
            assert values["diverged"] is False
            assert all(np.isfinite(values[k]) and values[k] >= 0
                       for k in keys - {"theta1_initial", "theta1_final", "diverged"})
            assert values["saturated_fraction"] <= 1.0
            adaptive = name in ("ARC", "DRC")
            assert (values["theta1_initial"] is not None) == adaptive
            assert (values["theta1_final"] is not None) == adaptive


def test_figures_and_report_are_written(study: Path) -> None:
    pngs = sorted(study.glob("*.png"))
    assert len(pngs) >= 4
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    text = (study / "report.md").read_text()
    for needle in ("| slow | ARC |", "| fast | PID_best |", "## PID tunings", "vendor-style procedure",
                   "least-RMS search", "## Assumptions and what each decides", "Supply pressure", "Servovalve",
                   "transducer", "Butterworth", "Position: white Gaussian noise", "peak jerk", "PID/ARC",
                   "— depends on: `", "### The loop linearised", "| at rest, x1 = 0 |",
                   "### The velocity estimate, chosen in closed loop", "(chosen)", " — the choice."):
        assert needle in text


def test_report_gives_the_loop_margins_of_the_default_rig(study: Path) -> None:
    """The first-order 10 Hz valve: a positive phase margin at every operating point of the table."""
    text = (study / "report.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith(("| at rest", "| cruising"))]
    assert len(rows) == len(sim_cli.MARGIN_SPEEDS)
    for row in rows:
        phase = row.split("|")[3].strip()
        assert phase.endswith("°") and float(phase[:-1]) > 0.0


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_arc_beats_drc_beats_the_vendor_tuned_pid(metrics: dict, experiment: str) -> None:
    row = metrics[experiment]
    assert row["ARC"]["rms_error_mm"] < row["DRC"]["rms_error_mm"] < row["PID"]["rms_error_mm"]


def test_arc_settles_to_below_the_position_resolution_and_below_drcs_offset(metrics: dict) -> None:
    """The slow move's final error after the 6 s dwell (paper: ARC at the noise level, DRC an offset):
    ARC within the position resolution and below DRC's offset, as the report's claim reads. (With the
    rig's 15 Hz velocity estimate DRC's offset, 0.08 mm, is itself below the 12-bit resolution.)"""
    arc, drc = metrics["slow"]["ARC"]["final_error_mm"], metrics["slow"]["DRC"]["final_error_mm"]
    assert arc <= SensorConfig.rig().position_resolution * 1e3 and arc < drc


def test_arc_beats_drc_with_the_load(metrics: dict) -> None:
    loaded = metrics["slow_loaded"]
    assert loaded["ARC"]["rms_error_mm"] < loaded["DRC"]["rms_error_mm"]


def test_arc_stays_within_5_mm_on_the_fast_move(metrics: dict) -> None:
    assert metrics["fast"]["ARC"]["max_abs_error_mm"] <= 5.0


def test_c_and_python_backends_give_the_same_closed_loop(tmp_path) -> None:
    gains = PIVFGains(135.0, 2000.0, 3.7, 30.0, 0.3)
    logs = {}
    for backend in ("python", "c"):
        arc = generated_step(SPEC, tmp_path / backend, backend)
        drc = generated_step(drc_variant(SPEC), tmp_path / backend, backend)
        factories = {"ARC": lambda n, s=arc: AdaptiveController(s), "DRC": lambda n, s=drc: AdaptiveController(s),
                     "PID": lambda n: PIVF([gains] * n, SPEC.controller.Ts)}
        move = point_to_point("m", (0.0, 0.01), 0.1, 0.2, 2.0, dwell=0.05)
        logs[backend] = run_experiments(SPEC, [Experiment("m", move, 2200.0, 1)], factories,
                                        PlantConfig.realistic(SPEC, 2200.0), SensorConfig.rig())
    for a, b in zip(logs["python"], logs["c"]):
        np.testing.assert_allclose(a.xv, b.xv, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(a.error, b.error, rtol=1e-9, atol=1e-12)


def test_cli_runs_a_reference_from_csv(tmp_path) -> None:
    move = point_to_point("m", (0.0, 0.02), 0.1, 0.2, 2.0, dwell=0.2)
    t = np.arange(0.0, move.duration, 0.005)
    lines = ["t,x"] + [f"{ti:.4f},{xi:.9f}" for ti, xi in zip(t, move.evaluate(t)[:, 0])]
    (tmp_path / "nudge.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    assert main(["sim", str(MODEL), "--trajectory", str(tmp_path / "nudge.csv"), "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics) == ["nudge"] and list(metrics["nudge"]) == list(CONTROLLERS)
    assert "Gaussian-kernel smoothing" in (out / "report.md").read_text()


def test_cli_rejects_a_bad_csv_with_one_line(tmp_path, capsys) -> None:
    (tmp_path / "bad.csv").write_text("time,position\n0,0\n1,1\n")
    assert main(["sim", str(MODEL), "--trajectory", str(tmp_path / "bad.csv"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "header" in err[0]


def test_valve_option_takes_the_order_bandwidth_and_damping() -> None:
    """--valve over the model file's plant.valve: nothing given is the model's valve (the rig has it
    already); a kind without numbers takes the model's valve of that order, else the defaults."""
    from arcgen.hydraulics.model import ValveSpec

    assert valve_option(None, SPEC) == {"valve_order": 1, "valve_hz": 10.0}
    assert valve_option("first-order", SPEC) == {"valve_order": 1, "valve_hz": 10.0}
    assert valve_option("first-order:12.5", SPEC) == {"valve_order": 1, "valve_hz": 12.5}
    assert valve_option("second-order", SPEC) == {"valve_order": 2, "valve_hz": 15.0, "valve_damping": 1.0}
    assert valve_option("second-order:20:0.7", SPEC) == {"valve_order": 2, "valve_hz": 20.0,
                                                                 "valve_damping": 0.7}
    assert valve_option("ideal", SPEC) == {"valve_hz": None}
    identified = dataclasses.replace(SPEC, plant=dataclasses.replace(SPEC.plant, valve=ValveSpec(1, 14.0)))
    assert valve_option(None, identified) == {"valve_order": 1, "valve_hz": 14.0}
    assert valve_option("first-order", identified) == {"valve_order": 1, "valve_hz": 14.0}
    second = dataclasses.replace(SPEC, plant=dataclasses.replace(SPEC.plant, valve=ValveSpec(2, 25.0, 0.6)))
    assert valve_option("second-order", second) == {"valve_order": 2, "valve_hz": 25.0, "valve_damping": 0.6}
    assert valve_option("first-order", second) == {"valve_order": 1, "valve_hz": 10.0}


@pytest.mark.parametrize("value", ["third-order", "first-order:fast", "second-order:15:1:2", "first-order:-3"])
def test_cli_rejects_a_bad_valve_with_one_line(tmp_path, capsys, value: str) -> None:
    assert main(["sim", str(MODEL), "--valve", value, "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("arcgen: --valve: ")


def test_a_run_whose_plant_diverged_says_so_instead_of_its_errors() -> None:
    """A frozen, overflowing state's errors (1e131 mm, once) are not numbers to print: the report's row
    says `diverged` in its error columns and keeps the rest."""
    from arcgen.sim.report import _result_rows

    row = {"max_abs_error_mm": 1.5e131, "cruise_max_error_mm": None, "final_error_mm": 1.5e131,
           "rms_error_mm": 1.5e131, "saturated_fraction": 0.5, "theta1_initial": 2.5874, "theta1_final": 2.5899,
           "diverged": True}
    ((experiment, controller, *cells),) = _result_rows({"slow": {"ARC": row}})
    assert (experiment, controller) == ("slow", "ARC")
    assert cells[:4] == ["diverged"] * 4 and cells[4] == "50.0 %" and cells[5:] == ["2.5874", "2.5899"]
    ((*_, rms, _final, _sat, _t0, _t1),) = _result_rows({"slow": {"ARC": {**row, "diverged": False}}})
    assert rms != "diverged"
