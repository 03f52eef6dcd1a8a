"""The closed loop compiled: plant, sensors, controllers and the command hold of a batch of runs in
one C call (`arcgen.sim.closed_loop` is the numpy reference it is pinned to).

What goes into the C, and where it comes from:
- the plant: `arcgen.symbolic.plant.plant_model` of every run's `PlantConfig`, through the same
  `arcgen.ir.lower` and C printer as `arcgen plant`. Runs of one structure share one derivative:
  the numbers of the sympy plant that differ between the runs (position by position in the
  expression trees, which must otherwise be identical) become a per-run parameter vector, the
  others stay literals. Runs whose trees differ (a value that is 0 or ±1 in one of them, or sympy
  ordering terms by their values) are compiled as groups of their own;
- the controllers: the generated C step of each adaptive controller (ARC, DRC), its sources
  verified against its build's manifest, compiled with the loop; the PIV&F law of
  `arcgen.sim.pid` (the same operations in the same order);
- the sensors: noise of numpy's `default_rng(seed).standard_normal` reproduced bit for bit (PCG64
  and numpy's ziggurat tables), so a run's noise is its seed's whatever the batch, and the
  quantisation and velocity estimates of `arcgen.sim.sensors`.

Everything outside the plant's derivative is computed in the numpy loop's order, so the two loops
agree to the rounding of the derivative's terms (tests/test_compiled_loop.py: 1e-9 mm).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import sympy as sp

from arcgen import runtime
from arcgen.backends.c.printer import CPrinter, c_literal, helpers_used, typed_assignments
from arcgen.ir import RATE, InputArray, OutputSpec, StepDescription, lower
from arcgen.model import ModelSpec, PlantParams
from arcgen.render import environment
from arcgen.sim.closed_loop import Run, RunLog
from arcgen.sim.plant import STATE_SIZE, Plant, PlantConfig
from arcgen.sim.sensors import SensorConfig, butterworth2
from arcgen.symbolic.plant import STATE_ROWS, plant_model

RECORDS = ("outcome", "full")  # what a run keeps: the error and saturation, or every signal
SENSOR_SIZE = 22


@dataclass(frozen=True)
class ControllerCode:
    """A generated adaptive controller for the loop: its C name and verified sources."""

    name: str
    sources: tuple[tuple[str, str], ...]


def controller_code(build_dir: str | Path) -> ControllerCode:
    """The C step of a build (`arcgen build`), each file checked against its manifest's sha256."""
    build_dir = Path(build_dir)
    manifest = json.loads(runtime.read_regular(build_dir / "manifest.json"))
    name = manifest["name"]
    sources = []
    for file in (f"{name}.h", f"{name}.c"):
        data = runtime.read_regular(build_dir / file)
        if hashlib.sha256(data).hexdigest() != manifest["files"].get(file):
            raise runtime.RuntimeBackendError(f"{build_dir / file}: does not match its manifest's sha256")
        sources.append((file, data.decode("utf-8")))
    return ControllerCode(name, tuple(sources))


# -- the plant as a parametric derivative ----------------------------------------------------------


def _skeleton(expr: sp.Basic, values: list[float]) -> sp.Basic:
    """`expr` with each Float replaced by c<i> in preorder; the Floats' values appended to `values`."""
    if isinstance(expr, sp.Float):
        values.append(float(expr))
        return sp.Symbol(f"c{len(values) - 1}", real=True)
    if not expr.args:
        return expr
    return expr.func(*(_skeleton(a, values) for a in expr.args))


@dataclass(frozen=True)
class PlantShape:
    """One plant structure: its state names, sympy skeleton of ṡ (numbers as c<i>) and Float values."""

    names: tuple[str, ...]
    skeleton: tuple[sp.Basic, ...]
    values: tuple[float, ...]
    floor: float | None


_shapes: dict[tuple[str, PlantConfig], PlantShape] = {}
_shapes_lock = threading.Lock()


