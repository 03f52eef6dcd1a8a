"""The controller FMU (`arcgen build --fmu 2|3`): valid for FMPy, and the same numbers as the C step.

FMPy is the judge: `fmpy.validation.validate_fmu` must report no problem, and `fmpy.simulate_fmu`
drives the FMU from an input table (the rows of `arcgen.targets.mcu.rows`, fault rows included)
with a communication step of Ts. Row k is applied at t_k = k*Ts; the output recorded at t_{k+1} is
the result of the step on row k, and must equal the direct C call (`arcgen.load(build, "c")`,
θ̂ carried from θ0) bit for bit: xv, status and θ̂.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.codegen.backends import BACKENDS
from arcgen.codegen.backends.fmu.backend import VERSIONS
from arcgen.targets.mcu.rows import COLUMNS, input_rows
from arcgen.hydraulics.pipeline import build
from arcgen.cli import main
from arcgen.hydraulics.model import load_model

fmpy = pytest.importorskip("fmpy", reason="needs FMPy: pip install fmpy==0.3.32")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
THETA = tuple(f"theta{i}" for i in range(1, 7))

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")


@pytest.fixture(scope="module")
def spec():
    return load_model(MODEL)


@pytest.fixture(scope="module")
def fmus(spec, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[int, str], Path]:
    """(FMI version, precision) -> build folder holding swing_arm.fmu."""
    out = {}
    for version in VERSIONS:
        for precision in ("double", "float"):
            target = tmp_path_factory.mktemp(f"fmu{version}{precision}")
            out[version, precision] = build(spec, target, precision=precision, fmu=version).path
    return out


def _table(rows: np.ndarray, Ts: float) -> np.ndarray:
    """FMPy's input signal: the time column k*Ts (as simulate_fmu computes its communication points)."""
    table = np.zeros(len(rows), dtype=[("time", np.float64)] + [(c, np.float64) for c in COLUMNS])
    table["time"] = np.arange(len(rows)) * Ts
    for i, column in enumerate(COLUMNS):
        table[column] = rows[:, i]
    return table


def _bits(value: float) -> str:
    return np.float64(value).tobytes().hex()


@pytest.mark.parametrize("version", VERSIONS)
def test_controller_fmu_validates_with_fmpy_without_problems(fmus, version: int) -> None:
    assert validate_fmu(str(fmus[version, "double"] / "swing_arm.fmu")) == []


@pytest.mark.parametrize("key", [(v, p) for v in VERSIONS for p in ("double", "float")])
def test_controller_fmu_driven_by_simulate_fmu_equals_the_direct_c_call_bit_for_bit(spec, fmus, key) -> None:
    folder = fmus[key]
    rows = input_rows(spec)
    step = arcgen.load(folder, backend="c")
    Ts = step.Ts
    result = simulate_fmu(str((folder / "swing_arm.fmu").resolve()), start_time=0.0, stop_time=len(rows) * Ts,
                          output_interval=Ts, input=_table(rows, Ts), output=["xv", "status", *THETA])
    assert len(result) == len(rows) + 1
    assert result["xv"][0] == 0.0 and result["status"][0] == 0
    assert [_bits(result[t][0]) for t in THETA] == [_bits(v) for v in step.theta0.astype(step.dtype)]
    theta = step.theta0
    expected, got = [], []
    for k, row in enumerate(rows):
        r = step.step(row[:4], row[4:], theta)
        theta = r.theta_next
        expected.append((_bits(r.xv), r.status, *(_bits(v) for v in theta)))
        got.append((_bits(result["xv"][k + 1]), int(result["status"][k + 1]),
                    *(_bits(result[t][k + 1]) for t in THETA)))
    assert got == expected
    statuses = {e[1] for e in expected}
    assert {1, 2, 4} <= {bit for s in statuses for bit in (1, 2, 4, 16) if s & bit}  # the fault rows ran


