"""The C step's code is printed for a short critical path (arcgen/codegen/backends/c/stepcode.py, latency.py)
and stays accurate: a sum adds its latest-ready term last, a division by a value of the inputs alone
is a product with its reciprocal computed up front, tanh is one expm1 (accurate to a few ulp, ±1 for
large |x|), and every operator's precedence is explicit (MISRA C:2012 rule 12.1).

A toy step, lowered and rendered like the controller: xv = tanh(a), late = aa + c + d with
aa = sqrt(b + sqrt(b)) (two square roots after the inputs; sympy's order puts it first), ratio =
(c - d)/e with e an input.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from support import compile_toy_c

from arcgen.codegen.backends.c.printer import CPrinter, primary
from arcgen.codegen.ir import (COMMAND, DIAGNOSTIC, NEXT_STATE, NONFINITE_INPUT, NUMERIC_FAULT, Constant, Fallback,
                       InputArray, OutputSpec, State, StatusBit, StepDescription, lower)

ROOT = Path(__file__).resolve().parents[2]
ULP = {"double": 2.0**-52, "float": 2.0**-23}


def toy_description() -> StepDescription:
    a, b, c, d, e = sp.symbols("a b c d e", real=True)
    t = sp.Symbol("t", real=True)
    aa, late, ratio = sp.symbols("aa late ratio", real=True)
    return StepDescription(
        name="toy", title="step code", source="toy.yaml", description=(),
        inputs=(InputArray("ref", (a, b, c, d, e), ("1",) * 5, "inputs"),
                InputArray("theta_hat", (t,), ("1",), "the state")),
        state=State("theta_hat", ("t",), (0.0,), (-1.0,), (1.0,), ("t_next",)),
        definitions=((aa, sp.sqrt(b + sp.sqrt(b))), (late, aa + c + d), (ratio, (c - d) / e)),
        finite_when_inputs_are=frozenset(),
        outputs=(OutputSpec("xv", sp.tanh(a), "1", "tanh", COMMAND),
                 OutputSpec("late_out", late, "1", "late", DIAGNOSTIC),
                 OutputSpec("ratio_out", ratio, "1", "ratio", DIAGNOSTIC),
                 OutputSpec("t_next", t, "1", "next t", NEXT_STATE)),
        status=(StatusBit(1, "NONFINITE_INPUT", "non-finite input", NONFINITE_INPUT),
                StatusBit(16, "NUMERIC_FAULT", "non-finite result", NUMERIC_FAULT)),
        fallback=Fallback(outputs=(("xv", 0.0), ("late_out", 0.0), ("ratio_out", 0.0))),
        constants=(Constant("Ts", 1e-3, "s", "sample period"),),
    )


@pytest.fixture(scope="module", params=["double", "float"])
def toy(request, tmp_path_factory: pytest.TempPathFactory):
    precision = request.param
    dll, text = compile_toy_c(lower(toy_description()), precision, tmp_path_factory.mktemp(precision))
    real = ctypes.c_double if precision == "double" else ctypes.c_float
    dtype = np.float64 if precision == "double" else np.float32

    def run(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = np.ascontiguousarray(rows, dtype=dtype)
        n = len(rows)
        theta, out, status = np.zeros(n, dtype), np.zeros((n, 3), dtype), np.zeros(n, np.intc)
        ptr = ctypes.POINTER(real)
        dll.toy_batch(n, rows.ctypes.data_as(ptr), theta.ctypes.data_as(ptr), out.ctypes.data_as(ptr),
                      status.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
        return out, status

    return precision, run, text


def body(text: str) -> str:
    return text[text.index("_step(toy_state"):]


def test_tanh_is_one_expm1_accurate_to_a_few_ulp(toy) -> None:
    precision, run, text = toy
    assert "toy_tanh(a)" in body(text) and "expm1" in text and "tanh(" not in body(text).replace("toy_tanh(", "")
    x = np.concatenate([np.linspace(-25, 25, 20001), np.geomspace(1e-30, 30, 2000), -np.geomspace(1e-30, 30, 2000),
                        [0.0, -0.0, 1e-300, 0.5, 1.0, 20.0, 1e10, -1e10, 1e300]])
    if precision == "float":
        x = x[np.abs(x) < 3e38].astype(np.float32)
    rows = np.column_stack([x, np.ones((len(x), 4))])
    out, status = run(rows)
    exact = np.tanh(x.astype(np.float64))
    assert np.all(status == 0)
    err = np.abs(out[:, 0].astype(np.float64) - exact)
    assert np.all(err <= 4 * ULP[precision] * np.abs(exact) + 1e-300), x[np.argmax(err)]
    assert np.all(np.abs(out[:, 0]) <= 1.0)
    assert np.all(out[x == 1e10, 0] == 1.0) and np.all(out[x == -1e10, 0] == -1.0)


def test_a_sum_adds_its_latest_term_last(toy) -> None:
    """aa is ready two square roots after the inputs: c and d are added first."""
    _, run, text = toy
    assert sp.Add(*sp.symbols("aa c d")).as_ordered_terms()[0] == sp.Symbol("aa")  # sympy's order
    line = next(ln for ln in body(text).splitlines() if " late = " in ln)
    assert line.strip().endswith("late = c + d + aa;"), line
    out, _ = run(np.array([[0.0, 9.0, 1.0, 2.0, 4.0]]))
    assert out[0, 1] == math.sqrt(12.0) + 3.0


def test_a_division_by_an_input_is_a_product_with_its_reciprocal(toy) -> None:
    precision, run, text = toy
    code = body(text)
    assert "_inv_e = (1.0" in code and "/e" not in code.replace("(1.0/e)", "").replace("(1.0f/e)", "")
    rng = np.random.default_rng(3)
    rows = np.column_stack([np.zeros(1000), np.ones(1000), rng.normal(size=(1000, 2)), rng.uniform(0.1, 10, 1000)])
    out, _ = run(rows)
    rows = rows.astype(np.float32 if precision == "float" else np.float64).astype(np.float64)  # as the step read them
    exact = (rows[:, 2] - rows[:, 3]) / rows[:, 4]
    assert np.all(np.abs(out[:, 2] - exact) <= 4 * ULP[precision] * np.abs(exact) + 1e-30)


def test_every_operand_that_is_an_operation_is_in_parentheses() -> None:
    """Rule 12.1 on the printer's own output: a*b + c, x > a || x < b, c ? a - b : d."""
    x, y, z = sp.symbols("x y z", real=True)
    c = sp.Symbol("c", real=True)
    printer = CPrinter("toy", "double", explicit=True)
    assert printer.doprint(2 * x * y + z) == "(2.0*x*y) + z"
    assert printer.doprint(sp.Or(x > 1, x < -1)) == "(x > 1.0) || (x < -1.0)"
    assert printer.doprint(sp.Piecewise((x - 1, c > 0), (y, True))) == "(!(c > 0.0) ? y : (x - 1.0))"
    assert printer.doprint(sp.Piecewise((x - 1, c > 0), (y - 1, True))) == "toy_select((c > 0.0), x - 1.0, y - 1.0)"
    assert printer.doprint(sp.Piecewise((x, c > 0), (y - 1, True))) == "((c > 0.0) ? x : (y - 1.0))"
    assert primary("f(a)") and primary("(a + b)") and not primary("(a) + (b)") and not primary("-x")


def test_a_bound_flag_compares_each_clamp_with_its_input() -> None:
    """x1 outside the stroke, θ̂ outside its bounds: `x1_c != x1` (one comparison per entry, the clamp
    is computed anyway) instead of `x1 < lo || x1 > hi`; the truth is the same for every finite
    input (the reference tests compare the bits)."""
    text = (ROOT / "generated" / "swing_arm" / "swing_arm.c").read_text()
    assert "if (x1_c != x1) {" in text
    assert "if ((theta1_c != theta1) || (theta2_c != theta2) || (theta3_c != theta3)" in text
    assert "theta1 > " not in text and "x1 > " not in text
