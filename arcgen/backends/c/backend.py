"""The C99 backend: `<name>.h`, `<name>.c` (the step) and `<name>_batch.c` (n steps in one call,
the loader's entry point), in double or in float throughout."""

from __future__ import annotations

from collections.abc import Mapping

from arcgen.backends.c.misra import STEP_RULES, deviation_record
from arcgen.backends.c.printer import CPrinter, c_bound_literal, c_literal, float_inward, helpers_used
from arcgen.backends.c.stepcode import balanced_sum, step_code
from arcgen.ir import DIAGNOSTIC, NONFINITE_INPUT, NUMERIC_FAULT, PROJECT, StepIR
from arcgen.render import render, template_path

PRECISIONS = ("double", "float")
RESERVED = {"s", "ref", "y", "xv", "diag", "status", "finite"}


class CBackend:
    """`render(ir, {"precision": "double" | "float"})`: the C step, its header and the batch shim."""

    name = "c"
    options = {"precision": PRECISIONS}

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        files = render_c(ir, options.get("precision", PRECISIONS[0]))
        return {path: text.encode() for path, text in files.items()}


def render_c(ir: StepIR, precision: str = "double") -> dict[str, str]:
    """The files of the C backend: `<name>.h`, `<name>.c` and `<name>_batch.c`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    clash = RESERVED & {name for name, _ in ir.assignments}
    if clash:
        raise ValueError(f"quantity names clash with C parameter names: {sorted(clash)}")
    if ir.state is None or ir.fallback is None or ir.fallback.state != PROJECT:
        raise ValueError("the C step needs a state and the fallback policy 'project'")
    printer = CPrinter(ir.name, precision, tanh_helper=True, explicit=True)
    real_type = f"{ir.name}_real"
    step = step_code(printer, ir, real_type)
    arrays = [g for g in ir.inputs if g.name != ir.state.name]
    finite = [f"(!{ir.name}_all_finite({g.name}, {g.size}))" for g in arrays]
    finite.append(f"(!{ir.name}_all_finite(s->{ir.state.name}, {ir.name.upper()}_N_THETA))")
    entries = [f"{'s->' if g.name == ir.state.name else ''}{g.name}[{i}]" for g in ir.inputs for i in range(g.size)]
    context = {
        "ir": ir,
        "NAME": ir.name.upper(),
        "precision": precision,
        "real": real_type,
        "theta0": float_inward(ir.state.init, ir.state.min, ir.state.max, precision),
        "theta_min": [c_bound_literal(v, precision, 1) for v in ir.state.min],
        "theta_max": [c_bound_literal(v, precision, -1) for v in ir.state.max],
        "assignments": step.assignments,
        "outputs": step.outputs,
        "flags": step.flags,
        "checks": step.checks,
        "check_sum": step.check_sum if step.checks else "",
        "command": ir.command,
        "diag_outputs": ir.role(DIAGNOSTIC),
        "values": [o.name for o in ir.values],
        "arrays": arrays,
        "fallback": [(name, c_literal(value, precision)) for name, value in ir.fallback.outputs],
        "nonfinite": ir.bit(NONFINITE_INPUT),
        "numeric_fault": ir.bit(NUMERIC_FAULT),
        "parameters": ", ".join(f"const {real_type} {g.name}[{g.size}]" for g in arrays),
        "arguments": ", ".join(g.name for g in arrays),
        "batch_inputs": ", ".join(f"const {real_type} *{g.name}" for g in arrays),
        "input_sum": balanced_sum(entries),
        "finite_inputs": " || ".join(finite[:2]) + "".join(f"\n            || {f}" for f in finite[2:]),
        "uses": helpers_used(ir.name, step.text),
    }
    templates = {f"{ir.name}.h": "c/step.h.j2", f"{ir.name}.c": "c/step.c.j2", f"{ir.name}_batch.c": "c/batch.c.j2"}
    files = {path: render(t, context | {"template": template_path(t)}) for path, t in templates.items()}
    files[f"{ir.name}_misra.txt"] = deviation_record(ir.name, sorted(templates), STEP_RULES)
    return files
