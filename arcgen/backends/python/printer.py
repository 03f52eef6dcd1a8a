"""The Python printers: scalar on `math`, vectorised on numpy; the same forms as every language."""

from __future__ import annotations

from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from arcgen.backends.printing import StepPrinterMixin


class ScalarPrinter(StepPrinterMixin, PythonCodePrinter):
    """Python floats and the math module; _min, _max, _clamp are defined by the template."""

    forms = {"select": "({a} if {c} else {b})", "min": "_min({a}, {b})", "max": "_max({a}, {b})",
             "clamp": "_clamp({v}, {lo}, {hi})", "sqrt": "math.sqrt({x})"}

    def real_literal(self, value: float) -> str:
        return repr(value)


class VectorPrinter(StepPrinterMixin, NumPyPrinter):
    """numpy arrays, element by element."""

    forms = {"select": "numpy.where({c}, {a}, {b})", "min": "numpy.minimum({a}, {b})",
             "max": "numpy.maximum({a}, {b})", "clamp": "numpy.clip({v}, {lo}, {hi})", "sqrt": "numpy.sqrt({x})"}

    def __init__(self) -> None:
        super().__init__({"allow_unknown_functions": False})

    def real_literal(self, value: float) -> str:
        return repr(value)

    def _print_Or(self, expr) -> str:
        return "(" + " | ".join(self._print(a) for a in expr.args) + ")"

    def _print_And(self, expr) -> str:
        return "(" + " & ".join(self._print(a) for a in expr.args) + ")"

    def _print_Relational(self, expr) -> str:
        return f"({self._print(expr.lhs)} {expr.rel_op} {self._print(expr.rhs)})"
