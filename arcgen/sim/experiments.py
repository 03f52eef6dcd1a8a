"""The experiments of the paper's §4 and their figures of merit.

Paper experiment (Figs. 3–6): point-to-point moves of the swing cylinder, jerk-limited with
jmax = 10·amax, between x = −0.15 m and +0.15 m and back (inside the stroke [−0.2, 0.2] m):
  - `slow`: vmax = 0.1 m/s, amax = 0.2 m/s², 0.5 s at rest first, 2 s after the first move and
    SETTLE_DWELL = 6 s after the last (15.7 s), so that the final error is measured once the
    controllers have settled (θ̂2 of the ARC needs several seconds to unlearn the sliding friction);
  - `slow_loaded`: the same with the 4000 kg equivalent mass of the 45 kg payload;
  - `fast`: vmax = 0.3 m/s, amax = 3 m/s², 0.5 s first, 1.5 s after each move (5.9 s).
Each experiment runs ARC, DRC and the motion controller with two tunings (PID: the vendor's
procedure, PID_best: the least-RMS search) on the same plant with the same sensor noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.interface import REF, REF_VALVE, REF_VALVE2
from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.closed_loop import Run, RunLog, simulate
from arcgen.sim.controllers import Controller
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import JerkProfile, Sinusoid, Trajectory, point_to_point

CONTROLLERS = ("ARC", "DRC", "PID", "PID_best")
POSITIONS = (-0.15, 0.15, -0.15)
LOADED_MASS = 4000.0  # kg, with the 45 kg payload (paper §4)
FINAL_WINDOW = 0.5  # s: the final error is the mean error over the last FINAL_WINDOW of a run
SETTLE_DWELL = 6.0  # s at rest after the slow move's last move
SINE_FREQUENCIES = (0.1, 0.2, 0.4)  # Hz
SINE_AMPLITUDE = 0.1  # m


@dataclass(frozen=True)
class Experiment:
    """One reference on one plant; all controllers see the noise drawn from `seed`."""

    name: str
    trajectory: Trajectory
    mass: float
    seed: int


FAST_VMAX = 0.3  # m/s: the fast move's cruise speed (ARC_SPEC §4)


@dataclass(frozen=True)
class Moves:
    """The paper's moves, or moves sized to another cylinder: where they go, how fast, with what payload."""

    positions: tuple[float, ...]
    slow: tuple[float, float, float]  # vmax [m/s], amax [m/s²], jmax [m/s³]
    fast: tuple[float, float, float]
    loaded_mass: float  # kg, the slow_loaded experiment's
    sized: bool  # False: the paper's moves, unchanged

    def describe(self) -> str:
        what = "sized to the model (the paper's do not fit it)" if self.sized else "the paper's"
        return (f"moves {what}: {' → '.join(f'{p * 1e3:.0f}' for p in self.positions)} mm; slow {self.slow[0]:.3g} m/s, "
                f"{self.slow[1]:.3g} m/s²; fast {self.fast[0]:.3g} m/s, {self.fast[1]:.3g} m/s²; payload "
                f"{self.loaded_mass:.4g} kg")


PAPER_MOVES = Moves(POSITIONS, (0.1, 0.2, 2.0), (FAST_VMAX, 3.0, 30.0), LOADED_MASS, False)


def speed_limit(spec: ModelSpec) -> float:
    """The no-load speed [m/s] with the valve fully open, the slower of extending and retracting:
    the orifice law (3) through both lands with the force balance A1·P1 = A2·P2 at constant speed."""
    p = spec.plant
    u = spec.controller.xv_max
    r = p.A2 / p.A1
    g1, g2 = (p.kq1 / p.A1) ** 2, (p.kq2 / p.A2) ** 2
    # extending: v = kq1·u·√(Ps − P1)/A1 = kq2·u·√(P2 − Pr)/A2 with P1 = r·P2 (gauge above Pr)
    p2 = (g1 * (p.Ps - p.Pr)) / (g2 + r * g1)
    extend = p.kq2 * u * max(p2, 0.0) ** 0.5 / p.A2
    # retracting: v = kq1·u·√(P1 − Pr)/A1 = kq2·u·√(Ps − P2)/A2 with P2 = P1/r
    p1 = (g2 * (p.Ps - p.Pr)) / (g1 + g2 / r)
    retract = p.kq1 * u * max(p1, 0.0) ** 0.5 / p.A1
    return min(extend, retract)