def plant_shape(spec: ModelSpec, config: PlantConfig) -> PlantShape:
    """The skeleton of `config`'s sympy plant (cached per process: tuning reuses its rigs)."""
    key = (spec.name + repr(spec.plant), config)
    with _shapes_lock:
        if key in _shapes:
            return _shapes[key]
    model = plant_model(spec, config)
    values: list[float] = []
    skeleton = tuple(_skeleton(e, values) for e in model.rhs)
    shape = PlantShape(model.names, skeleton, tuple(values), model.pressure_floor)
    with _shapes_lock:
        _shapes[key] = shape
    return shape


@dataclass(frozen=True)
class PlantCode:
    """The lowered derivative of a group of runs' plants and each run's parameter values."""

    names: tuple[str, ...]
    state_loads: tuple[tuple[str, int], ...]
    param_loads: tuple[tuple[str, int], ...]
    command_used: bool
    assignments: tuple[tuple[str, str, str], ...]
    derivatives: tuple[str, ...]
    uses: dict[str, bool]
    ops: int
    floor: float | None
    params: np.ndarray  # (runs, parameters)


def plant_groups(spec: ModelSpec, configs: Sequence[PlantConfig]) -> list[tuple[list[int], PlantShape, np.ndarray]]:
    """Runs grouped by plant skeleton: (their indices, the shape, the (runs, Floats) value table)."""
    groups: dict[tuple, tuple[list[int], PlantShape, list[tuple[float, ...]]]] = {}
    for i, config in enumerate(configs):
        shape = plant_shape(spec, config)
        key = (shape.names, shape.skeleton, shape.floor)
        if key not in groups:
            groups[key] = ([], shape, [])
        groups[key][0].append(i)
        groups[key][2].append(shape.values)
    return [(rows, shape, np.array(values, dtype=float).reshape(len(rows), -1))
            for rows, shape, values in groups.values()]


def lower_plant(prefix: str, shape: PlantShape, table: np.ndarray) -> PlantCode:
    """The derivative of the shape with the columns of `table` that vary as parameters p[j]."""
    varying = [i for i in range(table.shape[1]) if np.any(table[:, i] != table[0, i])]
    params = {sp.Symbol(f"c{i}", real=True): sp.Symbol(f"par{j}", real=True) for j, i in enumerate(varying)}
    literal = {sp.Symbol(f"c{i}", real=True): sp.Float(table[0, i]) for i in range(table.shape[1])
               if i not in varying}
    state = sp.symbols(shape.names, real=True)
    command = sp.Symbol("xv_cmd", real=True)
    rhs = [e.xreplace(literal).xreplace(params) for e in shape.skeleton]
    step = StepDescription(
        name=prefix, title="simulated cylinder in the compiled loop", source="", description=(),
        inputs=(InputArray("s", tuple(state), ("",) * len(state), "state"),
                InputArray("xv_cmd", (command,), ("V",), "command"),
                InputArray("p", tuple(params.values()), ("",) * len(params), "plant constants")),
        state=None, definitions=(), finite_when_inputs_are=frozenset(),
        outputs=tuple(OutputSpec(f"d{n}", e, "", n, RATE) for n, e in zip(shape.names, rhs)),
        status=(), fallback=None, constants=())
    lowered = lower(step)
    printer = CPrinter(prefix, "double")
    assignments = tuple(typed_assignments(printer, lowered.assignments, "double"))
    derivatives = tuple(printer.doprint(o.expr) for o in lowered.outputs)
    used = {s.name for s in set().union(*(e.free_symbols for _, e in lowered.assignments),
                                        *(o.expr.free_symbols for o in lowered.outputs))}
    code = " ".join([a[2] for a in assignments] + list(derivatives))
    return PlantCode(
        names=shape.names,
        state_loads=tuple((n, i) for i, n in enumerate(shape.names) if n in used),
        param_loads=tuple((f"par{j}", j) for j in range(len(varying)) if f"par{j}" in used),
        command_used="xv_cmd" in used,
        assignments=assignments,
        derivatives=derivatives,
        uses=helpers_used(prefix, code),
        ops=lowered.ops_after_cse,
        floor=shape.floor,
        params=table[:, varying],
    )


