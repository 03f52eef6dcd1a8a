"""The sampled closed loop of `arcgen.sim.closed_loop.simulate`, keeping only what a sweep needs.

`simulate` logs every state, measurement, command, θ̂ and z of every sample: 160 bytes per run
and sample, a gigabyte for a batch of 576 runs of the 11.7 s paper moves. A sweep needs the
tracking error and whether the valve command sat at its limit, so this loop keeps those two
(9 bytes per run and sample) and the same final status and divergence flags. It steps the same
`Plant`, `Sensors` and controllers in the same order, so every run's numbers are the ones
`simulate` gives (tests/test_sweep_loop.py checks they are equal to the last bit).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.model import PlantParams
from arcgen.sim.closed_loop import Run
from arcgen.sim.controllers import Controller
from arcgen.sim.plant import Plant
from arcgen.sim.sensors import SensorConfig, Sensors


@dataclass(frozen=True)
class RunOutcome:
    """One run: the true tracking error x1 − x1d [m] at each of its samples, the samples whose
    command was at ±xv_limit, the controller's status bits (0 for a PID) and divergence."""

    error: np.ndarray
    saturated: np.ndarray
    status: int
    diverged: bool


def _sensors(config: SensorConfig, dt: float, n_steps: int, seeds: list[int], geometry: PlantParams) -> Sensors:
    """The sensors as `simulate` makes them (a `Sensors` that models the cylinder takes its geometry)."""
    if len(inspect.signature(Sensors).parameters) > 4:
        return Sensors(config, dt, n_steps, seeds, geometry)
    return Sensors(config, dt, n_steps, seeds)


def run_loop(runs: Sequence[Run], controllers: Mapping[str, Controller], geometry: PlantParams,
             sensors: SensorConfig, dt: float, xv_limit: float) -> list[RunOutcome]:
    """All runs together, as `simulate` runs them; outcomes in the order of `runs`."""
    lengths = [round(r.trajectory.duration / dt) + 1 for r in runs]
    n_steps = max(lengths)
    t = np.arange(n_steps) * dt
    ref = np.stack([r.trajectory.evaluate(t) for r in runs])  # (R, N, 4)
    plant = Plant(geometry, [r.plant for r in runs])
    sense = _sensors(sensors, dt, n_steps, [r.seed for r in runs], geometry)
    rows_of: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        rows_of.setdefault(r.controller, []).append(i)
    groups = {name: np.array(rows) for name, rows in rows_of.items()}
    for name, rows in groups.items():
        controllers[name].reset(len(rows))

    saturation = xv_limit * (1.0 - 1e-9)  # as run_metrics counts it
    n = len(runs)
    position = np.empty((n, n_steps))
    saturated = np.empty((n, n_steps), dtype=bool)
    u = np.zeros(n)
    frozen = np.zeros(n, dtype=bool)
    state = plant.initial_state(np.array([ref[i, 0, 0] if r.x0 is None else r.x0 for i, r in enumerate(runs)]))
    for k in range(n_steps):
        y = sense.measure(k, state)
        for name, rows in groups.items():
            u[rows] = controllers[name].command(ref[rows, k], y[rows])
        position[:, k] = state[0]
        saturated[:, k] = np.abs(u) >= saturation
        advanced = plant.advance(k * dt, state, u, dt)
        bad = ~np.all(np.isfinite(advanced), axis=0)
        if bad.any() or frozen.any():
            frozen |= bad
            advanced[:, frozen] = state[:, frozen]
        state = advanced

    outcomes = []
    for i, r in enumerate(runs):
        m = lengths[i]
        status = getattr(controllers[r.controller], "status", None)
        row_status = 0 if status is None else int(status[rows_of[r.controller].index(i)])
        outcomes.append(RunOutcome(error=position[i, :m] - ref[i, :m, 0], saturated=saturated[i, :m],
                                   status=row_status, diverged=bool(frozen[i])))
    return outcomes