def test_theta0_is_a_parameter_that_sets_the_initial_estimate(spec, fmus) -> None:
    folder = fmus[2, "double"]
    step = arcgen.load(folder, backend="c")
    theta0 = step.theta0.copy()
    theta0[0] = 0.5 * (step.theta_min[0] + step.theta_max[0])
    rows = input_rows(spec)[:5]
    result = simulate_fmu(str((folder / "swing_arm.fmu").resolve()), start_time=0.0, stop_time=5 * step.Ts,
                          output_interval=step.Ts, input=_table(rows, step.Ts), output=["xv", "theta1"],
                          start_values={"theta1_0": float(theta0[0])})
    assert result["theta1"][0] == theta0[0]
    r = step.step(rows[0, :4], rows[0, 4:], theta0)
    assert _bits(result["xv"][1]) == _bits(r.xv) and _bits(result["theta1"][1]) == _bits(r.theta_next[0])


@pytest.mark.parametrize("version", VERSIONS)
def test_a_communication_step_other_than_a_multiple_of_Ts_is_an_error_with_a_logged_message(fmus, version: int) -> None:
    folder = fmus[version, "double"]
    messages: list[str] = []

    def logger(*args) -> None:
        messages.append(args[-1].decode())

    with pytest.raises(Exception):
        simulate_fmu(str((folder / "swing_arm.fmu").resolve()), stop_time=0.015, output_interval=0.0015,
                     logger=logger)
    assert any("communication step size 0.0015" in m and "Ts = 0.001" in m for m in messages), messages


def test_an_out_of_bounds_theta0_is_refused_at_initialization_with_a_logged_message(fmus) -> None:
    folder = fmus[2, "double"]
    messages: list[str] = []
    with pytest.raises(Exception):
        simulate_fmu(str((folder / "swing_arm.fmu").resolve()), stop_time=0.01, output_interval=0.001,
                     start_values={"theta1_0": 100.0}, logger=lambda *a: messages.append(a[-1].decode()))
    assert any("theta1_0 = 100 is outside its bounds" in m for m in messages), messages


