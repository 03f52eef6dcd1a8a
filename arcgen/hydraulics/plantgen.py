"""`arcgen plant`: the physical plant (1)-(3) of a model file as C99, for simulation in C.

The right-hand side ṡ = f(s, xv_cmd) of `arcgen.hydraulics.plant_symbolic` becomes a neutral step
description, goes through the same `arcgen.codegen.ir.lower` as the controller (CSE, scheduling,
reciprocal reuse, finite-constant checks) and is printed with the controller's C printer;
the template adds a classical RK4 step with the command held and the rest state. Output:
`<out>/<name>_plant/` with `<name>_plant.h`, `<name>_plant.c` and `manifest.json`, written
atomically like `arcgen build`. The command line is `arcgen plant` (arcgen.cli).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

from arcgen.codegen.backends.c.printer import CPrinter, c_literal, helpers_used, typed_assignments
from arcgen.codegen.backends.c.misra import PLANT_RULES, deviation_record
from arcgen.codegen.backends.fmu.backend import MAX_SUBSTEPS, FmuModel, Variable, build_fmu, fmi_unit, xml_number
from arcgen.codegen.files import BUILD_FORMAT, BUILD_MARKER, write_folder
from arcgen.codegen.ir import INITIAL_STATE, RATE, InputArray, LoweringError, OutputSpec, StepDescription, lower
from arcgen.hydraulics.model import ModelError, ModelSpec
from arcgen.codegen.render import render, template_path
from arcgen.hydraulics.plant import P_ATM, P_VAPOUR, STOP_DAMPING_RATIO, STOP_STIFFNESS, UNITS, PlantConfig
from arcgen.hydraulics.plant_symbolic import INPUT_NAME, STATES, PlantModel, plant_model

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class Assignment:
    """`const <ctype> <name> = <code>;` in the generated C."""

    ctype: str
    name: str
    code: str


@dataclass(frozen=True)
class LoweredPlant:
    """The plant as C code fragments: derivative assignments and outputs, rest state."""

    name: str  # C prefix, <model>_plant
    state_loads: tuple[tuple[str, int], ...]  # (symbol, index) read from s[] in the derivative
    command_used: bool
    assignments: tuple[Assignment, ...]
    derivatives: tuple[str, ...]  # code of ṡ[i]
    rest: tuple[str, ...]  # code of the rest state over x0
    floor: tuple[tuple[int, str], ...]  # (index, C literal): s[index] kept at or above it after a step
    uses: dict[str, bool]  # static helpers the code calls
    ops: int


def plant_steps(spec: ModelSpec, model: PlantModel) -> tuple[StepDescription, StepDescription]:
    """The plant as two neutral descriptions for `lower()`: ṡ = f(s, xv_cmd), and the rest state over x0."""
    prefix = f"{spec.name}_plant"
    rates = tuple(OutputSpec(f"d{n}", e, f"({u})/s", f"time derivative of {n}", RATE)
                  for n, u, e in zip(model.names, model.units, model.rhs))
    derivative = StepDescription(
        name=prefix, title="simulated single-rod cylinder", source=spec.source, description=(),
        inputs=(InputArray("s", model.state, model.units, "the plant's state"),
                InputArray(INPUT_NAME, (model.command,), ("V",), "the valve command")),
        state=None, definitions=(), finite_when_inputs_are=frozenset(), outputs=rates, status=(),
        fallback=None, constants=())
    rest = StepDescription(
        name=prefix, title="simulated single-rod cylinder", source=spec.source, description=(),
        inputs=(InputArray("x0", (model.x0,), ("m",), "position at rest"),),
        state=None, definitions=(), finite_when_inputs_are=frozenset(),
        outputs=tuple(OutputSpec(n, e, u, f"{n} at rest", INITIAL_STATE)
                      for n, u, e in zip(model.names, model.units, model.rest)),
        status=(), fallback=None, constants=())
    return derivative, rest


def lower_plant(model: PlantModel, spec: ModelSpec) -> LoweredPlant:
    """The plant's derivative and rest state through `lower()` (one CSE, scheduling, reciprocal
    reuse, finite-constant checks), printed with the controller's C printer."""
    derivative_step, rest_step = plant_steps(spec, model)
    try:
        derivative, rest = lower(derivative_step), lower(rest_step)
    except LoweringError as exc:
        raise ModelError(str(exc)) from None
    prefix = derivative.name
    printer = CPrinter(prefix, "double")
    assignments = [Assignment(*typed) for typed in typed_assignments(printer, derivative.assignments, "double")]
    derivatives = tuple(printer.doprint(o.expr) for o in derivative.outputs)
    used = set().union(*(e.free_symbols for _, e in derivative.assignments),
                       *(o.expr.free_symbols for o in derivative.outputs))
    used_names = {s.name for s in used}
    if rest.assignments:
        raise ValueError("the rest state must be a list of closed-form values")
    rest_code = tuple(printer.doprint(o.expr) for o in rest.outputs)
    code = " ".join([a.code for a in assignments] + list(derivatives) + list(rest_code))
    floor = () if model.pressure_floor is None else tuple(
        (model.names.index(p), c_literal(model.pressure_floor, "double")) for p in ("P1", "P2"))
    return LoweredPlant(
        name=prefix,
        state_loads=tuple((n, i) for i, n in enumerate(derivative.input("s").entries) if n in used_names),
        command_used=INPUT_NAME in used_names,
        assignments=tuple(assignments),
        derivatives=derivatives,
        rest=rest_code,
        floor=floor,
        uses=helpers_used(prefix, code),
        ops=derivative.ops_after_cse,
    )


