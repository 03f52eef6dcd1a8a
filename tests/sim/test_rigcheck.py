"""arcgen.sim.rigcheck: the designed law on the simulated rig, the last check of `arcgen design`."""

from __future__ import annotations

from pathlib import Path

import pytest

from arcgen.cli import main
from arcgen.hydraulics.model import load_model, parse_model
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.controllers import AdaptiveController, generated_step
from arcgen.sim.experiments import paper_experiments, run_experiments, run_metrics
from arcgen.sim.rigcheck import MoveResult, RigCheck, check_on_rig
from arcgen.sim.sensors import SensorConfig

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)

# The swing arm with θ bounds narrowed to m 1500–5000 kg, βe 2e8–3.5e8 Pa, a second-order 15 Hz valve and
# the valve step at the gains `arcgen design` gives it there (43.7° at every corner): on the simulated
# rig its θ̂2 runs to its bound after the slow move's second stop, and the move ends millimetres off.
DRIFTING = (MODEL.read_text()
            .replace('theta1: {min: "0.94873 m/s^2", max: "5.6924 m/s^2", gamma: 0.01}   # m in [6000, 1000] kg',
                     'theta1: {min: "1.1385 m/s^2", max: "3.7949 m/s^2", gamma: 0.01}')
            .replace('theta3: {min: "0.48052 1/s", max: "1.2013 1/s"}                    # beta_e in [2e8, 5e8] Pa',
                     'theta3: {min: "0.48052 1/s", max: "0.84091 1/s"}')
            .replace('valve: {order: 1, bandwidth: "10 Hz"}', 'valve: {order: 2, bandwidth: "15 Hz", damping: 1}')
            .replace("controller:\n", 'controller:\n  valve_step: {k4: "15 1/s", k5: "180 1/s"}\n', 1))


def _with(text: str, **gains: str) -> str:
    for name, value in gains.items():
        lines = text.splitlines(keepends=True)
        (i,) = [k for k, line in enumerate(lines) if line.strip().startswith(f"{name}:")]
        lines[i] = f'  {name}: "{value}"\n'
        text = "".join(lines)
    return text


def test_the_rig_check_is_arc_on_the_paper_moves_as_the_numpy_loop_runs_them(tmp_path: Path) -> None:
    """The compiled loop's moves, RMS and final errors equal the numpy loop's (the reference) to 1e-9;
    the paper's gains on the swing arm settle, keep θ̂ inside its bounds, and warn of nothing."""
    step = generated_step(SPEC, tmp_path, "c")
    check = check_on_rig(SPEC, step)
    logs = run_experiments(SPEC, paper_experiments(SPEC, 1), {"ARC": lambda n: AdaptiveController(step)},
                           PlantConfig.realistic(SPEC, SPEC.plant.m), SensorConfig.rig(SPEC), loop="numpy")
    assert [m.name for m in check.moves] == ["slow", "slow_loaded", "fast"] == [log.run.experiment for log in logs]
    for move, log in zip(check.moves, logs, strict=True):
        metrics = run_metrics(log, SPEC.controller.xv_max)
        assert move.rms_mm == pytest.approx(metrics["rms_error_mm"], rel=1e-9)
        assert move.final_mm == pytest.approx(metrics["final_error_mm"], rel=1e-6, abs=1e-9)
        assert not move.diverged and move.at_bound == ()
    assert check.warning() is None
    assert f"slow {check.moves[0].rms_mm:.3g}" in check.summary()
    assert check.offset_limit_mm == pytest.approx(10 * 0.4 / 4096 * 1e3)


@pytest.mark.parametrize(("moves", "says"), [
    ((MoveResult("slow", 0.1, 0.05, False, ()), MoveResult("fast", 0.7, 0.2, False, ())), None),
    ((MoveResult("slow", 4.1, 7.04, False, (2,)), MoveResult("fast", 6.7, 0.5, False, ())),
     "ends the slow move 7.04 mm off with θ̂2 at its bound: the margins hold about θ0, the adaptation drifts"),
    ((MoveResult("slow", 4.1, 0.1, False, (1, 2)),), "designed law θ̂1, θ̂2 at their bounds"),
    ((MoveResult("slow", 43.0, 2.5, False, ()),), "ends the slow move 2.5 mm off at rest: the margins hold, the tracking"),
    ((MoveResult("slow", 0.1, 0.0, False, ()), MoveResult("fast", 1e3, 9.0, True, (2,))), "diverges on the fast move"),
])
def test_the_warning_names_what_the_margins_did_not_show(moves, says) -> None:
    check = RigCheck(moves, 0.977)
    warning, problem = check.warning(), check.problem()
    assert warning == says if says is None else says in warning
    # the phrase `arcgen design` quotes when it designs again is the warning's own
    assert problem is None if says is None else warning.startswith(f"on the simulated rig the designed law {problem}")


def test_a_design_that_drifts_on_the_rig_is_designed_again_with_faster_inner_steps(tmp_path: Path, capsys) -> None:
    """The valve step's 43.7° design on the second-order valve (DRIFTING at kp 15.3, k2 = k3 = k4 = 15,
    k5 = 180): on the simulated rig θ̂2 ends at its bound and the slow move millimetres off. `arcgen
    design` sees it, designs again on the faster inner rays (k4 = 4·ω, k5 = 12·ω) and takes that one: it
    holds the target at every corner and settles, with no warning left."""
    spec = parse_model(_with(DRIFTING, kp="15.3 1/s", k2="15 1/s", k3="15 1/s"), source="drifting.yaml")
    assert spec.plant.valve is not None and spec.plant.valve.order == 2
    check = check_on_rig(spec, generated_step(spec, tmp_path, "c"))
    slow = check.moves[0]
    assert slow.final_mm > 3.0 and 2 in slow.at_bound
    assert "θ̂2 at its bound" in check.warning()
    model = tmp_path / "drifting.yaml"
    model.write_text(DRIFTING)
    out = tmp_path / "designed.yaml"
    assert main(["design", str(model), "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "on the simulated rig (arcgen sim, ARC, seed 1): RMS slow" in captured.out
    (said,) = [line for line in captured.err.splitlines() if "simulated rig" in line]
    assert "does not settle on the simulated rig" in said and "with faster inner steps (k4 = 4·ω, k5 = 12·ω)" in said
    designed = load_model(out)
    c = designed.controller
    assert c.valve_step.k4 == pytest.approx(4 * min(c.kp, c.k2, c.k3), rel=0.35) and c.kp > 15.3
    again = check_on_rig(designed, generated_step(designed, tmp_path / "again", "c"))
    assert again.warning() is None and max(m.rms_mm for m in again.moves) < 1.0