@pytest.mark.parametrize("version", VERSIONS)
def test_fmu_bytes_are_the_same_for_every_build_and_the_token_is_the_sources_hash(spec, fmus, version,
                                                                                 tmp_path: Path) -> None:
    again = build(spec, tmp_path, fmu=version).path / "swing_arm.fmu"
    first = fmus[version, "double"] / "swing_arm.fmu"
    assert again.read_bytes() == first.read_bytes()
    with zipfile.ZipFile(first) as archive:
        names = archive.namelist()
        assert names == sorted(names)
        assert {i.date_time for i in archive.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        header = archive.read("sources/fmu_model.h").decode()
    token = read_model_description(str(first)).guid
    assert f'#define FMU_TOKEN "{token}"' in header
    other = build(spec, tmp_path / "float", precision="float", fmu=version).path / "swing_arm.fmu"
    assert read_model_description(str(other)).guid != token  # other sources, other token


def test_build_command_writes_the_fmu_and_lists_it_in_the_manifest(tmp_path: Path, capsys) -> None:
    assert main(["build", str(MODEL), "--out", str(tmp_path), "--fmu", "2"]) == 0
    assert "FMI 2.0 FMU" in capsys.readouterr().out
    folder = tmp_path / "swing_arm"
    assert zipfile.is_zipfile(folder / "swing_arm.fmu")
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["backends"]["fmu"] == {"files": ["swing_arm.fmu"], "options": {"fmi": "2", "precision": "double"}}
    assert manifest["files"]["swing_arm.fmu"] == hashlib.sha256((folder / "swing_arm.fmu").read_bytes()).hexdigest()


def test_the_fmu_is_a_registered_backend_that_writes_nothing_unless_asked(spec, fmus, tmp_path: Path) -> None:
    fmu = BACKENDS["fmu"]
    result = build(spec, tmp_path)
    assert not (result.path / "swing_arm.fmu").exists()
    assert "fmu" not in json.loads((result.path / "manifest.json").read_text())["backends"]
    assert fmu.render(result.ir, {"fmi": "none", "precision": "double"}) == {}
    options = {"fmi": "3", "precision": "float"}
    files = fmu.render(result.ir, options)
    with zipfile.ZipFile(io.BytesIO(files["swing_arm.fmu"])) as archive:  # render is pure: sources, no binary
        assert not [n for n in archive.namelist() if n.startswith("binaries/")]
        assert "sources/swing_arm.c" in archive.namelist()
    assert fmu.render(result.ir, options) == files
    assert fmu.compile(files, options) == {"swing_arm.fmu": (fmus[3, "float"] / "swing_arm.fmu").read_bytes()}


def test_without_fmpys_headers_the_build_stops_with_one_line_naming_the_install_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import arcgen.codegen.backends.fmu.backend as backend

    monkeypatch.setattr(backend.importlib.util, "find_spec", lambda name: None)
    assert main(["build", str(MODEL), "--out", str(tmp_path), "--fmu", "3"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install fmpy==0.3.32" in err[0]
    assert not (tmp_path / "swing_arm").exists()


@pytest.mark.parametrize("version", VERSIONS)
def test_the_fmus_sources_rebuild_with_fmpys_cmake_project_into_a_binary_giving_the_same_results(
        spec, fmus, version: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The sources folder is a complete source FMU: FMPy's own build (its CMake project over the
    SourceFiles of FMI 2 / the buildDescription.xml of FMI 3) makes a binary with the same numbers."""
    from fmpy.build import build_platform_binary

    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}:{os.environ.get('PATH', '')}")
    if shutil.which("cmake") is None:
        pytest.skip("needs cmake (a dependency of FMPy): pip install fmpy==0.3.32")
    fmu = fmus[version, "double"] / "swing_arm.fmu"
    source = tmp_path / "source"
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(source, members=[n for n in archive.namelist() if not n.startswith("binaries/")])
    (tmp_path / "cmake").mkdir()
    build_platform_binary(str(source), build_dir=str(tmp_path / "cmake"))
    assert list((source / "binaries").rglob("swing_arm.so"))
    rows = input_rows(spec)[::3]
    runs = [simulate_fmu(str(path.resolve()), stop_time=len(rows) * 1e-3, output_interval=1e-3,
                         input=_table(rows, 1e-3), output=["xv", "status", *THETA]) for path in (fmu, source)]
    assert runs[0].tobytes() == runs[1].tobytes()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_saved_fmu_state_and_its_serialized_copy_replay_the_same_steps(spec, fmus, version: int) -> None:
    """canGetAndSetFMUState: after restoring a state taken at step 10 (directly or through its
    serialized bytes) the next steps give the same xv and θ̂ bits as the first time."""
    from fmu_slave import start_slave

    fmu, description = start_slave(fmus[version, "double"] / "swing_arm.fmu", "c")
    vrs = {v.name: v.valueReference for v in description.modelVariables}
    get, put = (fmu.getReal, fmu.setReal) if version == 2 else (fmu.getFloat64, fmu.setFloat64)
    rows = input_rows(spec)
    inputs = [vrs[c] for c in COLUMNS]
    outputs = [vrs["xv"], *(vrs[t] for t in THETA)]

    def run(first: int, last: int) -> list[str]:
        out = []
        for k in range(first, last):
            put(inputs, list(rows[k]))
            fmu.doStep(k * 1e-3, 1e-3)
            out += [_bits(v) for v in get(outputs)]
        return out

    run(0, 10)
    state = fmu.getFMUState()
    serialized = fmu.serializeFMUstate(state) if version == 2 else fmu.serializeFMUState(state)
    first = run(10, 30)
    fmu.setFMUState(state)
    assert run(10, 30) == first
    copy = fmu.deSerializeFMUstate(serialized) if version == 2 else fmu.deserializeFMUState(serialized)
    fmu.setFMUState(copy)
    assert run(10, 30) == first
    fmu.freeFMUState(state)
    fmu.freeFMUState(copy)
    fmu.terminate()
    fmu.freeInstance()
