"""The C code of the step's body, printed from the `StepIR`: assignments, outputs, flags and the one
numeric-fault test.

- *Finite proxies.* An output `Piecewise((value, |u| <= DBL_MAX), (u, True))` where `value` is
  finite whenever u is (the projection (8) that must not hide an infinite update,
  `arcgen.hydraulics.arc.projected_update`: a clamp of u, or that clamp and the held θ̂ selected by a
  condition) is finite exactly when `u` is. The numeric-fault test looks at `u`, and the output,
  read only once that test passed, is `value`: one comparison and select less per adapted θ, and
  the same value bit for bit.
- *Reciprocals up front.* A division by a value computed from the inputs alone (θ̂3 clamped, in
  the α3a of (16)) sits at the end of a long chain of dependent operations; multiplying by that
  value's reciprocal, computed at the start where it is off every chain, takes a division's latency
  off the chain. This changes the result by at most an ulp of that product (the C step's results
  are no longer bit-identical with the Python backend's, which is unchanged; both are within the
  1e-12 of the reference tests).
- *One test for all checked values.* The fault test is `isfinite` of the sum of the checked values,
  added pairwise (a balanced tree, so the chain is log2(n) additions): a NaN or an infinity in any
  term makes the sum NaN or infinite. Only when the sum is not finite are the values tested one by
  one, so a sum that overflowed although every term is finite raises no fault: the fault bit is set
  exactly when a checked value is not finite, as with one test per value.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import sympy as sp

from arcgen.codegen.backends.c.latency import ReadyTimes
from arcgen.codegen.backends.c.printer import CPrinter, typed_assignments
from arcgen.codegen.backends.printing import as_clamp
from arcgen.codegen.ir import Output, StatusFlag, StepIR

DBL_MAX = sys.float_info.max


@dataclass(frozen=True)
class StepCode:
    """What the step template prints: typed assignments (C type, name, code), each output's code,
    each flag's code, and the code of the values whose finiteness stands for the checked outputs'."""

    assignments: tuple[tuple[str, str, str], ...]
    outputs: tuple[tuple[Output, str], ...]
    flags: tuple[tuple[StatusFlag, str], ...]
    checks: tuple[str, ...]

    @property
    def check_sum(self) -> str:
        return balanced_sum(list(self.checks))

    @property
    def text(self) -> str:
        """All the code, for `helpers_used`."""
        return " ".join([c for _, _, c in self.assignments] + [c for _, c in self.outputs] + [c for _, c in self.flags])


def finite_proxy(expr: sp.Basic, finite: set[sp.Symbol]) -> tuple[sp.Basic, sp.Basic] | None:
    """(u, value) for `Piecewise((value, |u| <= DBL_MAX), (u, True))` where `value` is finite whenever u
    is (`finite_if`): the output is finite exactly when u is, and equal to `value` whenever it is."""
    if not isinstance(expr, sp.Piecewise) or len(expr.args) != 2:
        return None
    (value, condition), (otherwise, last) = expr.args
    if (last is not sp.true or not isinstance(condition, sp.LessThan) or condition.lhs != sp.Abs(otherwise)
            or not condition.rhs.is_Number or float(condition.rhs) != DBL_MAX):
        return None
    return (otherwise, value) if finite_if(value, otherwise, finite) else None


def finite_if(value: sp.Basic, u: sp.Basic, finite: set[sp.Symbol]) -> bool:
    """`value` is finite whenever u is: a number, a symbol of `finite`, a clamp of u to constant
    bounds, or a select whose every branch is one of these (whatever its conditions)."""
    if value in finite:
        return True
    if value.is_Number:
        return bool(value.is_finite)
    if isinstance(value, sp.Min):
        clamp = as_clamp(value)
        return clamp is not None and clamp[0] == u
    if isinstance(value, sp.Piecewise):
        return all(finite_if(v, u, finite) for v, _ in value.args)
    return False


def finite_values(ir: StepIR) -> set[sp.Symbol]:
    """The inputs and the assignments that clamp an input to constant bounds: finite once the inputs
    passed the step's first test."""
    inputs = {sp.Symbol(e, real=True) for g in ir.inputs for e in g.entries}
    finite = set(inputs)
    for name, expr in ir.assignments:
        clamp = as_clamp(expr) if isinstance(expr, sp.Min) else None
        if clamp is not None and clamp[0] in inputs:
            finite.add(sp.Symbol(str(name), real=True))
    return finite