def generate_plant(spec: ModelSpec, config: PlantConfig | None = None) -> dict[str, str]:
    """All files of a plant build, in memory: {file name: text}. `config`: the rig's true parameters
    (default: `arcgen.hydraulics.plant_symbolic.default_config`, the simulator's realistic rig)."""
    try:
        model = plant_model(spec, config)
    except ValueError as exc:
        raise ModelError(str(exc)) from None
    prefix = f"{spec.name}_plant"
    lowered = lower_plant(model, spec)
    context = {
        "spec": spec,
        "plant": lowered,
        "NAME": prefix.upper(),
        "states": list(zip(model.names, model.units, model.docs)),
        "command": INPUT_NAME,
        "config": model.config,
        "truth": [(k, repr(v), UNITS[k]) for k, v in dataclasses.asdict(model.config).items()],
        "supply": (repr(model.Ps), repr(model.Pr)),
        "stops": (repr(STOP_STIFFNESS), repr(2.0 * STOP_DAMPING_RATIO * math.sqrt(STOP_STIFFNESS * model.config.mass))),
        "air": (repr(P_ATM), repr(P_VAPOUR - P_ATM)),
        "constants": {
            "TS": c_literal(spec.controller.Ts, "double"),
            "STROKE_MIN": c_literal(spec.plant.stroke[0], "double"),
            "STROKE_MAX": c_literal(spec.plant.stroke[1], "double"),
            "XV_MAX": c_literal(model.config.xv_limit, "double"),
        },
    }
    files = {
        f"{prefix}.h": render("c/plant.h.j2", context | {"template": template_path("c/plant.h.j2")}),
        f"{prefix}.c": render("c/plant.c.j2", context | {"template": template_path("c/plant.c.j2")}),
    }
    files[f"{prefix}_misra.txt"] = deviation_record(prefix, sorted(files), PLANT_RULES)
    files[MANIFEST] = json.dumps({
        BUILD_MARKER: BUILD_FORMAT,
        "name": prefix,
        "model": spec.name,
        "source": spec.source,
        "state": list(model.names),
        "state_units": list(model.units),
        "input": INPUT_NAME,
        "truth": dataclasses.asdict(model.config),
        "Ts": spec.controller.Ts,
        "ops": lowered.ops,
        "files": {n: hashlib.sha256(t.encode()).hexdigest() for n, t in sorted(files.items())},
    }, indent=1, sort_keys=True) + "\n"
    return files


