"""Python backend: a scalar step on `math` and a vectorised step on numpy arrays."""

from __future__ import annotations

from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from arcgen.backends.printing import StepPrinterMixin
from arcgen.ir import NONFINITE_INPUT, NUMERIC_FAULT, PROJECT, StepIR
from arcgen.render import render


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


def python_tuple(items: list[str]) -> str:
    """A Python tuple display of already printed items: (a, b), (a,) or ()."""
    return f"({items[0]},)" if len(items) == 1 else f"({', '.join(items)})"


def render_python(ir: StepIR) -> dict[str, str]:
    """The files of the Python backend: `<name>.py`."""
    if ir.state is None or ir.fallback is None or ir.fallback.state != PROJECT:
        raise ValueError("the Python step needs a state and the fallback policy 'project'")
    scalar, vector = ScalarPrinter(), VectorPrinter()
    context = {
        "ir": ir,
        "values": [o.name for o in ir.values],
        "next": f"{ir.state.name}_next",
        "checked": [o.name for o in ir.outputs if o.checked],
        "fallback": python_tuple([repr(float(v)) for _, v in ir.fallback.outputs]),
        "nonfinite": ir.bit(NONFINITE_INPUT),
        "numeric_fault": ir.bit(NUMERIC_FAULT),
        "arguments": ", ".join(g.name for g in ir.inputs),
        "starred": ", ".join(f"*{g.name}" for g in ir.inputs),
        "shapes": ", ".join(f"{g.name} (N, {g.size})" for g in ir.inputs),
        "scalar": [(name, scalar.doprint(expr)) for name, expr in ir.assignments],
        "scalar_outputs": [(o.name, scalar.doprint(o.expr)) for o in ir.outputs],
        "scalar_flags": [(f, scalar.doprint(f.expr)) for f in ir.flags],
        "vector": [(name, vector.doprint(expr)) for name, expr in ir.assignments],
        "vector_outputs": [(o.name, vector.doprint(o.expr)) for o in ir.outputs],
        "vector_flags": [(f, vector.doprint(f.expr)) for f in ir.flags],
        "template": "python/step.py.j2",
    }
    return {f"{ir.name}.py": render("python/step.py.j2", context)}
