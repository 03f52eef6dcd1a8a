"""The contract between the math and the code: a step description in, a lowered `StepIR` out.

The symbolic side describes one evaluation of a step function as a `StepDescription`: named
input arrays (entry names, units), the states it carries (each an input array with its initial
value, bounds and the outputs that are its next value), named quantities in definition order, outputs tagged by role, every status bit
with its meaning, the fallback after a fault as data, and named constants. `lower()` takes only
that: it orders the quantities, runs one CSE over all outputs and conditions at once, schedules
each temporary right before its first use, reuses computed reciprocals, refuses constants that
folded to Inf/NaN, and marks the outputs that are finite by construction. Every backend is a pure
function of the resulting `StepIR`; nothing here knows of any model or language.

JSON round-trips exactly (expressions as prefix trees; floats by their shortest repr), one
assignment per line.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import sympy as sp

from arcgen.codegen.signature import InputGroup

TEMP_PREFIX = "_tmp"

# Output roles.
COMMAND = "command"  # what the step drives: replaced by its fallback value after a fault
DIAGNOSTIC = "diagnostic"  # what the step reports besides: replaced by its fallback value after a fault
NEXT_STATE = "next_state"  # the state's value for the next sample
RATE = "rate"  # the time derivative of the state, of a continuous-time model
INITIAL_STATE = "initial_state"  # an entry of a state to start from
ROLES = (COMMAND, DIAGNOSTIC, NEXT_STATE, RATE, INITIAL_STATE)

# Kinds of status bits.
NONFINITE_INPUT = "nonfinite_input"  # raised by the step when an input is NaN/Inf; the law is skipped
NUMERIC_FAULT = "numeric_fault"  # raised by the step when a checked output is NaN/Inf
INPUT_CONDITION = "input_condition"  # a condition on the inputs, evaluated before the law
RESULT_CONDITION = "result_condition"  # a condition on the law's quantities
STATUS_KINDS = (NONFINITE_INPUT, NUMERIC_FAULT, INPUT_CONDITION, RESULT_CONDITION)

# State after a fault: each entry projected into [min, max], `init` where it is not finite.
PROJECT = "project"


class LoweringError(ValueError):
    """A description that cannot be lowered to code that is finite; one line for the user."""


# -- the description the symbolic side hands over -------------------------------------------------

@dataclass(frozen=True)
class InputArray:
    """An input array of the step: its name, one symbol per entry, their units."""

    name: str
    symbols: tuple[sp.Symbol, ...]
    units: tuple[str, ...]
    doc: str

    @property
    def size(self) -> int:
        return len(self.symbols)


@dataclass(frozen=True)
class State:
    """A state the step carries from sample to sample: the input array `name`; a step may carry
    several (one input array each), each with its own initial value, bounds and next outputs."""

    name: str
    entries: tuple[str, ...]
    init: tuple[float, ...]
    min: tuple[float, ...]
    max: tuple[float, ...]
    next_outputs: tuple[str, ...]  # the outputs (role next_state) that are the next sample's state

    @property
    def base(self) -> str:
        """The name its generated constants and result fields are built from: `name` without a
        trailing `_hat` (theta_hat: THETA0, N_THETA, theta_next; xv_hat: XV0, N_XV, xv_next)."""
        return self.name.removesuffix("_hat")


@dataclass(frozen=True)
class OutputSpec:
    """An output of the step: name, expression, unit, meaning and role (one of ROLES)."""

    name: str
    expr: sp.Basic
    unit: str
    doc: str
    role: str


@dataclass(frozen=True)
class StatusBit:
    """A status bit: its value, name, meaning, kind (one of STATUS_KINDS) and, for a condition,
    the expression that raises it."""

    bit: int
    name: str
    doc: str
    kind: str
    condition: sp.Basic | None = None

    @property
    def from_inputs(self) -> bool:
        """It depends on the inputs only, so it still holds when a numeric fault replaces the outputs."""
        return self.kind == INPUT_CONDITION


@dataclass(frozen=True)
class Fallback:
    """What the step returns instead of the law's results after a fault, as data.

    `outputs`: the value of each command and diagnostic output; `state`: how each state entering
    the step becomes the state leaving it (PROJECT: each projected into its own bounds, its own
    `init` where an entry is not finite). `maps`: for a state named there, the projected state is
    then multiplied by the matrix given (one row per entry) and each entry projected again: the
    state's response over one sample to the fallback's command (a spool estimate following the
    valve to the 0 V the step sends), each entry the sum of its row's products in order.
    A numeric fault keeps the status bits of the input conditions.
    """

    outputs: tuple[tuple[str, float], ...]
    state: str = PROJECT
    maps: tuple[tuple[str, tuple[tuple[float, ...], ...]], ...] = ()

    def map_of(self, state: str) -> tuple[tuple[float, ...], ...] | None:
        """The matrix applied to `state` after its projection, or None."""
        return dict(self.maps).get(state)


@dataclass(frozen=True)
class Constant:
    """A named constant of the step, for the generated files and their loaders (e.g. Ts)."""

    name: str
    value: float
    unit: str
    doc: str


@dataclass(frozen=True)
class StepDescription:
    """One step function, described neutrally: what `lower()` needs and nothing more."""

    name: str  # the prefix of every generated symbol
    title: str  # what the step is, in a few words, for the generated files' first lines
    source: str  # where it came from, for the generated files' headers
    description: tuple[tuple[str, str], ...]  # (key, text) rows for the headers
    inputs: tuple[InputArray, ...]
    definitions: tuple[tuple[sp.Symbol, sp.Expr], ...]  # named quantities, in definition order
    finite_when_inputs_are: frozenset[sp.Symbol]  # quantities finite whenever the inputs are
    outputs: tuple[OutputSpec, ...]
    status: tuple[StatusBit, ...]
    fallback: Fallback | None
    constants: tuple[Constant, ...]
    states: tuple[State, ...] = ()  # the input arrays the step carries, in input order
    state: State | None = None  # a step of one state may give it here instead of in `states`

    def __post_init__(self) -> None:
        if self.state is not None:
            if self.states not in ((), (self.state,)):
                raise ValueError("give the states either as `states` or one as `state`, not both")
            object.__setattr__(self, "states", (self.state,))


# -- the lowered form every backend renders --------------------------------------------------------

@dataclass(frozen=True)
class Output:
    name: str
    expr: sp.Basic
    unit: str
    doc: str
    checked: bool  # the step tests it for NaN/Inf; False where it is finite by construction
    role: str


@dataclass(frozen=True)
class StatusFlag:
    """A status bit raised by a condition; `expr` is the condition after CSE."""

    bit: int
    name: str
    doc: str
    expr: sp.Basic
    from_inputs: bool


@dataclass(frozen=True)
class StepIR:
    name: str
    title: str
    source: str
    description: tuple[tuple[str, str], ...]  # the model's values, for the generated files' headers
    inputs: tuple[InputGroup, ...]
    states: tuple[State, ...]  # the input arrays the step carries, in input order
    constants: tuple[Constant, ...]
    assignments: tuple[tuple[str, sp.Basic], ...]
    outputs: tuple[Output, ...]
    status: tuple[StatusBit, ...]  # every bit, conditions without their expressions (see `flags`)
    flags: tuple[StatusFlag, ...]  # the condition bits, with their expressions
    fallback: Fallback | None
    ops_before_cse: int
    ops_after_cse: int

    @property
    def state(self) -> State | None:
        """The state of a step that carries one (None without); a step with several has `states`."""
        if len(self.states) > 1:
            raise ValueError(f"{self.name} carries {len(self.states)} states; use `states`")
        return self.states[0] if self.states else None

    def state_of(self, group: str) -> State | None:
        """The state carried in the input array `group`, None where it is a plain input."""
        return next((s for s in self.states if s.name == group), None)

    @property
    def arguments(self) -> tuple[InputGroup, ...]:
        """The input arrays that are not states, in input order (the C step's array parameters)."""
        return tuple(g for g in self.inputs if self.state_of(g.name) is None)

    @property
    def next_outputs(self) -> tuple[str, ...]:
        """Every state's next outputs, the states in order."""
        return tuple(n for s in self.states for n in s.next_outputs)

    def bit(self, kind: str) -> StatusBit:
        """The status bit of a kind raised by the step itself (NONFINITE_INPUT, NUMERIC_FAULT)."""
        (found,) = (b for b in self.status if b.kind == kind)
        return found

    @property
    def input_flag_mask(self) -> int:
        """Flags that still hold when the outputs are replaced after a numeric fault."""
        return sum(f.bit for f in self.flags if f.from_inputs)

    def role(self, role: str) -> tuple[Output, ...]:
        """The outputs of one role, in order."""
        return tuple(o for o in self.outputs if o.role == role)

    @property
    def command(self) -> Output:
        (found,) = self.role(COMMAND)
        return found

    @property
    def values(self) -> tuple[Output, ...]:
        """The outputs a caller receives besides the next state: the command, then the diagnostics."""
        return tuple(o for o in self.outputs if o.role in (COMMAND, DIAGNOSTIC))

    def input(self, name: str) -> InputGroup:
        (found,) = (g for g in self.inputs if g.name == name)
        return found

    def constant(self, name: str) -> float:
        return {c.name: c.value for c in self.constants}[name]

    def to_json(self) -> str:
        return _dump(_ir_to_data(self))

    @staticmethod
    def from_json(text: str) -> StepIR:
        return _ir_from_data(json.loads(text))

    def digest(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()


def lower(step: StepDescription) -> StepIR:
    """Order the named quantities, run one CSE over all of them, the outputs and flags at once.

    The named quantities stay assignments of their own (so the generated code reads `z2 = ...`,
    `alpha2 = ...`); CSE adds temporaries for what they share. Quantities no output needs are
    dropped. Input conditions are evaluated before the law, outside the CSE.
    """
    _check_description(step)
    conditions = [b for b in step.status if b.condition is not None]
    input_flags = [b for b in conditions if b.kind == INPUT_CONDITION]
    result_flags = [b for b in conditions if b.kind == RESULT_CONDITION]
    output_exprs = [o.expr for o in step.outputs]
    targets = [*output_exprs, *(b.condition for b in result_flags)]
    definitions = dict(step.definitions)
    needed = _needed(definitions, targets)
    named = [(s, e) for s, e in step.definitions if s in needed]
    ops_before = _inlined_op_count(named, output_exprs)

    temps = sp.numbered_symbols(TEMP_PREFIX, real=True)
    replacements, reduced = sp.cse([e for _, e in named] + targets, symbols=temps, order="canonical")
    reduced_named = [(s, e) for (s, _), e in zip(named, reduced)]
    reduced_outputs = reduced[len(named): len(named) + len(output_exprs)]
    reduced_flags = reduced[len(named) + len(output_exprs):]
    assignments = _reuse_reciprocals(_schedule(replacements, reduced_named, reduced_outputs + reduced_flags))
    _check_finite_constants(step.source, [*assignments, *zip((o.name for o in step.outputs), reduced_outputs)])
    ops_after = sum(sp.count_ops(e) for _, e in assignments) + sum(sp.count_ops(e) for e in reduced_outputs)

    inputs = {s for g in step.inputs for s in g.symbols}
    finite = _finite_by_construction(reduced_outputs, inputs | set(step.finite_when_inputs_are))
    outputs = tuple(Output(name=o.name, expr=expr, unit=o.unit, doc=o.doc, checked=expr not in finite, role=o.role)
                    for o, expr in zip(step.outputs, reduced_outputs))
    return StepIR(
        name=step.name,
        title=step.title,
        source=step.source,
        description=step.description,
        inputs=tuple(InputGroup(g.name, tuple(map(str, g.symbols)), g.units, g.doc) for g in step.inputs),
        states=step.states,
        constants=step.constants,
        assignments=assignments,
        outputs=outputs,
        status=tuple(StatusBit(b.bit, b.name, b.doc, b.kind) for b in sorted(step.status, key=lambda b: b.bit)),
        flags=(*(StatusFlag(b.bit, b.name, b.doc, b.condition, True) for b in input_flags),
               *(StatusFlag(b.bit, b.name, b.doc, e, False) for b, e in zip(result_flags, reduced_flags))),
        fallback=step.fallback,
        ops_before_cse=int(ops_before),
        ops_after_cse=int(ops_after),
    )


def _check_description(step: StepDescription) -> None:
    """The description's own consistency: roles, kinds, distinct bits, the state's outputs."""
    for o in step.outputs:
        if o.role not in ROLES:
            raise ValueError(f"output {o.name}: unknown role {o.role!r}")
    bits = [b.bit for b in step.status]
    if len(set(bits)) != len(bits) or any(b <= 0 or b & (b - 1) for b in bits):
        raise ValueError(f"status bits must be distinct powers of two, got {bits}")
    for b in step.status:
        if b.kind not in STATUS_KINDS or (b.condition is None) != (b.kind in (NONFINITE_INPUT, NUMERIC_FAULT)):
            raise ValueError(f"status bit {b.name}: kind {b.kind!r} and condition disagree")
    sizes = {g.name: g.size for g in step.inputs}
    for state in step.states:
        n = sizes.get(state.name)
        if n is None or not n or any(len(v) != n for v in (state.entries, state.init, state.min, state.max,
                                                            state.next_outputs)):
            raise ValueError(f"state {state.name}: not an input array whose entries, init, min, max and "
                             "next_outputs have its size")
    order = [g.name for g in step.inputs if any(s.name == g.name for s in step.states)]
    if [s.name for s in step.states] != order or len({s.base for s in step.states}) != len(step.states):
        raise ValueError("the states must be distinct input arrays (distinct without _hat), in input order")
    values = tuple(o.name for o in step.outputs if o.role in (COMMAND, DIAGNOSTIC))
    roles = [o.role for o in step.outputs if o.role in (COMMAND, DIAGNOSTIC)]
    if roles and (roles[0] != COMMAND or roles.count(COMMAND) != 1):
        raise ValueError("a step's value outputs are one command, then its diagnostics")
    if step.fallback is not None and tuple(n for n, _ in step.fallback.outputs) != values:
        raise ValueError("the fallback must give every command and diagnostic output a value, in order")
    if step.fallback is not None:
        sizes_of = {st.name: len(st.entries) for st in step.states}
        for name, matrix in step.fallback.maps:
            n = sizes_of.get(name)
            if n is None or len(matrix) != n or any(len(row) != n for row in matrix) or not all(
                    math.isfinite(v) for row in matrix for v in row):
                raise ValueError(f"fallback map of {name}: not a finite square matrix of a state's size")
    next_outputs = tuple(o.name for o in step.outputs if o.role == NEXT_STATE)
    if next_outputs != tuple(n for s in step.states for n in s.next_outputs):
        raise ValueError("the states' next_outputs must be the next_state outputs, in order")


def _check_finite_constants(source: str, named: list[tuple[str, sp.Basic]]) -> None:
    """Extreme model values can fold into an infinite or undefined constant; refuse such a build."""
    for name, expr in named:
        if expr.has(sp.oo, -sp.oo, sp.zoo, sp.nan) or any(
                not math.isfinite(float(n)) for n in expr.atoms(sp.Float)):
            raise LoweringError(f"{source}: the model's values make a constant of {name} infinite or "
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


class _OneLine:
    """A JSON value `_dump` writes on one line."""

    def __init__(self, value: Any) -> None:
        self.value = value


def _dump(data: Any) -> str:
    """JSON with sorted keys, indented, every `_OneLine` value (an assignment, an expression) on one line."""
    lines: list[str] = []
    parts: dict[str, str] = {}

    def mark(value: Any) -> Any:
        if isinstance(value, _OneLine):
            key = f"\x00{len(parts)}\x00"
            parts[json.dumps(key)] = json.dumps(value.value, separators=(", ", ": "), sort_keys=True)
            return key
        if isinstance(value, dict):
            return {k: mark(v) for k, v in value.items()}
        if isinstance(value, list):
            return [mark(v) for v in value]
        return value

    for line in json.dumps(mark(data), indent=1, sort_keys=True).splitlines():
        stripped = line.strip().rstrip(",")
        key, sep, rest = stripped.partition(": ")
        token = rest if sep and rest in parts else stripped
        lines.append(line.replace(token, parts[token]) if token in parts else line)
    return "\n".join(lines) + "\n"


def _state_to_data(state: State) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in vars(state).items()}


def _states_to_data(states: tuple[State, ...]) -> dict:
    """A step of one state (or none) keeps the form from before several existed, `"state"`: its
    builds stay byte for byte what they were; a step of several writes `"states"`."""
    if len(states) <= 1:
        return {"state": _state_to_data(states[0]) if states else None}
    return {"states": [_state_to_data(s) for s in states]}


def _states_from_data(data: dict) -> tuple[State, ...]:
    listed = data["states"] if "states" in data else [] if data["state"] is None else [data["state"]]
    return tuple(State(**{k: tuple(v) if isinstance(v, list) else v for k, v in s.items()}) for s in listed)


def _ir_to_data(ir: StepIR) -> dict:
    return {
        "name": ir.name, "title": ir.title, "source": ir.source, "description": [_OneLine(list(d)) for d in ir.description],
        "inputs": [{"name": g.name, "doc": g.doc, "entries": _OneLine(list(g.entries)), "units": _OneLine(list(g.units))}
                   for g in ir.inputs],
        **_states_to_data(ir.states),
        "constants": [_OneLine(vars(c)) for c in ir.constants],
        "assignments": [_OneLine([n, expr_to_tree(e)]) for n, e in ir.assignments],
        "outputs": [{"name": o.name, "unit": o.unit, "doc": o.doc, "checked": o.checked, "role": o.role,
                     "expr": _OneLine(expr_to_tree(o.expr))} for o in ir.outputs],
        "status": [_OneLine({"bit": b.bit, "name": b.name, "doc": b.doc, "kind": b.kind}) for b in ir.status],
        "flags": [{"bit": f.bit, "name": f.name, "doc": f.doc, "from_inputs": f.from_inputs,
                   "expr": _OneLine(expr_to_tree(f.expr))} for f in ir.flags],
        "fallback": None if ir.fallback is None else {
            "outputs": [_OneLine(list(o)) for o in ir.fallback.outputs], "state": ir.fallback.state,
            # only when there are maps: a step without them is byte for byte the IR from before they existed
            **({"maps": [_OneLine([n, [list(r) for r in m]]) for n, m in ir.fallback.maps]} if ir.fallback.maps else {})},
        "ops_before_cse": ir.ops_before_cse, "ops_after_cse": ir.ops_after_cse,
    }


def _ir_from_data(data: dict) -> StepIR:
    fallback = data["fallback"]
    return StepIR(
        name=data["name"], title=data["title"], source=data["source"], description=tuple(tuple(d) for d in data["description"]),
        inputs=tuple(InputGroup(g["name"], tuple(g["entries"]), tuple(g["units"]), g["doc"]) for g in data["inputs"]),
        states=_states_from_data(data),
        constants=tuple(Constant(c["name"], float(c["value"]), c["unit"], c["doc"]) for c in data["constants"]),
        assignments=tuple((n, tree_to_expr(t)) for n, t in data["assignments"]),
        outputs=tuple(Output(o["name"], tree_to_expr(o["expr"]), o["unit"], o["doc"], o["checked"], o["role"])
                      for o in data["outputs"]),
        status=tuple(StatusBit(b["bit"], b["name"], b["doc"], b["kind"]) for b in data["status"]),
        flags=tuple(StatusFlag(f["bit"], f["name"], f["doc"], tree_to_expr(f["expr"]), f["from_inputs"])
                    for f in data["flags"]),
        fallback=None if fallback is None else Fallback(
            tuple((n, float(v)) for n, v in fallback["outputs"]), fallback["state"],
            tuple((n, tuple(tuple(float(v) for v in row) for row in m)) for n, m in fallback.get("maps", ()))),
        ops_before_cse=data["ops_before_cse"], ops_after_cse=data["ops_after_cse"],
    )
