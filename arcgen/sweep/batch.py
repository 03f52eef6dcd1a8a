"""One batch of draws as one simulation: the unit of work of a Dask task.

A `BatchTask` holds everything a worker needs (the model, the experiments, the draws, the
controllers, the base rig); `run_batch` builds the generated controllers once per worker
process, simulates every draw × experiment × controller of the batch, and returns one
`RunRecord` per run and the error traces of the batch's worst runs of each controller. With
`loop="compiled"` (the default) the batch is one call of the compiled loop
(`arcgen.sim.compiled`: plant, sensors and controllers in C); with `loop="numpy"` it is the
numpy reference (one vectorised `Plant` batch, each controller stepping all its rows at once with
`step_batch`). Both give the same errors to rounding (tests/sim/test_compiled_loop.py).

`runtime_gains` (`arcgen tune`'s tuned gains, in the compiled loop): ARC's step takes those gains
as an input array instead of as constants. Its law is derived with them as symbols (independent
variables of the derivation, as `arcgen design` derives it) and lowered and rendered by the same
`lower` and C backend as a build, once per process for every value of them: a candidate of a tune
changes numbers only, not the controller's code. Its records equal those of the step built with the
gains as constants (the model file's way) to rounding (tests/sweep/test_tune_runtime_gains.py).

The C of a controller for the compiled loop (the sympy derivation, lowering and rendering: a second
or more of each law) is a pure function of the model as parsed and of the generator: it is kept in
the user's cache (`arcgen.sim.user_cache.derived`, verified when read) and derived once for every
process that runs the same law.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tempfile
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import arcgen
from arcgen.hydraulics.gains import value as gain_value
from arcgen.hydraulics.gains import with_values
from arcgen.hydraulics.model import ModelError, ModelSpec
from arcgen.sim import compiled
from arcgen.runtime import RuntimeBackendError
from arcgen.sim import user_cache
from arcgen.sim.closed_loop import Run
from arcgen.sim.controllers import AdaptiveController, Controller, drc_variant, generated_step
from arcgen.sim.experiments import Experiment, error_metrics
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sweep.draws import Draw
from arcgen.sweep.loop import RunOutcome, run_loop
from arcgen.sim.rig import true_rig

if TYPE_CHECKING:
    from arcgen.codegen.ir import StepDescription

CONTROLLERS = ("ARC", "DRC", "PID")
LOOPS = ("compiled", "numpy")
METRICS = ("rms_error_mm", "max_abs_error_mm", "final_error_mm", "saturated_fraction", "diverged", "status_bits")


@dataclass(frozen=True)
class BatchTask:
    """Draws to simulate; each experiment's `seed` is an offset added to the draw's noise seed."""

    spec: ModelSpec
    experiments: tuple[Experiment, ...]
    draws: tuple[Draw, ...]
    controllers: tuple[str, ...]
    backend: str
    base_plant: PlantConfig
    sensors: SensorConfig
    pid_gains: PIVFGains | None
    worst_per_controller: int = 3
    trace_every: int = 5
    loop: str = "compiled"  # LOOPS
    runtime_gains: tuple[str, ...] = ()  # gains of ARC that are inputs of its compiled step (module docstring)


@dataclass(frozen=True)
class RunRecord:
    """One row of runs.csv: draw, experiment, controller, the drawn values and the metrics."""

    draw: int
    experiment: str
    controller: str
    values: tuple[tuple[str, float], ...]
    metrics: tuple[tuple[str, float], ...]

    def metric(self, name: str) -> float:
        return dict(self.metrics)[name]


@dataclass(frozen=True)
class Trace:
    """The error of one run [m], every `every`-th sample of period dt (float32)."""

    record: RunRecord
    dt: float
    every: int
    error: np.ndarray


@dataclass(frozen=True)
class BatchResult:
    records: tuple[RunRecord, ...]
    traces: tuple[Trace, ...]


def badness(record: RunRecord) -> tuple[float, float, int]:
    """Sort key of the worst runs (greatest worst): diverged first, then by RMS error; of equals,
    the lower draw."""
    return (record.metric("diverged"), record.metric("rms_error_mm"), -record.draw)


def outcome_metrics(outcome: RunOutcome, dt: float) -> dict[str, float]:
    """The metrics of runs.csv: `arcgen sim`'s (arcgen.sim.experiments.error_metrics), mm."""
    metrics = {**error_metrics(outcome.error, outcome.saturated, dt), "diverged": float(outcome.diverged),
               "status_bits": float(outcome.status)}
    return {name: metrics[name] for name in METRICS}


_steps: dict[tuple[str, str], arcgen.StepFunction] = {}
_codes: dict[str, compiled.ControllerCode] = {}
_lock = threading.Lock()


