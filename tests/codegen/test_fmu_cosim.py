"""Controller FMU + plant FMU in co-simulation reproduce the direct C closed loop exactly.

The plant FMU (`arcgen plant --fmu 2|3`) must validate with FMPy. The master is a few lines on
`fmpy.fmi2.FMU2Slave` / `fmpy.fmi3.FMU3Slave`, Gauss-Seidel with the controller first: at
t_k = k*Ts it reads the plant's x, v, P1, P2, sets them and the reference into the controller,
steps it, passes xv to the plant and steps the plant over [t_k, t_k + Ts]. The direct loop does the
same with the same C: `arcgen.load(build, "c")` for the controller and the plant's own C through
ctypes (the rig's `substeps` RK4 steps of Ts/substeps each, the plant FMU's default). Every recorded value
(xv, status, θ̂, the plant state) must be equal bit for bit at every step.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.codegen.backends.fmu.backend import C_FLAGS, VERSIONS
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.plantgen import build_plant

fmpy = pytest.importorskip("fmpy", reason="needs FMPy: pip install fmpy==0.3.32")
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_slave import start_slave  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
STEPS = 1500  # 1.5 s at 1 kHz: a move of 5 cm and back, with the adaptation running
X0 = 0.0
REF = ("x1d", "dx1d", "ddx1d", "dddx1d")
Y = ("x1", "x2", "P1", "P2")
THETA = tuple(f"theta{i}" for i in range(1, 7))

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")


def plant_states(folder: Path) -> list[str]:
    """The states of a plant build (x, v, P1, P2 first), from its manifest."""
    return json.loads((folder / "manifest.json").read_text())["state"]


def reference(t: float) -> tuple[float, float, float, float]:
    """A smooth move of 5 cm in 0.5 s (a raised cosine), held, then back: x1d and three derivatives."""
    a, T = 0.05, 0.5
    w = np.pi / T
    tau = t % 1.0
    sign = 1.0 if t % 2.0 < 1.0 else -1.0
    if tau >= T:
        return (a if sign > 0 else 0.0, 0.0, 0.0, 0.0)
    base = 0.0 if sign > 0 else a
    return (base + sign * 0.5 * a * (1 - np.cos(w * tau)), sign * 0.5 * a * w * np.sin(w * tau),
            sign * 0.5 * a * w**2 * np.cos(w * tau), -sign * 0.5 * a * w**3 * np.sin(w * tau))


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[Path, Path]]:
    """FMI version -> (controller build, plant build), each with its FMU."""
    spec = load_model(MODEL)
    out = {}
    for version in VERSIONS:
        target = tmp_path_factory.mktemp(f"cosim{version}")
        out[version] = (build(spec, target, fmu=version).path, build_plant(spec, target, fmu=version))
    return out


class Plant:
    """The plant's own C, compiled with the FMU's flags and called through ctypes."""

    def __init__(self, folder: Path, tmp: Path) -> None:
        name = folder.name
        library = tmp / f"lib{name}.so"
        flags = [f for f in C_FLAGS if f != "-fvisibility=hidden"]
        subprocess.run(["cc", *flags, "-o", str(library), str(folder / f"{name}.c"), "-lm"], check=True)
        self.lib = ctypes.CDLL(str(library))
        self.state = (ctypes.c_double * len(plant_states(folder)))()
        getattr(self.lib, f"{name}_rest")(self.state, ctypes.c_double(X0))
        self._step = getattr(self.lib, f"{name}_step")
        self._step.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.c_double]
        self.substeps = json.loads((folder / "manifest.json").read_text())["truth"]["substeps"]

    def step(self, xv: float, h: float) -> None:
        dt = h / self.substeps
        for _ in range(self.substeps):
            self._step(self.state, xv, dt)


def direct_loop(controller: Path, plant_folder: Path, tmp: Path) -> list[tuple]:
    step = arcgen.load(controller, backend="c")
    plant = Plant(plant_folder, tmp)
    theta = step.theta0
    log = []
    for k in range(STEPS):
        t = k * step.Ts
        y = list(plant.state)[:4]
        r = step.step(reference(t), y, theta)
        theta = r.theta_next
        plant.step(r.xv, step.Ts)
        log.append((r.xv, r.status, *theta, *plant.state))
    return log


def _slave(path: Path, version: int, name: str):
    fmu, description = start_slave(path, name)
    assert int(description.fmiVersion[0]) == version
    return fmu, {v.name: v.valueReference for v in description.modelVariables}


def cosimulation(controller: Path, plant_folder: Path, version: int) -> list[tuple]:
    Ts = arcgen.load(controller, backend="python").Ts
    ctl, cv = _slave(controller / f"{controller.name}.fmu", version, "controller")
    plant, pv = _slave(plant_folder / f"{plant_folder.name}.fmu", version, "plant")
    get_real = (lambda f, v: f.getReal(v)) if version == 2 else (lambda f, v: f.getFloat64(v))
    set_real = (lambda f, v, x: f.setReal(v, x)) if version == 2 else (lambda f, v, x: f.setFloat64(v, x))
    get_int = (lambda f, v: f.getInteger(v)) if version == 2 else (lambda f, v: f.getInt32(v))
    ctl_in = [cv[n] for n in REF + Y]
    plant_y = [pv[n] for n in plant_states(plant_folder)[:4]]
    plant_all = [pv[n] for n in plant_states(plant_folder)]
    ctl_out = [cv["xv"], *(cv[n] for n in THETA)]
    log = []
    for k in range(STEPS):
        t = k * Ts
        set_real(ctl, ctl_in, [*reference(t), *get_real(plant, plant_y)])
        ctl.doStep(t, Ts)
        xv, *theta = get_real(ctl, ctl_out)
        (status,) = get_int(ctl, [cv["status"]])
        set_real(plant, [pv["xv_cmd"]], [xv])
        plant.doStep(t, Ts)
        log.append((xv, status, *theta, *get_real(plant, plant_all)))
    for fmu in (ctl, plant):
        fmu.terminate()
        fmu.freeInstance()
    return log


@pytest.mark.parametrize("version", VERSIONS)
def test_plant_fmu_validates_with_fmpy_without_problems(folders, version: int) -> None:
    plant = folders[version][1]
    assert validate_fmu(str(plant / f"{plant.name}.fmu")) == []


@pytest.mark.parametrize("version", VERSIONS)
def test_cosimulation_of_the_two_fmus_reproduces_the_direct_c_closed_loop_exactly(folders, version: int,
                                                                                tmp_path: Path) -> None:
    controller, plant = folders[version]
    expected = direct_loop(controller, plant, tmp_path)
    got = cosimulation(controller, plant, version)
    as_bits = [[np.float64(v).tobytes() for v in row] for row in expected]
    assert [[np.float64(v).tobytes() for v in row] for row in got] == as_bits
    x = np.array([row[8] for row in expected])
    x1d = np.array([reference(k * 1e-3)[0] for k in range(STEPS)])
    assert x.max() > 0.04 and np.max(np.abs(x - x1d)) < 5e-3  # it moved and tracked: a real closed loop
