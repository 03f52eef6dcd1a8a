"""A whole sweep: draws, batches, the scheduler, and the merged records and worst traces."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.experiments import Experiment
from arcgen.sim.pid import PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sweep.batch import BatchResult, BatchTask, RunRecord, Trace, badness, run_batch
from arcgen.sweep.draws import Vary, draws
from arcgen.sweep.execute import Executor

# Memory of a batch: about 65 bytes per run and sample (reference, noise, error, saturation).
MAX_RUN_SAMPLES = 4_000_000
WORST_PER_CONTROLLER = 3


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep. Each experiment's `seed` is the offset of its noise seed from the draw's."""

    spec: ModelSpec
    experiment_set: str
    experiments: tuple[Experiment, ...]
    varies: tuple[Vary, ...]
    n_draws: int
    seed: int
    controllers: tuple[str, ...]
    backend: str
    base_plant: PlantConfig
    sensors: SensorConfig
    pid_gains: PIVFGains | None
    batch_size: int | None = None
    loop: str = "compiled"  # arcgen.sweep.batch.LOOPS
    runtime_gains: tuple[str, ...] = ()  # ARC's gains that are inputs of its compiled step (arcgen.sweep.batch)

    def samples_per_draw(self) -> int:
        ts = self.spec.controller.Ts
        return len(self.controllers) * sum(round(e.trajectory.duration / ts) + 1 for e in self.experiments)


@dataclass(frozen=True)
class SweepResult:
    """Records in (draw, experiment, controller) order; the worst traces of each controller."""

    records: tuple[RunRecord, ...]
    traces: tuple[Trace, ...]
    batches: int
    batch_size: int
    seconds: float
    run_samples: int
    where: str

    @property
    def run_steps_per_second(self) -> float:
        return self.run_samples / self.seconds if self.seconds > 0 else math.inf


def batch_size(sweep: SweepSpec, workers: int) -> int:
    """`--batch-size`, or as large as the memory cap allows while every worker gets batches
    and the number of batches is a multiple of the workers (none idles at the end)."""
    if sweep.batch_size is not None:
        return sweep.batch_size
    cap = max(1, MAX_RUN_SAMPLES // max(1, sweep.samples_per_draw()))
    n_batches = workers * math.ceil(sweep.n_draws / (workers * cap))
    return max(1, math.ceil(sweep.n_draws / n_batches))


def tasks_of(sweep: SweepSpec, size: int) -> list[BatchTask]:
    all_draws = draws(sweep.seed, sweep.n_draws, sweep.varies)
    return [BatchTask(spec=sweep.spec, experiments=sweep.experiments, draws=tuple(all_draws[i:i + size]),
                      controllers=sweep.controllers, backend=sweep.backend, base_plant=sweep.base_plant,
                      sensors=sweep.sensors, pid_gains=sweep.pid_gains, worst_per_controller=WORST_PER_CONTROLLER,
                      loop=sweep.loop, runtime_gains=sweep.runtime_gains)
            for i in range(0, sweep.n_draws, size)]


def merge_traces(results: list[BatchResult], controllers: tuple[str, ...], keep: int) -> tuple[Trace, ...]:
    """The `keep` worst runs of each controller over all batches."""
    out = []
    for name in controllers:
        mine = [t for r in results for t in r.traces if t.record.controller == name]
        mine.sort(key=lambda t: badness(t.record), reverse=True)
        out.extend(mine[:keep])
    return tuple(out)


def run_sweep(sweep: SweepSpec, executor: Executor, desc: str = "sweep") -> SweepResult:
    """Every draw × experiment × controller of the sweep on the executor's scheduler."""
    size = batch_size(sweep, executor.n_workers)
    tasks = tasks_of(sweep, size)
    started = time.perf_counter()
    results = executor.map(run_batch, tasks, desc)
    seconds = time.perf_counter() - started
    records = tuple(r for result in results for r in result.records)
    return SweepResult(records=records, traces=merge_traces(results, sweep.controllers, WORST_PER_CONTROLLER),
                       batches=len(tasks), batch_size=size, seconds=seconds,
                       run_samples=sweep.samples_per_draw() * sweep.n_draws, where=executor.describe())
