"""The Python backend: `<name>.py` with `step` on Python floats and `step_batch` on numpy arrays.

Option `precision` (`double` | `float`, `arcgen build --precision`): the real type the module
computes in. A float build's module computes in float (numpy.float32 scalars and arrays) with the
literals, clamp bounds and constant comparisons of the C backend's float build, so that the two
backends of one build agree: an input no float holds (1e39) is a non-finite input, a value that
overflows the float range on the way (x2 = 1e19) is a numeric fault, and the status bits are those
of the C step (up to the last bits of rounding, the C step ordering its sums differently).
"""

from __future__ import annotations

from collections.abc import Mapping

from arcgen.codegen.backends.printing import fallback_rows
from arcgen.codegen.backends.python.printer import ScalarPrinter, VectorPrinter, float32_of, python_literal
from arcgen.codegen.ir import NONFINITE_INPUT, NUMERIC_FAULT, PROJECT, State, StepIR
from arcgen.codegen.render import render, template_path


PRECISIONS = ("double", "float")


class PythonBackend:
    """`render(ir, {"precision": ...})`: one module, `math` and numpy only."""

    name = "python"
    options: dict[str, tuple[str, ...]] = {"precision": PRECISIONS}

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        precision = options.get("precision", PRECISIONS[0])
        return {path: text.encode() for path, text in render_python(ir, precision).items()}


def python_tuple(items: list[str]) -> str:
    """A Python tuple display of already printed items: (a, b), (a,) or ()."""
    return f"({items[0]},)" if len(items) == 1 else f"({', '.join(items)})"


def state_constants(state: State, precision: str) -> dict[str, str]:
    """A state's init, min and max as the step uses them, as Python tuples: in float the bounds
    rounded inward and the init the nearest float kept inside them (as the C float build's), in
    double the model's."""
    if precision == "double":
        return {"init": python_tuple(list(map(str, state.init))), "min": python_tuple(list(map(str, state.min))),
                "max": python_tuple(list(map(str, state.max)))}
    lo = [float32_of(v, 1) for v in state.min]
    hi = [float32_of(v, -1) for v in state.max]
    init = [min(max(float32_of(v), a), b) for v, a, b in zip(state.init, lo, hi)]
    return {key: python_tuple([python_literal(v, precision) for v in values])
            for key, values in (("init", init), ("min", lo), ("max", hi))}


def state_names(ir: StepIR, precision: str) -> list[dict]:
    """What the module names after each state: its constants `<BASE>0`, `<BASE>_MIN`, `<BASE>_MAX`,
    its next value `<name>_next`, the function and value of its state after a fault (`_safe_state`
    and `safe` for a step of one state, as before several existed; `_safe_<base>`, `safe_<base>`),
    and the name the array is held under once its entries are unpacked (`held_<name>` where an
    entry or a quantity takes the array's name, as xv_hat's one entry xv_hat)."""
    single = len(ir.states) == 1
    taken = {e for g in ir.inputs for e in g.entries} | {n for n, _ in ir.assignments}
    return [{"state": s, "name": s.name, "held": f"held_{s.name}" if s.name in taken else s.name, "base": s.base, "init": f"{s.base.upper()}0",
             "min": f"{s.base.upper()}_MIN", "max": f"{s.base.upper()}_MAX", "next": f"{s.name}_next",
             "next_tuple": python_tuple([f"out_{n}" for n in s.next_outputs]),
             "safe": "_safe_state" if single else f"_safe_{s.base}", "safe_value": "safe" if single else f"safe_{s.base}",
             "constants": state_constants(s, precision),
             "map": fallback_rows(ir, s.name, lambda m: python_literal(m, precision), "p[{}]".format),
             "vector_map": fallback_rows(ir, s.name, lambda m: python_literal(m, precision), "p[:, {}]".format)}
            for s in ir.states]


def render_python(ir: StepIR, precision: str = "double") -> dict[str, str]:
    """The files of the Python backend: `<name>.py`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    if not ir.states or ir.fallback is None or ir.fallback.state != PROJECT:
        raise ValueError("the Python step needs a state and the fallback policy 'project'")
    scalar, vector = ScalarPrinter(precision), VectorPrinter(precision)
    context = {
        "ir": ir,
        "precision": precision,
        "states": state_names(ir, precision),
        "values": [o.name for o in ir.values],
        "checked": [o.name for o in ir.outputs if o.checked],
        "fallback": python_tuple([repr(float(v)) for _, v in ir.fallback.outputs]),
        "nonfinite": ir.bit(NONFINITE_INPUT),
        "numeric_fault": ir.bit(NUMERIC_FAULT),
        "arguments": ", ".join(g.name for g in ir.inputs),
        "starred": ", ".join(f"*{g.name}" for g in ir.inputs),
        "shapes": ", ".join(f"{g.name} (N, {g.size})" for g in ir.inputs),
        "scalar": [(name, scalar.doprint(expr)) for name, expr in ir.assignments],
        "scalar_outputs": [(o.name, scalar.doprint(o.expr)) for o in ir.outputs],
        "scalar_flags": [(f, scalar.doprint(f.expr)) for f in ir.flags],
        "vector": [(name, vector.doprint(expr)) for name, expr in ir.assignments],
        "vector_outputs": [(o.name, vector.doprint(o.expr)) for o in ir.outputs],
        "vector_flags": [(f, vector.doprint(f.expr)) for f in ir.flags],
        "template": template_path("python/step.py.j2"),
    }
    return {f"{ir.name}.py": render("python/step.py.j2", context)}
