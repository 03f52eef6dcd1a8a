"""The C99 backend: `<name>.h`, `<name>.c` (the step) and `<name>_batch.c` (n steps in one call,
the loader's entry point), in double or in float throughout."""

from __future__ import annotations

from collections.abc import Mapping

from arcgen.codegen.backends.c.misra import STEP_RULES, deviation_record
from arcgen.codegen.backends.c.printer import CPrinter, c_bound_literal, c_literal, float_inward, helpers_used
from arcgen.codegen.backends.c.stepcode import balanced_sum, step_code
from arcgen.codegen.backends.printing import fallback_rows
from arcgen.codegen.ir import DIAGNOSTIC, NONFINITE_INPUT, NUMERIC_FAULT, PROJECT, StepIR
from arcgen.codegen.render import render, template_path

PRECISIONS = ("double", "float")
RESERVED = {"s", "diag", "status", "finite"}  # the step function's own names, besides its arrays and command


class CBackend:
    """`render(ir, {"precision": "double" | "float"})`: the C step, its header and the batch shim."""

    name = "c"
    options = {"precision": PRECISIONS}

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        files = render_c(ir, options.get("precision", PRECISIONS[0]))
        return {path: text.encode() for path, text in files.items()}


def row_start(size: int) -> str:
    """Where row i of an array of `size` entries starts in the batch shim (`i` for one entry: a
    multiplication by 1 is dead code, MISRA C:2012 rule 2.2)."""
    return "i" if size == 1 else f"{size} * i"


def state_names(ir: StepIR, precision: str) -> list[dict]:
    """What the C code names after each state: its size macro `<NAME>_N_<BASE>`, its fault function
    (`<name>_keep_state` for a step of one state, as before several existed; `<name>_keep_<base>`)
    and its init and bounds as the step uses them (in float rounded inward)."""
    single = len(ir.states) == 1
    return [{"state": s, "name": s.name, "base": s.base, "size": f"{ir.name.upper()}_N_{s.base.upper()}",
             "keep": f"{ir.name}_keep_state" if single else f"{ir.name}_keep_{s.base}",
             "init": float_inward(s.init, s.min, s.max, precision),
             "min": [c_bound_literal(v, precision, 1) for v in s.min],
             "max": [c_bound_literal(v, precision, -1) for v in s.max],
             "map": fallback_rows(ir, s.name, lambda m: c_literal(m, precision), "p[{}]".format)}
            for s in ir.states]


def render_c(ir: StepIR, precision: str = "double") -> dict[str, str]:
    """The files of the C backend: `<name>.h`, `<name>.c` and `<name>_batch.c`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    if not ir.states or ir.fallback is None or ir.fallback.state != PROJECT:
        raise ValueError("the C step needs a state and the fallback policy 'project'")
    parameters = RESERVED | {g.name for g in ir.arguments} | {ir.command.name}
    locals_ = {name for name, _ in ir.assignments} | {e for g in ir.inputs for e in g.entries}
    clash = parameters & locals_
    if clash:
        raise ValueError(f"quantity or entry names clash with C parameter names: {sorted(clash)}")
    printer = CPrinter(ir.name, precision, tanh_helper=True, explicit=True)
    real_type = f"{ir.name}_real"
    step = step_code(printer, ir, real_type)
    arrays = list(ir.arguments)
    states = state_names(ir, precision)
    finite = [f"(!{ir.name}_all_finite({g.name}, {g.size}))" for g in arrays]
    finite += [f"(!{ir.name}_all_finite(s->{st['name']}, {st['size']}))" for st in states]
    entries = [f"{'s->' if ir.state_of(g.name) else ''}{g.name}[{i}]" for g in ir.inputs for i in range(g.size)]
    used = {str(s) for e in (*(e for _, e in ir.assignments), *(o.expr for o in ir.outputs),
                             *(f.expr for f in ir.flags)) for s in e.free_symbols}
    context = {
        "ir": ir,
        "NAME": ir.name.upper(),
        "precision": precision,
        "real": real_type,
        "states": states,
        "used": used,  # the input entries the step reads (a law may leave some unread)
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
        "batch_states": ", ".join(f"{real_type} *{st['name']}" for st in states),
        "row_start": row_start,
        "state_loops": any(len(s.entries) > 1 for s in ir.states),  # a state of one entry is copied without one
        "input_sum": balanced_sum(entries),
        "finite_inputs": " || ".join(finite[:2]) + "".join(f"\n            || {f}" for f in finite[2:]),
        # a fault's map clamps each entry of its state again (c/step.c.j2)
        "uses": helpers_used(ir.name, step.text) | ({"clamp": True} if any(st["map"] for st in states) else {}),
    }
    templates = {f"{ir.name}.h": "c/step.h.j2", f"{ir.name}.c": "c/step.c.j2", f"{ir.name}_batch.c": "c/batch.c.j2"}
    files = {path: render(t, context | {"template": template_path(t)}) for path, t in templates.items()}
    files[f"{ir.name}_misra.txt"] = deviation_record(ir.name, sorted(templates), STEP_RULES)
    return files
