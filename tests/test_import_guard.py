"""What a cheap entry point imports, checked in a fresh interpreter: `import arcgen` and `arcgen --version`
load none of the heavy libraries, and arcgen.ir, the contract between the math and the backends, loads
no other module of arcgen (test_backend_protocol reads ir.py's own import lines; this follows them all).

Only the sets of modules are asserted; their cost in CPU seconds is a measurement (docs/benchmarks.md),
not a test, so a loaded machine cannot fail it."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import version

import pytest

HEAVY = ("sympy", "jinja2", "pint", "scipy", "dask", "distributed", "casadi", "matplotlib")

# Runs `body` in a fresh interpreter, then prints the names of every module loaded, as JSON.
PROBE = """
import json, sys
{body}
print(json.dumps(sorted(sys.modules)))
"""

VERSION = """
from arcgen.cli import main
try:
    main(["--version"])
except SystemExit:
    pass
"""


def run_fresh(body: str) -> tuple[set[str], list[str]]:
    """The modules `body` loads in a fresh interpreter, and the lines it prints."""
    run = subprocess.run([sys.executable, "-c", PROBE.format(body=body)], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    *printed, last = run.stdout.splitlines()
    return set(json.loads(last)), printed


def loaded_by(body: str) -> set[str]:
    return run_fresh(body)[0]


def heavy(modules: set[str]) -> list[str]:
    return sorted(m for m in modules if m.split(".")[0] in HEAVY)


def test_import_arcgen_loads_no_heavy_library_and_no_other_arcgen_module() -> None:
    modules = loaded_by("import arcgen")
    assert heavy(modules) == []
    assert sorted(m for m in modules if m.startswith("arcgen")) == ["arcgen"]


def test_the_runtime_names_of_arcgen_are_still_there_on_first_use() -> None:
    modules = loaded_by("import arcgen\nassert callable(arcgen.load) and arcgen.StepFunction and arcgen.StepResult")
    assert "arcgen.runtime" in modules


@pytest.mark.parametrize("how", ["main", "module"])
def test_arcgen_version_loads_no_heavy_library(how: str) -> None:
    if how == "main":
        modules, printed = run_fresh(VERSION)
    else:  # the command as a user runs it: python -m arcgen.cli --version
        modules, printed = run_fresh("import runpy, sys\nsys.argv = ['arcgen', '--version']\ntry:\n"
                                     "    runpy.run_module('arcgen.cli', run_name='__main__')\nexcept SystemExit:\n    pass")
    assert printed == [f"arcgen {version('arcgen')}"]
    assert heavy(modules) == []


def test_the_ir_loads_no_other_arcgen_module_even_indirectly() -> None:
    modules = loaded_by("import arcgen.ir")
    assert sorted(m for m in modules if m.startswith("arcgen")) == ["arcgen", "arcgen.ir"]
