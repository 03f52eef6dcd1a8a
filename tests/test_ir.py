"""The intermediate form and the derivation machinery behind it."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import sympy as sp
from support import CONFIGS, to_yaml

from arcgen.backends import BACKENDS
from arcgen.ir import StepIR, expr_to_tree, lower, tree_to_expr
from arcgen.model import parse_model
from arcgen.symbolic.arc import arc_law
from arcgen.symbolic.derivation import Derivation

ROOT = Path(__file__).resolve().parents[1]


def test_reverse_mode_gradient_matches_direct_differentiation() -> None:
    x, y = sp.symbols("x y", real=True)
    d = Derivation([x, y])
    a = d.define("a", sp.sin(x) * y)
    b = d.define("b", a**2 + sp.exp(a * x))
    c = d.define("c", b / (1 + a**2) + y * b)
    direct = d.expand(c)
    gradient = d.gradient(c, [x, y], "c")
    for var in (x, y):
        assert sp.simplify(d.expand(gradient[var]) - sp.diff(direct, var)) == 0


def test_each_adjoint_is_named_once_and_reused() -> None:
    x, y = sp.symbols("x y", real=True)
    d = Derivation([x, y])
    a = d.define("a", sp.sin(x) * y)
    b = d.define("b", a**3 + a * x)
    d.gradient(b**2 * a, [x, y], "f")
    adjoints = [str(s) for s in d.definitions if str(s).startswith("d_f_d_")]
    assert adjoints == ["d_f_d_b", "d_f_d_a"]


def test_gradient_is_zero_for_variables_not_used() -> None:
    x, y = sp.symbols("x y", real=True)
    d = Derivation([x, y])
    a = d.define("a", sp.cos(x))
    assert d.gradient(a, [x, y], "a")[y] == 0


def test_undefined_symbols_and_redefinition_are_refused() -> None:
    x, z = sp.symbols("x z", real=True)
    d = Derivation([x])
    d.define("a", 2 * x)
    with pytest.raises(ValueError, match="undefined"):
        d.define("b", x * z)
    with pytest.raises(ValueError, match="twice"):
        d.define("a", 3 * x)


def test_ir_json_has_one_assignment_per_line() -> None:
    spec = parse_model(to_yaml(CONFIGS["theorem_model"]()), "theorem.yaml")
    ir = lower(arc_law(spec).step)
    lines = ir.to_json().splitlines()
    start = lines.index(' "assignments": [') + 1
    block = lines[start: start + len(ir.assignments) + 1]
    assert block[-1] == " ],"
    assert [json.loads(x.strip().rstrip(","))[0] for x in block[:-1]] == [n for n, _ in ir.assignments]


@pytest.mark.parametrize("name", CONFIGS)
def test_ir_json_round_trip_renders_the_same_files(name: str) -> None:
    spec = parse_model(to_yaml(CONFIGS[name]()), f"{name}.yaml")
    ir = lower(arc_law(spec).step)
    again = StepIR.from_json(ir.to_json())
    assert again.to_json() == ir.to_json()
    for backend in BACKENDS.values():
        for options in ({}, {"precision": "float"} if "precision" in backend.options else {}):
            assert backend.render(again, options) == backend.render(ir, options), backend.name


def test_expression_trees_cover_piecewise_min_max_and_relations() -> None:
    x, y = sp.symbols("x y", real=True)
    expr = sp.Piecewise((sp.Min(x, sp.Max(y, sp.Float(0.1))), sp.GreaterThan(x, 0)),
                        (sp.sqrt(sp.Abs(y)) * sp.tanh(x) / 3, True))
    assert tree_to_expr(expr_to_tree(expr)) == expr


@pytest.mark.parametrize("name", CONFIGS)
def test_cse_reduces_the_op_count(name: str) -> None:
    spec = parse_model(to_yaml(CONFIGS[name]()), f"{name}.yaml")
    ir = lower(arc_law(spec).step)
    assert 0 < ir.ops_after_cse < ir.ops_before_cse / 3


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A non-editable wheel of the project, as `pip install .` would build it."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(ROOT)],
                   check=True, capture_output=True)
    (path,) = out.glob("arcgen-*.whl")
    return path


def test_wheel_ships_the_templates_of_every_backend_folder(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    templates = {p.relative_to(ROOT).as_posix() for p in (ROOT / "arcgen" / "backends").glob("*/templates/*.j2")}
    assert {t.split("/")[2] for t in templates} >= {"c", "python"}
    assert templates <= names, sorted(templates - names)


def test_installed_wheel_builds_the_example_byte_for_byte(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    script = ("import sys; sys.path.insert(0, sys.argv[1]); import arcgen, arcgen.cli; "
              "assert arcgen.__file__.startswith(sys.argv[1]), arcgen.__file__; "
              "sys.exit(arcgen.cli.main(['build', sys.argv[2], '--out', sys.argv[3]]))")
    out = tmp_path / "out"
    subprocess.run([sys.executable, "-c", script, str(target), str(ROOT / "examples" / "swing_arm.yaml"), str(out)],
                   check=True, capture_output=True, cwd=tmp_path)
    for file in (ROOT / "generated" / "swing_arm").iterdir():
        assert (out / "swing_arm" / file.name).read_bytes() == file.read_bytes(), file.name


def test_a_reciprocal_once_computed_replaces_later_divisions() -> None:
    spec = parse_model(to_yaml(CONFIGS["theorem_model"]()), "theorem.yaml")
    ir = lower(arc_law(spec).step)
    theta1 = sp.Symbol("theta1_c", real=True)
    divisions = [p for _, e in ir.assignments for p in e.atoms(sp.Pow) if p.base == theta1 and p.exp < 0]
    assert divisions == [1 / theta1], divisions
