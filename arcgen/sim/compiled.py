"""The closed loop compiled: plant, sensors, controllers and the command hold of a batch of runs in
one C call (`arcgen.sim.closed_loop` is the numpy reference it is pinned to).

What goes into the C, and where it comes from:
- the plant: `arcgen.hydraulics.plant_symbolic.plant_model` of every run's `PlantConfig`, through the same
  `arcgen.codegen.ir.lower` and C printer as `arcgen plant`. Runs of one structure share one derivative:
  the numbers of the sympy plant that differ between the runs (position by position in the
  expression trees, which must otherwise be identical) become a per-run parameter vector, the
  others stay literals. Runs whose trees differ (a value that is 0 or ±1 in one of them, or sympy
  ordering terms by their values) are compiled as groups of their own;
- the controllers: the generated C step of each adaptive controller (ARC, DRC), its sources
  verified against its build's manifest, compiled with the loop (or, for `arcgen tune`, the same
  law's step with the tuned gains as an input array `gains`: its `ControllerPlan.gains` are copied into
  each run's controller state, so one compiled step serves every candidate); the PIV&F law of
  `arcgen.sim.pid` (the same operations in the same order);
- the sensors: noise of numpy's `default_rng(seed).standard_normal` reproduced bit for bit (PCG64
  and numpy's ziggurat tables), so a run's noise is its seed's whatever the batch, and the
  quantisation and velocity estimates of `arcgen.sim.sensors`.

Everything outside the plant's derivative is computed in the numpy loop's order, so the two loops
agree to the rounding of the derivative's terms (tests/sim/test_compiled_loop.py: 1e-9 mm).
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import json
import re
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from arcgen import runtime
from arcgen.hydraulics.model import ModelSpec, PlantParams
from arcgen.codegen.render import render
from arcgen.sim import user_cache
from arcgen.sim.closed_loop import Run, RunLog
from arcgen.hydraulics.plant import STATE_ROWS, STATE_SIZE, Plant, PlantConfig
from arcgen.hydraulics.velocity import butterworth2, observer_gains
from arcgen.sim.sensors import SensorConfig

RECORDS = ("outcome", "full")  # what a run keeps: the error and saturation, or every signal
SENSOR_SIZE = 22
LANES = 8  # runs whose plants advance together (the W of loop.c.j2): one AVX-512 vector of doubles
# The loop library is compiled on the machine that runs it: for its processor, with the
# plant's lanes vectorised; no contraction into FMA and no fast-math, so that every operation rounds
# as the C of the generated step does (errno is not read, its setting not kept).
LOOP_FLAGS = ("-O2", "-fvect-cost-model=dynamic", "-march=native", "-fno-math-errno", "-ffp-contract=off")


@dataclass(frozen=True)
class ControllerCode:
    """A generated adaptive controller for the loop: its C name and verified sources."""

    name: str
    sources: tuple[tuple[str, str], ...]
    n_ref: int = 4  # the reference entries its step takes (x1d⁽⁴⁾, x1d⁽⁵⁾ for the valve step)
    gains: tuple[str, ...] = ()  # the entries of its run-time `gains` array (none: a build's step)


def reference_width(codes: Sequence[ControllerCode]) -> int:
    """The columns of the loop's reference table: the most any of its controllers takes (4 at least)."""
    return max([4, *(c.n_ref for c in codes)])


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
    return code_of(name, sources[0][1], sources[1][1], build_dir / f"{name}.h")


def code_of(name: str, header: str, source: str, where: str | Path, gains: Sequence[str] = ()) -> ControllerCode:
    """The loop's controller of a C step's header and source (`where`: what an error names). `gains`:
    the entries of the step's input array `gains` after y (a law with run-time gains), none for a
    build's step."""
    # the step of the paper's law, or of a law with more reference entries and more states (the valve
    # step's spool estimate: in the state struct, initialised by NAME_init like θ̂)
    extra = rf"const {name}_real gains\[{len(gains)}\],\s*" if gains else ""
    step = re.search(rf"\bint {name}_step\({name}_state \*s,\s*const {name}_real ref\[([4-6])\],\s*const {name}_real "
                     rf"y\[4\],\s*{extra}{name}_real \*xv,\s*{name}_diag \*diag\);", header)
    diag = re.search(rf"typedef struct \{{([^}}]*)\}} {name}_diag;", header)
    if (step is None or f"{name}_real theta_hat[6];" not in header.replace(f"{name.upper()}_N_THETA", "6")
            or diag is None or not {"z2", "z3"} <= set(re.findall(r"\b(z2|z3)\b", diag.group(1)))
            or f"typedef double {name}_real;" not in header or f"#define {name.upper()}_N_THETA 6\n" not in header):
        raise runtime.RuntimeBackendError(
            f"{where}: the compiled loop runs a double step of ref[4..6], y[4] and theta_hat[6] "
            "(and any further states) with z2, z3 among its diagnostics; use the numpy loop (--loop numpy) for this one")
    return ControllerCode(name, ((f"{name}.h", header), (f"{name}.c", source)), int(step.group(1)), tuple(gains))


