"""What every backend's printer shares: exact literals, no pow() for small integer powers,
and min/max/select written the same way in every language (NaN-propagating min and max)."""

from __future__ import annotations

import sympy as sp


class StepPrinterMixin:
    """Overrides for sympy code printers; a backend sets the language-specific hooks."""

    def real_literal(self, value: float) -> str:
        raise NotImplementedError

    def select(self, condition: str, if_true: str, if_false: str) -> str:
        raise NotImplementedError

    def binary_min(self, a: str, b: str) -> str:
        raise NotImplementedError

    def binary_max(self, a: str, b: str) -> str:
        raise NotImplementedError

    def sqrt_call(self, arg: str) -> str:
        raise NotImplementedError

    def clamp_call(self, value: str, lo: str, hi: str) -> str:
        raise NotImplementedError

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
            return self.sqrt_call(self._print(base))
        if exp == -sp.S.Half:
            return f"({self.real_literal(1.0)}/{self.sqrt_call(self._print(base))})"
        if exp.is_Integer and 1 <= abs(int(exp)) <= 4:
            product = "*".join([b] * abs(int(exp)))
            return f"({product})" if exp > 0 else f"({self.real_literal(1.0)}/({product}))"
        return super()._print_Pow(expr)

    def _fold(self, args, combine) -> str:
        printed = [self._print(a) for a in args]
        result = printed[0]
        for item in printed[1:]:
            result = combine(result, item)
        return result

    def _print_Min(self, expr: sp.Min) -> str:
        clamp = _as_clamp(expr)
        if clamp:
            value, lo, hi = clamp
            return self.clamp_call(self._print(value), self._print(lo), self._print(hi))
        return self._fold(expr.args, self.binary_min)

    def _print_Max(self, expr: sp.Max) -> str:
        return self._fold(expr.args, self.binary_max)

    def _print_Piecewise(self, expr: sp.Piecewise) -> str:
        *pieces, (last, last_condition) = expr.args
        if last_condition is not sp.true:
            raise ValueError("a Piecewise must end with an otherwise-branch")
        result = self._print(last)
        for value, condition in reversed(pieces):
            result = self.select(self._print(condition), self._print(value), result)
        return result


def _as_clamp(expr: sp.Min) -> tuple[sp.Basic, sp.Number, sp.Number] | None:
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
