"""The generated C: strict-clean in both precisions (step, batch shim and simulated plant), prefixed
symbols, libm only, float really float."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from reference.arc_reference import reference_step
from support import CONFIGS, random_points, to_yaml

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import parse_model
from arcgen.hydraulics.plantgen import build_plant

STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wmissing-prototypes", "-Wstrict-prototypes", "-Wconversion", "-Wcast-qual", "-Wundef", "-Werror", "-O2"]
LIBM = {"sqrt", "sqrtf", "tanh", "tanhf", "expm1", "expm1f", "fabs", "fabsf", "exp", "expf", "log", "logf", "pow", "powf"}
CC = shutil.which("cc") or shutil.which("gcc")


@pytest.fixture(scope="module")
def both_precisions(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    out = {}
    for name, make in CONFIGS.items():
        spec = parse_model(to_yaml(make()), f"{name}.yaml")
        for precision in ("double", "float"):
            out[name, precision] = build(spec, tmp_path_factory.mktemp(precision), precision=precision).path
    return out


def compile_object(build_dir: Path, tmp_path: Path, file: str | None = None) -> Path:
    name = file or f"{build_dir.name}.c"
    obj = tmp_path / f"{Path(name).stem}.o"
    result = subprocess.run([CC, *STRICT, "-c", str(build_dir / name), "-o", str(obj)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return obj


def symbols(obj: Path, *flags: str) -> set[str]:
    listing = subprocess.run(["nm", *flags, str(obj)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in listing.splitlines() if line.strip()}


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", CONFIGS)
def test_c_compiles_clean_under_strict_flags(both_precisions, name: str, precision: str, tmp_path: Path) -> None:
    compile_object(both_precisions[name, precision], tmp_path)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_batch_shim_compiles_clean_and_exports_only_its_entry_point(both_precisions, precision: str,
                                                                    tmp_path: Path) -> None:
    for name in CONFIGS:
        build_dir = both_precisions[name, precision]
        obj = compile_object(build_dir, tmp_path, f"{build_dir.name}_batch.c")
        assert symbols(obj, "-g", "--defined-only") == {f"{build_dir.name}_batch"}


def test_simulated_plant_compiles_clean_under_strict_flags_with_libm_only(tmp_path: Path) -> None:
    spec = parse_model(to_yaml(CONFIGS["friction_leak_model"]()), "plant.yaml")
    folder = build_plant(spec, tmp_path)
    obj = compile_object(folder, tmp_path)
    prefix = folder.name + "_"
    assert symbols(obj, "-g", "--defined-only") == {prefix + "rest", prefix + "derivative", prefix + "step"}
    assert symbols(obj, "-u") <= LIBM


@pytest.mark.parametrize("precision", ["double", "float"])
def test_exported_symbols_are_prefixed_and_only_libm_is_needed(both_precisions, precision: str,
                                                               tmp_path: Path) -> None:
    for name in CONFIGS:
        build_dir = both_precisions[name, precision]
        obj = compile_object(build_dir, tmp_path)
        exported = symbols(obj, "-g", "--defined-only")
        prefix = build_dir.name + "_"
        assert exported == {prefix + "init", prefix + "step"}, exported
        undefined = symbols(obj, "-u")
        assert undefined <= LIBM, f"needs more than libm: {sorted(undefined - LIBM)}"


def test_float_build_uses_float_functions_and_literals_only(both_precisions) -> None:
    for name in CONFIGS:
        build_dir = both_precisions[name, "float"]
        code = (build_dir / f"{build_dir.name}.c").read_text()
        body = code[code.index("_step("):]
        assert "typedef float" in (build_dir / f"{build_dir.name}.h").read_text()
        assert not re.search(r"\b(sqrt|tanh|fabs|exp|log|pow)\(", body), "a double libm call in the float build"
        literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[+-]?\d+)?|\d+e[+-]?\d+)(f?)\b", body)
        assert literals and all(suffix == "f" for _, suffix in literals), "a double literal in the float build"


def test_no_allocation_no_io_no_mutable_globals(both_precisions, tmp_path: Path) -> None:
    for name in CONFIGS:
        obj = compile_object(both_precisions[name, "double"], tmp_path)
        listing = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
        kinds = {line.split()[-2] for line in listing.splitlines() if len(line.split()) >= 2}
        assert not kinds & {"D", "d", "B", "b", "C"}, f"writable data in the object: {listing}"


@pytest.mark.parametrize("name", CONFIGS)
def test_float_build_xv_is_within_10_mV_of_the_double_reference(both_precisions, name: str) -> None:
    model = CONFIGS[name]()
    step = arcgen.load(both_precisions[name, "float"], backend="c")
    points = random_points(model, 4000, seed=5)
    ref, y, theta = (np.array([p[i] for p in points]) for i in range(3))
    got = step.step_batch(ref=ref, y=y, theta_hat=theta).xv
    expected = np.array([reference_step(model, r, m, t)["xv"] for r, m, t in points])
    within = np.abs(got - expected) <= 0.01
    assert within.mean() >= 0.999, f"only {within.mean():.4%} within 10 mV; worst {np.abs(got - expected).max():.3g} V"