# -- the plant as a parametric derivative ----------------------------------------------------------

# The fields of PlantConfig that may differ between the runs of one compiled plant: each is an entry
# of the plant's parameter vector. Every other field is a number of the generated code.
PARAMETERS = ("mass", "b", "Fc", "Fs", "sigma0", "sigma1", "beta_e", "kq1", "kq2", "valve_hz", "valve_damping",
              "load_force", "Ps", "Pr")


def parameters_of(config: PlantConfig) -> tuple[str, ...]:
    """The PARAMETERS `config` uses (the valve's only with a valve, its damping only of order 2; the
    bristles' σ0 and σ1 only with LuGre friction: a drawn Fc scales them, PlantConfig.with_coulomb)."""
    skip = set() if config.friction == "lugre" else {"sigma0", "sigma1"}
    if config.valve_hz is None:
        skip |= {"valve_hz", "valve_damping"}
    elif config.valve_order != 2:
        skip.add("valve_damping")
    return tuple(n for n in PARAMETERS if n not in skip)


def parameter_values(geometry: PlantParams, config: PlantConfig) -> tuple[float, ...]:
    """The values of `parameters_of(config)`; a true supply or return pressure not set is the model file's."""
    defaults = {"Ps": geometry.Ps, "Pr": geometry.Pr}
    return tuple(float(defaults[n] if getattr(config, n) is None else getattr(config, n))
                 for n in parameters_of(config))


def structure_key(config: PlantConfig) -> tuple[tuple[str, object], ...]:
    """The config's fields but its parameters: runs with equal keys share one compiled plant."""
    names = set(parameters_of(config))
    return tuple((f.name, getattr(config, f.name)) for f in dataclasses.fields(PlantConfig) if f.name not in names)


@dataclass(frozen=True)
class PlantCode:
    """The lowered derivative of one plant structure, printed as C; `constants`: the code of the
    per-run constants k<j> from the parameters."""

    names: tuple[str, ...]
    state_loads: tuple[tuple[str, int], ...]
    param_loads: tuple[tuple[str, int], ...]
    n_param: int
    parameter_names: tuple[str, ...]
    n_constant: int
    constants: tuple[tuple[str, str, str], ...]
    constant_outputs: tuple[str, ...]
    command_used: bool
    assignments: tuple[tuple[str, str, str], ...]
    derivatives: tuple[str, ...]
    uses: dict[str, bool]
    ops: int
    floor: float | None


def plant_groups(spec: ModelSpec, configs: Sequence[PlantConfig]) -> list[tuple[list[int], PlantCode, np.ndarray]]:
    """Runs grouped by plant structure: (their indices, the plant's code, the (runs, parameters) values)."""
    groups: dict[tuple, list[int]] = {}
    for i, config in enumerate(configs):
        groups.setdefault(structure_key(config), []).append(i)
    out = []
    for rows in groups.values():
        code = plant_code(spec, configs[rows[0]])
        table = np.array([parameter_values(spec.plant, configs[i]) for i in rows], dtype=float)
        out.append((rows, code, table.reshape(len(rows), code.n_param)))
    return out


_plant_codes: dict[tuple[str, tuple], PlantCode] = {}
_sources: dict[str, dict[str, str]] = {}
_derived_lock = threading.Lock()


def plant_code(spec: ModelSpec, config: PlantConfig) -> PlantCode:
    """`arcgen.sim.loopgen.lower_plant` of the config's `plant_shape`, once per process per structure and kept in the user's
    cache (`arcgen.sim.user_cache.derived`, by the model and the structure): a process that finds it
    there runs the loop without deriving the plant."""
    prefix = f"{spec.name}_loop"
    key = (spec.name + repr(spec.plant), structure_key(config))
    with _derived_lock:
        if key not in _plant_codes:
            def derive() -> PlantCode:
                from arcgen.sim import loopgen  # sympy: only when the cache has no entry

                return loopgen.lower_plant(prefix, loopgen.plant_shape(spec, config))

            _plant_codes[key], _ = user_cache.derived(
                "loop-plant", [prefix, repr(spec), repr(structure_key(config))], derive, _plant_json, _plant_of_json)
        return _plant_codes[key]