# -- the C sources and the library ----------------------------------------------------------------


@lru_cache(maxsize=1)
def _templates() -> jinja2.Environment:
    base = environment()
    return jinja2.Environment(
        loader=jinja2.ChoiceLoader([jinja2.FileSystemLoader(str(resources.files("arcgen.sim") / "templates")),
                                    base.loader]),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True,
        autoescape=False)


def loop_sources(prefix: str, plant: PlantCode, controllers: Sequence[ControllerCode], substeps: int,
                 source: str) -> dict[str, str]:
    """The C files of one loop library: the loop, the ziggurat's tables and the controllers' steps."""
    rows = {n: i for i, n in enumerate(plant.names)}
    context = {
        "prefix": prefix, "source": source, "controllers": controllers, "n_state": len(plant.names),
        "n_param": plant.params.shape[1], "substeps": substeps, "state_loads": plant.state_loads,
        "param_loads": plant.param_loads, "command_used": plant.command_used,
        "assignments": [{"ctype": t, "name": n, "code": c} for t, n, c in plant.assignments],
        "derivatives": plant.derivatives, "uses": plant.uses, "ops": plant.ops,
        "rows": rows, "numpy_rows": [(i, STATE_ROWS[n]) for i, n in enumerate(plant.names)],
        "floor_rows": [rows["P1"], rows["P2"]] if plant.floor is not None else [],
        "floor": c_literal(plant.floor, "double") if plant.floor is not None else "",
    }
    env = _templates()
    files = {f"{prefix}.c": env.get_template("loop.c.j2").render(**context),
             "ziggurat.h": env.get_template("ziggurat.h.j2").render()}
    for c in controllers:
        files.update(dict(c.sources))
    return files


class LoopLibrary:
    """A compiled loop: `run` on flat arrays (see loop.c.j2)."""

    def __init__(self, prefix: str, sources: dict[str, str]) -> None:
        library, self.path = runtime.load_library(prefix, sources)
        self.run = getattr(library, f"{prefix}_run")
        self.run.restype = ctypes.c_int
        self.run.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 15
        self.normals = getattr(library, f"{prefix}_normals")
        self.normals.restype = None
        self.normals.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]


_libraries: dict[str, LoopLibrary] = {}
_libraries_lock = threading.Lock()


def loop_library(prefix: str, sources: dict[str, str]) -> LoopLibrary:
    key = hashlib.sha256(json.dumps(sorted(sources.items())).encode()).hexdigest()
    with _libraries_lock:
        if key not in _libraries:
            _libraries[key] = LoopLibrary(prefix, sources)
        return _libraries[key]


def rng_state(seed: int) -> tuple[int, int, int, int]:
    """The PCG64 state of numpy's `default_rng(seed)` as (state hi, lo, increment hi, lo)."""
    state = np.random.PCG64(seed).state["state"]
    mask = (1 << 64) - 1
    return (state["state"] >> 64, state["state"] & mask, state["inc"] >> 64, state["inc"] & mask)


# -- running a batch -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerPlan:
    """How the loop runs one controller name: a generated step (code) or the PID (gains per row)."""

    code: ControllerCode | None = None
    pid_gains: np.ndarray | None = None  # (rows, 5) for the PID
    u_max: float = 10.0


def sensor_vector(config: SensorConfig, dt: float, geometry: PlantParams, saturation: float, u_max: float) -> np.ndarray:
    b, a = butterworth2(config.velocity_cutoff_hz, dt)
    w = 2.0 * np.pi * config.observer_hz
    values = [dt, config.position_noise, config.position_resolution, config.pressure_noise,
              config.pressure_resolution, float(config.pressure_offset[0]), float(config.pressure_offset[1]),
              b[0], b[1], b[2], a[1], a[2], 3.0 * w, 3.0 * w * w, w**3, geometry.A1, geometry.A2, 1.0 / geometry.m,
              saturation, u_max, float(config.exact), float(config.velocity == "observer")]
    return np.array(values, dtype=float)


