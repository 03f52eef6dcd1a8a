"""The sampled closed loop of `arcgen.sim.closed_loop.simulate`, keeping only what a sweep needs.

`simulate` logs every state, measurement, command, θ̂ and z of every sample: 160 bytes per run
and sample, a gigabyte for a batch of 576 runs of the 11.7 s paper moves. A sweep needs the
tracking error and whether the valve command sat at its limit, so it runs the same `ClosedLoop`
and records those two (9 bytes per run and sample), with the same final status and divergence
flags: every run's numbers are the ones `simulate` gives (tests/sweep/test_sweep.py checks they are
equal to the last bit).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.model import PlantParams
from arcgen.sim.closed_loop import ClosedLoop, Run
from arcgen.sim.controllers import Controller
from arcgen.sim.experiments import saturated_samples
from arcgen.sim.sensors import SensorConfig


@dataclass(frozen=True)
class RunOutcome:
    """One run: the true tracking error x1 − x1d [m] at each of its samples, the samples whose
    command was at ±xv_limit, the controller's status bits (0 for a PID) and divergence."""

    error: np.ndarray
    saturated: np.ndarray
    status: int
    diverged: bool


def run_loop(runs: Sequence[Run], controllers: Mapping[str, Controller], geometry: PlantParams,
             sensors: SensorConfig, dt: float, xv_limit: float) -> list[RunOutcome]:
    """All runs together, as `simulate` runs them; outcomes in the order of `runs`."""
    loop = ClosedLoop(runs, controllers, geometry, sensors, dt)
    position = np.empty((len(runs), loop.n_steps))
    saturated = np.empty((len(runs), loop.n_steps), dtype=bool)

    def record(k: int, state: np.ndarray, y: np.ndarray, u: np.ndarray) -> None:
        position[:, k] = state[0]
        saturated[:, k] = saturated_samples(u, xv_limit)

    loop.run(record)
    return [RunOutcome(error=position[i, :m] - loop.ref[i, :m, 0], saturated=saturated[i, :m],
                       status=loop.status(i), diverged=bool(loop.frozen[i]))
            for i, m in enumerate(loop.lengths)]
