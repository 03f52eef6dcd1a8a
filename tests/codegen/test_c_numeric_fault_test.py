"""The C step's numeric-fault test (one `isfinite` of a sum of the checked values, then one test per
value only when the sum is not finite) raises NUMERIC_FAULT exactly when one checked value is not
finite, as one test per value would; and a projected update is tested before its clamp.

A toy step, lowered and rendered like the controller, where each checked value is driven by its own
input: a diagnostic p = a*K, a diagnostic q = b*K, and two projected updates θ1 + c*K, θ2 + d*K
(`projected_update`, the form of (8); the second one holds θ2 where b < -1e-30), with K = 1e38 and
K2 = 1e30.
"""

from __future__ import annotations

import ctypes
import math
import sys

import pytest
import sympy as sp
from support import compile_toy_c

from arcgen.codegen.backends.c.stepcode import finite_proxy, finite_values
from arcgen.codegen.ir import (COMMAND, DIAGNOSTIC, NEXT_STATE, NONFINITE_INPUT, NUMERIC_FAULT, Constant, Fallback,
                       InputArray, OutputSpec, State, StatusBit, StepDescription, lower)
from arcgen.hydraulics.arc import clamp, projected_update

K = 1e38
K2 = 1e30
FAULT = 16
BIG = {"double": 1.5e270, "float": 3.0}  # times K: finite, but two of them overflow a sum
LARGEST = {"double": sys.float_info.max, "float": 3.4028234663852886e38}


def toy_description() -> StepDescription:
    a, b, c, d = sp.symbols("a b c d", real=True)
    t1, t2 = sp.symbols("t1 t2", real=True)
    p, q = sp.symbols("p q", real=True)
    k, k2 = sp.Float(K), sp.Float(K2)
    return StepDescription(
        name="toy", title="numeric-fault test", source="toy.yaml", description=(),
        inputs=(InputArray("ref", (a, b, c, d), ("1",) * 4, "the four drives"),
                InputArray("theta_hat", (t1, t2), ("1", "1"), "the state")),
        state=State("theta_hat", ("t1", "t2"), (0.0, 0.0), (-1.0, -1.0), (1.0, 1.0), ("t1_next", "t2_next")),
        definitions=((p, a * k), (q, b * k)),
        finite_when_inputs_are=frozenset(),
        outputs=(OutputSpec("xv", clamp(p, -1, 1), "1", "command", COMMAND),
                 OutputSpec("p_out", p, "1", "p", DIAGNOSTIC),
                 OutputSpec("q_out", q, "1", "q", DIAGNOSTIC),
                 OutputSpec("t1_next", projected_update(t1 + c * k2, -1, 1), "1", "next t1", NEXT_STATE),
                 OutputSpec("t2_next", projected_update(t2 + d * k2, -1, 1, sp.StrictLessThan(b, -1e-30), t2), "1",
                            "next t2", NEXT_STATE)),
        status=(StatusBit(1, "NONFINITE_INPUT", "non-finite input", NONFINITE_INPUT),
                StatusBit(FAULT, "NUMERIC_FAULT", "non-finite result", NUMERIC_FAULT)),
        fallback=Fallback(outputs=(("xv", 0.0), ("p_out", 0.0), ("q_out", 0.0))),
        constants=(Constant("Ts", 1e-3, "s", "sample period"),),
    )


@pytest.fixture(scope="module", params=["double", "float"])
def toy(request, tmp_path_factory: pytest.TempPathFactory):
    """The toy's batch entry point, compiled from its rendered C; a call runs one row."""
    precision = request.param
    dll, text = compile_toy_c(lower(toy_description()), precision, tmp_path_factory.mktemp(precision))
    real = ctypes.c_double if precision == "double" else ctypes.c_float

    def run(drives: tuple[float, float, float, float], theta=(0.5, -0.5)):
        ref, th, out, status = (real * 4)(*drives), (real * 2)(*theta), (real * 3)(), (ctypes.c_int * 1)()
        dll.toy_batch(1, ref, th, out, status)
        return list(out), list(th), status[0]

    return precision, run, text


