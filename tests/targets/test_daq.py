"""The DAQ example (examples/daq) builds and runs, and its generated plant is the simulator's plant.

The example is built with its own Makefile into a temporary copy and run for a short time; the
checks are on the JSON summary it prints last (timing is not asserted: test machines are noisy).
The generated plant C is loaded with ctypes and compared with the numpy plant of the simulator
(arcgen.hydraulics.plant.Plant) at the same PlantConfig: the derivatives at random states (RTOL_PLANT, see
there), for the realistic rig of the example and two other structures, and a short RK4 trajectory.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.cli import main
from arcgen.hydraulics.plantgen import build_plant, generate_plant
from arcgen.hydraulics.plant import P_ATM, P_VAPOUR, STATE_SIZE, Plant, PlantConfig
from arcgen.hydraulics.plant import STATE_ROWS
from arcgen.hydraulics.plant_symbolic import default_config, nominal_config

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "daq"
MODEL = ROOT / "examples" / "swing_arm.yaml"
SECONDS = 1.5
CFLAGS = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wmissing-prototypes", "-Wstrict-prototypes", "-Werror", "-O2"]
JSON_KEYS = {"steps", "step_ns_mean", "step_ns_p99", "step_ns_max", "overruns", "max_abs_error_m"}

pytestmark = pytest.mark.skipif(
    shutil.which("cc") is None or shutil.which("make") is None or not sys.platform.startswith("linux"),
    reason="needs cc, make and Linux (clock_nanosleep)")


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of examples/daq built with its Makefile (`all`); returns the copy's folder."""
    work = tmp_path_factory.mktemp("daq") / "daq"
    shutil.copytree(EXAMPLE, work, ignore=shutil.ignore_patterns("build"))
    arcgen = f"{sys.executable} -m arcgen.cli"
    subprocess.run(["make", "-C", str(work), "--no-print-directory", "all", f"ROOT={ROOT}", f"MODEL={MODEL}",
                    f"ARCGEN={arcgen}", f"PYTHON={sys.executable}"],
                   check=True, capture_output=True, text=True, timeout=120)
    return work