def spec_digest(spec: ModelSpec) -> str:
    return hashlib.sha256(repr(spec).encode()).hexdigest()[:16]


def step_function(spec: ModelSpec, backend: str) -> arcgen.StepFunction:
    """The generated step of `spec` (arcgen.sim.controllers.generated_step: its build derived once, then
    read from the user's cache), loaded once per process from a private folder that is removed once the
    step is loaded (the loaded step keeps what it needs: the Python module's verified source, or the
    C library in the runtime's cache)."""
    key = (spec_digest(spec), backend)
    with _lock:
        if key not in _steps:
            with tempfile.TemporaryDirectory(prefix="arcgen-sweep-") as folder:
                _steps[key] = generated_step(spec, Path(folder) / key[0], backend)
        return _steps[key]


def controller_code(spec: ModelSpec) -> compiled.ControllerCode:
    """The generated C step of `spec` for the compiled loop, once per process (and kept in the user's
    cache): the C backend's files of the step `arcgen build` generates (the law lowered to the same IR,
    rendered by the same backend at double precision), without the other backends, the manifest or a
    folder."""
    def law() -> StepDescription:
        from arcgen.hydraulics.pipeline import controller_law

        return controller_law(spec)

    return _code(spec_digest(spec), law, identity=["controller_law", repr(spec)])


def _code(key: str, law: Callable[[], StepDescription], gains: tuple[str, ...] = (), *,
          identity: object) -> compiled.ControllerCode:
    """The loop's controller of the step `law()` describes, lowered and rendered once per process per `key`,
    or read from the user's cache by `identity` (JSON data: what `law` derives it from)."""
    with _lock:
        if key not in _codes:
            _codes[key], _ = user_cache.derived("loop-controller", [identity, list(gains)],
                                                lambda: _derive(law, gains), _encode, _decode)
        return _codes[key]


def _derive(law: Callable[[], StepDescription], gains: tuple[str, ...]) -> compiled.ControllerCode:
    """The law lowered and rendered (sympy, the IR and the C backend: only when the cache has no entry)."""
    from arcgen.codegen.backends.c.backend import render_c
    from arcgen.codegen.ir import LoweringError, lower

    try:
        ir = lower(law())
    except LoweringError as exc:
        raise ModelError(str(exc)) from None
    files = render_c(ir, "double")
    return compiled.code_of(ir.name, files[f"{ir.name}.h"], files[f"{ir.name}.c"], f"{ir.name}.h", gains)


def _encode(code: compiled.ControllerCode) -> dict[str, object]:
    sources = dict(code.sources)
    return {"name": code.name, "header": sources[f"{code.name}.h"], "source": sources[f"{code.name}.c"],
            "gains": list(code.gains)}


def _decode(data: dict[str, object]) -> compiled.ControllerCode:
    """A cache entry's controller, checked as a freshly rendered one is (ValueError if it is none)."""
    name, header, source, gains = data["name"], data["header"], data["source"], data["gains"]
    if not (isinstance(name, str) and isinstance(header, str) and isinstance(source, str)
            and isinstance(gains, list) and all(isinstance(g, str) for g in gains)):
        raise ValueError("not a controller")
    try:
        return compiled.code_of(name, header, source, f"{name}.h", tuple(gains))
    except RuntimeBackendError as exc:
        raise ValueError(str(exc)) from None


def runtime_law(spec: ModelSpec, names: Sequence[str]) -> StepDescription:
    """ARC's step with the gains `names` (`gain`'s) as an input array `gains` after its others: the law
    derived with them as symbols (`arc_law(spec, gains)`, Γ's entries among them as a tuple), every
    other value the model file's. A build never takes this path."""
    import sympy as sp

    from arcgen.codegen.ir import InputArray
    from arcgen.hydraulics.arc import arc_law, law_gains

    symbols = {n: sp.Symbol(n, real=True, positive=True) for n in names}
    step = arc_law(spec, law_gains(spec, symbols)).step
    values = tuple(symbols.values())
    return dataclasses.replace(step, inputs=(*step.inputs, InputArray(
        "gains", values, ("",) * len(values), "run-time gains " + ", ".join(names))))


def runtime_code(spec: ModelSpec, names: tuple[str, ...]) -> compiled.ControllerCode:
    """`controller_code` of ARC with the gains `names` run-time inputs (`runtime_law`): once per process
    for every value of those gains."""
    placeholder = with_values(spec, dict.fromkeys(names, 1.0))  # the gains' values are not in the code
    key = "runtime " + spec_digest(placeholder) + " " + ",".join(names)
    return _code(key, lambda: runtime_law(spec, names), names, identity=["runtime_law", repr(placeholder)])