@dataclass
class LoopOutput:
    """What a pass of the compiled loop recorded, rows in the order of the runs."""

    lengths: list[int]
    n_steps: int
    t: np.ndarray
    ref: np.ndarray  # (runs, n_steps, 4)
    error: np.ndarray | None
    saturated: np.ndarray | None
    state: np.ndarray | None
    y: np.ndarray | None
    xv: np.ndarray | None
    theta: np.ndarray | None
    z: np.ndarray | None
    status: np.ndarray
    diverged: np.ndarray
    offsets: np.ndarray


def run_compiled(spec: ModelSpec, runs: Sequence[Run], plans: Mapping[str, ControllerPlan], sensors: SensorConfig,
                 dt: float, record: str = "outcome", saturation: float | None = None) -> LoopOutput:
    """Every run of `runs` in the compiled loop, as `arcgen.sim.closed_loop.ClosedLoop.run` runs them.

    `plans` maps each controller name of the runs to its `ControllerPlan`; a PID's gain rows are its
    runs' in their order. `record`: "outcome" (the error and whether the command sat at its limit),
    "full" (also the states, measurements, commands, θ̂ and z of every sample).
    """
    if record not in RECORDS:
        raise ValueError(f"record must be one of {', '.join(RECORDS)}")
    geometry = spec.plant
    lengths = [round(r.trajectory.duration / dt) + 1 for r in runs]
    n_steps = max(lengths)
    t = np.arange(n_steps) * dt
    # references: one table per distinct trajectory
    refs: dict[int, np.ndarray] = {}
    ref_of = []
    for r in runs:
        key = id(r.trajectory)
        if key not in refs:
            refs[key] = np.ascontiguousarray(r.trajectory.evaluate(t), dtype=float)
        ref_of.append(key)
    keys = list(refs)
    ref_table = np.ascontiguousarray(np.concatenate([refs[k] for k in keys]))
    ref_start = {k: i * n_steps for i, k in enumerate(keys)}
    plant = Plant(geometry, [r.plant for r in runs])  # the reference's checks and initial state
    state0 = plant.initial_state(np.array([refs[ref_of[i]][0, 0] if r.x0 is None else r.x0
                                           for i, r in enumerate(runs)]))
    adaptive = [name for name, p in plans.items() if p.code is not None]
    codes = [plans[n].code for n in adaptive]
    kind = {name: adaptive.index(name) if name in adaptive else len(adaptive) for name in plans}
    pid_row: dict[str, int] = {}
    pid_gains = np.zeros((len(runs), 5))
    u_max = spec.controller.xv_max
    for i, r in enumerate(runs):
        plan = plans[r.controller]
        if plan.code is None:
            row = pid_row.get(r.controller, 0)
            pid_gains[i] = plan.pid_gains[row]
            pid_row[r.controller] = row + 1
            u_max = plan.u_max
    offsets = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(int)
    total = int(np.sum(lengths))
    out = LoopOutput(lengths, n_steps, t, np.stack([refs[k] for k in ref_of]), None, None, None, None, None, None,
                     None, np.zeros(len(runs), dtype=np.intc), np.zeros(len(runs), dtype=np.intc), offsets)
    out.error = np.empty(total)
    out.saturated = np.empty(total, dtype=np.uint8)
    if record == "full":
        out.state, out.y, out.xv = np.empty((total, STATE_SIZE)), np.empty((total, 4)), np.empty(total)
        out.theta, out.z = np.empty((total, 6)), np.empty((total, 2))
    saturation = u_max * (1.0 - 1e-9) if saturation is None else saturation
    sensor = sensor_vector(sensors, dt, geometry, saturation, u_max)
    substeps = runs[0].plant.substeps
    rng = np.array([rng_state(r.seed) for r in runs], dtype=np.uint64)
    work = np.empty(3 * n_steps)

    def pointer(a: np.ndarray | None) -> int | None:
        return None if a is None else a.ctypes.data

    for rows, shape, table in plant_groups(spec, [r.plant for r in runs]):
        code, library = _library(spec, shape, table, codes, substeps)
        n_state, n_param = len(shape.names), max(1, code.params.shape[1])
        ints = np.zeros((len(rows), 5), dtype=np.intc)
        reals = np.zeros((len(rows), n_state + n_param + 5))
        for j, i in enumerate(rows):
            ints[j] = (kind[runs[i].controller], lengths[i], n_steps, ref_start[ref_of[i]], offsets[i])
            reals[j, :n_state] = [state0[STATE_ROWS[n], i] for n in shape.names]
            reals[j, n_state:n_state + code.params.shape[1]] = code.params[j]
            reals[j, n_state + n_param:] = pid_gains[i]
        status = np.zeros(len(rows), dtype=np.intc)
        diverged = np.zeros(len(rows), dtype=np.intc)
        grng = np.ascontiguousarray(rng[rows])
        library.run(len(rows), ints.ctypes.data, reals.ctypes.data, grng.ctypes.data, ref_table.ctypes.data,
                    sensor.ctypes.data, work.ctypes.data, pointer(out.error), pointer(out.saturated),
                    pointer(out.state), pointer(out.y), pointer(out.xv), pointer(out.theta), pointer(out.z),
                    status.ctypes.data, diverged.ctypes.data)
        out.status[rows] = status
        out.diverged[rows] = diverged
    return out


