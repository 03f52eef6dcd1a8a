"""The Cortex-M target (`make mcu`): the float step runs on Cortex-M4F and Cortex-M7 under QEMU and
agrees with the host float build exactly.

examples/mcu is built with its own Makefile in a temporary copy: the float build, cross-compiled
with the strict flags and -Werror for both cores, linked with the harness against picolibc and run
under QEMU (`mps2-an386`, `mps2-an500`) on the rows of `arcgen.backends.mcu.rows` (operating points
and fault rows), θ̂ carried from θ0. `make run` fails unless every row's xv, status and θ̂ equal the
host's bit for bit; the tests then read its report.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from arcgen.backends.mcu.backend import INSTALL_HINT, McuError, check, missing_tools, parse_run

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "mcu"
MODEL = ROOT / "examples" / "swing_arm.yaml"

pytestmark = pytest.mark.skipif(bool(missing_tools()) or shutil.which("make") is None,
                                reason=f"needs the Cortex-M toolchain and QEMU ({', '.join(missing_tools())} "
                                       f"missing): {INSTALL_HINT}")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A copy of examples/mcu after `make run`: its build folder and report."""
    work = tmp_path_factory.mktemp("mcu") / "mcu"
    shutil.copytree(EXAMPLE, work, ignore=shutil.ignore_patterns("build"))
    arcgen = f"{sys.executable} -m arcgen.cli"
    result = subprocess.run(["make", "-C", str(work), "--no-print-directory", "run", f"ROOT={ROOT}",
                             f"MODEL={MODEL}", f"ARCGEN={arcgen}", f"PYTHON={sys.executable}"],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "equal to the host float build bit for bit" in result.stdout
    return work / "build", json.loads((work / "build" / "report.json").read_text())


def test_both_cores_run_every_row_and_agree_with_the_host_float_build_bit_for_bit(run) -> None:
    build, report = run
    expected = (build / "expected.txt").read_text().splitlines()
    statuses = {int(line.split()[1]) for line in expected}
    assert {1, 2, 4} <= {bit for s in statuses for bit in (1, 2, 4) if s & bit}  # the fault rows are there
    for core in ("m4", "m7"):
        assert report["cores"][core]["rows_equal_to_host"] == len(expected) == report["rows"]
        assert parse_run((build / core / "run.txt").read_text()).results == expected


def test_the_float_step_object_has_no_double_precision_code_or_soft_float_call(run) -> None:
    _, report = run
    for core in ("m4", "m7"):
        figures = report["cores"][core]
        assert figures["double_instructions"] == [] and figures["soft_double_calls"] == []
        assert figures["static_instructions"] > 100  # the disassembly was read


def test_report_gives_flash_stack_and_instructions_per_step_for_each_core(run) -> None:
    _, report = run
    for core in ("m4", "m7"):
        c = report["cores"][core]
        assert 500 < c["flash_bytes"] < 20000
        assert 0 < c["stack_bytes"] < 1024
        assert 100 < c["instructions_per_step_mean"] <= c["instructions_per_step_max"] < 5000
        assert c["instructions_per_step_nonfinite_input"] < c["instructions_per_step_mean"]  # early return
        assert c["estimate_us"] > 0


def test_a_row_that_differs_from_the_host_fails_the_check_naming_the_row(run, tmp_path: Path) -> None:
    build, _ = run
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    lines = (copy / "expected.txt").read_text().splitlines()
    xv, rest = lines[5].split(" ", 1)
    lines[5] = f"{int(xv, 16) ^ 1:08x} {rest}"  # one ulp of xv
    (copy / "expected.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(McuError, match="row 5: target"):
        check(copy, ["m4"], "swing_arm")
