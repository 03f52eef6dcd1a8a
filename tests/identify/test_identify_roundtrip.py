"""From a rig the development never saw to a controller: identify → build → closed loop.

The rig is the issue's held-out rig (`identify_rig.variant_rig`): the rig drawn from seed 9173 (a
seed fixed before any run on it: mass, bulk modulus, entrained air, flow gains, LuGre friction,
leakage, noise levels and sample rate from the draw) with a faster, second-order valve (30 Hz,
damping 0.55), twice the sensor noise, an internal leakage the model file does not give,
timestamps with 35 % jitter and 1 % of the samples lost, and another mass, other flow gains and
friction. The issue's numbers: kq1, kq2 within 5 %, m within 15 %, beta_e within 25 %; the valve's
order found; the identified model builds; its ARC, on that rig, tracks within 1.3 times the RMS
error of an ARC built from the true parameters.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from identify_rig import BASE_SEED, lose_samples, record, short_programs, truth, variant_rig, write_log

import arcgen
from arcgen.cli import main
from arcgen.cli.identify import identify_files
from arcgen.identify.rewrite import rewrite
from arcgen.hydraulics.model import load_model
from arcgen.sim.closed_loop import Run, simulate
from arcgen.sim.controllers import AdaptiveController
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "identify" / "arm.yaml"
HELD_OUT = BASE_SEED
DONE_WHEN = {"kq1": 0.05, "kq2": 0.05, "m": 0.15, "beta_e": 0.25}
RMS_RATIO = 1.3
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def held_out(tmp_path_factory: pytest.TempPathFactory):
    """The held-out rig, its logs (one with its columns in another order), and the identification."""
    folder = tmp_path_factory.mktemp("held_out")
    rig, lost = variant_rig()
    geometry = load_model(MODEL, allow_identify=True).plant
    programs = short_programs()
    logs = []
    for i, (p, columns) in enumerate(zip(programs, record(rig, geometry, programs))):
        columns = lose_samples(columns, lost, HELD_OUT + i)
        order = ("t", "u", "x1", "P1", "P2") if i % 2 == 0 else ("P2", "P1", "x1", "u", "t")
        logs.append(write_log(folder / f"{p.name}.csv", columns, order))
    out = folder / "arm_identified.yaml"
    result = identify_files(MODEL, logs, out, folder / "report", lambda message: None)
    return rig, out, result, folder


def test_held_out_rig_parameters_meet_the_issue_tolerances(held_out):
    rig, out, _, _ = held_out
    true = truth(rig)
    plant = load_model(out).plant
    errors = {k: getattr(plant, k) / true[k] - 1.0 for k in DONE_WHEN}
    assert all(abs(errors[k]) <= tol for k, tol in DONE_WHEN.items()), errors


def test_the_valve_is_written_second_order_with_its_bandwidth_within_30_percent(held_out):
    rig, out, result, _ = held_out
    valve = load_model(out).plant.valve
    assert valve.order == 2 == truth(rig)["valve_order"]
    assert valve.bandwidth == pytest.approx(result.valve_hz, rel=1e-5)
    assert abs(valve.bandwidth / truth(rig)["valve_hz"] - 1.0) <= 0.3
    line = next(x for x in out.read_text().splitlines() if x.startswith("  valve: {order: 2, bandwidth: "))
    assert "damping: " in line and "# bandwidth in Hz, identified valve, second order: residual " in line, line


def test_identified_model_builds_as_written(held_out, tmp_path, capsys):
    _, out, _, _ = held_out
    assert main(["build", str(out), "--out", str(tmp_path)]) == 0, capsys.readouterr().err
    assert (tmp_path / "swing_arm" / "swing_arm.c").is_file()


def test_report_has_the_estimates_table_and_real_png_figures(held_out):
    _, _, result, folder = held_out
    report = (folder / "report" / "report.md").read_text()
    for heading in ("## Estimates (±2σ)", "## Fits", "condition number", "| `kq1` |", "| `beta_e` |"):
        assert heading in report
    figures = sorted((folder / "report").glob("*.png"))
    assert [f.stem for f in figures] == ["flows", "force", "output_error", "pressure_rates", "residuals",
                                         "segments"]
    for figure in figures:
        data = figure.read_bytes()
        assert data[:8] == PNG and len(data) > 10_000
        assert f"![{figure.stem}]({figure.name})" in report
    assert result.output_error is not None and np.isfinite(result.output_error.cond)


def test_identified_arc_tracks_within_1_3_times_the_arc_of_the_true_parameters(held_out, tmp_path):
    rig, out, _, _ = held_out
    true = truth(rig)
    true_model = tmp_path / "arm_true.yaml"
    values = {k: true[k] for k in ("kq1", "kq2", "beta_e", "m", "b", "Fc")}
    true_model.write_text(rewrite(MODEL.read_text(), values, {}, "arm_true.yaml"))
    specs = {"true": load_model(true_model), "identified": load_model(out)}
    steps = {}
    for name, spec in specs.items():
        code = main(["build", str(true_model if name == "true" else out), "--out", str(tmp_path / name)])
        assert code == 0
        steps[name] = arcgen.load(tmp_path / name / spec.name, backend="python")
    ts = specs["true"].controller.Ts
    move = point_to_point("move", (-0.12, 0.12, -0.12), vmax=0.2, amax=2.0, jmax=20.0, dwell=0.4, dwell_start=0.2)
    plant = dataclasses.replace(rig.plant, substeps=2)  # RK4 steps of 0.5 ms at Ts = 1 ms
    sensors = SensorConfig(position_noise=rig.sigma_x, position_resolution=rig.x_step,
                           pressure_noise=rig.sigma_p, pressure_resolution=rig.p_step)
    runs = [Run("move", name, move, plant, seed=HELD_OUT) for name in steps]
    controllers = {name: AdaptiveController(step) for name, step in steps.items()}
    logs = simulate(runs, controllers, specs["true"].plant, sensors, ts)
    rms = {log.run.controller: float(np.sqrt(np.mean(log.error**2))) for log in logs}
    assert not any(log.diverged for log in logs)
    assert rms["identified"] <= RMS_RATIO * rms["true"], rms


def test_report_figures_are_laid_out_within_their_frames(held_out):
    """Fixed margins (arcgen.sim.panels) hold every label of the held-out rig's figures (tests/figure_layout.py)."""
    from figure_layout import assert_laid_out

    from arcgen.identify import figures

    _, _, result, _ = held_out
    for name, draw in figures.FIGURES.items():
        assert_laid_out(draw(result))
