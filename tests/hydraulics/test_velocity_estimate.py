"""The velocity estimate `arcgen build` writes beside the controller (`<name>_velocity`,
arcgen.hydraulics.velocity) against the simulated rig's own (arcgen.sim.sensors.Sensors, the numpy
estimator the loop check, design, sim and sweep use): the same y[1] from the same measured position
and pressures, for the default filtered difference, a model file's `velocity_cutoff` and its
`velocity_observer`, in both backends of a double build (to 1e-12 of the run's peak velocity) and
of a float build (to 1e-4: the backward difference of a position in float loses its 2⁻²⁴ relative
resolution over Ts, 3e-6 m/s at 5 cm, 2e-5 of the peak); its start at rest, its fallback, its header and the command line.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from functools import cache
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.runtime import BACKENDS, StepFunction
from arcgen.cli import main
from arcgen.hydraulics.model import parse_model
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.velocity import RIG_CUTOFF_HZ, estimate_kind, velocity_law
from arcgen.sim.sensors import SensorConfig, Sensors

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
ESTIMATES = {  # name: the controller section's extra line
    "default": None,
    "cutoff": '  velocity_cutoff: "30 Hz"\n',
    "observer": '  velocity_observer: "40 Hz"\n',
}
SAMPLES = 1500
RTOL = {"double": 1e-12, "float": 1e-4}
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wconversion", "-Wmissing-prototypes", "-Wstrict-prototypes", "-Wundef", "-Werror"]


def model_text(estimate: str) -> str:
    text = MODEL.read_text()
    extra = ESTIMATES[estimate]
    return text if extra is None else text.replace("\ncontroller:\n", f"\ncontroller:\n{extra}")


@pytest.fixture(scope="module")
def builds(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    out = tmp_path_factory.mktemp("velocity")
    return {(e, p): build(parse_model(model_text(e), "swing_arm.yaml"), out / e / p, precision=p, law=velocity_law).path
            for e in ESTIMATES for p in RTOL}


@cache
def measured(estimate: str) -> tuple[np.ndarray, np.ndarray]:
    """The rig's measurements (x, P1, P2) of a 0.5 Hz sine move with noise, and its velocity estimate."""
    spec = parse_model(model_text(estimate), "swing_arm.yaml")
    dt = spec.controller.Ts
    t = np.arange(SAMPLES) * dt
    w = 2.0 * math.pi * 0.5
    true = np.zeros((6, 1, SAMPLES))
    true[0, 0], true[1, 0] = 0.05 * np.sin(w * t), 0.05 * w * np.cos(w * t)
    true[2, 0], true[3, 0] = 3e6 + 5e5 * np.sin(w * t), 2e6 - 3e5 * np.sin(w * t)
    sensors = Sensors(SensorConfig.rig(spec), dt, SAMPLES, [3], spec.plant)
    y = np.array([sensors.measure(k, true[:, :, k])[0] for k in range(SAMPLES)])
    return y[:, [0, 2, 3]], y[:, 1]


def run(step: StepFunction, meas: np.ndarray) -> np.ndarray:
    states = step.initial_states()
    v = np.empty(len(meas))
    for k, row in enumerate(meas):
        r = step.step(row, **states)
        assert r.status == 0
        states = {"est_hat": r.est_next}
        v[k] = r.v
    return v


@pytest.mark.parametrize("precision", list(RTOL))
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("estimate", list(ESTIMATES))
def test_the_generated_estimate_is_the_simulated_rigs(builds, estimate: str, backend: str, precision: str) -> None:
    meas, expected = measured(estimate)
    got = run(arcgen.load(builds[estimate, precision], backend), meas)
    peak = np.max(np.abs(expected))
    assert peak > 0.1  # the move was seen
    assert np.max(np.abs(got - expected)) <= RTOL[precision] * peak, np.max(np.abs(got - expected)) / peak


def test_which_estimate_the_model_file_declares() -> None:
    kinds = {e: estimate_kind(parse_model(model_text(e), "swing_arm.yaml")) for e in ESTIMATES}
    assert kinds == {"default": ("difference", RIG_CUTOFF_HZ, "default"),
                     "cutoff": ("difference", 30.0, "controller.velocity_cutoff"),
                     "observer": ("observer", 40.0, "controller.velocity_observer")}
    assert SensorConfig.rig(parse_model(model_text("default"), "swing_arm.yaml")).velocity_cutoff_hz == RIG_CUTOFF_HZ


@pytest.mark.parametrize("estimate", list(ESTIMATES))
def test_it_starts_at_rest_and_falls_back_to_zero_keeping_its_state(builds, estimate: str) -> None:
    spec = parse_model(model_text(estimate), "swing_arm.yaml")
    for backend in BACKENDS:
        step = arcgen.load(builds[estimate, "double"], backend)
        first = step.step([0.05, 3e6, 2e6], **step.initial_states())
        force = spec.plant.A1 * 3e6 - spec.plant.A2 * 2e6
        # the first sample is its own previous position: no difference, only the observer's force term
        assert first.v == pytest.approx(spec.controller.Ts * force / spec.plant.m if estimate == "observer" else 0.0,
                                        rel=1e-12, abs=0.0)
        assert first.est_next[0] == pytest.approx(0.05, rel=1e-12) and first.est_next[-1] == 1.0
        for bad in ([math.nan, 3e6, 2e6], [0.05, math.inf, 2e6]):
            r = step.step(bad, est_hat=first.est_next)
            assert r.status == 1 and r.v == 0.0 and np.array_equal(r.est_next, first.est_next), (backend, r)
        broken = first.est_next.copy()
        broken[1] = math.nan
        r = step.step([0.05, 3e6, 2e6], est_hat=broken)
        assert r.status == 1 and r.v == 0.0 and r.est_next[1] == 0.0 and r.est_next[0] == first.est_next[0]


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
def test_the_c_compiles_with_the_projects_strict_flags_and_documents_its_estimate(builds, tmp_path: Path) -> None:
    for (estimate, precision), folder in builds.items():
        name = folder.name
        subprocess.run(["cc", *STRICT, "-c", str(folder / f"{name}.c"), "-o", str(tmp_path / f"{name}.o")],
                       check=True, capture_output=True, text=True)
        header = (folder / f"{name}.h").read_text()
        kind, hz, key = estimate_kind(parse_model(model_text(estimate), "swing_arm.yaml"))
        assert f"set by = {key}" in header and f"{hz:g} Hz" in header
        assert ("pressure-aided observer" in header) == (kind == "observer")
        assert "meas[3] = { x_meas, P1, P2 }" in header
        assert json.loads((folder / "manifest.json").read_text())["outputs"][0] == "v"


def test_arcgen_build_writes_the_estimate_beside_the_controller(tmp_path: Path, capsys) -> None:
    model = tmp_path / "swing_arm.yaml"
    model.write_text(model_text("observer"))
    assert main(["build", str(model), "--out", str(tmp_path / "out")]) == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["swing_arm", "swing_arm_velocity"]
    out = capsys.readouterr().out
    assert "swing_arm_velocity: the velocity estimate y[1] the loop check assumes: pressure-aided observer at 40 Hz " \
           "(controller.velocity_observer)" in out


def test_no_model_may_be_named_as_another_models_estimate() -> None:
    """The estimate's folder and C prefix `<name>_velocity` is a name the model file refuses."""
    from arcgen.hydraulics.model import COMPANION_SUFFIXES
    from arcgen.hydraulics.velocity import SUFFIX

    assert SUFFIX in COMPANION_SUFFIXES
