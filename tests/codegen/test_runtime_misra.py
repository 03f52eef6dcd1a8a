"""The generated C is MISRA C:2012 clean under cppcheck's addon, but for the rules its build's
deviation record names.

Every committed build (generated/) and the Theorem-1 test configuration (all six θ adapted) are
checked with `cppcheck --addon=misra --std=c99`; each finding must be of a rule named in the
build's `<name>_misra.txt`, which the manifest lists. CI installs cppcheck (.ci/run).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = sorted(p.parent for p in (ROOT / "generated").rglob("manifest.json") if any(p.parent.glob("*.c")))

pytestmark = pytest.mark.skipif(shutil.which("cppcheck") is None,
                                reason="needs cppcheck: apt-get install -y cppcheck")


def misra_findings(folder: Path) -> list[str]:
    """`file:line:rule` of every MISRA finding on the C files of `folder`."""
    run = subprocess.run(["cppcheck", "--addon=misra", "--std=c99", "--quiet", "--error-exitcode=0",
                          "--template={file}:{line}:{id}", *sorted(str(p) for p in folder.glob("*.c"))],
                         capture_output=True, text=True, cwd=folder, timeout=300)
    assert run.returncode == 0, run.stderr
    return [line for line in run.stderr.splitlines() if re.search(r":misra-c2012-[\d.]+$", line)]


def recorded_rules(folder: Path) -> set[str]:
    manifest = json.loads((folder / "manifest.json").read_text())
    records = [f for f in manifest["files"] if f.endswith("_misra.txt")]
    assert len(records) == 1, f"{folder.name}: the manifest lists no deviation record"
    return set(re.findall(r"^Rule (\d+\.\d+) ", (folder / records[0]).read_text(), re.M))


def check(folder: Path) -> None:
    allowed = recorded_rules(folder)
    findings = misra_findings(folder)
    stray = [f for f in findings if f.rsplit("misra-c2012-", 1)[1] not in allowed]
    assert stray == [], f"findings of rules the deviation record does not name: {stray[:10]}"


def test_there_are_committed_c_builds_to_check() -> None:
    assert {p.name for p in COMMITTED} >= {"swing_arm", "swing_arm_plant"}


@pytest.mark.parametrize("folder", COMMITTED, ids=[str(p.relative_to(ROOT)) for p in COMMITTED])
def test_every_misra_finding_on_a_committed_build_is_a_recorded_deviation(folder: Path) -> None:
    check(folder)


def test_the_theorem_form_with_all_six_adapted_has_only_recorded_deviations(builds) -> None:
    check(builds["theorem_model"])
