"""The C99 printer: exact literals in double or float, the static helpers as calls, typed assignments."""

from __future__ import annotations

import numpy as np
import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter

from arcgen.backends.printing import StepPrinterMixin


def c_literal(value: float, precision: str) -> str:
    """The shortest C literal that reads back as exactly `value` in the given precision."""
    if precision == "double":
        text = repr(float(value))
    else:
        target = np.float32(value)
        text = np.format_float_positional(target, unique=True, trim="0")
        if len(text) > 12:
            text = np.format_float_scientific(target, unique=True, trim="0")
    if "e" not in text and "." not in text:
        text += ".0"
    return text + ("f" if precision == "float" else "")


class CPrinter(StepPrinterMixin, C99CodePrinter):
    """C99 expressions in `<name>_real`; `<name>_min/_max/_clamp` are the static helpers of helpers.c.j2."""

    def __init__(self, name: str, precision: str) -> None:
        alias = float32 if precision == "float" else float64
        super().__init__({"type_aliases": {real: alias}})
        self.name = name
        self.precision = precision
        sqrt = "sqrtf" if precision == "float" else "sqrt"
        self.forms = {"select": "({c} ? {a} : {b})", "min": f"{name}_min({{a}}, {{b}})",
                      "max": f"{name}_max({{a}}, {{b}})", "clamp": f"{name}_clamp({{v}}, {{lo}}, {{hi}})",
                      "sqrt": f"{sqrt}({{x}})"}

    def real_literal(self, value: float) -> str:
        return c_literal(value, self.precision)


def typed_assignments(printer: CPrinter, assignments, real: str) -> list[tuple[str, str, str]]:
    """(C type, name, code) of each assignment: `int` for a condition, `real` for a number."""
    truth: set[str] = set()
    out = []
    for name, expr in assignments:
        is_truth = isinstance(expr, (sp.core.relational.Relational, sp.logic.boolalg.BooleanFunction)) or (
            isinstance(expr, sp.Symbol) and expr.name in truth)
        if is_truth:
            truth.add(name)
        out.append(("int" if is_truth else real, str(name), printer.doprint(expr)))
    return out


def helpers_used(prefix: str, code: str) -> dict[str, bool]:
    """Which of the static helpers of helpers.c.j2 the printed code calls."""
    return {helper: f"{prefix}_{helper}(" in code for helper in ("min", "max", "clamp")}
