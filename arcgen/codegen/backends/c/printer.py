"""The C99 printer: exact literals in double or float, the static helpers as calls, typed assignments."""

from __future__ import annotations

import re
import numpy as np
import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter

from arcgen.codegen.backends.c.latency import ReadyTimes
from arcgen.codegen.backends.printing import StepPrinterMixin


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

    def __init__(self, name: str, precision: str, tanh_helper: bool = False, explicit: bool = False) -> None:
        alias = float32 if precision == "float" else float64
        super().__init__({"type_aliases": {real: alias}})
        self.name = name
        self.precision = precision
        self.tanh_helper = tanh_helper
        self.explicit = explicit  # every operand that is itself an operation in parentheses (MISRA 12.1)
        self.ready: ReadyTimes | None = None  # set: the terms of a sum are added earliest-ready first
        sqrt = "sqrtf" if precision == "float" else "sqrt"
        self.forms = {"select": "({c} ? {a} : {b})", "min": f"{name}_min({{a}}, {{b}})",
                      "max": f"{name}_max({{a}}, {{b}})", "clamp": f"{name}_clamp({{v}}, {{lo}}, {{hi}})",
                      "sqrt": f"{sqrt}({{x}})"}

    def real_literal(self, value: float) -> str:
        return c_literal(value, self.precision)

    def operand(self, expr: sp.Basic) -> str:
        """`expr` printed as an operand of another operator: in parentheses unless it is primary."""
        text = self._print(expr)
        return text if not self.explicit or primary(text) else f"({text})"

    def form(self, key: str, **parts: str) -> str:
        if self.explicit and key == "select":
            return self.select(**parts)
        return super().form(key, **parts)

    def select(self, c: str, a: str, b: str) -> str:
        """`c ? a : b` with explicit precedence. cppcheck's MISRA addon reports an operation as the
        middle operand even in parentheses, so that one is kept primary: the branches are swapped
        under `!c` when only `b` is primary, and `<name>_select(c, a, b)` (helpers.c.j2) is called
        when neither is (both branches are then evaluated; they are plain arithmetic)."""
        c = c if primary(c) else f"({c})"
        if primary(a):
            return f"({c} ? {a} : {b if primary(b) else f'({b})'})"
        if primary(b):
            return f"(!{c} ? {b} : ({a}))"
        return f"{self.name}_select({c}, {a}, {b})"

    def _print_Add(self, expr: sp.Add, order=None) -> str:
        if not self.explicit:
            return super()._print_Add(expr, order=order)
        out = []
        for term in self._as_ordered_terms(expr, order=order):
            text = self._print(term)
            sign = "+"
            if text.startswith("-") and not term.is_Add:
                sign, text = "-", text[1:]
            out += [sign, text if primary(text) else f"({text})"]
        return ("" if out[0] == "+" else "-") + " ".join(out[1:])

    def _print_And(self, expr) -> str:
        if not self.explicit:
            return super()._print_And(expr)
        return " && ".join(self.operand(a) for a in sorted(expr.args, key=sp.default_sort_key))

    def _print_Or(self, expr) -> str:
        if not self.explicit:
            return super()._print_Or(expr)
        return " || ".join(self.operand(a) for a in sorted(expr.args, key=sp.default_sort_key))

    def _as_ordered_terms(self, expr, order=None):
        terms = super()._as_ordered_terms(expr, order=order)
        if self.ready is None or not isinstance(expr, sp.Add):
            return terms
        return self.ready.order(list(terms))

    def _print_tanh(self, expr: sp.tanh) -> str:
        """`<name>_tanh(x)` (helpers.c.j2: one expm1, no call through libm's tanh) when asked for."""
        if self.tanh_helper:
            return f"{self.name}_tanh({self._print(expr.args[0])})"
        return super()._print_tanh(expr)

    def _print_clamp(self, value: sp.Basic, lo: sp.Number, hi: sp.Number) -> str:
        """clamp with its bounds rounded inward, so the result lies in the exact [lo, hi]."""
        return self.form("clamp", v=self._print(value), lo=c_bound_literal(float(lo), self.precision, 1),
                         hi=c_bound_literal(float(hi), self.precision, -1))

    def _print_Relational(self, expr) -> str:
        """x < c, x <= c, x > c, x >= c against a constant: the literal rounded so that the comparison
        in `<name>_real` is the exact comparison with c (x < c iff x < the smallest float >= c)."""
        lhs, rhs, op = expr.lhs, expr.rhs, expr.rel_op
        if self.precision != "float" or op not in ("<", "<=", ">", ">="):
            return f"{self.operand(lhs)} {op} {self.operand(rhs)}"
        flip = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}
        if lhs.is_Number and not rhs.is_Number:
            lhs, rhs, op = rhs, lhs, flip[op]
        if not rhs.is_Number or lhs.is_Number:
            return f"{self.operand(lhs)} {op} {self.operand(rhs)}"
        direction = 1 if op in ("<", ">=") else -1
        return f"{self.operand(lhs)} {op} {c_bound_literal(float(rhs), self.precision, direction)}"


_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NUMBER = re.compile(r"-?[0-9][0-9.]*(e[+-]?[0-9]+)?f?")


def primary(text: str) -> bool:
    """`text` is a C primary expression: a name, a literal, a call or a parenthesised expression."""
    if _NAME.fullmatch(text) or _NUMBER.fullmatch(text):
        return True
    call = _NAME.match(text)
    start = call.end() if call else 0
    if start >= len(text) or text[start] != "(":
        return False
    depth = 0
    for i in range(start, len(text)):
        depth += {"(": 1, ")": -1}.get(text[i], 0)
        if depth == 0:
            return i == len(text) - 1
    return False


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
    return {helper: f"{prefix}_{helper}(" in code for helper in ("min", "max", "clamp", "tanh", "select")}
