"""The DAQ example (examples/daq) builds and runs, and its generated plant is equations (1)-(3).

The example is built with its own Makefile into a temporary copy and run for a short time; the
checks are on the JSON summary it prints last (timing is not asserted: test machines are noisy).
The generated plant C is loaded with ctypes and compared with an independent numpy evaluation of
(1)-(3) at random states: |c - r| <= RTOL * scale, where `scale` is the sum of the magnitudes of the
terms each derivative is summed from (so a derivative whose terms cancel is still checked to a few
ulp of its terms).
"""

from __future__ import annotations

import ctypes
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arcgen.model import load_model
from arcgen.cli import main
from arcgen.plantgen import generate_plant
from arcgen.symbolic.plant import PlantTruth

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "daq"
MODEL = ROOT / "examples" / "swing_arm.yaml"
SECONDS = 1.5
RTOL = 1e-12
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


def test_bad_arguments(example: Path) -> None:
    run = subprocess.run([str(example / "build" / "daq"), "--seconds", "-1"],
                         check=False, capture_output=True, text=True, timeout=10)
    assert run.returncode == 2 and run.stdout == ""


def test_trajectory_matches_the_python_profile(example: Path) -> None:
    """trajectory.c's slow move equals arcgen.sim.trajectory's jerk profile (x1d and 3 derivatives)."""
    from arcgen.sim.trajectory import point_to_point

    lib_path = example / "build" / "libtrajectory.so"
    subprocess.run(["cc", *CFLAGS, "-fPIC", "-shared", "-o", str(lib_path), str(example / "trajectory.c"), "-lm"],
                   check=True, capture_output=True, text=True, timeout=60)
    lib = ctypes.CDLL(str(lib_path))
    d4 = ctypes.c_double * 4
    positions = (ctypes.c_double * 3)(-0.1, 0.1, -0.1)
    lib.trajectory_point_to_point.argtypes = [ctypes.c_void_p, ctypes.c_double * 3, ctypes.c_int, *[ctypes.c_double] * 4]
    lib.trajectory_duration.restype = ctypes.c_double
    lib.trajectory_sample.argtypes = [ctypes.c_void_p, ctypes.c_double, d4]
    tr = ctypes.create_string_buffer(16384)  # larger than sizeof(trajectory)
    assert lib.trajectory_point_to_point(tr, positions, 3, 0.1, 0.2, 2.0, 2.4) == 0
    assert lib.trajectory_duration(tr) == pytest.approx(10.0, abs=1e-12)
    python = point_to_point("slow", (-0.1, 0.1, -0.1), 0.1, 0.2, 2.0, dwell=2.4, dwell_start=1.2)
    times = np.concatenate((np.linspace(0.0, 9.999, 4001), np.random.default_rng(3).uniform(0.0, 8.8, 500)))
    expected = python.evaluate(times)
    for t, row in zip(times, expected):
        out = d4()
        lib.trajectory_sample(tr, float(t), out)
        assert np.allclose(out[:], row, rtol=0, atol=1e-12), (t, out[:], row)
    out = d4()
    lib.trajectory_sample(tr, 10.0 + 3.7, out)  # periodic: a second pass
    assert np.allclose(out[:], python.evaluate(np.array([3.7]))[0], atol=1e-12)


# -- the generated plant against (1)-(3) -------------------------------------------------------


def plant_rhs(s: np.ndarray, u: float, g, t: dict) -> tuple[np.ndarray, np.ndarray]:
    """ds/dt of (1)-(3) with the first-order valve, and the scale of each entry's terms."""
    x, v, p1, p2, xv = s
    if xv >= 0:
        dp1, dp2 = g.Ps - p1, p2 - g.Pr
    else:
        dp1, dp2 = p1 - g.Pr, g.Ps - p2
    q1 = t["kq1"] * xv * math.sqrt(max(dp1, 0.0))
    q2 = t["kq2"] * xv * math.sqrt(max(dp2, 0.0))
    forces = (g.A1 * p1, -g.A2 * p2, -t["b"] * v, -t["Fc"] * math.tanh(v / t["v_friction"]), t["d"])
    v1, v2 = g.Vh1 + g.A1 * x, g.Vh2 - g.A2 * x
    cross = t["Ctm"] * (p1 - p2)
    flows1 = (q1, -g.A1 * v, -cross, -t["Cem1"] * (p1 - g.Pr))
    flows2 = (-q2, g.A2 * v, cross, -t["Cem2"] * (p2 - g.Pr))
    rate = 2.0 * math.pi * t["valve_hz"]
    command = min(max(u, -t["xv_max"]), t["xv_max"])
    rhs = np.array((v, sum(forces) / t["mass"], t["beta_e"] / v1 * sum(flows1), t["beta_e"] / v2 * sum(flows2),
                    rate * (command - xv)))
    scale = np.array((abs(v), sum(map(abs, forces)) / t["mass"], t["beta_e"] / v1 * sum(map(abs, flows1)),
                      t["beta_e"] / v2 * sum(map(abs, flows2)), rate * (abs(command) + abs(xv))))
    return rhs, scale


