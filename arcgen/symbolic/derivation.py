"""Named intermediate quantities and total derivatives through them.

A backstepping design is a chain of quantities, each defined from the ones before. Keeping each
quantity as a named symbol and applying the chain rule over the names (forward mode) keeps every
expression small: d(q)/d(x2) is computed once and reused wherever q appears, instead of
differentiating a fully expanded α2.
"""

from __future__ import annotations

import sympy as sp


class Derivation:
    """An ordered set of definitions `name = expression` over independent variables."""

    def __init__(self, variables: list[sp.Symbol]) -> None:
        self.variables = tuple(variables)
        self.definitions: dict[sp.Symbol, sp.Expr] = {}
        self._derivatives: dict[tuple[sp.Symbol, sp.Symbol], sp.Expr] = {}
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

    def diff(self, expr: sp.Expr, variable: sp.Symbol) -> sp.Expr:
        """Total derivative of `expr` with respect to an independent variable (chain rule)."""
        if variable not in self.variables:
            raise ValueError(f"{variable} is not an independent variable")
        total = sp.S.Zero
        for symbol in sorted(sp.sympify(expr).free_symbols, key=sp.default_sort_key):
            inner = self._total(symbol, variable)
            if inner != 0:
                total += sp.diff(expr, symbol) * inner
        return total

    def _total(self, symbol: sp.Symbol, variable: sp.Symbol) -> sp.Expr:
        if symbol == variable:
            return sp.S.One
        if symbol not in self.definitions:
            return sp.S.Zero
        key = (symbol, variable)
        if key not in self._derivatives:
            derivative = self.diff(self.definitions[symbol], variable)
            self._derivatives[key] = self.define(f"d_{symbol}_d_{variable}", derivative)
        return self._derivatives[key]

    def expand(self, expr: sp.Expr) -> sp.Expr:
        """`expr` with every named quantity replaced by its definition (a DAG; nothing is copied)."""
        for symbol in list(self.definitions)[len(self._expanded):]:
            self._expanded[symbol] = self.definitions[symbol].xreplace(self._expanded)
        return sp.sympify(expr).xreplace(self._expanded)