def test_short_run(example: Path) -> None:
    run = subprocess.run([str(example / "build" / "daq"), "--seconds", str(SECONDS)],
                         check=False, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert set(summary) == JSON_KEYS
    ts = json.loads((example / "build" / "swing_arm" / "manifest.json").read_text())["constants"]["Ts"]
    assert summary["steps"] == round(SECONDS / ts)
    assert isinstance(summary["overruns"], int) and summary["overruns"] >= 0
    assert 0 < summary["step_ns_mean"] and 0 < summary["step_ns_p99"] <= summary["step_ns_max"]
    assert 0 <= summary["max_abs_error_m"] < 0.01
    assert run.stderr.count("\nt ") >= 1  # a progress line per second


VALVE_STEPS = {  # order of the valve: the controller section's valve_step, the plant's valve (None: its own)
    1: ('{k4: "60 1/s"}', None),
    2: ('{k4: "60 1/s", k5: "150 1/s"}', '  valve: {order: 2, bandwidth: "25 Hz", damping: 0.8}'),
}


@pytest.mark.parametrize("order", list(VALVE_STEPS))
def test_the_loop_runs_the_valve_step_on_its_smoother_reference(tmp_path: Path, order: int) -> None:
    """A model with controller.valve_step (beyond the paper): the loop builds with its larger ref
    (x1d⁽⁴⁾, with a second-order valve x1d⁽⁵⁾: the move smoothed once or twice) and its spool
    estimate in the state, and tracks the slow move."""
    gains, valve = VALVE_STEPS[order]
    text = MODEL.read_text().replace("\ncontroller:\n", f"\ncontroller:\n  valve_step: {gains}\n")
    text = text.replace("name: swing_arm\n", "name: valve_arm\n")
    if valve is not None:
        text = re.sub(r"^  valve: \{order: 1, .*$", valve, text, flags=re.M)
    model = tmp_path / "valve_arm.yaml"
    model.write_text(text)
    work = tmp_path / "daq"
    shutil.copytree(EXAMPLE, work, ignore=shutil.ignore_patterns("build"))
    subprocess.run(["make", "-C", str(work), "--no-print-directory", "all", f"ROOT={ROOT}", f"MODEL={model}",
                    f"ARCGEN={sys.executable} -m arcgen.cli", f"PYTHON={sys.executable}"],
                   check=True, capture_output=True, text=True, timeout=300)
    assert f"#define DAQ_N_REF {4 + order}" in (work / "build" / "daq_config.h").read_text()
    run = subprocess.run([str(work / "build" / "daq"), "--seconds", "3"], check=False, capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["steps"] == 3000 and 0 <= summary["max_abs_error_m"] < 0.01, summary


def test_bad_arguments(example: Path) -> None:
    run = subprocess.run([str(example / "build" / "daq"), "--seconds", "-1"],
                         check=False, capture_output=True, text=True, timeout=10)
    assert run.returncode == 2 and run.stdout == ""


@pytest.mark.parametrize("smoothings", [0, 1, 2])
def test_trajectory_matches_the_python_profile(example: Path, smoothings: int) -> None:
    """trajectory.c's slow move equals arcgen.sim.trajectory's jerk profile (x1d and 3 derivatives),
    and smoothed once or twice (the valve step's ref[5], ref[6]) arcgen.sim.snap.smoothed's of it."""
    from arcgen.sim.experiments import SNAP_RISE
    from arcgen.sim.snap import smoothed
    from arcgen.sim.trajectory import point_to_point

    assert f"#define MOVE_SNAP_RISE {SNAP_RISE!r}" in (EXAMPLE / "daq_main.c").read_text()
    lib_path = example / "build" / f"libtrajectory{smoothings}.so"
    subprocess.run(["cc", *CFLAGS, "-fPIC", "-shared", "-o", str(lib_path), str(example / "trajectory.c"), "-lm"],
                   check=True, capture_output=True, text=True, timeout=60)
    lib = ctypes.CDLL(str(lib_path))
    entries = 4 + smoothings
    row_type = ctypes.c_double * entries
    positions = (ctypes.c_double * 3)(-0.1, 0.1, -0.1)
    lib.trajectory_point_to_point.argtypes = [ctypes.c_void_p, ctypes.c_double * 3, ctypes.c_int, *[ctypes.c_double] * 4]
    lib.trajectory_smooth.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.trajectory_duration.restype = ctypes.c_double
    lib.trajectory_sample.argtypes = [ctypes.c_void_p, ctypes.c_double, row_type]
    tr = ctypes.create_string_buffer(65536)  # larger than sizeof(trajectory)
    assert lib.trajectory_point_to_point(tr, positions, 3, 0.1, 0.2, 2.0, 2.4) == 0
    python = point_to_point("slow", (-0.1, 0.1, -0.1), 0.1, 0.2, 2.0, dwell=2.4, dwell_start=1.2)
    for _ in range(smoothings):
        assert lib.trajectory_smooth(tr, SNAP_RISE) == 0
        python = smoothed(python, SNAP_RISE)
    assert lib.trajectory_smooth(tr, 0.0) == -1
    duration = 10.0 + smoothings * SNAP_RISE
    assert lib.trajectory_duration(tr) == pytest.approx(duration, abs=1e-12)
    times = np.concatenate((np.linspace(0.0, duration - 1e-3, 4001), np.random.default_rng(3).uniform(0.0, 8.8, 500)))
    expected = python.evaluate(times)
    scale = np.max(np.abs(expected), axis=0)  # each derivative on its own scale (the snap's is 1e4 m/s⁴)
    for t, row in zip(times, expected):
        out = row_type()
        lib.trajectory_sample(tr, float(t), out)
        assert np.all(np.abs(np.array(out[:]) - row) <= 1e-12 * np.maximum(scale, 1.0)), (t, out[:], row)
    out = row_type()
    lib.trajectory_sample(tr, duration + 3.7, out)  # periodic: a second pass
    assert np.allclose(out[:], python.evaluate(np.array([3.7]))[0], rtol=0, atol=1e-12 * max(scale.max(), 1.0))
    if smoothings == 2:
        assert lib.trajectory_smooth(tr, SNAP_RISE) == -1  # beyond crackle: refused


# -- the generated plant against the numpy plant ------------------------------------------------

# |C - numpy| <= RTOL_PLANT * (|numpy| + typical), per state: `typical` is the mean magnitude of that
# derivative over the sampled states (a derivative whose terms cancel is checked against the size
# of its terms, not against its own near-zero value). Both evaluate the same expressions in double
# in a different order; what is left is rounding.
RTOL_PLANT = 1e-13  # measured: 5.2e-16 at worst (P1 of the realistic rig); 1 ppm of beta_e shows as 9e-7
N_POINTS = 2000


def _compile_plant(folder: Path) -> tuple[ctypes.CDLL, dict]:
    """A plant build compiled as a shared library, with its manifest."""
    name = folder.name
    lib_path = folder / f"lib{name}.so"
    subprocess.run(["cc", *CFLAGS, "-fPIC", "-shared", "-o", str(lib_path), str(folder / f"{name}.c"), "-lm"],
                   check=True, capture_output=True, text=True, timeout=60)
    lib = ctypes.CDLL(str(lib_path))
    manifest = json.loads((folder / "manifest.json").read_text())
    n = len(manifest["state"])
    vector = ctypes.c_double * n
    getattr(lib, f"{name}_derivative").argtypes = [vector, ctypes.c_double, vector]
    getattr(lib, f"{name}_step").argtypes = [vector, ctypes.c_double, ctypes.c_double]
    getattr(lib, f"{name}_rest").argtypes = [vector, ctypes.c_double]
    return lib, manifest


@pytest.fixture(scope="module")
def plant_lib(example: Path) -> tuple[ctypes.CDLL, dict]:
    """The example's generated plant (the default, realistic rig) compiled as a shared library."""
    return _compile_plant(example / "build" / "swing_arm_plant")


def test_plant_truth_is_the_realistic_rig_of_the_simulator(plant_lib: tuple[ctypes.CDLL, dict]) -> None:
    _, manifest = plant_lib
    spec = load_model(MODEL)
    assert spec.plant.valve is not None and default_config(spec) == PlantConfig.realistic(spec, spec.plant.m)
    assert (default_config(spec).valve_order, default_config(spec).valve_hz) == (spec.plant.valve.order, spec.plant.valve.bandwidth)
    assert manifest["truth"] == dataclasses.asdict(default_config(spec))
    assert manifest["state"] == ["x", "v", "P1", "P2", "xv_valve", "zf"]


def _configs() -> dict[str, PlantConfig]:
    """Structures beside the realistic rig: smooth Stribeck friction with a second-order valve, load and
    supply of its own; the controller's structure with an ideal valve."""
    spec = load_model(MODEL)
    realistic = PlantConfig.realistic(spec, spec.plant.m)
    smooth = realistic.replace(friction="smooth", v_smooth=2.0e-3, air_fraction=0.0, p_laminar=0.0, valve_order=2,
                               valve_damping=0.8, valve_hz=25.0, end_stops=False, load_force=-800.0, dn=0.3,
                               Ps=0.9 * spec.plant.Ps, Pr=2.0e5)
    ideal = PlantConfig.ideal(spec, mass=1.3 * spec.plant.m, dn=-0.2).replace(b=500.0, Fc=150.0, Fs=150.0)
    return {"smooth_second_order": smooth, "ideal_valve": ideal}


def _states(names: list[str], config: PlantConfig, n: int, rng: np.random.Generator) -> np.ndarray:
    """n random states (n, len(names)) over the stroke (and 1 mm beyond), both flow directions, both
    signs of velocity, with closed-valve and standstill points."""
    g = load_model(MODEL).plant
    ps = g.Ps if config.Ps is None else config.Ps
    low = max(-0.05 * ps, P_VAPOUR - P_ATM) if config.air_fraction > 0 else -0.05 * ps
    ranges = {"x": (g.stroke[0] - 1e-3, g.stroke[1] + 1e-3), "v": (-0.5, 0.5), "P1": (low, 1.05 * ps),
              "P2": (low, 1.05 * ps), "xv_valve": (-1.2 * config.xv_limit, 1.2 * config.xv_limit),
              "dxv_valve": (-500.0, 500.0), "zf": (-3e-4, 3e-4)}
    s = np.column_stack([rng.uniform(*ranges[name], n) for name in names])
    s[::10, names.index("v")] = 0.0
    if "xv_valve" in names:
        s[1::10, names.index("xv_valve")] = 0.0
    return s


def _numpy_derivatives(config: PlantConfig, names: list[str], s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """ds/dt of arcgen.hydraulics.plant.Plant at the same states: (n, len(names))."""
    rows = [STATE_ROWS[name] for name in names]
    full = np.zeros((STATE_SIZE, len(s)))
    full[rows] = s.T
    plant = Plant(load_model(MODEL).plant, [config] * len(s))
    return plant.derivative(0.0, full, u)[rows].T


def _c_derivatives(lib: ctypes.CDLL, manifest: dict, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    vector = ctypes.c_double * s.shape[1]
    derivative = getattr(lib, f"{manifest['name']}_derivative")
    out = np.empty_like(s)
    ds = vector()
    for i in range(len(s)):
        derivative(vector(*s[i]), float(u[i]), ds)
        out[i] = ds[:]
    return out


def _agree(lib: ctypes.CDLL, manifest: dict, config: PlantConfig) -> None:
    rng = np.random.default_rng(20240611)
    names = manifest["state"]
    s = _states(names, config, N_POINTS, rng)
    u = rng.uniform(-config.xv_limit, config.xv_limit, N_POINTS)  # the numpy plant is driven within range
    expected = _numpy_derivatives(config, names, s, u)
    got = _c_derivatives(lib, manifest, s, u)
    assert np.all(np.isfinite(expected)) and np.all(np.isfinite(got))
    typical = np.mean(np.abs(expected), axis=0)
    bad = np.abs(got - expected) > RTOL_PLANT * (np.abs(expected) + typical)
    assert not bad.any(), [(names[j], s[i], u[i], got[i, j], expected[i, j]) for i, j in zip(*np.nonzero(bad))][:3]


def test_generated_plant_of_the_realistic_rig_has_the_numpy_plants_derivatives(
        plant_lib: tuple[ctypes.CDLL, dict]) -> None:
    spec = load_model(MODEL)
    _agree(*plant_lib, PlantConfig.realistic(spec, spec.plant.m))


@pytest.mark.parametrize("structure", sorted(_configs()))
def test_generated_plant_of_other_structures_has_the_numpy_plants_derivatives(structure: str,
                                                                              tmp_path: Path) -> None:
    config = _configs()[structure]
    folder = build_plant(load_model(MODEL), tmp_path, config)
    lib, manifest = _compile_plant(folder)
    assert manifest["truth"] == dataclasses.asdict(config)
    _agree(lib, manifest, config)


def test_generated_plant_step_follows_the_numpy_plants_trajectory(plant_lib: tuple[ctypes.CDLL, dict]) -> None:
    """From rest, 40 RK4 steps of 0.25 ms with the valve opening: the C step and `Plant.advance`
    (one substep each) stay within 1e-9 relative (+ 1e-9 of the state's scale) of each other."""
    lib, manifest = plant_lib
    spec = load_model(MODEL)
    config = PlantConfig.realistic(spec, spec.plant.m).replace(substeps=1)
    names = manifest["state"]
    rows = [STATE_ROWS[name] for name in names]
    vector = ctypes.c_double * len(names)
    state = vector()
    lib.swing_arm_plant_rest(state, -0.1)
    plant = Plant(spec.plant, [config])
    s = plant.initial_state(np.array([-0.1]))
    assert np.array_equal(np.array(state[:]), s[rows, 0])
    h, u = 2.5e-4, 3.0
    typical = {"x": 0.1, "v": 0.1, "P1": spec.plant.Ps, "P2": spec.plant.Ps, "xv_valve": config.xv_limit,
               "dxv_valve": 100.0, "zf": 1e-4}
    scale = np.array([typical[name] for name in names])
    for k in range(40):
        lib.swing_arm_plant_step(state, u, h)
        s = plant.advance(k * h, s, np.array([u]), h)
        got, expected = np.array(state[:]), s[rows, 0]
        assert np.all(np.abs(got - expected) <= 1e-9 * (np.abs(expected) + scale)), (k, got, expected)
    assert state[names.index("xv_valve")] > 0 and state[names.index("v")] > 0  # the valve opened, the rod moves


def test_plant_command_line_builds_with_a_changed_parameter_and_refuses_bad_ones_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plant", str(MODEL), "--out", str(tmp_path), "--set", "mass=4000"]) == 0
    manifest = json.loads((tmp_path / "swing_arm_plant" / "manifest.json").read_text())
    assert manifest["truth"]["mass"] == 4000.0
    assert main(["plant", str(MODEL), "--out", str(tmp_path), "--set", "Fc=600"]) == 0
    truth = json.loads((tmp_path / "swing_arm_plant" / "manifest.json").read_text())["truth"]
    # the realistic rig's 400/300 stiction ratio kept, and its bristles' σ0, σ1 scaled alike (PlantConfig.with_coulomb)
    assert (truth["Fc"], truth["Fs"], truth["sigma0"], truth["sigma1"]) == (600.0, 800.0, 4.0e6, 4.0e3)
    assert main(["plant", str(MODEL), "--out", str(tmp_path), "--set", "Fc=600", "--set", "sigma0=3e6"]) == 0
    truth = json.loads((tmp_path / "swing_arm_plant" / "manifest.json").read_text())["truth"]
    assert (truth["Fs"], truth["sigma0"], truth["sigma1"]) == (800.0, 3.0e6, 4.0e3)  # a value set is kept as set
    assert sorted(p.name for p in tmp_path.iterdir()) == ["swing_arm_plant"]  # no staging left
    capsys.readouterr()
    for setting, problem in (("colour=red", "expected NAME=VALUE with NAME one of"), ("mass", "expected NAME=VALUE"),
                             ("mass=heavy", "'heavy' is not a number"), ("mass=nan", "'nan' is not a finite number"),
                             ("mass=1e999", "is beyond the range of a double"), ("mass=-1", "mass must be positive")):
        assert main(["plant", str(MODEL), "--out", str(tmp_path / "bad"), "--set", setting]) == 2
        err = capsys.readouterr().err
        assert err.startswith("arcgen: --set") and problem in err and err.count("\n") == 1, err
    # a time-varying disturbance is the one PlantConfig field the generated plant cannot have (no time input)
    assert main(["plant", str(MODEL), "--out", str(tmp_path / "bad"), "--set", "disturbance=0.5"]) == 2
    err = capsys.readouterr().err
    assert "disturbance must be 0" in err and err.count("\n") == 1, err
    assert not (tmp_path / "bad").exists()


def test_plant_nominal_has_the_model_values() -> None:
    spec = load_model(MODEL)
    text = generate_plant(spec, nominal_config(spec))["swing_arm_plant.c"]
    assert "tanh" not in text  # no Coulomb friction in the swing arm's model
