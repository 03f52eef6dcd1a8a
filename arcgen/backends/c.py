"""C99 backend: `<name>.h` and `<name>.c`, in double or in float throughout."""

from __future__ import annotations

import numpy as np
import sympy as sp
from sympy.codegen.ast import float32, float64, real
from sympy.printing.c import C99CodePrinter

from arcgen.backends.printing import StepPrinterMixin
from arcgen.ir import DIAGNOSTIC, NONFINITE_INPUT, NUMERIC_FAULT, PROJECT, StepIR
from arcgen.render import render

PRECISIONS = ("double", "float")
RESERVED = {"s", "ref", "y", "xv", "diag", "status", "finite"}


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
    """Which of the static helpers of templates/c/helpers.c.j2 the printed code calls."""
    return {helper: f"{prefix}_{helper}(" in code for helper in ("min", "max", "clamp")}


def render_c(ir: StepIR, precision: str = "double") -> dict[str, str]:
    """The files of the C backend: `<name>.h` and `<name>.c`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    clash = RESERVED & {name for name, _ in ir.assignments}
    if clash:
        raise ValueError(f"quantity names clash with C parameter names: {sorted(clash)}")
    if ir.state is None or ir.fallback is None or ir.fallback.state != PROJECT:
        raise ValueError("the C step needs a state and the fallback policy 'project'")
    printer = CPrinter(ir.name, precision)
    real_type = f"{ir.name}_real"
    assignments = typed_assignments(printer, ir.assignments, real_type)
    outputs = [(o, printer.doprint(o.expr)) for o in ir.outputs]
    code = " ".join([c for _, _, c in assignments] + [c for _, c in outputs])
    arrays = [g for g in ir.inputs if g.name != ir.state.name]
    finite = [f"!{ir.name}_all_finite({g.name}, {g.size})" for g in arrays]
    finite.append(f"!{ir.name}_all_finite(s->{ir.state.name}, {ir.name.upper()}_N_THETA)")
    context = {
        "ir": ir,
        "NAME": ir.name.upper(),
        "precision": precision,
        "real": real_type,
        "theta0": [c_literal(v, precision) for v in ir.state.init],
        "theta_min": [c_literal(v, precision) for v in ir.state.min],
        "theta_max": [c_literal(v, precision) for v in ir.state.max],
        "assignments": assignments,
        "outputs": outputs,
        "flags": [(f, printer.doprint(f.expr)) for f in ir.flags],
        "command": ir.command,
        "diag_outputs": ir.role(DIAGNOSTIC),
        "fallback": [(name, c_literal(value, precision)) for name, value in ir.fallback.outputs],
        "nonfinite": ir.bit(NONFINITE_INPUT),
        "numeric_fault": ir.bit(NUMERIC_FAULT),
        "arrays": ", ".join(f"const {real_type} {g.name}[{g.size}]" for g in arrays),
        "arguments": ", ".join(g.name for g in arrays),
        "finite_inputs": " || ".join(finite[:2]) + "".join(f"\n        || {f}" for f in finite[2:]),
        "uses": helpers_used(ir.name, code),
    }
    return {
        f"{ir.name}.h": render("c/step.h.j2", context | {"template": "c/step.h.j2"}),
        f"{ir.name}.c": render("c/step.c.j2", context | {"template": "c/step.c.j2"}),
    }