def _plant_json(code: PlantCode) -> dict[str, Any]:
    return dataclasses.asdict(code)


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _plant_of_json(data: dict[str, Any]) -> PlantCode:
    """A cache entry's plant code (TypeError or ValueError if it is of another shape)."""
    fields = {f.name for f in dataclasses.fields(PlantCode)}
    if set(data) != fields or not isinstance(data["uses"], dict):
        raise ValueError("not a plant")
    code = PlantCode(**{k: v if k == "uses" else _tuples(v) for k, v in data.items()})
    if not (all(isinstance(n, str) for n in code.names) and isinstance(code.n_param, int)
            and isinstance(code.n_constant, int) and all(isinstance(d, str) for d in code.derivatives)
            and all(len(a) == 3 and all(isinstance(x, str) for x in a) for a in code.assignments + code.constants)
            and (code.floor is None or isinstance(code.floor, (int, float)) and not isinstance(code.floor, bool))):
        raise ValueError("not a plant")
    return code


# -- the C sources and the library ----------------------------------------------------------------


def _compile_library(prefix: str, sources: dict[str, str]) -> tuple[ctypes.CDLL, Path]:
    """`runtime.load_library` with LOOP_FLAGS, or the portable flags if the compiler refuses them."""
    main = f"{prefix}.c"
    try:
        return runtime.load_library(prefix, {**sources, main: _for_this_cpu(sources[main])}, LOOP_FLAGS)
    except runtime.RuntimeBackendError:
        return runtime.load_library(prefix, sources)


def controller_shim(code: ControllerCode) -> str:
    """The loop's entry points of `code` (templates/loop/controller.c.j2), with its run-time gains if it
    has any."""
    return render("loop/controller.c.j2", {"name": code.name, "NAME": code.name.upper(), "gains": list(code.gains)})


class ControllerLibrary:
    """A generated step compiled for the loop: the addresses of its init and step, its state's size."""

    def __init__(self, code: ControllerCode) -> None:
        name = code.name
        library, self.path = _compile_library(f"{name}_loop", {**dict(code.sources),
                                                                f"{name}_loop.c": controller_shim(code)})
        self._library = library  # the addresses below live as long as it does
        size = getattr(library, f"{name}_loop_state_bytes")
        size.restype = ctypes.c_int
        self.state_bytes = int(size())
        self.init = ctypes.cast(getattr(library, f"{name}_loop_init"), ctypes.c_void_p).value
        self.step = ctypes.cast(getattr(library, f"{name}_loop_step"), ctypes.c_void_p).value


_controllers: dict[str, ControllerLibrary] = {}


def controller_library(code: ControllerCode) -> ControllerLibrary:
    key = hashlib.sha256(json.dumps([code.name, list(code.sources), list(code.gains)]).encode()).hexdigest()
    with _libraries_lock:
        if key not in _controllers:
            _controllers[key] = ControllerLibrary(code)
        return _controllers[key]


class LoopLibrary:
    """A compiled loop: `run` on flat arrays (see loop.c.j2)."""

    def __init__(self, prefix: str, sources: dict[str, str]) -> None:
        library, self.path = _compile_library(prefix, sources)
        self.run = getattr(library, f"{prefix}_run")
        self.run.restype = ctypes.c_int
        self.run.argtypes = ([ctypes.c_int] + [ctypes.c_void_p] * 16
                             + [ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p])
        self.normals = getattr(library, f"{prefix}_normals")
        self.normals.restype = None
        self.normals.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]


