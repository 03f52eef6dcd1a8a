"""The Cortex-M target (`make mcu`): the float step runs on Cortex-M4F and Cortex-M7 under QEMU and
agrees with the host float build exactly, for the paper's law and for the valve step.

examples/mcu is built with its own Makefile in a temporary copy: the float build, cross-compiled
with the strict flags and -Werror for both cores, linked with the harness against picolibc and run
under QEMU (`mps2-an386`, `mps2-an500`) on the rows of `arcgen.targets.mcu.rows` (operating points
and fault rows), every state carried from its initial value. `make run` fails unless every row's
command, status and state entries equal the host's bit for bit; the tests then read its report.
The harness is generic over the step's interface (mcu_rows.h is generated from the build's IR): the
same harness runs the paper's law (ref[4], y[4], θ̂) and the valve step with an estimated spool
(ref[5] with x1d⁽⁴⁾, y[4], θ̂ and the spool estimate xv_hat).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arcgen.targets.mcu.backend import INSTALL_HINT, McuError, check, missing_tools, parse_run
from arcgen.targets.mcu.rows import COLUMNS, input_rows, reference_order
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "mcu"
MODEL = ROOT / "examples" / "swing_arm.yaml"
VALVE_STEP_NAME = "valve_arm"

toolchain = pytest.mark.skipif(bool(missing_tools()) or shutil.which("make") is None,
                               reason=f"needs the Cortex-M toolchain and QEMU ({', '.join(missing_tools())} "
                                      f"missing): {INSTALL_HINT}")


def valve_step_model(folder: Path, order: int = 1) -> Path:
    """The swing arm with the valve step (estimated spool) under another name: a first-order valve,
    or a second-order one (step 4: ref[6] with x1d⁽⁵⁾, a two-entry spool estimate)."""
    text = MODEL.read_text()
    assert "\ncontroller:\n" in text and "\nname: swing_arm\n" in f"\n{text}"
    gains = '{k4: "60 1/s"}' if order == 1 else '{k4: "60 1/s", k5: "150 1/s"}'
    text = (text.replace("\ncontroller:\n", f"\ncontroller:\n  valve_step: {gains}\n")
            .replace("name: swing_arm\n", f"name: {VALVE_STEP_NAME}\n"))
    if order == 2:
        valve = re.compile(r"^  valve: \{order: 1, .*$", re.M)
        assert valve.search(text)
        text = valve.sub('  valve: {order: 2, bandwidth: "25 Hz", damping: 0.8}', text)
    model = folder / f"{VALVE_STEP_NAME}.yaml"
    model.write_text(text)
    return model


def ir_of(build: Path, name: str) -> tuple[dict, list[dict]]:
    """The build's IR and its states (`state` in a step of one, `states` in a step of several)."""
    ir = json.loads((build / name / f"{name}.ir.json").read_text())
    return ir, ir["states"] if "states" in ir else [ir["state"]]


LAWS = {"paper": None, "valve_step": 1, "valve_step_order2": 2}  # the valve's order of each valve step


class Runs:
    """`make run` in a copy of examples/mcu, once per law: its build folder and report."""

    def __init__(self, factory: pytest.TempPathFactory) -> None:
        self.factory = factory
        self.made: dict[str, tuple[Path, subprocess.CompletedProcess, str]] = {}

    def make(self, law: str) -> tuple[Path, subprocess.CompletedProcess, str]:
        """The build folder, `make run`'s outcome and the step's name; the run may have failed."""
        if law not in self.made:
            work = self.factory.mktemp(f"mcu-{law}") / "mcu"
            shutil.copytree(EXAMPLE, work, ignore=shutil.ignore_patterns("build"))
            order = LAWS[law]
            model, name = (MODEL, "swing_arm") if order is None else (valve_step_model(work.parent, order),
                                                                      VALVE_STEP_NAME)
            arcgen = f"{sys.executable} -m arcgen.cli"
            result = subprocess.run(["make", "-C", str(work), "--no-print-directory", "run", f"ROOT={ROOT}",
                                     f"MODEL={model}", f"ARCGEN={arcgen}", f"PYTHON={sys.executable}"],
                                    capture_output=True, text=True, timeout=600)
            self.made[law] = (work / "build", result, name)
        return self.made[law]

    def __call__(self, law: str) -> tuple[Path, dict, str]:
        build, result, name = self.make(law)
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
        assert "equal to the host float build bit for bit" in result.stdout
        return build, json.loads((build / "report.json").read_text()), name


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    return Runs(tmp_path_factory)