@pytest.fixture(scope="module")
def plant_lib(example: Path) -> tuple[ctypes.CDLL, dict]:
    """The example's generated plant compiled as a shared library, with its manifest."""
    folder = example / "build" / "swing_arm_plant"
    lib_path = folder / "libplant.so"
    subprocess.run(["cc", *CFLAGS, "-fPIC", "-shared", "-o", str(lib_path), str(folder / "swing_arm_plant.c"),
                    "-lm"], check=True, capture_output=True, text=True, timeout=60)
    lib = ctypes.CDLL(str(lib_path))
    d5 = ctypes.c_double * 5
    lib.swing_arm_plant_derivative.argtypes = [d5, ctypes.c_double, d5]
    lib.swing_arm_plant_step.argtypes = [d5, ctypes.c_double, ctypes.c_double]
    lib.swing_arm_plant_rest.argtypes = [d5, ctypes.c_double]
    return lib, json.loads((folder / "manifest.json").read_text())


def test_plant_truth_is_the_stated_default(plant_lib: tuple[ctypes.CDLL, dict]) -> None:
    _, manifest = plant_lib
    spec = load_model(MODEL)
    assert manifest["truth"] == vars(PlantTruth.default(spec))
    assert manifest["state"] == ["x", "v", "P1", "P2", "xv_valve"]


def test_plant_derivative_matches_equations(plant_lib: tuple[ctypes.CDLL, dict]) -> None:
    lib, manifest = plant_lib
    g, t = load_model(MODEL).plant, manifest["truth"]
    rng = np.random.default_rng(20240611)
    d5 = ctypes.c_double * 5
    worst = 0.0
    for i in range(3000):
        s = np.array((rng.uniform(*g.stroke), rng.uniform(-0.5, 0.5), rng.uniform(-0.05, 1.05) * g.Ps,
                      rng.uniform(-0.05, 1.05) * g.Ps, rng.uniform(-1.2, 1.2) * t["xv_max"]))
        if i % 10 == 0:
            s[4] = 0.0  # closed valve: the branch of (5) at xv = 0
        if i % 10 == 1:
            s[1] = 0.0
        u = float(rng.uniform(-1.5, 1.5) * t["xv_max"])
        out = d5()
        lib.swing_arm_plant_derivative(d5(*s), u, out)
        ref, scale = plant_rhs(s, u, g, t)
        err = np.abs(np.array(out[:]) - ref)
        assert np.all(err <= RTOL * scale), (s, u, list(out), ref)
        worst = max(worst, float(np.max(err / np.maximum(scale, 1e-300))))
    assert worst < RTOL


def test_plant_step_is_rk4(plant_lib: tuple[ctypes.CDLL, dict]) -> None:
    lib, manifest = plant_lib
    g, t = load_model(MODEL).plant, manifest["truth"]
    d5 = ctypes.c_double * 5
    state = d5()
    lib.swing_arm_plant_rest(state, -0.1)
    s = np.array(state[:])
    assert s[0] == -0.1 and s[1] == 0.0 and s[4] == 0.0
    assert abs(g.A1 * s[2] - g.A2 * s[3] + t["d"]) < 1e-9 * g.A1 * g.Ps  # force balance at rest
    assert s[2] + s[3] == pytest.approx(g.Ps + g.Pr, rel=1e-14)
    h, u = 2.5e-4, 3.0

    def f(z: np.ndarray) -> np.ndarray:
        return plant_rhs(z, u, g, t)[0]

    for _ in range(40):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        expected = s + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        lib.swing_arm_plant_step(state, u, h)
        s = np.array(state[:])
        assert np.allclose(s, expected, rtol=1e-11, atol=1e-12)
    assert s[4] > 0 and s[1] > 0  # the valve opened and the rod moves out


def test_plant_command_line_builds_with_a_changed_parameter_and_refuses_bad_ones_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plant", str(MODEL), "--out", str(tmp_path), "--set", "mass=4000"]) == 0
    manifest = json.loads((tmp_path / "swing_arm_plant" / "manifest.json").read_text())
    assert manifest["truth"]["mass"] == 4000.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["swing_arm_plant"]  # no staging left
    capsys.readouterr()
    for setting, problem in (("colour=red", "expected NAME=VALUE with NAME one of"), ("mass", "expected NAME=VALUE"),
                             ("mass=heavy", "'heavy' is not a finite number"), ("mass=-1", "mass must be positive")):
        assert main(["plant", str(MODEL), "--out", str(tmp_path / "bad"), "--set", setting]) == 2
        err = capsys.readouterr().err
        assert err.startswith("arcgen: --set") and problem in err and err.count("\n") == 1, err
    assert not (tmp_path / "bad").exists()


def test_plant_nominal_has_the_model_values() -> None:
    spec = load_model(MODEL)
    text = generate_plant(spec, PlantTruth.nominal(spec))["swing_arm_plant.c"]
    assert "tanh" not in text  # no Coulomb friction in the swing arm's model
