"""What a cheap entry point imports, checked in a fresh interpreter: `import arcgen` and `arcgen --version`
load none of the heavy libraries, and arcgen.codegen.ir, the contract between the math and the backends,
loads no other module of arcgen but the plain-data signature it shares with the runtime
(test_backend_protocol reads ir.py's own import lines; this follows them all).

Only the sets of modules are asserted; their cost in CPU seconds is a measurement (docs/benchmarks.md),
not a test, so a loaded machine cannot fail it."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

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
    modules = loaded_by("import arcgen.codegen.ir")
    assert sorted(m for m in modules if m.startswith("arcgen")) == ["arcgen", "arcgen.codegen", "arcgen.codegen.ir",
                                                                    "arcgen.codegen.signature"]


# The layers of the package (README "Layout"): the generator and the runtime know no hydraulics and no
# consumer; the hydraulics knows the generator but not the simulated rig, identification or sweeps that
# use it. Read from every import statement of every module, the ones inside functions included, so
# that a lazy import cannot hide a layer pointing up.
FORBIDDEN = {
    "arcgen.codegen": ("arcgen.hydraulics", "arcgen.sim", "arcgen.identify", "arcgen.sweep", "arcgen.cli",
                       "arcgen.targets", "arcgen.runtime"),
    "arcgen.runtime": ("arcgen.hydraulics", "arcgen.sim", "arcgen.identify", "arcgen.sweep", "arcgen.cli",
                       "arcgen.targets"),
    "arcgen.hydraulics": ("arcgen.sim", "arcgen.identify", "arcgen.sweep", "arcgen.cli", "arcgen.targets"),
}
PACKAGE = Path(__file__).resolve().parents[2] / "arcgen"


def _imports(path: Path) -> set[str]:
    """Every arcgen module `path` imports (absolute imports: the project uses no relative ones)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: a relative import"
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return {m for m in found if m and m.split(".")[0] == "arcgen"}


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_a_layer_imports_nothing_above_it(layer: str) -> None:
    files = sorted(PACKAGE.rglob("*.py"))
    mine = [f for f in files if _within(_module(f), layer)]
    assert mine, f"no module of {layer}"
    wrong = sorted(f"{_module(f)} imports {m}" for f in mine for m in _imports(f)
                   if any(_within(m, up) for up in FORBIDDEN[layer]))
    assert wrong == []


def test_the_guard_sees_a_lazy_import_that_points_up(tmp_path: Path) -> None:
    """The guard's reader finds an import inside a function, the way a layer would hide one."""
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from arcgen.sim.loopcheck import check_build\n    return check_build\n")
    assert "arcgen.sim.loopcheck" in _imports(probe)


def test_every_package_of_the_tree_is_in_the_wheels_list() -> None:
    """pyproject.toml lists the packages (the templates are mapped into the wheel by that list)."""
    import tomllib

    listed = set(tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    tree = {_module(p) for p in PACKAGE.rglob("__init__.py")}
    assert tree | {"arcgen.templates"} == listed


def test_the_closed_loops_load_no_symbolic_library() -> None:
    """The simulations (the numpy loop, the compiled loop, the sensors and the velocity estimate's
    coefficients) run without sympy: a warm `arcgen sim` or sweep takes its builds from the cache."""
    modules = loaded_by("import arcgen.sim.closed_loop, arcgen.sim.compiled, arcgen.sim.sensors\n"
                        "from arcgen.hydraulics.velocity import butterworth2, observer_gains, estimate_kind")
    assert not [m for m in modules if m.split(".")[0] in ("sympy", "pint", "casadi")]
