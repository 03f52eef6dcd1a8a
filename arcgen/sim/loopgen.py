"""The compiled loop's code, derived: the plant's derivative lowered through `arcgen.codegen.ir.lower`
and printed as C, and the loop's C sources rendered (templates/loop/). sympy and the printer are
needed here only: `arcgen.sim.compiled` runs the loop from these (kept in the user's cache, so a
warm process imports neither), and derives through this module when an entry is missing.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
import threading
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import sympy as sp

from arcgen.codegen.backends.c.printer import CPrinter, c_literal, helpers_used, typed_assignments
from arcgen.codegen.ir import RATE, InputArray, OutputSpec, StepDescription, lower
from arcgen.codegen.render import render
from arcgen.hydraulics import plant_symbolic as symbolic_plant
from arcgen.hydraulics.cylinder import number
from arcgen.hydraulics.model import ModelSpec
from arcgen.hydraulics.plant import STATE_ROWS, PlantConfig
from arcgen.sim.compiled import (LANES, ControllerCode, PlantCode, parameters_of, reference_width,
                                 structure_key)


_trace_lock = threading.Lock()


class _SymbolicMath:
    """`math` for the plant's derivation with some fields symbolic: sqrt of a sympy expression is sympy's."""

    pi = math.pi

    @staticmethod
    def sqrt(value: Any) -> Any:
        return sp.sqrt(value) if isinstance(value, sp.Basic) else math.sqrt(value)

    def __getattr__(self, name: str) -> Any:
        return getattr(math, name)


def _number(value: Any) -> sp.Expr:
    """`arcgen.hydraulics.cylinder.number`, with a sympy expression of the parameters passed through."""
    if isinstance(value, sp.Basic) and not value.is_Number:
        return value
    return number(value)


@dataclass(frozen=True)
class PlantShape:
    """One plant structure: the state names, ṡ over the state, command and parameter symbols."""

    names: tuple[str, ...]
    rhs: tuple[sp.Expr, ...]
    parameters: tuple[sp.Symbol, ...]
    floor: float | None


_shapes: dict[tuple[str, tuple], PlantShape] = {}


def plant_shape(spec: ModelSpec, config: PlantConfig) -> PlantShape:
    """`arcgen.hydraulics.plant_symbolic.plant_model` of the config with its PARAMETERS as sympy symbols (cached
    per structure). The derivation takes them through its `number` and `math`, which are given
    symbol-aware versions for the call: the same equations, with those values left open."""
    key = (spec.name + repr(spec.plant), structure_key(config))
    names = parameters_of(config)
    symbols = tuple(sp.Symbol(f"rig_{n}", real=True) for n in names)
    with _trace_lock:
        if key in _shapes:
            return _shapes[key]
        # Not through replace(): its dataclass checks are for numbers.
        traced = object.__new__(PlantConfig)
        for f in dataclasses.fields(PlantConfig):
            object.__setattr__(traced, f.name, getattr(config, f.name))
        for n, symbol in zip(names, symbols):
            object.__setattr__(traced, n, symbol)
        saved = symbolic_plant.number, symbolic_plant.math
        symbolic_plant.number, symbolic_plant.math = _number, _SymbolicMath()
        try:
            model = symbolic_plant.plant_model(spec, traced)
        finally:
            symbolic_plant.number, symbolic_plant.math = saved
        shape = PlantShape(model.names, tuple(model.rhs), symbols, model.pressure_floor)
        _shapes[key] = shape
        return shape


class LoopPrinter(CPrinter):
    """The C printer of the controller; x**(1/4) as sqrt(sqrt(x)) (the orifice's laminar root, as the
    numpy plant computes it, and several times faster than pow)."""

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        if expr.exp == sp.Rational(1, 4):
            return f"sqrt(sqrt({self._print(expr.base)}))"
        if expr.base == sp.E:
            return self._print_exp(sp.exp(expr.exp, evaluate=False))
        return super()._print_Pow(expr, rational)

    def _print_exp(self, expr: sp.Expr) -> str:
        """exp as the loop's `<prefix>_exp` (loop.c.j2): 0 where exp is below the normal doubles."""
        return f"{self.name}_exp({self._print(expr.args[0])})"


def hoist(rhs: Sequence[sp.Expr], parameters: Sequence[sp.Symbol]) -> tuple[list[sp.Expr], list[tuple[sp.Symbol, sp.Expr]]]:
    """The terms of ṡ that depend on the parameters alone (and the factors or terms of a product or
    sum that do), each replaced by a symbol k<j>: computed once per run, not in every evaluation."""
    params = set(parameters)
    table: dict[sp.Expr, sp.Symbol] = {}

    def name(e: sp.Expr) -> sp.Expr:
        if e.is_Symbol or e.is_Number:
            return e
        if e not in table:
            table[e] = sp.Symbol(f"k{len(table)}", real=True)
        return table[e]

    def walk(e: sp.Basic) -> sp.Basic:
        if not e.args:
            return e
        if isinstance(e, sp.Expr) and e.free_symbols and e.free_symbols <= params:
            return name(e)
        if isinstance(e, (sp.Add, sp.Mul)):
            fixed = [a for a in e.args if a.free_symbols <= params]
            if any(a.free_symbols for a in fixed) and len(fixed) > 1:
                rest = [walk(a) for a in e.args if not a.free_symbols <= params]
                return e.func(name(e.func(*fixed)), *rest)
        return e.func(*(walk(a) for a in e.args))

    return [walk(e) for e in rhs], [(symbol, expr) for expr, symbol in table.items()]