@pytest.mark.parametrize("which", range(6))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_one_nonfinite_input_alone_is_a_nonfinite_input(toy, which: int, bad: float) -> None:
    """The inputs are tested as the results are (one sum, then each value): any one of the four
    drives or the two θ entries non-finite gives status 1 exactly, the fallback outputs, θ kept
    (θ0 for a non-finite entry)."""
    _, run, _ = toy
    drives, theta = [1e-36, 1e-36, 1e-31, 1e-31], [0.5, -0.5]
    (drives if which < 4 else theta)[which % 4 if which < 4 else which - 4] = bad
    out, theta_next, status = run(tuple(drives), tuple(theta))
    assert status == 1 and out == [0.0, 0.0, 0.0]
    assert theta_next == [0.0 if which == 4 else 0.5, 0.0 if which == 5 else -0.5]


def test_finite_inputs_whose_sum_overflows_are_no_nonfinite_input(toy) -> None:
    precision, run, _ = toy
    big = 3e38 if precision == "float" else 1.7e308
    out, theta, status = run((big, big, 1e-31, 1e-31))
    assert status == FAULT  # p = big*K is infinite: a numeric fault, but the inputs were finite


def test_the_toy_outputs_use_the_proxy_form() -> None:
    """The projected updates are recognised: tested before the clamp, printed as the clamp alone."""
    ir = lower(toy_description())
    proxies = [finite_proxy(o.expr, finite_values(ir)) for o in ir.outputs]
    assert [p is not None for p in proxies] == [False, False, False, True, True]


def test_finite_values_give_no_fault_and_the_clamped_update(toy) -> None:
    _, run, _ = toy
    out, theta, status = run((1e-36, 2e-36, 2.5e-31, -1e-29))
    assert status == 0
    assert out == [1.0, pytest.approx(100.0, rel=1e-6), pytest.approx(200.0, rel=1e-6)]  # xv = p clamped
    assert theta == [pytest.approx(0.75, rel=1e-6), -1.0]  # -0.5 - 10: clamped


def test_a_held_update_keeps_theta_and_a_held_infinite_update_is_still_a_fault(toy) -> None:
    precision, run, _ = toy
    out, theta, status = run((1e-36, -1e-20, 2.5e-31, -1e-29))
    assert status == 0 and theta == [pytest.approx(0.75, rel=1e-6), -0.5]
    out, theta, status = run((1e-36, -1e-20, 2.5e-31, 1e30 if precision == "float" else 1e300))
    assert status == FAULT and out == [0.0, 0.0, 0.0] and theta == [0.5, -0.5]


@pytest.mark.parametrize("which", range(4))
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_one_infinite_checked_value_alone_is_a_numeric_fault(toy, which: int, sign: float) -> None:
    """Each checked value (two diagnostics, two projected updates) infinite on its own: fault, the
    fallback outputs, θ̂ kept. The update is infinite although its clamp would be finite."""
    _, run, _ = toy
    drives = [1e-36, 1e-36, 1e-31, 1e-31]
    drives[which] = sign * (1e30 if toy[0] == "float" else 1e300)  # times K or K2: beyond the largest finite
    out, theta, status = run(tuple(drives))
    assert status == FAULT
    assert out == [0.0, 0.0, 0.0] and theta == [0.5, -0.5]


def test_infinities_of_opposite_sign_in_two_values_are_a_numeric_fault(toy) -> None:
    """inf + (-inf) in the sum is NaN: still not finite."""
    _, run, _ = toy
    big = 1e30 if toy[0] == "float" else 1e300
    out, theta, status = run((big, -big, 1e-31, 1e-31))
    assert status == FAULT and out == [0.0, 0.0, 0.0] and theta == [0.5, -0.5]


def test_finite_values_whose_sum_overflows_are_no_fault(toy) -> None:
    """p and q finite, p + q beyond the largest finite: the values are then tested one by one."""
    precision, run, _ = toy
    big = BIG[precision]
    out, theta, status = run((big, big, 1e-31, 1e-31))
    assert status == 0
    assert math.isfinite(out[1]) and out[1] == out[2] and out[1] + out[2] > LARGEST[precision]
    assert theta == [pytest.approx(0.6, rel=1e-6), pytest.approx(-0.4, rel=1e-6)]


def test_the_step_tests_one_sum_and_no_update_twice(toy) -> None:
    """The generated C has two isfinite() on its hot path, of the inputs' sum and of the results' sum,
    and no |u| <= largest-finite select."""
    _, _, text = toy
    body = text[text.index("_step(toy_state"):]
    assert body.count("if (!isfinite((") == 2 and body.count("isfinite(") == 2 + 4  # + the 4 values one by one
    assert "fabs" not in body  # the toy's only |.| was the |u| <= largest-finite test of the updates
