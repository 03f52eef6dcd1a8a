"""What every backend's printer shares: exact literals, no pow() for small integer powers,
and min/max/select written the same way in every language (NaN-propagating min and max)."""

from __future__ import annotations

import sympy as sp


class StepPrinterMixin:
    """Overrides for sympy code printers. A backend gives `real_literal` and `forms`: how its
    language writes a select, a NaN-propagating min/max/clamp and a square root."""

    forms: dict[str, str] = {}  # keys select, min, max, clamp, sqrt; fields {c} {a} {b} {v} {lo} {hi} {x}

    def real_literal(self, value: float) -> str:
        raise NotImplementedError

    def form(self, key: str, **parts: str) -> str:
        return self.forms[key].format(**parts)

    def _print_Float(self, expr: sp.Float) -> str:
        return self.real_literal(float(expr))

    def _print_Integer(self, expr: sp.Integer) -> str:
        return self.real_literal(float(expr))

    def _print_Rational(self, expr: sp.Rational) -> str:
        return self.real_literal(float(expr))

    def _print_Zero(self, expr) -> str:
        return self.real_literal(0.0)

    def _print_One(self, expr) -> str:
        return self.real_literal(1.0)

    def _print_NegativeOne(self, expr) -> str:
        return self.real_literal(-1.0)

    def _print_Half(self, expr) -> str:
        return self.real_literal(0.5)

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        base, exp = expr.args
        b = self.parenthesize(base, sp.printing.precedence.PRECEDENCE["Mul"] + 1)
        if exp == sp.S.Half:
            return self.form("sqrt", x=self._print(base))
        if exp == -sp.S.Half:
            return f"({self.real_literal(1.0)}/{self.form('sqrt', x=self._print(base))})"
        if exp.is_Rational and exp.q == 2 and 3 <= abs(exp.p) <= 5:
            # x^(3/2) = x*sqrt(x), x^(5/2) = x*x*sqrt(x) (the derivatives of a square root): no pow(),
            # which a float target would promote to double
            product = "*".join([b] * (abs(exp.p) // 2) + [self.form("sqrt", x=self._print(base))])
            return f"({product})" if exp > 0 else f"({self.real_literal(1.0)}/({product}))"
        if exp.is_Integer and 1 <= abs(int(exp)) <= 4:
            n = abs(int(exp))
            product = "*".join([b] * n)
            if exp > 0:
                return f"({product})"
            return f"({self.real_literal(1.0)}/{product if n == 1 else f'({product})'})"
        return super()._print_Pow(expr)

    def _print_clamp(self, value: sp.Basic, lo: sp.Number, hi: sp.Number) -> str:
        return self.form("clamp", v=self._print(value), lo=self._print(lo), hi=self._print(hi))

    def _fold(self, args, key: str) -> str:
        printed = [self._print(a) for a in args]
        result = printed[0]
        for item in printed[1:]:
            result = self.form(key, a=result, b=item)
        return result

    def _print_Min(self, expr: sp.Min) -> str:
        clamp = as_clamp(expr)
        if clamp:
            return self._print_clamp(*clamp)
        return self._fold(expr.args, "min")

    def _print_Max(self, expr: sp.Max) -> str:
        return self._fold(expr.args, "max")

    def _print_Piecewise(self, expr: sp.Piecewise) -> str:
        *pieces, (last, last_condition) = expr.args
        if last_condition is not sp.true:
            raise ValueError("a Piecewise must end with an otherwise-branch")
        result = self._print(last)
        for value, condition in reversed(pieces):
            result = self.form("select", c=self._print(condition), a=self._print(value), b=result)
        return result


def as_clamp(expr: sp.Min) -> tuple[sp.Basic, sp.Number, sp.Number] | None:
    """(value, lo, hi) when `expr` is Min(hi, Max(lo, value)) with constant bounds lo < hi."""
    if len(expr.args) != 2:
        return None
    hi, inner = sorted(expr.args, key=lambda a: not a.is_Number)
    if not (hi.is_Number and isinstance(inner, sp.Max) and len(inner.args) == 2):
        return None
    lo, value = sorted(inner.args, key=lambda a: not a.is_Number)
    if not lo.is_Number or value.is_Number or not lo < hi:
        return None
    return value, lo, hi


def matrix_rows(matrix: tuple[tuple[float, ...], ...], literal, entry) -> list[str]:
    """Each row of the constant `matrix` times a vector, as text in a backend's language: the row's
    products `literal(m) * entry(j)` summed in order, zeros left out (one term bare, several each in
    parentheses, an all-zero row `literal(0.0)`)."""
    rows = []
    for row in matrix:
        terms = [f"{literal(m)} * {entry(j)}" for j, m in enumerate(row) if m != 0.0]
        rows.append(" + ".join(f"({t})" for t in terms) if len(terms) > 1 else (terms[0] if terms else literal(0.0)))
    return rows


def fallback_rows(ir, state: str, literal, entry) -> list[str] | None:
    """The fallback's map of `state` (arcgen.codegen.ir.Fallback.maps) as `matrix_rows`, or None where
    the state is only projected."""
    matrix = ir.fallback.map_of(state) if ir.fallback is not None else None
    return None if matrix is None else matrix_rows(matrix, literal, entry)
