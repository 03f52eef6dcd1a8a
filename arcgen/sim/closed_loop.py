"""The sampled closed loop: measure, command, hold, integrate — for a batch of runs at once.

At sample k (t = k·Ts) the sensors measure the true state, each controller computes its rows'
commands from the reference at t, and the plant integrates over [t, t + Ts] with the commands
held (zero-order hold). All runs advance together; a run shorter than the longest one continues
at its final reference, and its log is cut at its own duration.

This numpy loop is the reference: `arcgen.sim.compiled` runs the same loop in C (the default of
`arcgen sim`, `sweep` and `tune`; `--loop numpy` runs this one), and tests/sim/test_compiled_loop.py
pins the two together to 1e-9 mm.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.interface import THETA_NAMES, Y_NAMES
from arcgen.hydraulics.model import PlantParams
from arcgen.sim.controllers import Controller
from arcgen.hydraulics.plant import STATE_SIZE, Plant, PlantConfig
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
    step_status: np.ndarray | None = None  # each sample's status bits (the compiled loop records them)

    @property
    def error(self) -> np.ndarray:
        """Tracking error x1 − x1d of the true position [m]."""
        return self.state[:, 0] - self.ref[:, 0]


class ClosedLoop:
    """The batch of runs set up for one pass of the loop: references, plant, sensors, controllers reset.

    `run(record)` steps every sample k and calls `record(k, state, y, u)` with the true state
    (STATE_SIZE, R), the measurements (R, 4) and the held commands (R,) before integrating, so that a
    caller keeps what it needs: `simulate` every signal, a sweep only the error and the saturation.
    """

    def __init__(self, runs: Sequence[Run], controllers: Mapping[str, Controller], geometry: PlantParams,
                 sensors: SensorConfig, dt: float) -> None:
        self.runs, self.controllers, self.dt = runs, controllers, dt
        self.lengths = [round(r.trajectory.duration / dt) + 1 for r in runs]
        self.n_steps = max(self.lengths)
        self.t = np.arange(self.n_steps) * dt
        # (R, N, 4), or 5 where a reference is snap-limited (x1d⁽⁴⁾, arcgen.sim.snap): NaN then for
        # the others, which only a law that takes x1d⁽⁴⁾ refuses
        refs = [r.trajectory.evaluate(self.t) for r in runs]
        columns = max(v.shape[-1] for v in refs)
        self.ref = np.stack([np.pad(v, ((0, 0), (0, columns - v.shape[-1])), constant_values=np.nan)
                             for v in refs])
        self._plant = Plant(geometry, [r.plant for r in runs])
        self._sense = Sensors(sensors, dt, self.n_steps, [r.seed for r in runs], geometry)
        self.rows_of: dict[str, list[int]] = {}
        for i, r in enumerate(runs):
            self.rows_of.setdefault(r.controller, []).append(i)
        self.groups = {name: np.array(rows) for name, rows in self.rows_of.items()}
        for name, rows in self.groups.items():
            controllers[name].reset(len(rows))
        self.frozen = np.zeros(len(runs), dtype=bool)

    def run(self, record: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None],
            progress: Callable[[float], None] | None = None) -> None:
        """Measure, command, record, integrate over [t, t + Ts] with the commands held; a run whose
        state stops being finite is frozen at its last finite state and marked in `frozen`."""
        ref, dt, frozen = self.ref, self.dt, self.frozen
        u = np.zeros(len(self.runs))
        state = self._plant.initial_state(
            np.array([ref[i, 0, 0] if r.x0 is None else r.x0 for i, r in enumerate(self.runs)]))
        report_every = max(1, self.n_steps // 20)
        for k in range(self.n_steps):
            y = self._sense.measure(k, state)
            for name, rows in self.groups.items():
                u[rows] = self.controllers[name].command(ref[rows, k], y[rows])
            record(k, state, y, u)
            advanced = self._plant.advance(k * dt, state, u, dt)
            bad = ~np.all(np.isfinite(advanced), axis=0)
            if bad.any() or frozen.any():
                frozen |= bad
                advanced[:, frozen] = state[:, frozen]
            state = advanced
            if progress is not None and (k % report_every == 0 or k == self.n_steps - 1):
                progress((k + 1) / self.n_steps)

    def status(self, i: int) -> int:
        """Run i's controller status bits after the pass (0 for a controller without them, a PID)."""
        name = self.runs[i].controller
        status = getattr(self.controllers[name], "status", None)
        return 0 if status is None else int(status[self.rows_of[name].index(i)])


def simulate(
    runs: Sequence[Run],
    controllers: Mapping[str, Controller],
    geometry: PlantParams,
    sensors: SensorConfig,
    dt: float,
    progress: Callable[[float], None] | None = None,
) -> list[RunLog]:
    """Simulate all runs together and return their logs in the order given."""
    loop = ClosedLoop(runs, controllers, geometry, sensors, dt)
    adaptive = {name for name in loop.groups if getattr(controllers[name], "theta", None) is not None}
    n, n_steps = len(runs), loop.n_steps
    states = np.empty((n, n_steps, STATE_SIZE))
    measured = np.empty((n, n_steps, len(Y_NAMES)))
    commands = np.empty((n, n_steps))
    thetas = np.full((n, n_steps, len(THETA_NAMES)), np.nan)
    zs = np.full((n, n_steps, 2), np.nan)

    def record(k: int, state: np.ndarray, y: np.ndarray, u: np.ndarray) -> None:
        for name in adaptive:
            rows, controller = loop.groups[name], controllers[name]
            thetas[rows, k] = controller.theta
            zs[rows, k, 0] = controller.last.z2
            zs[rows, k, 1] = controller.last.z3
        states[:, k] = state.T
        measured[:, k] = y
        commands[:, k] = u

    loop.run(record, progress)
    logs = []
    for i, r in enumerate(runs):
        m = loop.lengths[i]
        is_adaptive = r.controller in adaptive
        logs.append(RunLog(
            run=r, t=loop.t[:m], ref=loop.ref[i, :m], state=states[i, :m], y=measured[i, :m], xv=commands[i, :m],
            theta=thetas[i, :m] if is_adaptive else None, z=zs[i, :m] if is_adaptive else None,
            status=loop.status(i), diverged=bool(loop.frozen[i]),
        ))
    return logs
