"""`controller.freeze_adaptation_on_saturation: true` (beyond the paper): a step whose command
saturates (|xv_raw| > xv_max, status bit 4) keeps θ̂ exactly (θ̂next = θ̂), in the C and the Python
step, scalar and batch, as the reference does; without the key the same step adapts; a step that
does not saturate adapts either way; a build with the key false is the build without it."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from reference.arc_reference import STATUS_XV_SATURATED, paper_model, reference_step
from support import close, to_yaml

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[2]
Y = [0.0, 0.0, 3.0e6, 4.0e6]
SATURATING = [0.05, 0.0, 0.0, 0.0]  # 5 cm of tracking error: far beyond what the valve corrects in one step
LINEAR = [0.001, 0.0, 0.0, 0.0]  # 1 mm: |xv_raw| < xv_max


def frozen_model() -> dict:
    model = copy.deepcopy(paper_model())
    model["name"] = "paper_frozen"
    model["controller"]["freeze_adaptation_on_saturation"] = True
    return model


@pytest.fixture(scope="module")
def frozen(tmp_path_factory: pytest.TempPathFactory) -> dict[str, arcgen.StepFunction]:
    folder = tmp_path_factory.mktemp("frozen")
    (folder / "paper_frozen.yaml").write_text(to_yaml(frozen_model(), units=True))
    path = build(load_model(folder / "paper_frozen.yaml"), folder).path
    return {backend: arcgen.load(path, backend=backend) for backend in ("python", "c")}


def results(step: arcgen.StepFunction, ref: list[float], theta: list[float]) -> list[tuple[float, list[float], int]]:
    """(xv, θ̂next, status) of the scalar step and of a batch of two identical rows."""
    r = step.step(ref, Y, theta)
    b = step.step_batch(np.tile(ref, (2, 1)), np.tile(Y, (2, 1)), np.tile(theta, (2, 1)))
    return [(r.xv, list(r.theta_next), r.status)] + [(b.xv[i], list(b.theta_next[i]), int(b.status[i]))
                                                     for i in range(2)]


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_saturating_step_keeps_theta_exactly_with_freeze_on_and_moves_it_with_freeze_off(
        frozen, steps, backend: str) -> None:
    theta = [float(v) for v in frozen[backend].theta0]
    held = reference_step(frozen_model(), SATURATING, Y, theta)
    moved = reference_step(paper_model(), SATURATING, Y, theta)
    assert held["status"] == moved["status"] == STATUS_XV_SATURATED
    assert held["theta_next"] == theta != moved["theta_next"]
    for xv, theta_next, status in results(frozen[backend], SATURATING, theta):
        assert status == STATUS_XV_SATURATED and abs(xv) == 10.0
        assert theta_next == theta  # exactly
    for xv, theta_next, status in results(steps("paper_model", backend), SATURATING, theta):
        assert status == STATUS_XV_SATURATED and abs(xv) == 10.0
        assert theta_next != theta
        assert all(close(a, b, abs(b)) for a, b in zip(theta_next, moved["theta_next"]))  # 1e-12


@pytest.mark.parametrize("backend", ["python", "c"])
def test_an_unsaturated_step_adapts_with_freeze_on_as_the_reference_does(frozen, backend: str) -> None:
    theta = [float(v) for v in frozen[backend].theta0]
    r = reference_step(frozen_model(), LINEAR, Y, theta)
    assert r["status"] == 0 and r["theta_next"] != theta
    for xv, theta_next, status in results(frozen[backend], LINEAR, theta):
        assert status == 0 and close(xv, r["xv"], abs(r["xv"]))
        assert all(close(a, b, abs(b)) for a, b in zip(theta_next, r["theta_next"]))  # 1e-12


def test_freeze_false_builds_the_same_files_as_no_key(tmp_path: Path) -> None:
    text = (ROOT / "examples" / "swing_arm.yaml").read_text()
    assert "freeze_adaptation_on_saturation" not in text
    marker = "  theta:\n"
    (tmp_path / "swing_arm.yaml").write_text(text.replace(marker, "  freeze_adaptation_on_saturation: false\n"
                                                          + marker, 1))
    path = build(load_model(tmp_path / "swing_arm.yaml"), tmp_path / "out").path
    committed = ROOT / "generated" / "swing_arm"
    for name in ("swing_arm.c", "swing_arm.h", "swing_arm.py", "swing_arm.ir.json"):
        assert (path / name).read_bytes() == (committed / name).read_bytes(), name


def test_the_float_build_keeps_theta_exactly_on_a_saturating_step_with_freeze_on(tmp_path: Path) -> None:
    (tmp_path / "paper_frozen.yaml").write_text(to_yaml(frozen_model(), units=True))
    step = arcgen.load(build(load_model(tmp_path / "paper_frozen.yaml"), tmp_path, precision="float").path,
                       backend="c")
    theta = np.float32(step.theta0).astype(float)  # exactly representable: held means equal
    held = step.step(SATURATING, Y, theta)
    assert held.status == STATUS_XV_SATURATED and abs(held.xv) == 10.0
    assert np.array_equal(held.theta_next, theta)
    moved = step.step(LINEAR, Y, theta)
    assert moved.status == 0 and not np.array_equal(moved.theta_next, theta)