def moves(spec: ModelSpec | None = None) -> Moves:
    """The paper's moves when they fit the model (inside the stroke with 5 % to spare at each end, the
    fast cruise within 80 % of the valve's no-load speed, the payload inside the θ1 bound's mass),
    else moves sized to it: ±75 % of the half-stroke about its centre, the fast cruise at 77 % of the
    no-load speed (the paper's 0.3 of 0.39 m/s), the slow one a third of it, each reached in the paper's
    times (0.1 s, 0.5 s; jmax = 10·amax/s, ARC_SPEC §4), the payload the paper's 4000/2200 of the
    mass, within the bound."""
    if spec is None:
        return PAPER_MOVES
    lo, hi = spec.plant.stroke
    margin = 0.05 * (hi - lo)
    limit = speed_limit(spec)
    heaviest = spec.scaling.Sc3 * spec.plant.A1 / spec.controller.theta[0].min
    fits = (all(lo + margin <= x <= hi - margin for x in POSITIONS) and FAST_VMAX <= 0.8 * limit
            and spec.plant.m < LOADED_MASS <= heaviest * (1.0 + 1e-9))
    if fits:
        return PAPER_MOVES
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    positions = (centre - 0.75 * half, centre + 0.75 * half, centre - 0.75 * half)
    fast = float(f"{0.77 * limit:.2g}")
    slow = float(f"{fast / 3.0:.2g}")
    loaded = min(heaviest, spec.plant.m * LOADED_MASS / 2200.0)
    return Moves(positions, (slow, slow / 0.5, 10.0 * slow / 0.5), (fast, fast / 0.1, 10.0 * fast / 0.1),
                 float(f"{loaded:.3g}"), True)


# s: the time over which a snap-limited move's jerk ramps where the jerk-limited one jumps (the
# valve step's references; a tenth of the fast move's jerk phase)
SNAP_RISE = 0.01


def slow_move(spec: ModelSpec | None = None) -> Trajectory:
    """The slow point-to-point move: the paper's vmax = 0.1 m/s, amax = 0.2 m/s², jmax = 2 m/s³
    (or `moves(spec)`'s)."""
    m = moves(spec)
    v, a, j = m.slow
    return for_law(spec, point_to_point("slow", m.positions, vmax=v, amax=a, jmax=j, dwell=2.0, dwell_start=0.5,
                                        dwell_end=SETTLE_DWELL))


def fast_move(spec: ModelSpec | None = None) -> Trajectory:
    """The fast point-to-point move: the paper's vmax = 0.3 m/s, amax = 3 m/s², jmax = 30 m/s³ (or
    `moves(spec)`'s)."""
    m = moves(spec)
    v, a, j = m.fast
    return for_law(spec, point_to_point("fast", m.positions, vmax=v, amax=a, jmax=j, dwell=1.5, dwell_start=0.5))


def reference_order(spec: ModelSpec | None) -> int:
    """The highest derivative of x1d the law of `spec` takes (arcgen.hydraulics.interface): 3, the
    paper's; with the valve step 4 (x1d⁽⁴⁾) on a first-order valve, 5 (x1d⁽⁵⁾) on a second-order one."""
    if spec is None or spec.controller.valve_step is None:
        return len(REF) - 1
    return len(REF_VALVE if spec.plant.valve.order == 1 else REF_VALVE2) - 1


def for_law(spec: ModelSpec | None, move: JerkProfile) -> Trajectory:
    """`move` as the law of `spec` takes it: for the valve step, which differentiates the paper's
    command once per valve order, snap-limited (x1d⁽⁴⁾) with a first-order valve and
    crackle-limited (x1d⁽⁵⁾) with a second-order one, each order by a `SNAP_RISE` average; the
    jerk-limited move itself otherwise."""
    if spec is None or spec.controller.valve_step is None:
        return move
    from arcgen.sim.snap import smoothed

    smooth = smoothed(move, SNAP_RISE)
    return smooth if spec.plant.valve.order == 1 else smoothed(smooth, SNAP_RISE)  # the step needs plant.valve


def paper_experiments(spec: ModelSpec, seed: int) -> list[Experiment]:
    """slow, slow_loaded, fast (module docstring), sized to the model when the paper's do not fit it."""
    m = spec.plant.m
    slow = slow_move(spec)
    return [
        Experiment("slow", slow, m, seed),
        Experiment("slow_loaded", slow, moves(spec).loaded_mass, seed + 1),
        Experiment("fast", fast_move(spec), m, seed + 2),
    ]


def sine_experiments(spec: ModelSpec, seed: int) -> list[Experiment]:
    """x1d = −A·cos(2πft), A = 0.1 m, f = 0.1, 0.2, 0.4 Hz, two periods (at least 10 s)."""
    out = []
    for i, f in enumerate(SINE_FREQUENCIES):
        name = f"sine_{f:g}Hz"
        duration = max(2.0 / f, 10.0)
        out.append(Experiment(name, Sinusoid(name, 0.0, SINE_AMPLITUDE, f, duration), spec.plant.m, seed + i))
    return out


@dataclass(frozen=True)
class Case:
    """One run of a batch: an experiment's reference and noise seed, a controller, a true rig.

    The rig's mass is used as it is (the experiment's `mass` is not applied); `seed` overrides
    the experiment's noise seed when given.
    """

    experiment: Experiment
    controller: str
    rig: PlantConfig
    seed: int | None = None


LOOPS = ("numpy", "compiled")


