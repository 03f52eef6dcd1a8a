"""The Python printers: scalar on `math`, vectorised on numpy; the same forms as every language.

In float (`precision="float"`) both print the step as the C backend's float build computes it: every
literal is the float nearest it, a clamp's bounds are rounded inward and a comparison with a
constant is the exact comparison (x < c iff x < the smallest float >= c), as in
`arcgen.codegen.backends.c.printer`; the functions are numpy's, so that float32 operands stay float32.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from arcgen.codegen.backends.printing import StepPrinterMixin


def float32_of(value: float, direction: int = 0) -> float:
    """The float nearest `value` (direction 0), the smallest float >= value (+1, a lower bound) or the
    largest float <= value (-1, an upper bound), as a Python float; beyond FLT_MAX, +1/-1 give ±FLT_MAX."""
    with np.errstate(over="ignore"):
        target = np.float32(value)
    if direction > 0 and float(target) < value:
        target = np.nextafter(target, np.float32(np.inf))
    elif direction < 0 and float(target) > value:
        target = np.nextafter(target, np.float32(-np.inf))
    return float(target)


def float32_literal(value: float) -> str:
    """A Python literal that numpy reads back as exactly the float `value`: the shortest text of the
    float when a double of that text rounds to it, else the double's exact repr."""
    if not math.isfinite(value):
        return "math.nan" if math.isnan(value) else ("math.inf" if value > 0 else "-math.inf")
    target = np.float32(value)
    text = np.format_float_positional(target, unique=True, trim="0")
    if len(text) > 12:
        text = np.format_float_scientific(target, unique=True, trim="0")
    if np.float32(float(text)) != target:
        text = repr(float(target))
    return text


def python_literal(value: float, precision: str, direction: int = 0) -> str:
    """The literal of a constant in `precision` (direction as in `float32_of`; double: exact repr)."""
    if precision == "double":
        return repr(float(value))
    return float32_literal(float32_of(value, direction))


class _PrecisionMixin:
    """Literals, clamp bounds and constant comparisons of `precision` (see the module docstring)."""

    precision = "double"

    def real_literal(self, value: float) -> str:
        return python_literal(value, self.precision)

    def _print_clamp(self, value: sp.Basic, lo: sp.Number, hi: sp.Number) -> str:
        return self.form("clamp", v=self._print(value), lo=python_literal(float(lo), self.precision, 1),
                         hi=python_literal(float(hi), self.precision, -1))

    def relation(self, expr) -> tuple[str, str, str]:
        """(lhs, op, rhs) printed; against a constant in float the literal is rounded so that the
        float comparison is the exact comparison with the constant."""
        lhs, rhs, op = expr.lhs, expr.rhs, expr.rel_op
        flip = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}
        if self.precision == "float" and op in flip and lhs.is_Number and not rhs.is_Number:
            lhs, rhs, op = rhs, lhs, flip[op]
        if self.precision == "float" and op in flip and rhs.is_Number and not lhs.is_Number:
            direction = 1 if op in ("<", ">=") else -1
            return self._print(lhs), op, python_literal(float(rhs), self.precision, direction)
        return self._print(lhs), op, self._print(rhs)

    def _module_format(self, fqn: str, register: bool = True) -> str:
        if self.precision == "float" and fqn.startswith("math."):  # math.tanh(float32) would be a double
            fqn = "numpy." + fqn[len("math."):]
        return super()._module_format(fqn, register)  # type: ignore[misc]


class ScalarPrinter(_PrecisionMixin, StepPrinterMixin, PythonCodePrinter):
    """Python floats and the math module (float: numpy.float32 scalars and numpy's functions);
    _min, _max, _clamp are defined by the template."""

    forms = {"select": "({a} if {c} else {b})", "min": "_min({a}, {b})", "max": "_max({a}, {b})",
             "clamp": "_clamp({v}, {lo}, {hi})", "sqrt": "math.sqrt({x})"}

    def __init__(self, precision: str = "double") -> None:
        super().__init__()
        self.precision = precision
        if precision == "float":
            self.forms = {**type(self).forms, "sqrt": "numpy.sqrt({x})"}

    def _print_Relational(self, expr) -> str:
        if self.precision != "float":
            return super()._print_Relational(expr)
        lhs, op, rhs = self.relation(expr)
        return f"({lhs} {op} {rhs})"


class VectorPrinter(_PrecisionMixin, StepPrinterMixin, NumPyPrinter):
    """numpy arrays, element by element."""

    forms = {"select": "numpy.where({c}, {a}, {b})", "min": "numpy.minimum({a}, {b})",
             "max": "numpy.maximum({a}, {b})", "clamp": "numpy.clip({v}, {lo}, {hi})", "sqrt": "numpy.sqrt({x})"}

    def __init__(self, precision: str = "double") -> None:
        super().__init__({"allow_unknown_functions": False})
        self.precision = precision

    def _print_Or(self, expr) -> str:
        return "(" + " | ".join(self._print(a) for a in expr.args) + ")"

    def _print_And(self, expr) -> str:
        return "(" + " & ".join(self._print(a) for a in expr.args) + ")"

    def _print_Relational(self, expr) -> str:
        lhs, op, rhs = self.relation(expr)
        return f"({lhs} {op} {rhs})"
