"""The C step keeps its promises where float rounding and compiler flags could break them.

- A float build keeps θ̂ inside the model file's bounds: its bounds are rounded inward to float
  (0.94873 is 0.94873005f, not the nearest 0.9487299919f), its comparisons against constants are
  the exact comparisons, and its header reports the bounds it uses.
- A finite double beyond the float range, passed to a float build, becomes infinite at the
  runtime's conversion: status NONFINITE_INPUT, xv = 0, no numpy warning.
- The generated C refuses -ffast-math and -ffinite-math-only (#error): they let the compiler delete
  the isfinite() checks the never-NaN guarantee rests on.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
from support import CONFIGS, to_yaml

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import parse_model

ROOT = Path(__file__).resolve().parents[2]
CC = shutil.which("cc") or "cc"


@pytest.fixture(scope="module")
def float_builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, arcgen.StepFunction]:
    """The committed float build and a float build of the Theorem-1 configuration (all six adapted)."""
    theorem = CONFIGS["theorem_model"]()
    spec = parse_model(to_yaml(theorem), "theorem.yaml")
    path = build(spec, tmp_path_factory.mktemp("float"), precision="float").path
    return {"swing_arm": arcgen.load(ROOT / "generated" / "float" / "swing_arm", backend="c"),
            "theorem": arcgen.load(path, backend="c")}


@pytest.mark.parametrize("name", ["swing_arm", "theorem"])
def test_the_float_build_keeps_theta_hat_inside_the_model_bounds(float_builds, name: str) -> None:
    step = float_builds[name]
    lo, hi = step.theta_min, step.theta_max
    rng = np.random.default_rng(6)
    n = 4000
    outward_lo = np.nextafter(lo.astype(np.float32), np.float32(-np.inf)).astype(float)
    outward_hi = np.nextafter(hi.astype(np.float32), np.float32(np.inf)).astype(float)
    theta = np.vstack([np.tile(lo, (n // 4, 1)), np.tile(hi, (n // 4, 1)),
                       np.tile(outward_lo, (n // 4, 1)), np.tile(outward_hi, (n // 4, 1))])
    ref = rng.normal(0.0, [0.2, 1.0, 50.0, 500.0], (n, 4))  # large errors: large adaptation steps
    y = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.normal(0, 1.0, n), rng.uniform(-1e6, 3e7, (n, 2))])
    result = step.step_batch(ref, y, theta)
    assert np.all(result.theta_next >= lo) and np.all(result.theta_next <= hi)
    for i in range(0, n, 97):
        one = step.step(ref[i], y[i], theta[i])
        assert np.all(one.theta_next >= lo) and np.all(one.theta_next <= hi)


@pytest.mark.parametrize("name", ["swing_arm", "theorem"])
def test_the_float_header_reports_the_inward_rounded_bounds_it_uses(float_builds, name: str) -> None:
    step = float_builds[name]
    header = (step.build_dir / f"{step.name}.h").read_text()
    found = re.search(r"min = \{ ([^}]*) \},\s*\*\s*max = \{ ([^}]*) \}", header)
    assert found, "the float header names the bounds it uses"
    used_lo, used_hi = (np.array([float(np.float32(v.rstrip("f"))) for v in g.split(", ")]) for g in found.groups())
    assert np.all(used_lo >= step.theta_min) and np.all(used_hi <= step.theta_max)
    assert np.all(used_lo.astype(np.float32) == used_lo) and np.all(used_hi.astype(np.float32) == used_hi)
    # the tightest such floats: one float further out is outside the model's bounds
    assert np.all(np.nextafter(used_lo.astype(np.float32), np.float32(-np.inf)) < step.theta_min)
    assert np.all(np.nextafter(used_hi.astype(np.float32), np.float32(np.inf)) > step.theta_max)


def test_a_double_beyond_the_float_range_is_a_nonfinite_input_without_a_warning(float_builds) -> None:
    step = float_builds["swing_arm"]
    nonfinite = step.status_bits["NONFINITE_INPUT"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one = step.step((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e300, 4e6), step.theta0)
        many = step.step_batch([(0.0, 0.0, 0.0, 0.0)] * 2, [(0.0, 0.0, 1e300, 4e6), (0.0, -1e39, 3e6, 4e6)],
                               [step.theta0] * 2)
    assert one.status == nonfinite and one.xv == 0.0
    assert list(many.status) == [nonfinite, nonfinite] and list(many.xv) == [0.0, 0.0]
    assert np.all(np.isfinite(many.theta_next))


@pytest.mark.parametrize("flag", ["-ffast-math", "-ffinite-math-only"])
def test_the_generated_c_refuses_fast_math(tmp_path: Path, flag: str) -> None:
    for build_dir in (ROOT / "generated" / "swing_arm", ROOT / "generated" / "float" / "swing_arm"):
        source = build_dir / "swing_arm.c"
        plain = subprocess.run([CC, "-std=c99", "-O2", "-c", str(source), "-o", str(tmp_path / "a.o")],
                               capture_output=True, text=True)
        assert plain.returncode == 0, plain.stderr
        fast = subprocess.run([CC, "-std=c99", "-O2", flag, "-c", str(source), "-o", str(tmp_path / "b.o")],
                              capture_output=True, text=True)
        assert fast.returncode != 0
        assert "must not be compiled with -ffast-math or -ffinite-math-only" in fast.stderr


@pytest.mark.parametrize("backend", ["python", "c"])
def test_an_infinite_adaptation_step_is_a_numeric_fault_that_keeps_theta_hat(backend: str) -> None:
    """y = (0, 0, 1e200, 1e6): finite inputs, but tau and theta_hat + Ts*Gamma*tau are infinite; the
    clamp used to turn that into theta_max with status 4 only. Now: NUMERIC_FAULT, xv = 0, θ̂ kept."""
    step = arcgen.load(ROOT / "generated" / "swing_arm", backend=backend)
    fault = step.status_bits["NUMERIC_FAULT"]
    theta = step.theta0
    one = step.step((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e200, 1e6), theta)
    many = step.step_batch([(0.0, 0.0, 0.0, 0.0)] * 2, [(0.0, 0.0, 1e200, 1e6), (0.0, 0.0, 3e6, 4e6)], [theta] * 2)
    assert one.status & fault and one.xv == 0.0 and np.array_equal(one.theta_next, theta)
    assert many.status[0] & fault and many.xv[0] == 0.0 and np.array_equal(many.theta_next[0], theta)
    assert many.status[1] & fault == 0  # the fault is of that row only