def _simulate(spec: ModelSpec, runs: Sequence[Run], instances: Mapping[str, Controller], sensors: SensorConfig,
              progress: Callable[[float], None] | None, loop: str) -> list[RunLog]:
    """The runs in the numpy loop (`arcgen.sim.closed_loop.simulate`) or the compiled one
    (`arcgen.sim.compiled`, for generated C steps and the PID; the same numbers to rounding)."""
    if loop == "numpy":
        return simulate(runs, instances, spec.plant, sensors, spec.controller.Ts, progress)
    if loop != "compiled":
        raise ValueError(f"loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    from arcgen.sim import compiled

    logs = compiled.simulate_compiled(spec, runs, compiled.plans_of(instances), sensors, spec.controller.Ts)
    if progress is not None:
        progress(1.0)
    return logs


def simulate_cases(
    spec: ModelSpec,
    cases: Sequence[Case],
    controllers: Mapping[str, Callable[[int], Controller]],
    sensors: SensorConfig,
    progress: Callable[[float], None] | None = None,
    loop: str = "numpy",
) -> list[RunLog]:
    """Any (experiment, controller, rig) runs in one vectorised batch; logs in the order given.

    `controllers` maps a name to a factory taking the number of rows that controller runs; its
    rows are the cases naming it, in their order (a PIVF built with one gain set per row can so
    give every rig its own gains). The rigs must share their structure (`Plant`).
    """
    runs = [Run(c.experiment.name, c.controller, c.experiment.trajectory, c.rig,
                c.experiment.seed if c.seed is None else c.seed) for c in cases]
    counts: dict[str, int] = {}
    for c in cases:
        counts[c.controller] = counts.get(c.controller, 0) + 1
    instances = {name: controllers[name](n) for name, n in counts.items()}
    return _simulate(spec, runs, instances, sensors, progress, loop)


def run_experiments(
    spec: ModelSpec,
    experiments: Sequence[Experiment],
    controllers: Mapping[str, Callable[[int], Controller]],
    plant: PlantConfig,
    sensors: SensorConfig,
    progress: Callable[[float], None] | None = None,
    loop: str = "numpy",
) -> list[RunLog]:
    """Every controller on every experiment, all in one batch (`loop`: LOOPS).

    `controllers` maps a name to a factory taking the number of rows it will run; `plant` is the
    true plant, with its mass replaced by each experiment's.
    """
    runs = [
        Run(e.name, name, e.trajectory, dataclasses.replace(plant, mass=e.mass), e.seed)
        for e in experiments
        for name in controllers
    ]
    instances = {name: make(len(experiments)) for name, make in controllers.items()}
    return _simulate(spec, runs, instances, sensors, progress, loop)


def run_metrics(log: RunLog, xv_max: float = 10.0) -> dict[str, float | None]:
    """Errors of the true position in mm, the share of samples with the valve command at ±xv_max,
    and θ̂1 at the start and end (None for the PID).

    max |e| and RMS e over the whole run; max |e| while the reference cruises at its peak speed
    (None when it never does); the final error is |mean e| over the last 0.5 s (the offset that
    remains at rest); `diverged`: the plant's state stopped being finite (the run is frozen at its
    last finite state, so its errors say nothing).
    """
    e = log.error
    theta = log.theta
    speed = np.abs(log.ref[:, 1])
    cruise = (speed >= 0.99 * speed.max()) & (log.ref[:, 2] == 0.0) & (speed > 0.0)
    common = error_metrics(e, saturated_samples(log.xv, xv_max), log.t[1] - log.t[0])
    return {
        "max_abs_error_mm": common["max_abs_error_mm"],
        "cruise_max_error_mm": float(np.max(np.abs(e[cruise])) * 1e3) if cruise.any() else None,
        "final_error_mm": common["final_error_mm"],
        "rms_error_mm": common["rms_error_mm"],
        "saturated_fraction": common["saturated_fraction"],
        "theta1_initial": None if theta is None else float(theta[0, 0]),
        "theta1_final": None if theta is None else float(theta[-1, 0]),
        "diverged": bool(log.diverged),
    }


def saturated_samples(xv: np.ndarray, xv_max: float) -> np.ndarray:
    """The samples whose command is at ±xv_max (to 1e-9 of it: the step clamps to xv_max exactly)."""
    return np.abs(xv) >= xv_max * (1.0 - 1e-9)


def error_metrics(e: np.ndarray, saturated: np.ndarray, dt: float) -> dict[str, float]:
    """The metrics of a run's tracking error `e` [m] that `arcgen sim` and `arcgen sweep` both report,
    in mm: max |e| and RMS e over the run, the final error |mean e| over its last FINAL_WINDOW (the
    offset that remains at rest), and the share of `saturated` samples."""
    window = max(1, round(FINAL_WINDOW / dt))
    return {
        "max_abs_error_mm": float(np.max(np.abs(e)) * 1e3),
        "final_error_mm": float(abs(np.mean(e[-window:])) * 1e3),
        "rms_error_mm": float(np.sqrt(np.mean(e**2)) * 1e3),
        "saturated_fraction": float(np.mean(saturated)),
    }


def metrics_table(logs: Sequence[RunLog], xv_max: float = 10.0) -> dict[str, dict[str, dict[str, float | None]]]:
    """{experiment: {controller: run_metrics}} in the order of the logs."""
    table: dict[str, dict[str, dict[str, float | None]]] = {}
    for log in logs:
        table.setdefault(log.run.experiment, {})[log.run.controller] = run_metrics(log, xv_max)
    return table