@lru_cache(maxsize=32)
def lower_plant(prefix: str, shape: PlantShape) -> PlantCode:
    """The shape's derivative through `arcgen.codegen.ir.lower` and the controller's C printer."""
    state = sp.symbols(shape.names, real=True)
    command = sp.Symbol("xv_cmd", real=True)
    rhs, derived = hoist(shape.rhs, shape.parameters)
    per_run = (*shape.parameters, *(k for k, _ in derived))
    step = StepDescription(
        name=prefix, title="simulated cylinder in the compiled loop", source="", description=(),
        inputs=(InputArray("s", tuple(state), ("",) * len(state), "state"),
                InputArray("xv_cmd", (command,), ("V",), "command"),
                InputArray("p", per_run, ("",) * len(per_run), "plant parameters and constants")),
        state=None, definitions=(), finite_when_inputs_are=frozenset(),
        outputs=tuple(OutputSpec(f"d{n}", e, "", n, RATE) for n, e in zip(shape.names, rhs)),
        status=(), fallback=None, constants=())
    lowered = lower(step)
    printer = LoopPrinter(prefix, "double")
    constants: tuple = ()
    constant_outputs: tuple[str, ...] = ()
    if derived:
        constant_step = StepDescription(
            name=prefix, title="per-run constants", source="", description=(),
            inputs=(InputArray("p", shape.parameters, ("",) * len(shape.parameters), "plant parameters"),),
            state=None, definitions=(), finite_when_inputs_are=frozenset(),
            outputs=tuple(OutputSpec(k.name, e, "", k.name, RATE) for k, e in derived),
            status=(), fallback=None, constants=())
        lowered_constants = lower(constant_step)
        constants = tuple(typed_assignments(printer, lowered_constants.assignments, "double"))
        constant_outputs = tuple(printer.doprint(o.expr) for o in lowered_constants.outputs)
    assignments = tuple(typed_assignments(printer, lowered.assignments, "double"))
    derivatives = tuple(printer.doprint(o.expr) for o in lowered.outputs)
    used = {s.name for s in set().union(*(e.free_symbols for _, e in lowered.assignments),
                                        *(o.expr.free_symbols for o in lowered.outputs))}
    code = " ".join([a[2] for a in assignments + constants] + list(derivatives + constant_outputs))
    return PlantCode(
        names=shape.names,
        state_loads=tuple((n, i) for i, n in enumerate(shape.names) if n in used),
        param_loads=tuple((p.name, j) for j, p in enumerate(per_run) if p.name in used),
        n_param=len(shape.parameters),
        parameter_names=tuple(p.name for p in shape.parameters),
        n_constant=len(derived),
        constants=constants,
        constant_outputs=constant_outputs,
        command_used="xv_cmd" in used,
        assignments=assignments,
        derivatives=derivatives,
        uses=helpers_used(prefix, code),
        ops=lowered.ops_after_cse,
        floor=shape.floor,
    )


def loop_sources(prefix: str, plant: PlantCode, controllers: Sequence[ControllerCode], substeps: int,
                 source: str) -> dict[str, str]:
    """The C files of one loop library: the loop and the ziggurat's tables (the controllers' steps are
    libraries of their own, `controller_library`, passed to the loop's run by their addresses)."""
    rows = {n: i for i, n in enumerate(plant.names)}
    context = {
        "prefix": prefix, "source": source, "controllers": controllers, "n_state": len(plant.names),
        "n_param": plant.n_param, "n_constant": plant.n_constant, "parameter_names": plant.parameter_names,
        "constants": [{"ctype": t, "name": n, "code": c} for t, n, c in plant.constants],
        "constant_outputs": plant.constant_outputs, "substeps": substeps, "state_loads": plant.state_loads,
        "param_loads": plant.param_loads, "command_used": plant.command_used,
        "assignments": [{"ctype": t, "name": n, "code": c} for t, n, c in plant.assignments],
        "derivatives": plant.derivatives, "uses": plant.uses, "ops": plant.ops,
        "rows": rows, "numpy_rows": [(i, STATE_ROWS[n]) for i, n in enumerate(plant.names)],
        "n_ref": reference_width(controllers), "lanes": LANES,
        "floor_rows": [rows["P1"], rows["P2"]] if plant.floor is not None else [],
        "floor": c_literal(plant.floor, "double") if plant.floor is not None else "",
    }
    return {f"{prefix}.c": render("loop/loop.c.j2", context), "ziggurat.h": render("loop/ziggurat.h.j2", {})}