@pytest.fixture(scope="module", params=["paper", "valve_step"])
def run(request: pytest.FixtureRequest, runs: Runs) -> tuple[Path, dict, str]:
    """The build folder, report and step name of one law's run."""
    return runs(request.param)


@toolchain
def test_both_cores_run_every_row_and_agree_with_the_host_float_build_bit_for_bit(run) -> None:
    build, report, name = run
    expected = (build / "expected.txt").read_text().splitlines()
    statuses = {int(line.split()[1]) for line in expected}
    assert {1, 2, 4} <= {bit for s in statuses for bit in (1, 2, 4) if s & bit}  # the fault rows are there
    _, states = ir_of(build, name)
    entries = [e for s in states for e in s["entries"]]
    assert report["result_words"][2:] == [f"{s['name']}[{i}]" for s in states for i in range(len(s["entries"]))]
    assert {len(line.split()) for line in expected} == {2 + len(entries)}  # command, status, every state entry
    for core in ("m4", "m7"):
        assert report["cores"][core]["rows_equal_to_host"] == len(expected) == report["rows"]
        assert parse_run((build / core / "run.txt").read_text()).results == expected


@toolchain
def test_the_rows_hold_every_input_array_that_is_not_a_state_and_every_state_is_carried(run) -> None:
    build, report, name = run
    ir, carried = ir_of(build, name)
    states = [s["name"] for s in carried]
    plain = [g for g in ir["inputs"] if g["name"] not in states]
    header = (build / "mcu_rows.h").read_text()
    assert f"#define MCU_N_COLUMNS {sum(len(g['entries']) for g in plain)}\n" in header
    for g in plain:
        assert f"    MCU_REAL {g['name']}[{len(g['entries'])}];\n" in header
    assert report["states"] == states
    expected = [line.split()[2:] for line in (build / "expected.txt").read_text().splitlines()]
    start = 0
    for s in carried:
        columns = {tuple(words[start:start + len(s["entries"])]) for words in expected}
        assert len(columns) > 3, f"{s['name']} does not move from row to row"
        start += len(s["entries"])


def test_the_harness_has_no_array_size_or_name_of_its_own() -> None:
    source = (EXAMPLE / "mcu_main.c").read_text()
    code = re.sub(r"/\*.*?\*/", "", source, flags=re.S)
    for word in ("ref", "y", "theta_hat", "theta", "xv", "xv_hat", "N_THETA"):
        assert not re.search(rf"\b{word}\b", code), word
    assert not re.search(r"\[\d+\]", code)


@toolchain
def test_the_float_step_object_has_no_double_precision_code_or_soft_float_call(run) -> None:
    _, report, _ = run
    for core in ("m4", "m7"):
        figures = report["cores"][core]
        assert figures["double_instructions"] == [] and figures["soft_double_calls"] == []
        assert figures["static_instructions"] > 100  # the disassembly was read


@toolchain
def test_report_gives_flash_stack_and_instructions_per_step_for_each_core(run) -> None:
    _, report, _ = run
    for core in ("m4", "m7"):
        c = report["cores"][core]
        assert 500 < c["flash_bytes"] < 20000
        assert 0 < c["stack_bytes"] < 1024
        assert 100 < c["instructions_per_step_mean"] <= c["instructions_per_step_max"] < 5000
        assert c["instructions_per_step_nonfinite_input"] < c["instructions_per_step_mean"]  # early return
        assert c["estimate_us"] > 0


@toolchain
def test_the_valve_step_costs_more_instructions_than_the_papers_step(runs: Runs) -> None:
    _, paper, _ = runs("paper")
    _, valve, _ = runs("valve_step")
    for core in ("m4", "m7"):
        p, v = paper["cores"][core], valve["cores"][core]
        # the step's own work grows (more operations, 12 divisions/square roots against 7) ...
        assert v["static_instructions"] > p["static_instructions"]
        assert v["instructions_per_step_mean"] > 1.2 * p["instructions_per_step_mean"]
        # ... while a non-finite input returns early from both: the measured call is the same shape
        # in both runs, its cost subtracted (the early return of the valve step checks more inputs)
        assert abs(v["instructions_per_step_nonfinite_input"] - p["instructions_per_step_nonfinite_input"]) < 80


