"""Python backend: a scalar step on `math` and a vectorised step on numpy arrays."""

from __future__ import annotations

from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from arcgen.backends.printing import StepPrinterMixin
from arcgen.ir import StepIR
from arcgen.render import render


class ScalarPrinter(StepPrinterMixin, PythonCodePrinter):
    """Python floats and the math module."""

    def real_literal(self, value: float) -> str:
        return repr(value)

    def select(self, condition: str, if_true: str, if_false: str) -> str:
        return f"({if_true} if {condition} else {if_false})"

    def binary_min(self, a: str, b: str) -> str:
        return f"_min({a}, {b})"

    def binary_max(self, a: str, b: str) -> str:
        return f"_max({a}, {b})"

    def sqrt_call(self, arg: str) -> str:
        return f"math.sqrt({arg})"

    def clamp_call(self, value: str, lo: str, hi: str) -> str:
        return f"_clamp({value}, {lo}, {hi})"


class VectorPrinter(StepPrinterMixin, NumPyPrinter):
    """numpy arrays, element by element."""

    def __init__(self) -> None:
        super().__init__({"allow_unknown_functions": False})

    def real_literal(self, value: float) -> str:
        return repr(value)

    def select(self, condition: str, if_true: str, if_false: str) -> str:
        return f"numpy.where({condition}, {if_true}, {if_false})"

    def binary_min(self, a: str, b: str) -> str:
        return f"numpy.minimum({a}, {b})"

    def binary_max(self, a: str, b: str) -> str:
        return f"numpy.maximum({a}, {b})"

    def sqrt_call(self, arg: str) -> str:
        return f"numpy.sqrt({arg})"

    def clamp_call(self, value: str, lo: str, hi: str) -> str:
        return f"numpy.clip({value}, {lo}, {hi})"

    def _print_Or(self, expr) -> str:
        return "(" + " | ".join(self._print(a) for a in expr.args) + ")"

    def _print_And(self, expr) -> str:
        return "(" + " & ".join(self._print(a) for a in expr.args) + ")"

    def _print_Relational(self, expr) -> str:
        return f"({self._print(expr.lhs)} {expr.rel_op} {self._print(expr.rhs)})"


def render_python(ir: StepIR) -> dict[str, str]:
    """The files of the Python backend: `<name>.py`."""
    scalar, vector = ScalarPrinter(), VectorPrinter()
    context = {
        "ir": ir,
        "scalar": [(name, scalar.doprint(expr)) for name, expr in ir.assignments],
        "scalar_outputs": [(o.name, scalar.doprint(o.expr)) for o in ir.outputs],
        "scalar_flags": [(f, scalar.doprint(f.expr)) for f in ir.flags],
        "vector": [(name, vector.doprint(expr)) for name, expr in ir.assignments],
        "vector_outputs": [(o.name, vector.doprint(o.expr)) for o in ir.outputs],
        "vector_flags": [(f, vector.doprint(f.expr)) for f in ir.flags],
        "template": "python/step.py.j2",
    }
    return {f"{ir.name}.py": render("python/step.py.j2", context)}