def controller_plan(task: BatchTask, name: str, n: int) -> compiled.ControllerPlan:
    """The compiled loop's controller of `n` rows: ARC, DRC (its Γ = 0 variant) or PID (frozen gains)."""
    if name == "ARC" and task.runtime_gains:
        names = tuple(task.runtime_gains)
        return compiled.ControllerPlan(code=runtime_code(task.spec, names),
                                       gains=tuple(float(gain_value(task.spec, g)) for g in names))
    if name == "ARC":
        return compiled.ControllerPlan(code=controller_code(task.spec))
    if name == "DRC":
        return compiled.ControllerPlan(code=controller_code(drc_variant(task.spec)))
    if name == "PID" and task.pid_gains is not None:
        return compiled.ControllerPlan(pid_gains=np.tile(task.pid_gains.as_array(), (n, 1)),
                                       u_max=task.spec.controller.xv_max)
    raise ValueError(f"unknown controller {name!r}")


def compiled_outcomes(task: BatchTask, runs: Sequence[Run]) -> list[RunOutcome]:
    """The runs in the compiled loop (one call per plant structure), as `run_loop` gives them."""
    spec = task.spec
    counts = {name: sum(r.controller == name for r in runs) for name in task.controllers}
    plans = {name: controller_plan(task, name, n) for name, n in counts.items() if n}
    xv_max = spec.controller.xv_max
    out = compiled.run_compiled(spec, runs, plans, task.sensors, spec.controller.Ts, saturation=xv_max * (1.0 - 1e-9))
    return [RunOutcome(error=out.error[at:at + m], saturated=out.saturated[at:at + m].astype(bool),
                       status=int(out.status[i]), diverged=bool(out.diverged[i]))
            for i, (at, m) in enumerate(zip(out.offsets, out.lengths))]


def make_controller(task: BatchTask, name: str, n: int) -> Controller:
    """A controller of `n` rows: ARC (the model), DRC (its Γ = 0 variant) or PID (frozen gains)."""
    if name == "ARC":
        return AdaptiveController(step_function(task.spec, task.backend))
    if name == "DRC":
        return AdaptiveController(step_function(drc_variant(task.spec), task.backend))
    if name == "PID" and task.pid_gains is not None:
        return PIVF([task.pid_gains] * n, task.spec.controller.Ts, task.spec.controller.xv_max)
    raise ValueError(f"unknown controller {name!r}")


def run_batch(task: BatchTask) -> BatchResult:
    """Simulate the task's runs (module docstring); records in draw, experiment, controller order."""
    ts = task.spec.controller.Ts
    records: list[RunRecord] = []
    runs: list[Run] = []
    for d in task.draws:
        values = d.as_dict()
        for e in task.experiments:
            plant = true_rig(task.base_plant, task.spec.plant, values, e.mass)
            for name in task.controllers:
                records.append(RunRecord(d.index, e.name, name, d.values, ()))
                runs.append(Run(e.name, name, e.trajectory, plant, d.noise_seed + e.seed))
    outcomes: list = [None] * len(runs)
    # runs of one plant structure (the valve's order: a drawn valve_order) step together
    for structure in sorted({r.plant.valve_order for r in runs}):
        if task.loop == "compiled":
            group = [i for i, r in enumerate(runs) if r.plant.valve_order == structure]
            for i, outcome in zip(group, compiled_outcomes(task, [runs[i] for i in group])):
                outcomes[i] = outcome
            continue
        group = [i for i, r in enumerate(runs) if r.plant.valve_order == structure]
        counts = {name: sum(runs[i].controller == name for i in group) for name in task.controllers}
        controllers = {name: make_controller(task, name, n) for name, n in counts.items() if n}
        done = run_loop([runs[i] for i in group], controllers, task.spec.plant, task.sensors, ts,
                        task.spec.controller.xv_max)
        for i, outcome in zip(group, done):
            outcomes[i] = outcome
    records = [dataclasses.replace(r, metrics=tuple(outcome_metrics(o, ts).items()))
               for r, o in zip(records, outcomes)]
    return BatchResult(tuple(records), worst_traces(records, outcomes, task, ts))


def worst_traces(records: Sequence[RunRecord], outcomes: Sequence[RunOutcome], task: BatchTask,
                 dt: float) -> tuple[Trace, ...]:
    """The error traces of the `worst_per_controller` worst runs of each controller."""
    traces = []
    for name in task.controllers:
        mine = [i for i, r in enumerate(records) if r.controller == name]
        mine.sort(key=lambda i: badness(records[i]), reverse=True)
        for i in mine[: task.worst_per_controller]:
            error = outcomes[i].error[:: task.trace_every].astype(np.float32)
            traces.append(Trace(records[i], dt, task.trace_every, error))
    return tuple(traces)
