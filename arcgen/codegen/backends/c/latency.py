"""When each value of the step is ready, on a rough model of a pipelined floating-point unit, so that
the C printer can add the terms of a sum in the order they become ready.

A sum is evaluated left to right; written in sympy's canonical order, a term at the end of a long
chain of dependent operations (α̇2c in the numerator of α3a, φ3,3² in k3s1) can come first and
wait for every other term's addition after it. Adding the terms earliest-ready first puts only one
addition after the latest. The model only ranks terms: a few cycles for an addition or product, a
dozen for a division or square root, a few dozen for a libm call.
"""

from __future__ import annotations

import sympy as sp
from sympy.core.relational import Relational
from sympy.functions.elementary.piecewise import ExprCondPair
from sympy.logic.boolalg import BooleanFunction

ADD = 4
MUL = 4
DIV = 14
SQRT = 18
CALL = 40
CHEAP = 2  # fabs, a comparison, a select, min/max


class ReadyTimes:
    """Ready times of the step's values: inputs at 0, each assignment when its operands are ready
    plus its own operations."""

    def __init__(self) -> None:
        self.symbols: dict[sp.Symbol, float] = {}
        self.memo: dict[sp.Basic, float] = {}

    def define(self, symbol: sp.Symbol, expr: sp.Basic) -> None:
        self.symbols[symbol] = self.of(expr)

    def order(self, terms: list[sp.Basic]) -> list[sp.Basic]:
        """The terms of a sum, earliest ready first (a stable sort: ties keep the given order)."""
        return sorted(terms, key=self.of)

    def of(self, expr: sp.Basic) -> float:
        if expr in self.memo:
            return self.memo[expr]
        if isinstance(expr, sp.Symbol):
            return self.symbols.get(expr, 0.0)
        if expr.is_Number or expr is sp.true or expr is sp.false:
            return 0.0
        args = [self.of(a) for a in expr.args]
        if isinstance(expr, sp.Add):
            times = sorted(args)
            t = times[0]
            for other in times[1:]:
                t = max(t, other) + ADD
        elif isinstance(expr, sp.Mul):
            t = 0.0
            for factor, ready in zip(expr.args, args):
                cost = DIV if isinstance(factor, sp.Pow) and factor.exp.is_negative else MUL
                t = max(t, ready) + cost
        elif isinstance(expr, sp.Pow):
            exp = expr.exp
            if exp == sp.S.Half:
                t = args[0] + SQRT
            elif exp == -sp.S.Half:
                t = args[0] + SQRT + DIV
            elif exp.is_Integer and exp < 0:
                t = args[0] + DIV + MUL * (abs(int(exp)) - 1)
            elif exp.is_Integer:
                t = args[0] + MUL * max(int(exp) - 1, 0)
            else:
                t = args[0] + CALL
        elif isinstance(expr, (sp.Abs, sp.Min, sp.Max, sp.Piecewise, Relational, BooleanFunction, ExprCondPair)):
            t = max(args) + CHEAP
        else:  # a libm function
            t = max(args) + CALL
        self.memo[expr] = t
        return t
