"""The sampled closed loop: measure, command, hold, integrate — for a batch of runs at once.

At sample k (t = k·Ts) the sensors measure the true state, each controller computes its rows'
commands from the reference at t, and the plant integrates over [t, t + Ts] with the commands
held (zero-order hold). All runs advance together; a run shorter than the longest one continues
at its final reference, and its log is cut at its own duration.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.interface import THETA_NAMES, Y_NAMES
from arcgen.model import PlantParams
from arcgen.sim.controllers import Controller
from arcgen.sim.plant import STATE_SIZE, Plant, PlantConfig
from arcgen.sim.sensors import SensorConfig, Sensors
from arcgen.sim.trajectory import Trajectory


@dataclass(frozen=True)
class Run:
    """One simulation: which experiment, which controller (a key of the controllers mapping).

    The cylinder starts at rest at `x0`, by default where the reference starts.
    """

    experiment: str
    controller: str
    trajectory: Trajectory
    plant: PlantConfig
    seed: int
    x0: float | None = None


@dataclass(frozen=True)
class RunLog:
    """A run's samples; `state` columns are those of the plant state (true values)."""

    run: Run
    t: np.ndarray
    ref: np.ndarray
    state: np.ndarray
    y: np.ndarray
    xv: np.ndarray
    theta: np.ndarray | None
    z: np.ndarray | None
    status: int
    diverged: bool

    @property
    def error(self) -> np.ndarray:
        """Tracking error x1 − x1d of the true position [m]."""
        return self.state[:, 0] - self.ref[:, 0]


def simulate(
    runs: Sequence[Run],
    controllers: Mapping[str, Controller],
    geometry: PlantParams,
    sensors: SensorConfig,
    dt: float,
    progress: Callable[[float], None] | None = None,
) -> list[RunLog]:
    """Simulate all runs together and return their logs in the order given."""
    lengths = [round(r.trajectory.duration / dt) + 1 for r in runs]
    n_steps = max(lengths)
    t = np.arange(n_steps) * dt
    ref = np.stack([r.trajectory.evaluate(t) for r in runs])  # (R, N, 4)
    plant = Plant(geometry, [r.plant for r in runs])
    sense = Sensors(sensors, dt, n_steps, [r.seed for r in runs], geometry)
    rows_of: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        rows_of.setdefault(r.controller, []).append(i)
    groups = {name: np.array(rows) for name, rows in rows_of.items()}
    for name, rows in groups.items():
        controllers[name].reset(len(rows))
    adaptive = {name for name in groups if getattr(controllers[name], "theta", None) is not None}

    n = len(runs)
    states = np.empty((n, n_steps, STATE_SIZE))
    measured = np.empty((n, n_steps, len(Y_NAMES)))
    commands = np.empty((n, n_steps))
    thetas = np.full((n, n_steps, len(THETA_NAMES)), np.nan)
    zs = np.full((n, n_steps, 2), np.nan)
    u = np.zeros(n)
    frozen = np.zeros(n, dtype=bool)
    state = plant.initial_state(np.array([ref[i, 0, 0] if r.x0 is None else r.x0 for i, r in enumerate(runs)]))
    report_every = max(1, n_steps // 20)
    for k in range(n_steps):
        y = sense.measure(k, state)
        for name, rows in groups.items():
            controller = controllers[name]
            u[rows] = controller.command(ref[rows, k], y[rows])
            if name in adaptive:
                thetas[rows, k] = controller.theta
                zs[rows, k, 0] = controller.last.z2
                zs[rows, k, 1] = controller.last.z3
        states[:, k] = state.T
        measured[:, k] = y
        commands[:, k] = u
        advanced = plant.advance(k * dt, state, u, dt)
        bad = ~np.all(np.isfinite(advanced), axis=0)
        if bad.any() or frozen.any():
            frozen |= bad
            advanced[:, frozen] = state[:, frozen]
        state = advanced
        if progress is not None and (k % report_every == 0 or k == n_steps - 1):
            progress((k + 1) / n_steps)

    logs = []
    for i, r in enumerate(runs):
        m = lengths[i]
        is_adaptive = r.controller in adaptive
        status = getattr(controllers[r.controller], "status", None)
        row_status = 0
        if status is not None:
            row_status = int(status[rows_of[r.controller].index(i)])
        logs.append(RunLog(
            run=r, t=t[:m], ref=ref[i, :m], state=states[i, :m], y=measured[i, :m], xv=commands[i, :m],
            theta=thetas[i, :m] if is_adaptive else None, z=zs[i, :m] if is_adaptive else None,
            status=row_status, diverged=bool(frozen[i]),
        ))
    return logs