@toolchain
@pytest.mark.parametrize("law, word, where", [("paper", 0, "xv"), ("valve_step", -1, "xv_hat[0]")])
def test_a_row_that_differs_from_the_host_fails_the_check_naming_the_row_and_the_word(
        runs: Runs, tmp_path: Path, law: str, word: int, where: str) -> None:
    build, _, name = runs(law)
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    lines = (copy / "expected.txt").read_text().splitlines()
    words = lines[5].split()
    words[word] = f"{int(words[word], 16) ^ 1:08x}"  # one ulp of the command or of the last state entry
    lines[5] = " ".join(words)
    (copy / "expected.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(McuError, match=rf"row 5: target .* in {re.escape(where)} "):
        check(copy, ["m4"], name)


@toolchain
def test_a_second_order_valve_step_runs_on_both_cores_and_agrees_with_the_host_bit_for_bit(runs: Runs) -> None:
    """ref[6] (x1d⁽⁵⁾) and the two-entry spool estimate through the same harness, with no double code
    (the C printer writes x^1.5 in the rate of alpha4 as x*sqrtf(x), not powf, which picolibc
    computes in double)."""
    build, result, name = runs.make("valve_step_order2")
    _, states = ir_of(build, name)
    assert [s["name"] for s in states] == ["theta_hat", "xv_hat"] and len(states[1]["entries"]) == 2
    assert "#define MCU_N_COLUMNS 10\n" in (build / "mcu_rows.h").read_text()
    expected = (build / "expected.txt").read_text().splitlines()
    assert {len(line.split()) for line in expected} == {2 + 6 + 2}
    for core in ("m4", "m7"):
        assert parse_run((build / core / "run.txt").read_text()).results == expected
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]


# -- the rows (no toolchain needed) ------------------------------------------------------------------


VALVE_COLUMNS = ("x1d", "dx1d", "ddx1d", "dddx1d", "ddddx1d", "dddddx1d", "x1", "x2", "P1", "P2", "xv_meas")


def test_rows_of_any_columns_keep_the_papers_values_and_add_the_sines_derivatives() -> None:
    spec = load_model(MODEL)
    paper = input_rows(spec)
    assert paper.shape == (80, len(COLUMNS))
    assert paper.tobytes() == input_rows(spec, columns=COLUMNS).tobytes()
    rows = input_rows(spec, columns=VALVE_COLUMNS)
    assert rows.shape == (48 + 3 * len(VALVE_COLUMNS) + 8, len(VALVE_COLUMNS))
    # the first 32 operating points sit at the same rows (even) in both tables: the paper's columns
    # hold the same values, whatever else the law takes
    same = [VALVE_COLUMNS.index(c) for c in COLUMNS]
    assert rows[0:64:2][:, same].tobytes() == paper[0:64:2].tobytes()
    faults = 3 * len(VALVE_COLUMNS) + 8  # each of the first operating points followed by a fault row
    regular = rows[[*range(0, 2 * faults, 2), *range(2 * faults, len(rows))]]
    assert len(regular) == 48 and np.isfinite(regular).all()
    smin, smax = spec.plant.stroke
    amp, w = 0.5 * 0.4 * (smax - smin), np.pi
    t = np.arange(len(regular)) * 0.05
    for k in range(6):
        assert reference_order(VALVE_COLUMNS[k]) == k
        exact = amp * w**k * np.sin(w * t + k * np.pi / 2) + (0.5 * (smin + smax) if k == 0 else 0.0)
        np.testing.assert_allclose(regular[:, k], exact, rtol=1e-12, atol=1e-15 * w**k)
    xv = rows[:, VALVE_COLUMNS.index("xv_meas")]
    finite = xv[np.isfinite(xv)]
    assert np.all(np.abs(finite) <= spec.controller.xv_max) and np.ptp(finite) > spec.controller.xv_max
    for c in range(len(VALVE_COLUMNS)):  # NaN, +Inf and -Inf in each column, the others finite
        bad = rows[~np.isfinite(rows).all(axis=1)]
        hits = bad[~np.isfinite(bad[:, c])]
        assert sorted(map(str, hits[:, c])) == ["-inf", "inf", "nan"]
        assert np.isfinite(np.delete(hits, c, axis=1)).all()


def test_rows_refuse_a_column_they_cannot_fill() -> None:
    spec = load_model(MODEL)
    with pytest.raises(ValueError, match="'torque'"):
        input_rows(spec, columns=(*COLUMNS, "torque"))
    with pytest.raises(ValueError, match="repeated"):
        input_rows(spec, columns=(*COLUMNS, "x1"))
