"""The intermediate form and the derivation machinery behind it."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import sympy as sp
from support import CONFIGS, to_yaml

from arcgen.codegen.backends import BACKENDS
from arcgen.codegen.ir import (COMMAND, NEXT_STATE, NONFINITE_INPUT, NUMERIC_FAULT, Fallback, InputArray, OutputSpec, State,
                       StatusBit, StepDescription, StepIR, expr_to_tree, lower, tree_to_expr)
from arcgen.hydraulics.model import parse_model
from arcgen.hydraulics.arc import arc_law
from arcgen.hydraulics.derivation import Derivation

ROOT = Path(__file__).resolve().parents[2]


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


def test_wheel_ships_every_template_of_the_top_level_folder(wheel: Path) -> None:
    """templates/<folder>/<file> is arcgen/templates/<folder>/<file> in the wheel."""
    names = set(zipfile.ZipFile(wheel).namelist())
    templates = {"arcgen/" + p.relative_to(ROOT).as_posix() for p in (ROOT / "templates").glob("*/*.j2")}
    assert {t.split("/")[2] for t in templates} >= {"c", "python", "fmu", "loop", "mcu", "report"}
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


def _two_state_step(**changes):
    """A toy step: input u, states a (1 entry) and b_hat (2 entries), command y = u + a + b1."""
    u, a, b1, b2 = sp.symbols("u a b1 b2", real=True)
    step = StepDescription(
        name="toy", title="toy", source="toy.yaml", description=(),
        inputs=(InputArray("u", (u,), ("m",), "input"), InputArray("a", (a,), ("m",), "first state"),
                InputArray("b_hat", (b1, b2), ("m", "m"), "second state")),
        definitions=(), finite_when_inputs_are=frozenset(),
        outputs=(OutputSpec("y", u + a + b1, "m", "command", COMMAND),
                 OutputSpec("a_next", a + u, "m", "next a", NEXT_STATE),
                 OutputSpec("b1_next", b1 * u, "m", "next b1", NEXT_STATE),
                 OutputSpec("b2_next", b2 - u, "m", "next b2", NEXT_STATE)),
        status=(StatusBit(1, "NONFINITE_INPUT", "bad input", NONFINITE_INPUT),
                StatusBit(2, "NUMERIC_FAULT", "bad result", NUMERIC_FAULT)),
        fallback=Fallback((("y", 0.0),)), constants=(),
        states=(State("a", ("a",), (0.0,), (-1.0,), (1.0,), ("a_next",)),
                State("b_hat", ("b1", "b2"), (0.0, 1.0), (-2.0, -2.0), (2.0, 2.0), ("b1_next", "b2_next"))))
    return dataclasses.replace(step, **changes)


def test_an_ir_of_two_states_round_trips_and_one_state_keeps_its_json_form() -> None:
    ir = lower(_two_state_step())
    assert [s.name for s in ir.states] == ["a", "b_hat"] and [g.name for g in ir.arguments] == ["u"]
    assert ir.next_outputs == ("a_next", "b1_next", "b2_next") and ir.state_of("b_hat").base == "b"
    data = json.loads(ir.to_json())
    assert "state" not in data and [s["name"] for s in data["states"]] == ["a", "b_hat"]
    assert StepIR.from_json(ir.to_json()) == ir
    with pytest.raises(ValueError, match="carries 2 states"):
        _ = ir.state
    single = json.loads((ROOT / "generated" / "swing_arm" / "swing_arm.ir.json").read_text())
    assert single["state"]["name"] == "theta_hat" and "states" not in single


def test_a_fallback_map_round_trips_and_only_a_step_with_one_writes_it() -> None:
    mapped = Fallback((("y", 0.0),), maps=(("b_hat", ((0.5, 0.25), (0.0, 1.0))),))
    ir = lower(_two_state_step(fallback=mapped))
    assert ir.fallback.map_of("b_hat") == ((0.5, 0.25), (0.0, 1.0)) and ir.fallback.map_of("a") is None
    assert StepIR.from_json(ir.to_json()) == ir
    assert json.loads(ir.to_json())["fallback"]["maps"] == [["b_hat", [[0.5, 0.25], [0.0, 1.0]]]]
    assert "maps" not in json.loads(lower(_two_state_step()).to_json())["fallback"]


@pytest.mark.parametrize("maps", [(("b_hat", ((1.0,),)),), (("c", ((1.0,),)),), (("a", ((math.nan,),)),)])
def test_a_fallback_map_that_is_not_a_finite_square_matrix_of_a_states_size_is_refused(maps) -> None:
    with pytest.raises(ValueError, match="fallback map"):
        lower(_two_state_step(fallback=Fallback((("y", 0.0),), maps=maps)))


@pytest.mark.parametrize(("changes", "says"), [
    ({"states": ()}, "next_outputs must be the next_state outputs"),
    ({"fallback": Fallback(())}, "fallback must give every command and diagnostic output"),
    ({"states": (State("a", ("a",), (0.0,), (-1.0,), (1.0,), ("a_next", "b1_next")),)}, "state a: not an input"),
])
def test_a_description_whose_states_or_fallback_do_not_fit_its_outputs_is_refused(changes, says: str) -> None:
    with pytest.raises(ValueError, match=says):
        lower(_two_state_step(**changes))