def step_code(printer: CPrinter, ir: StepIR, real: str) -> StepCode:
    """The C code of the step's assignments, outputs, flags and finiteness checks (see the module)."""
    outputs = []
    checks = []
    finite = finite_values(ir)
    for o in ir.outputs:
        proxy = finite_proxy(o.expr, finite) if o.checked else None
        outputs.append((o, proxy[1] if proxy else o.expr))
        if o.checked:
            checks.append(printer.doprint(proxy[0]) if proxy else f"out_{o.name}")
    inputs = {sp.Symbol(e, real=True) for g in ir.inputs for e in g.entries}
    assignments, replace = reciprocals_up_front(ir.assignments, inputs)
    printer.ready = ReadyTimes()
    for name, expr in assignments:
        printer.ready.define(sp.Symbol(str(name), real=True), expr)
    return StepCode(
        assignments=tuple(typed_assignments(printer, assignments, real)),
        outputs=tuple((o, printer.doprint(e.xreplace(replace))) for o, e in outputs),
        flags=tuple((f, printer.doprint(clamp_tests(f.expr, ir.assignments) if f.from_inputs
                                        else f.expr.xreplace(replace))) for f in ir.flags),
        checks=tuple(checks),
    )


def clamp_tests(condition: sp.Basic, assignments) -> sp.Basic:
    """An input condition with each `v < lo || v > hi` whose clamp `c = clamp(v, lo, hi)` the step
    computes anyway written `c != v`: one comparison instead of two, the same truth for every finite
    v (the condition is tested once the inputs are known finite), in float too (the clamp's bounds
    and the comparisons' constants are both rounded to the nearest float inside [lo, hi])."""
    if not isinstance(condition, sp.Or):
        return condition
    clamps = {}
    for name, expr in assignments:
        clamp = as_clamp(expr) if isinstance(expr, sp.Min) else None
        if clamp is not None:
            clamps[clamp] = sp.Symbol(str(name), real=True)
    below = {(a.lhs, a.rhs) for a in condition.args if isinstance(a, sp.StrictLessThan) and a.rhs.is_Number}
    above = {(a.lhs, a.rhs) for a in condition.args if isinstance(a, sp.StrictGreaterThan) and a.rhs.is_Number}
    tests, used = [], set()
    for (value, lo, hi), symbol in clamps.items():
        if (value, lo) in below and (value, hi) in above:
            tests.append(sp.Ne(symbol, value))
            used |= {sp.StrictLessThan(value, lo), sp.StrictGreaterThan(value, hi)}
    if not tests:
        return condition
    return sp.Or(*tests, *(a for a in condition.args if a not in used))


def reciprocals_up_front(assignments, inputs: set[sp.Symbol]):
    """The assignments with each division by an early value v (an input, or a value computed from
    the inputs alone) written as a product with `1/v`, computed once right after v.

    Returns the new assignments and the replacement {1/v: symbol} for the outputs and flags.
    """
    early = set(inputs)
    named = {sp.Symbol(str(n), real=True) for n, _ in assignments}
    for name, expr in assignments:
        if expr.free_symbols <= inputs:
            early.add(sp.Symbol(str(name), real=True))
    existing = {e.base: sp.Symbol(str(n), real=True) for n, e in assignments
                if isinstance(e, sp.Pow) and e.exp == -1 and e.base in early}
    divisors = {p.base for _, e in assignments for p in e.atoms(sp.Pow)
                if p.exp == -1 and p.base in early and p.base not in existing}
    taken = named | inputs
    replace: dict[sp.Basic, sp.Symbol] = {sp.Pow(b, -1): s for b, s in existing.items()}
    new: dict[sp.Symbol, tuple[str, sp.Basic]] = {}
    for base in sorted(divisors, key=sp.default_sort_key):
        symbol = sp.Symbol(f"_inv_{base}", real=True)
        while symbol in taken:
            symbol = sp.Symbol(f"{symbol}_", real=True)
        taken.add(symbol)
        replace[sp.Pow(base, -1)] = symbol
        new[base] = (str(symbol), sp.Pow(base, -1))
    out = [new[b] for b in sorted(set(new) & inputs, key=sp.default_sort_key)]
    for name, expr in assignments:
        own = isinstance(expr, sp.Pow) and expr.exp == -1 and expr.base in early
        out.append((name, expr if own else expr.xreplace(replace)))
        symbol = sp.Symbol(str(name), real=True)
        if symbol in new:
            out.append(new[symbol])
    return tuple(out), replace


def balanced_sum(terms: list[str]) -> str:
    """The terms added pairwise, as a balanced tree: the sum's chain is log2(n) additions long."""
    if len(terms) == 1:
        return terms[0]
    half = (len(terms) + 1) // 2
    return f"({balanced_sum(terms[:half])} + {balanced_sum(terms[half:])})"
