"""The valve step (docs/valve_step.md) in the simulator's numpy loop: the controller carries its spool
estimate from sample to sample, takes the snap-limited reference's x1d⁽⁴⁾, and tracks the fast move
on the simulated rig; a reference without x1d⁽⁴⁾ is refused in one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import parse_model
from arcgen.sim.closed_loop import Run, simulate
from arcgen.sim.controllers import AdaptiveController
from arcgen.sim.experiments import SNAP_RISE, fast_move
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.snap import SmoothProfile

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")
SPEC = parse_model(EXAMPLE.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1), "vs.yaml")


@pytest.fixture(scope="module")
def step(tmp_path_factory):
    return arcgen.load(build(SPEC, tmp_path_factory.mktemp("vs")).path, backend="c")


def test_the_valve_steps_moves_are_snap_limited_and_the_papers_are_not():
    move = fast_move(SPEC)
    assert isinstance(move, SmoothProfile) and move.evaluate(np.zeros(3)).shape == (3, 5)
    plain = parse_model(EXAMPLE, "swing_arm.yaml")
    assert fast_move(plain).evaluate(np.zeros(3)).shape == (3, 4)
    assert move.duration == pytest.approx(fast_move(plain).duration + SNAP_RISE)


def test_the_valve_step_tracks_the_fast_move_on_the_rig_carrying_its_spool_estimate(step):
    rig = PlantConfig.realistic(SPEC, SPEC.plant.m)
    controller = AdaptiveController(step)
    run = Run("fast", "ARC", fast_move(SPEC), rig, seed=3)
    (log,) = simulate([run], {"ARC": controller}, SPEC.plant, SensorConfig.rig(), SPEC.controller.Ts)
    assert not log.diverged and log.status & 17 == 0
    assert np.abs(log.error).max() < 5e-3  # m: the paper's bound for ARC on the fast move
    # the spool estimate is the command through the declared 10 Hz lag, sample by sample
    xv_hat = controller.states["xv_hat"][0, 0]
    assert abs(xv_hat) <= SPEC.controller.xv_max
    e = np.exp(-SPEC.controller.Ts * 2 * np.pi * 10.0)
    estimate = 0.0
    for command in log.xv:
        estimate = command + (estimate - command) * e
    assert xv_hat == pytest.approx(estimate, rel=1e-9, abs=1e-12)


def test_a_reference_without_its_fourth_derivative_is_refused(step):
    plain = parse_model(EXAMPLE, "swing_arm.yaml")
    rig = PlantConfig.realistic(SPEC, SPEC.plant.m)
    run = Run("fast", "ARC", fast_move(plain), rig, seed=3)
    with pytest.raises(ValueError, match="takes 5 reference columns.*snap-limited"):
        simulate([run], {"ARC": AdaptiveController(step)}, SPEC.plant, SensorConfig.rig(), SPEC.controller.Ts)


@pytest.mark.parametrize("order", [1, 2])
def test_the_compiled_loop_runs_the_valve_step_as_the_numpy_loop_does(order, tmp_path):
    """The paper's experiments with the valve step (both valve orders: x1d⁽⁴⁾ or x1d⁽⁵⁾, one or two
    spool-estimate entries; the fast move, whose saturation and sign changes exercise every branch): the compiled
    loop's errors are the numpy loop's to 1e-9 mm."""
    from arcgen.sim.experiments import paper_experiments, run_experiments

    text = EXAMPLE.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1)
    if order == 2:
        text = text.replace('valve: {order: 1, bandwidth: "10 Hz"}', 'valve: {order: 2, bandwidth: "25 Hz", damping: 0.8}', 1)
        text = text.replace('valve_step: {k4: "60 1/s"}', 'valve_step: {k4: "60 1/s", k5: "150 1/s"}', 1)
    spec = parse_model(text, "vs.yaml")
    step = arcgen.load(build(spec, tmp_path).path, backend="c")
    rig = PlantConfig.realistic(spec, spec.plant.m)
    experiments = paper_experiments(spec, seed=1)
    assert all(e.trajectory.evaluate(np.zeros(1)).shape[1] == 4 + order for e in experiments)
    experiments = [e for e in experiments if e.name == "fast"]
    logs = {loop: run_experiments(spec, experiments, {"ARC": lambda n: AdaptiveController(step)}, rig,
                                  SensorConfig.rig(), loop=loop) for loop in ("numpy", "compiled")}
    for numpy_log, compiled_log in zip(logs["numpy"], logs["compiled"]):
        assert not numpy_log.diverged
        np.testing.assert_allclose(compiled_log.error * 1e3, numpy_log.error * 1e3, rtol=0, atol=1e-9)


def test_arcgen_sim_feeds_the_valve_step_a_file_of_positions_and_sinusoids(tmp_path, capsys):
    """`--trajectory` of t,x: x1d⁽⁴⁾ from the file's Gaussian smoothing, as its lower derivatives; the
    sinusoids carry theirs; a file of t,x,dx,ddx,dddx, which has no x1d⁽⁴⁾, is refused in one line."""
    from arcgen.cli import main

    model = tmp_path / "vs.yaml"
    model.write_text(EXAMPLE.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1))
    positions = tmp_path / "move.csv"
    t = np.arange(0.0, 3.0, 0.01)
    x = -0.05 + 0.05 * np.tanh(4.0 * (t - 1.5))
    positions.write_text("t,x\n" + "".join(f"{a:.2f},{b:.9f}\n" for a, b in zip(t, x)))
    for source in (["--trajectory", str(positions)], ["--experiment", "sine"]):
        out = tmp_path / source[-1].replace("/", "_")
        assert main(["sim", str(model), *source, "--controllers", "ARC", "--quiet", "--out", str(out)]) == 0
        metrics = json.loads((out / "metrics.json").read_text())
        assert all(row["ARC"]["rms_error_mm"] < 2.0 for row in metrics.values()), metrics
    given = tmp_path / "given.csv"
    given.write_text("t,x,dx,ddx,dddx\n0,0,0,0,0\n1,0.01,0,0,0\n")
    assert main(["sim", str(model), "--trajectory", str(given), "--controllers", "ARC", "--quiet",
                 "--out", str(tmp_path / "refused")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "derivatives up to order 4" in err
    assert not (tmp_path / "refused").exists()