@lru_cache(maxsize=1)
def _cpu() -> str:
    """What -march=native compiles for, as far as the library's cache must tell machines apart (a
    cache folder shared by different processors): the processor's model and flags."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return "unknown"
    lines = [line for line in text.splitlines() if line.split(":")[0].strip() in ("model name", "flags")]
    return hashlib.sha256("\n".join(sorted(set(lines))).encode()).hexdigest()[:16]


def _for_this_cpu(source: str) -> str:
    return f"{source}/* compiled with {' '.join(LOOP_FLAGS)} for processor {_cpu()} */\n"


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
    gains: tuple[float, ...] = ()  # the values of code.gains, its run-time gains (every run of the plan's)


def sensor_vector(config: SensorConfig, dt: float, geometry: PlantParams, saturation: float, u_max: float) -> np.ndarray:
    b, a = butterworth2(config.velocity_cutoff_hz, dt)
    l1, l2, l3 = observer_gains(config.observer_hz)
    values = [dt, config.position_noise, config.position_resolution, config.pressure_noise,
              config.pressure_resolution, float(config.pressure_offset[0]), float(config.pressure_offset[1]),
              b[0], b[1], b[2], a[1], a[2], l1, l2, l3, geometry.A1, geometry.A2, 1.0 / geometry.m,
              saturation, u_max, float(config.exact), float(config.velocity == "observer")]
    return np.array(values, dtype=float)


@dataclass
class LoopOutput:
    """What a pass of the compiled loop recorded, rows in the order of the runs."""

    lengths: list[int]
    n_steps: int
    t: np.ndarray
    references: list[np.ndarray]  # each run's reference table (n_steps, the reference entries), shared by equal ones
    error: np.ndarray | None
    saturated: np.ndarray | None
    state: np.ndarray | None
    y: np.ndarray | None
    xv: np.ndarray | None
    theta: np.ndarray | None
    z: np.ndarray | None
    step_status: np.ndarray | None
    status: np.ndarray
    diverged: np.ndarray
    offsets: np.ndarray

    @property
    def ref(self) -> np.ndarray:
        """(runs, n_steps, the reference entries): every run's reference, stacked (a copy)."""
        return np.stack(self.references)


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
    # references: one table per distinct trajectory (equal values of a hashable one, as the experiment
    # an array of runs rebuilds for each, are one)
    refs: dict[object, np.ndarray] = {}
    columns: dict[object, int] = {}
    ref_of = []
    width = reference_width([p.code for p in plans.values() if p.code is not None])
    for r in runs:
        key = _reference_key(r.trajectory)
        if key not in refs:
            values = np.asarray(r.trajectory.evaluate(t), dtype=float)
            columns[key] = values.shape[1]
            # a table of `width` columns; a reference with fewer (a PID's) padded with NaN
            refs[key] = np.ascontiguousarray(np.pad(values[:, :width], ((0, 0), (0, width - min(width, values.shape[1]))),
                                                    constant_values=np.nan))
            refs[key].flags.writeable = False  # shared by the runs of the trajectory (LoopOutput.references)
        code = plans[r.controller].code
        if code is not None and columns[key] < code.n_ref:
            raise ValueError(f"the controller takes {code.n_ref} reference columns (x1d and its derivatives up "
                             f"to order {code.n_ref - 1}); this reference has fewer: use a smoother one "
                             "(arcgen.sim.snap)")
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
    out = LoopOutput(lengths, n_steps, t, [refs[k] for k in ref_of], None, None, None, None, None, None,
                     None, None, np.zeros(len(runs), dtype=np.intc), np.zeros(len(runs), dtype=np.intc), offsets)
    out.error = np.empty(total)
    out.saturated = np.empty(total, dtype=np.uint8)
    if record == "full":
        out.state, out.y, out.xv = np.empty((total, STATE_SIZE)), np.empty((total, 4)), np.empty(total)
        out.theta, out.z = np.empty((total, 6)), np.empty((total, 2))
        out.step_status = np.empty(total, dtype=np.intc)
    saturation = u_max * (1.0 - 1e-9) if saturation is None else saturation
    sensor = sensor_vector(sensors, dt, geometry, saturation, u_max)
    rng = np.array([rng_state(r.seed) for r in runs], dtype=np.uint64)
    work = np.empty(LANES * 3 * n_steps)
    steps = [controller_library(c) for c in codes]
    gain_values = []
    for name, c in zip(adaptive, codes):
        values = np.ascontiguousarray(plans[name].gains, dtype=float)
        if values.shape != (len(c.gains),):
            raise ValueError(f"controller {name!r}: its step takes {len(c.gains)} run-time gains "
                             f"({', '.join(c.gains) or 'none'}), the plan gives {values.size}")
        gain_values.append(np.append(values, np.nan))  # never empty: its address is passed
    entries = np.array([a for s, g in zip(steps, gain_values) for a in (s.init, s.step, g.ctypes.data)] or [0],
                       dtype=np.uintp)
    state_bytes = 64 * -(-max([64, *(s.state_bytes for s in steps)]) // 64)
    states = np.zeros(LANES * state_bytes + 64, dtype=np.uint8)
    aligned = states.ctypes.data + (-states.ctypes.data) % 64  # each lane's state on a 64-byte line

    def pointer(a: np.ndarray | None) -> int | None:
        return None if a is None else a.ctypes.data

    for rows, code, table in plant_groups(spec, [r.plant for r in runs]):
        # the lanes of a block alike: runs of one length and one controller side by side
        order = sorted(range(len(rows)), key=lambda j: (-lengths[rows[j]], kind[runs[rows[j]].controller], j))
        rows, table = [rows[j] for j in order], table[order]
        library = _library(spec, code, codes, runs[rows[0]].plant.substeps)
        n_state, n_param = len(code.names), max(1, code.n_param)
        ints = np.zeros((len(rows), 5), dtype=np.intc)
        reals = np.zeros((len(rows), n_state + n_param + 5))
        for j, i in enumerate(rows):
            ints[j] = (kind[runs[i].controller], lengths[i], n_steps, ref_start[ref_of[i]], offsets[i])
            reals[j, :n_state] = [state0[STATE_ROWS[n], i] for n in code.names]
            reals[j, n_state:n_state + code.n_param] = table[j]
            reals[j, n_state + n_param:] = pid_gains[i]
        status = np.zeros(len(rows), dtype=np.intc)
        diverged = np.zeros(len(rows), dtype=np.intc)
        grng = np.ascontiguousarray(rng[rows])
        library.run(len(rows), ints.ctypes.data, reals.ctypes.data, grng.ctypes.data, ref_table.ctypes.data,
                    sensor.ctypes.data, work.ctypes.data, pointer(out.error), pointer(out.saturated),
                    pointer(out.state), pointer(out.y), pointer(out.xv), pointer(out.theta), pointer(out.z),
                    pointer(out.step_status), status.ctypes.data, diverged.ctypes.data,
                    len(steps), entries.ctypes.data, state_bytes, aligned)
        out.status[rows] = status
        out.diverged[rows] = diverged
    return out


def _reference_key(trajectory: Any) -> object:
    """A trajectory as a key of the reference tables: itself if it is hashable (a frozen dataclass of
    numbers: equal ones evaluate alike), else its identity."""
    try:
        hash(trajectory)
    except TypeError:
        return ("id", id(trajectory))
    return (type(trajectory), trajectory)


def _library(spec: ModelSpec, code: PlantCode, codes: Sequence[ControllerCode], substeps: int) -> LoopLibrary:
    prefix = f"{spec.name}_loop"
    return loop_library(prefix, cached_loop_sources(prefix, code, codes, substeps, spec.source))


def cached_loop_sources(prefix: str, plant: PlantCode, controllers: Sequence[ControllerCode], substeps: int,
                        source: str) -> dict[str, str]:
    """`arcgen.sim.loopgen.loop_sources`, rendered once per process and kept in the user's cache by everything it renders
    from (the plant's code, the reference's width, the substeps, the lanes and the model's source)."""
    identity = [prefix, _plant_json(plant), reference_width(controllers), substeps, source, LANES]
    key = json.dumps(identity, sort_keys=True)

    def decode(data: Any) -> dict[str, str]:
        if not (isinstance(data, dict) and set(data) == {f"{prefix}.c", "ziggurat.h"}
                and all(isinstance(v, str) for v in data.values())):
            raise ValueError("not the loop's sources")
        return data

    with _derived_lock:
        if key not in _sources:
            def rendered() -> dict[str, str]:
                from arcgen.sim import loopgen  # jinja2 and the printer: only when the cache has no entry

                return loopgen.loop_sources(prefix, plant, controllers, substeps, source)

            _sources[key], _ = user_cache.derived("loop-sources", identity, rendered, dict, decode)
        return _sources[key]


def loop_library_for(spec: ModelSpec, runs: Sequence[Run], plans: Mapping[str, ControllerPlan]) -> LoopLibrary:
    """The library that runs the first plant structure of `runs` (for its noise generator, in tests)."""
    rows, code, table = plant_groups(spec, [r.plant for r in runs])[0]
    codes = [p.code for p in plans.values() if p.code is not None]
    return _library(spec, code, codes, runs[0].plant.substeps)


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
            run=r, t=out.t[:m], ref=out.references[i][:m], state=out.state[part], y=out.y[part], xv=out.xv[part],
            theta=out.theta[part] if adaptive else None, z=out.z[part] if adaptive else None,
            status=int(out.status[i]), diverged=bool(out.diverged[i]),
            step_status=out.step_status[part].astype(np.int64)))
    return logs