def _library(spec: ModelSpec, shape: PlantShape, table: np.ndarray, codes: Sequence[ControllerCode],
             substeps: int) -> tuple[PlantCode, LoopLibrary]:
    prefix = f"{spec.name}_loop"
    code = lower_plant(prefix, shape, table)
    return code, loop_library(prefix, loop_sources(prefix, code, codes, substeps, spec.source))


def loop_library_for(spec: ModelSpec, runs: Sequence[Run], plans: Mapping[str, ControllerPlan]) -> LoopLibrary:
    """The library that runs the first plant structure of `runs` (for its noise generator, in tests)."""
    rows, shape, table = plant_groups(spec, [r.plant for r in runs])[0]
    codes = [p.code for p in plans.values() if p.code is not None]
    return _library(spec, shape, table, codes, runs[0].plant.substeps)[1]


def plans_of(controllers: Mapping[str, Any]) -> dict[str, ControllerPlan]:
    """The plans of the numpy loop's controller objects: an `AdaptiveController` of a C build, or a
    `PIVF` (its gain rows)."""
    from arcgen.sim.controllers import AdaptiveController
    from arcgen.sim.pid import PIVF

    plans = {}
    for name, c in controllers.items():
        if isinstance(c, AdaptiveController):
            plans[name] = ControllerPlan(code=controller_code(c.step_function.build_dir))
        elif isinstance(c, PIVF):
            gains = np.stack((c.sgp, c.sgi, c.sgv, c.sgvf, c.sgaf), axis=1)
            plans[name] = ControllerPlan(pid_gains=gains, u_max=c.u_max)
        else:
            raise ValueError(f"controller {name!r}: the compiled loop runs generated steps and the PID only")
    return plans


def simulate_compiled(spec: ModelSpec, runs: Sequence[Run], plans: Mapping[str, ControllerPlan],
                      sensors: SensorConfig, dt: float) -> list[RunLog]:
    """`arcgen.sim.closed_loop.simulate` in the compiled loop: every signal of every run."""
    out = run_compiled(spec, runs, plans, sensors, dt, record="full")
    logs = []
    for i, r in enumerate(runs):
        m, at = out.lengths[i], out.offsets[i]
        adaptive = plans[r.controller].code is not None
        part = slice(at, at + m)
        logs.append(RunLog(
            run=r, t=out.t[:m], ref=out.ref[i, :m], state=out.state[part], y=out.y[part], xv=out.xv[part],
            theta=out.theta[part] if adaptive else None, z=out.z[part] if adaptive else None,
            status=int(out.status[i]), diverged=bool(out.diverged[i])))
    return logs

