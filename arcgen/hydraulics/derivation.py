"""Named intermediate quantities and the chain rule over them.

A backstepping design is a chain of quantities, each defined from the ones before. Keeping each
quantity as a named symbol and applying the chain rule over the names keeps every expression small.
The partial derivatives of one quantity with respect to many variables (α2 with respect to x1, x2,
the reference and θ̂) are taken in reverse mode: one backward sweep names the adjoint ∂α2/∂s of
every quantity s once (∂α2/∂q, through k2s1 and the ε bound as well as directly), and each partial
derivative is then a short sum over the quantities that use that variable.
"""

from __future__ import annotations

from collections import defaultdict

import sympy as sp


class Derivation:
    """An ordered set of definitions `name = expression` over independent variables."""

    def __init__(self, variables: list[sp.Symbol]) -> None:
        self.variables = tuple(variables)
        self.definitions: dict[sp.Symbol, sp.Expr] = {}
        self._expanded: dict[sp.Symbol, sp.Expr] = {}  # filled on demand, in definition order

    def define(self, name: str, expr: sp.Expr) -> sp.Expr:
        """Name `expr`; constants and bare symbols are returned as they are, not named."""
        expr = sp.sympify(expr)
        if expr.is_Atom:
            return expr
        symbol = sp.Symbol(name, real=True)
        if symbol in self.definitions or symbol in self.variables:
            raise ValueError(f"quantity {name!r} is defined twice")
        unknown = expr.free_symbols - set(self.definitions) - set(self.variables)
        if unknown:
            raise ValueError(f"quantity {name!r} uses undefined symbols {sorted(map(str, unknown))}")
        self.definitions[symbol] = expr
        return symbol

    def gradient(self, expr: sp.Expr, variables: list[sp.Symbol], name: str) -> dict[sp.Symbol, sp.Expr]:
        """∂expr/∂v for each independent variable v, by one reverse sweep over the definitions.

        The adjoint ∂expr/∂s of every quantity s that `expr` depends on is named `d_{name}_d_{s}`.
        """
        unknown = set(variables) - set(self.variables)
        if unknown:
            raise ValueError(f"{sorted(map(str, unknown))} are not independent variables")
        pending: dict[sp.Symbol, sp.Expr] = defaultdict(lambda: sp.S.Zero)
        expr = sp.sympify(expr)
        for symbol in _ordered(expr.free_symbols):
            pending[symbol] += piecewise_diff(expr, symbol)
        for symbol in reversed(list(self.definitions)):
            adjoint = pending.pop(symbol, sp.S.Zero)
            if adjoint == 0:
                continue
            adjoint = self.define(f"d_{name}_d_{symbol}", adjoint)
            definition = self.definitions[symbol]
            for used in _ordered(definition.free_symbols):
                pending[used] += adjoint * piecewise_diff(definition, used)
        return {v: pending.get(v, sp.S.Zero) for v in variables}

    def expand(self, expr: sp.Expr) -> sp.Expr:
        """`expr` with every named quantity replaced by its definition (a DAG; nothing is copied)."""
        for symbol in list(self.definitions)[len(self._expanded):]:
            self._expanded[symbol] = self.definitions[symbol].xreplace(self._expanded)
        return sp.sympify(expr).xreplace(self._expanded)


def piecewise_diff(expr: sp.Expr, symbol: sp.Symbol) -> sp.Expr:
    """∂expr/∂symbol inside the piece the current values select: a Piecewise is differentiated
    branch by branch (its conditions held), Max(a, floor) as 1 where a > floor and 0 where it is
    floored (sympy's Heaviside), |a| as sign(a) written as a Piecewise. So the derivative stays in
    the functions a step can be printed with."""
    derivative = sp.diff(expr, symbol)
    if derivative.has(sp.Heaviside):
        derivative = derivative.replace(sp.Heaviside, lambda a, *_: _by_piece(a, lambda v: sp.Piecewise(
            (1, sp.StrictGreaterThan(v, 0)), (0, True))))
    if derivative.has(sp.sign):
        derivative = derivative.replace(sp.sign, lambda a: _by_piece(a, lambda v: sp.Piecewise(
            (1, sp.StrictGreaterThan(v, 0)), (-1, sp.StrictLessThan(v, 0)), (0, True))))
    return derivative


def _by_piece(arg: sp.Expr, step) -> sp.Expr:
    """step(arg), taken inside each branch where `arg` is a Piecewise (a condition on a Piecewise
    would be an if-then-else inside a comparison, which no step prints)."""
    folded = sp.piecewise_fold(arg)
    if isinstance(folded, sp.Piecewise):
        return sp.Piecewise(*[(step(value), condition) for value, condition in folded.args])
    return step(folded)


def _ordered(symbols: set[sp.Symbol]) -> list[sp.Symbol]:
    return sorted(symbols, key=sp.default_sort_key)
