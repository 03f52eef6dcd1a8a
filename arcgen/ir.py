"""The intermediate form every backend renders: a small, frozen, serialisable step description.

A `StepIR` holds the step's inputs, its state vector (θ̂ with initial value and bounds), the
folded constants a template needs, one ordered list of CSE'd assignments over all outputs at once,
the outputs, the status flags and the op counts. It knows nothing of hydraulics or of any language:
`lower(law, spec)` makes one from the symbolic law, and every backend is a pure function of it.
JSON round-trips exactly (expressions as prefix trees; floats by their shortest repr).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import sympy as sp

from arcgen.model import ModelError, ModelSpec
from arcgen.symbolic.arc import OUTPUT_NAMES, ArcLaw

TEMP_PREFIX = "_tmp"
NONFINITE_INPUT = 1
NUMERIC_FAULT = 16


@dataclass(frozen=True)
class InputGroup:
    """An input array of the step: its name, entry names and units."""

    name: str
    entries: tuple[str, ...]
    units: tuple[str, ...]
    doc: str


@dataclass(frozen=True)
class State:
    """The state vector the step carries from sample to sample."""

    name: str
    entries: tuple[str, ...]
    init: tuple[float, ...]
    min: tuple[float, ...]
    max: tuple[float, ...]
    next_outputs: tuple[str, ...]  # the outputs that are the next sample's state


@dataclass(frozen=True)
class Output:
    name: str
    expr: sp.Basic
    unit: str
    doc: str
    checked: bool  # the step tests it for NaN/Inf; False where it is finite by construction


@dataclass(frozen=True)
class StatusFlag:
    bit: int
    name: str
    doc: str
    expr: sp.Basic
    from_inputs: bool


@dataclass(frozen=True)
class StepIR:
    name: str
    source: str
    description: tuple[tuple[str, str], ...]  # the model's values, for the generated files' headers
    inputs: tuple[InputGroup, ...]
    state: State
    constants: tuple[tuple[str, float], ...]
    assignments: tuple[tuple[str, sp.Basic], ...]
    outputs: tuple[Output, ...]
    flags: tuple[StatusFlag, ...]
    ops_before_cse: int
    ops_after_cse: int

    @property
    def fault_flags(self) -> tuple[tuple[str, int, str], ...]:
        """The flags the step itself raises around the law (ARC_SPEC §3)."""
        return (
            ("NONFINITE_INPUT", NONFINITE_INPUT, "an input was NaN or infinite; xv = 0, state kept"),
            ("NUMERIC_FAULT", NUMERIC_FAULT, "the law gave a non-finite value; xv = 0, state kept"),
        )

    @property
    def input_flag_mask(self) -> int:
        """Flags that still hold when the outputs are replaced after a numeric fault."""
        return sum(f.bit for f in self.flags if f.from_inputs)

    def constant(self, name: str) -> float:
        return dict(self.constants)[name]

    def to_json(self) -> str:
        return json.dumps(_ir_to_data(self), indent=1, sort_keys=True) + "\n"

    @staticmethod
    def from_json(text: str) -> StepIR:
        return _ir_from_data(json.loads(text))

    def digest(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()


OUTPUT_DOCS = {
    "xv": ("V", "valve command, saturated to +-xv_max"),
    "xv_raw": ("V", "valve command before saturation"),
    "e1": ("m", "tracking error x1 - x1d"),
    "z2": ("m/s", "step-1 error z2 = x2 - x2eq"),
    "z3": ("1", "step-2 error z3 = x3 - Ac*x4 - alpha2 (scaled pressure)"),
    "alpha2": ("1", "virtual control alpha2 for the scaled load pressure"),
    "alpha3": ("1", "virtual control alpha3 for the load flow"),
}


def lower(law: ArcLaw, spec: ModelSpec) -> StepIR:
    """Order the law's named quantities, run one CSE over all of them, the outputs and flags at once.

    The named quantities of the derivation stay assignments of their own (so the generated code
    reads `z2 = ...`, `alpha2 = ...`); CSE adds temporaries for what they share. Quantities no
    output needs are dropped.
    """
    input_flags = [f for f in law.flags if f.from_inputs]  # evaluated before the law, outside the CSE
    result_flags = [f for f in law.flags if not f.from_inputs]
    targets = [*law.outputs.values(), *(f.condition for f in result_flags)]
    definitions = {**law.guards, **law.derivation.definitions}
    needed = _needed(definitions, targets)
    named = [(s, e) for s, e in definitions.items() if s in needed]
    ops_before = _inlined_op_count(named, law.outputs.values())

    temps = sp.numbered_symbols(TEMP_PREFIX, real=True)
    replacements, reduced = sp.cse([e for _, e in named] + targets, symbols=temps, order="canonical")
    reduced_named = [(s, e) for (s, _), e in zip(named, reduced)]
    reduced_outputs = reduced[len(named): len(named) + len(law.outputs)]
    reduced_flags = reduced[len(named) + len(law.outputs):]
    assignments = _reuse_reciprocals(_schedule(replacements, reduced_named, reduced_outputs + reduced_flags))
    _check_finite_constants(spec, [*assignments, *zip(law.outputs, reduced_outputs)])
    ops_after = sum(sp.count_ops(e) for _, e in assignments) + sum(sp.count_ops(e) for e in reduced_outputs)

    c = spec.controller
    out = []
    finite = _finite_by_construction(reduced_outputs, {*law.ref, *law.y, *law.theta_hat, *law.guards})
    for name, expr in zip(law.outputs, reduced_outputs):
        unit, doc = OUTPUT_DOCS.get(name, ("", f"estimate of theta{name[-1]} for the next sample"))
        out.append(Output(name=name, expr=expr, unit=unit, doc=doc, checked=expr not in finite))
    theta_units = ("m/s^2", "m/s^2", "1/s", "1/s", "1/s", "1/s")
    return StepIR(
        name=spec.name,
        source=spec.source,
        description=describe(spec),
        inputs=(
            InputGroup("ref", tuple(map(str, law.ref)), ("m", "m/s", "m/s^2", "m/s^3"),
                       "reference x1d and its first three time derivatives"),
            InputGroup("y", tuple(map(str, law.y)), ("m", "m/s", "Pa", "Pa"),
                       "measurement: position, velocity, chamber pressures P1 (head), P2 (rod)"),
            InputGroup("theta_hat", tuple(map(str, law.theta_hat)), theta_units,
                       "parameter estimate theta_hat of (6) for this sample"),
        ),
        state=State(
            name="theta_hat", entries=tuple(map(str, law.theta_hat)),
            init=tuple(t.init for t in c.theta), min=tuple(t.min for t in c.theta),
            max=tuple(t.max for t in c.theta),
            next_outputs=tuple(n for n in law.outputs if n not in OUTPUT_NAMES),
        ),
        constants=(("Ts", c.Ts), ("xv_max", c.xv_max), ("stroke_min", spec.plant.stroke[0]),
                   ("stroke_max", spec.plant.stroke[1])),
        assignments=assignments,
        outputs=tuple(out),
        flags=(*(StatusFlag(f.bit, f.name, f.doc, f.condition, True) for f in input_flags),
               *(StatusFlag(f.bit, f.name, f.doc, e, False) for f, e in zip(result_flags, reduced_flags))),
        ops_before_cse=int(ops_before),
        ops_after_cse=int(ops_after),
    )


def describe(spec: ModelSpec) -> tuple[tuple[str, str], ...]:
    """Every value of the model file, SI, as `section.key` = text."""
    rows: list[tuple[str, str]] = []
    for section in ("plant", "scaling", "controller"):
        for key, value in vars(getattr(spec, section)).items():
            if key == "theta":
                for i, t in enumerate(value):
                    rows.append((f"controller.theta{i + 1}", ", ".join(f"{k} {v!r}" for k, v in vars(t).items())))
            else:
                rows.append((f"{section}.{key}", repr(value)))
    return tuple(rows)


def _check_finite_constants(spec: ModelSpec, named: list[tuple[str, sp.Basic]]) -> None:
    """Extreme model values can fold into an infinite or undefined constant; refuse such a build."""
    for name, expr in named:
        if expr.has(sp.oo, -sp.oo, sp.zoo, sp.nan) or any(
                not math.isfinite(float(n)) for n in expr.atoms(sp.Float)):
            raise ModelError(f"{spec.source}: the model's values make a constant of {name} infinite or "
                             f"undefined; check for extreme values")


def _finite_by_construction(outputs: list[sp.Basic], inputs: set[sp.Symbol]) -> set[sp.Basic]:
    """Outputs that cannot be NaN or infinite once the inputs and the other outputs are finite:
    (clamped) inputs, and constant-bound clamps of another output (a clamp passes NaN on, never Inf)."""
    checked = {e for e in outputs if isinstance(e, sp.Symbol) and e not in inputs}
    safe = set(inputs) & set(outputs)
    for expr in outputs:
        inner = expr
        while isinstance(inner, (sp.Min, sp.Max)) and len(inner.args) == 2 and any(a.is_Number for a in inner.args):
            inner = next(a for a in inner.args if not a.is_Number)
        if inner is not expr and (inner in inputs or inner in checked):
            safe.add(expr)
    return safe


def _needed(definitions: dict[sp.Symbol, sp.Expr], targets: list[sp.Basic]) -> set[sp.Symbol]:
    """The named quantities the targets depend on, directly or through other quantities."""
    needed: set[sp.Symbol] = set()
    stack = [s for t in targets for s in t.free_symbols]
    while stack:
        symbol = stack.pop()
        if symbol in definitions and symbol not in needed:
            needed.add(symbol)
            stack.extend(definitions[symbol].free_symbols)
    return needed


def _inlined_op_count(named: list[tuple[sp.Symbol, sp.Expr]], outputs) -> int:
    """Operations of the outputs written out as trees, every quantity inlined where it is used."""
    weight: dict[sp.Symbol, int] = {}

    def tree_ops(expr: sp.Basic) -> int:
        return sp.count_ops(expr) + sum(expr.count(s) * weight[s] for s in expr.free_symbols if s in weight)

    for symbol, expr in named:
        weight[symbol] = tree_ops(expr)
    return sum(tree_ops(e) for e in outputs)


def _reuse_reciprocals(assignments: tuple[tuple[str, sp.Basic], ...]) -> tuple[tuple[str, sp.Basic], ...]:
    """Where `t = 1/v` is computed, write a later `v**-n` as `t**n`: a multiplication, not a division."""
    powers: dict[sp.Basic, sp.Basic] = {}
    out = []
    for name, expr in assignments:
        expr = expr.xreplace(powers) if powers else expr
        out.append((name, expr))
        if isinstance(expr, sp.Pow) and expr.exp == -1 and isinstance(expr.base, sp.Symbol):
            reciprocal = sp.Symbol(name, real=True)
            for n in range(2, 5):
                powers[sp.Pow(expr.base, -n)] = sp.Pow(reciprocal, n)
    return tuple(out)


def _schedule(replacements, named, targets) -> tuple[tuple[str, sp.Basic], ...]:
    """Interleave CSE temporaries with the named quantities: each right before its first use."""
    temps = dict(replacements)
    emitted: set[sp.Symbol] = set()
    order: list[tuple[str, sp.Basic]] = []

    def emit_temps(expr: sp.Basic) -> None:
        for symbol in sorted(expr.free_symbols, key=sp.default_sort_key):
            if symbol in temps and symbol not in emitted:
                emit_temps(temps[symbol])
                emitted.add(symbol)
                order.append((str(symbol), temps[symbol]))

    for symbol, expr in named:
        emit_temps(expr)
        emitted.add(symbol)
        order.append((str(symbol), expr))
    for expr in targets:
        emit_temps(expr)
    return tuple(order)


# -- expressions as JSON prefix trees ----------------------------------------------------------

_FUNCTIONS: dict[str, Any] = {
    "Add": sp.Add, "Mul": sp.Mul, "Pow": sp.Pow, "Min": sp.Min, "Max": sp.Max, "Abs": sp.Abs,
    "tanh": sp.tanh, "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt,
    "Or": sp.Or, "And": sp.And, "Not": sp.Not,
    "StrictLessThan": sp.StrictLessThan, "StrictGreaterThan": sp.StrictGreaterThan,
    "LessThan": sp.LessThan, "GreaterThan": sp.GreaterThan, "Equality": sp.Eq, "Unequality": sp.Ne,
}


def expr_to_tree(expr: sp.Basic) -> Any:
    """A sympy expression as nested lists: ["Add", a, b], ["sym", "x1"], ["float", "0.5"]."""
    if isinstance(expr, sp.Symbol):
        return ["sym", expr.name]
    if isinstance(expr, sp.Integer):
        return ["int", int(expr)]
    if isinstance(expr, sp.Rational):
        return ["rational", int(expr.p), int(expr.q)]
    if isinstance(expr, sp.Float):
        return ["float", repr(float(expr))]
    if expr is sp.true or expr is sp.false:
        return ["bool", bool(expr)]
    if isinstance(expr, sp.Piecewise):
        return ["Piecewise", *[[expr_to_tree(e), expr_to_tree(c)] for e, c in expr.args]]
    name = type(expr).__name__
    if name not in _FUNCTIONS:
        raise TypeError(f"no JSON form for {name}")
    return [name, *[expr_to_tree(a) for a in expr.args]]


def tree_to_expr(tree: Any) -> sp.Basic:
    """Inverse of `expr_to_tree`; builds only from the fixed table above (nothing is evaluated)."""
    head, *rest = tree
    if head == "sym":
        return sp.Symbol(rest[0], real=True)
    if head == "int":
        return sp.Integer(rest[0])
    if head == "rational":
        return sp.Rational(rest[0], rest[1])
    if head == "float":
        return sp.Float(float(rest[0]))
    if head == "bool":
        return sp.true if rest[0] else sp.false
    if head == "Piecewise":
        return sp.Piecewise(*[(tree_to_expr(e), tree_to_expr(c)) for e, c in rest], evaluate=False)
    args = [tree_to_expr(a) for a in rest]
    return _FUNCTIONS[head](*args, evaluate=False)


def _ir_to_data(ir: StepIR) -> dict:
    return {
        "name": ir.name, "source": ir.source, "description": [list(d) for d in ir.description],
        "inputs": [vars(g) | {"entries": list(g.entries), "units": list(g.units)} for g in ir.inputs],
        "state": {k: list(v) if isinstance(v, tuple) else v for k, v in vars(ir.state).items()},
        "constants": [[k, v] for k, v in ir.constants],
        "assignments": [[n, expr_to_tree(e)] for n, e in ir.assignments],
        "outputs": [{"name": o.name, "unit": o.unit, "doc": o.doc, "checked": o.checked, "expr": expr_to_tree(o.expr)}
                    for o in ir.outputs],
        "flags": [{"bit": f.bit, "name": f.name, "doc": f.doc, "from_inputs": f.from_inputs,
                   "expr": expr_to_tree(f.expr)} for f in ir.flags],
        "ops_before_cse": ir.ops_before_cse, "ops_after_cse": ir.ops_after_cse,
    }


def _ir_from_data(data: dict) -> StepIR:
    return StepIR(
        name=data["name"], source=data["source"], description=tuple(tuple(d) for d in data["description"]),
        inputs=tuple(InputGroup(g["name"], tuple(g["entries"]), tuple(g["units"]), g["doc"]) for g in data["inputs"]),
        state=State(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["state"].items()}),
        constants=tuple((k, float(v)) for k, v in data["constants"]),
        assignments=tuple((n, tree_to_expr(t)) for n, t in data["assignments"]),
        outputs=tuple(Output(o["name"], tree_to_expr(o["expr"]), o["unit"], o["doc"], o["checked"])
                      for o in data["outputs"]),
        flags=tuple(StatusFlag(f["bit"], f["name"], f["doc"], tree_to_expr(f["expr"]), f["from_inputs"])
                    for f in data["flags"]),
        ops_before_cse=data["ops_before_cse"], ops_after_cse=data["ops_after_cse"],
    )