def build_plant(spec: ModelSpec, out_dir: str | Path, config: PlantConfig | None = None,
                fmu: int | None = None) -> Path:
    """Write `out_dir/<name>_plant/` (with `<name>_plant.fmu` of FMI `fmu` if given): all files
    appear at once or not at all."""
    files: dict[str, str | bytes] = dict(generate_plant(spec, config))
    if fmu is not None:
        files[f"{spec.name}_plant.fmu"] = plant_fmu(spec, files, fmu)
    return write_folder(Path(out_dir) / f"{spec.name}_plant", files)


# -- the plant as an FMU --------------------------------------------------------------------------


def plant_fmu_model(name: str, source: str, c_files: dict[str, str], states: tuple[tuple[str, str, str], ...],
                command: str, Ts: float, stroke: tuple[float, float], substeps: int) -> FmuModel:
    """The plant FMU of `arcgen plant`: input the valve command, outputs the states, parameters
    the rest position x0 and the RK4 steps per communication step (any step size > 0; `substeps`
    the default, the rig's as its header states it)."""
    if not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"substeps = {substeps}: the plant FMU takes 1 to {MAX_SUBSTEPS} RK4 steps per step")
    prefix = f"{name}_plant"
    variables: list[Variable] = [Variable(command, 1, "real", "input", "continuous", None, "0.0", "V",
                                          "valve command, held over the communication step", "m->command")]
    vr = 2
    for i, (state, unit, doc) in enumerate(states):
        variables.append(Variable(state, vr, "real", "output", "continuous", "calculated", None, fmi_unit(unit),
                                  doc, f"m->s[{i}]", depends_on=("x0",)))
        vr += 1
    variables.append(Variable("x0", vr, "real", "parameter", "fixed", "exact", "0.0", "m",
                              f"rest position at the start, within the stroke [{stroke[0]!r}, {stroke[1]!r}]",
                              "m->x0", min=xml_number(stroke[0]), max=xml_number(stroke[1])))
    variables.append(Variable("substeps", vr + 1, "int", "parameter", "fixed", "exact", str(substeps), None,
                              f"classical RK4 steps per communication step, 1 to {MAX_SUBSTEPS} (default: the "
                              "rig's, as arcgen sim integrates it)", "m->substeps",
                              min="1", max=str(MAX_SUBSTEPS)))
    return FmuModel(
        identifier=prefix,
        description=f"simulated single-rod cylinder (1)-(3) with the true rig's friction and servovalve, of {source}",
        variables=tuple(variables),
        c_files=dict(c_files),
        model_template="plant_model.c.j2",
        context={"name": prefix, "NAME": prefix.upper(), "n_state": len(states), "substeps": substeps,
                 "max_substeps": MAX_SUBSTEPS},
        fixed_step=None,
        step_size=Ts,
    )



def plant_fmu(spec: ModelSpec, plant_files: dict[str, str], version: int) -> bytes:
    """The plant of `arcgen plant` (its files as `generate_plant` returns them) as an FMU of FMI
    `version` (2 or 3)."""
    prefix = f"{spec.name}_plant"
    c_files = {n: plant_files[n] for n in (f"{prefix}.h", f"{prefix}.c")}
    manifest = json.loads(plant_files["manifest.json"])
    names = manifest["state"]  # the states this plant's structure has
    states = tuple((n, STATES[n][0], STATES[n][1]) for n in names)
    model = plant_fmu_model(spec.name, spec.source, c_files, states, INPUT_NAME, spec.controller.Ts, spec.plant.stroke,
                        int(manifest["truth"]["substeps"]))
    return build_fmu(model, version, spec.source)

