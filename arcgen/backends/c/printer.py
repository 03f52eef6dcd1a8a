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


def c_bound_literal(value: float, precision: str, direction: int) -> str:
    """The literal of a bound in `precision`, rounded inward: direction +1 gives the smallest real of
    that precision >= value (a lower bound), -1 the largest <= value (an upper bound). In float, a
    bound rounded to nearest can lie outside the double bound (0.94873 -> 0.9487299919)."""
    if precision == "double":
        return c_literal(value, precision)
    with np.errstate(over="ignore"):  # beyond FLT_MAX: inf, then the largest float below
        target = np.float32(value)
    if direction > 0 and float(target) < value:
        target = np.nextafter(target, np.float32(np.inf))
    elif direction < 0 and float(target) > value:
        target = np.nextafter(target, np.float32(-np.inf))
    return c_literal(float(target), precision)


def float_inward(values: tuple[float, ...], lo: tuple[float, ...], hi: tuple[float, ...], precision: str) -> list[str]:
    """Literals of `values` kept inside the inward-rounded [lo, hi] (theta0 of a float build)."""
    out = []
    for v, a, b in zip(values, lo, hi):
        low, high = (float(np.float32(c_bound_literal(x, precision, d).rstrip("f")))
                     for x, d in ((a, 1), (b, -1)))
        nearest = float(np.float32(v)) if precision == "float" else v
        out.append(c_literal(min(max(nearest, low), high), precision))
    return out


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

    def _print_clamp(self, value: sp.Basic, lo: sp.Number, hi: sp.Number) -> str:
        """clamp with its bounds rounded inward, so the result lies in the exact [lo, hi]."""
        return self.form("clamp", v=self._print(value), lo=c_bound_literal(float(lo), self.precision, 1),
                         hi=c_bound_literal(float(hi), self.precision, -1))

    def _print_Relational(self, expr) -> str:
        """x < c, x <= c, x > c, x >= c against a constant: the literal rounded so that the comparison
        in `<name>_real` is the exact comparison with c (x < c iff x < the smallest float >= c)."""
        lhs, rhs, op = expr.lhs, expr.rhs, expr.rel_op
        if self.precision != "float" or op not in ("<", "<=", ">", ">="):
            return super()._print_Relational(expr)
        flip = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}
        if lhs.is_Number and not rhs.is_Number:
            lhs, rhs, op = rhs, lhs, flip[op]
        if not rhs.is_Number or lhs.is_Number:
            return super()._print_Relational(expr)
        direction = 1 if op in ("<", ">=") else -1
        return f"{self._print(lhs)} {op} {c_bound_literal(float(rhs), self.precision, direction)}"


def typed_assignments(printer: CPrinter, assignments, real: str) -> list[tuple[str, str, str]]:
    """(C type, name, code) of each assignment: `_Bool` for a condition, `real` for a number."""
    truth: set[str] = set()
    out = []
    for name, expr in assignments:
        is_truth = isinstance(expr, (sp.core.relational.Relational, sp.logic.boolalg.BooleanFunction)) or (
            isinstance(expr, sp.Symbol) and expr.name in truth)
        if is_truth:
            truth.add(name)
        # a condition is a _Bool (essentially Boolean, MISRA C:2012 rules 10.3 and 14.4)
        out.append(("_Bool" if is_truth else real, str(name), printer.doprint(expr)))
    return out


def helpers_used(prefix: str, code: str) -> dict[str, bool]:
    """Which of the static helpers of helpers.c.j2 the printed code calls."""
    return {helper: f"{prefix}_{helper}(" in code for helper in ("min", "max", "clamp")}
