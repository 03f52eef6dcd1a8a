"""The Python backend: `<name>.py` with `step` on Python floats and `step_batch` on numpy arrays."""

from __future__ import annotations

from collections.abc import Mapping

from arcgen.backends.python.printer import ScalarPrinter, VectorPrinter
from arcgen.ir import NONFINITE_INPUT, NUMERIC_FAULT, PROJECT, StepIR
from arcgen.render import render, template_path


class PythonBackend:
    """`render(ir, {})`: one module, `math` and numpy only."""

    name = "python"
    options: dict[str, tuple[str, ...]] = {}

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        return {path: text.encode() for path, text in render_python(ir).items()}


def python_tuple(items: list[str]) -> str:
    """A Python tuple display of already printed items: (a, b), (a,) or ()."""
    return f"({items[0]},)" if len(items) == 1 else f"({', '.join(items)})"


def render_python(ir: StepIR) -> dict[str, str]:
    """The files of the Python backend: `<name>.py`."""
    if ir.state is None or ir.fallback is None or ir.fallback.state != PROJECT:
        raise ValueError("the Python step needs a state and the fallback policy 'project'")
    scalar, vector = ScalarPrinter(), VectorPrinter()
    context = {
        "ir": ir,
        "values": [o.name for o in ir.values],
        "next": f"{ir.state.name}_next",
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
