"""The loop check: the generated law's margins at every corner of what its model leaves unknown.

The paper's law neglects the servovalve, and the projection bounds multiply its gains: in the
constant-gain form the pressure loop's gain at rest is about kp + k2·θ1/θ1min + k3·θ3/θ3min
(ARC_SPEC §4), so θ1min and θ3min set the loop's speed as much as kp, k2, k3 do, and the valve
decides whether that speed is stable. This module answers the question for a build:

- the law as built: the build's own step (its Python backend), with θ̂ at θ0, its projection
  and its flow inverse, not a re-derivation;
- in closed loop with the controller's own model (6) (`PlantConfig.ideal`: its friction,
  leakage and flow gains, constant βe, no end stops), whose true θ1 and θ3 are each corner's
  (m = Sc3·A1/θ1, βe = θ3·Vh·√Sc3/(Sc4·kq1)), the declared valve (`plant.valve`; the paper's
  first-order 10 Hz when the model file gives none, said so), the zero-order hold, one sample
  of computation delay and the velocity estimate the simulator uses (`SensorConfig.rig`);
- at rest and cruising at the fast move's speed both ways, at θ1min, nominal θ1 and θ1max and
  at both θ3 bounds: 18 corners a valve.

Each corner gives the crossover, the phase and gain margins and the dominant closed-loop mode
(arcgen.sim.linear, python-control's margins). `arcgen build` prints one line with the worst
corner, a warning when its phase margin is below WARN_PHASE_MARGIN or a mode grows, the whole
table with `--margins`, and records the table in the manifest (`loop_check`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.model import ModelSpec, ValveSpec, nominal_theta

WARN_PHASE_MARGIN = 30.0  # degrees
DEFAULT_VALVE = ValveSpec(1, 10.0)  # the paper's "bandwidth around 10 Hz", when the model gives none
DELAY_SAMPLES = 1
THETA1_CORNERS = ("min", "nominal", "max")
THETA3_CORNERS = ("min", "max")


@dataclass(frozen=True)
class Corner:
    """One corner: which θ1 and θ3 the plant has, its speed [m/s] and its valve."""

    theta1: str
    theta3: str
    speed: float
    valve: ValveSpec

    def label(self) -> str:
        where = "at rest" if self.speed == 0.0 else f"{self.speed:+.2g} m/s"
        return f"θ1 {self.theta1}, θ3 {self.theta3}, {where}, {self.valve.describe()}"

    def theta(self, spec: ModelSpec) -> tuple[float, float]:
        """(θ1, θ3) of this corner."""
        t1, t3 = spec.controller.theta[0], spec.controller.theta[2]
        nominal = nominal_theta(spec.plant, spec.scaling)
        theta1 = {"min": t1.min, "nominal": nominal[0], "max": t1.max}[self.theta1]
        theta3 = {"min": t3.min, "nominal": nominal[2], "max": t3.max}[self.theta3]
        return theta1, theta3


@dataclass(frozen=True)
class CornerMargins:
    corner: Corner
    margins: object  # arcgen.sim.linear.LoopMargins

    @property
    def phase_margin(self) -> float:
        """The phase margin, +inf when the loop has no gain crossover above 3 Hz."""
        pm = self.margins.phase_margin_deg
        return math.inf if pm is None else pm

    def badness(self) -> tuple[int, float]:
        """Sorts a growing mode first (least damped first), then the least phase margin."""
        if not self.margins.stable:
            return (1, -self.margins.mode_damping)
        return (0, -self.phase_margin)


@dataclass(frozen=True)
class LoopCheck:
    """The margins of every corner, and whether the valve was the model file's."""

    rows: tuple[CornerMargins, ...]
    valve_declared: bool

    @property
    def worst(self) -> CornerMargins:
        return max(self.rows, key=CornerMargins.badness)

    def passes(self, phase_margin: float = WARN_PHASE_MARGIN) -> bool:
        return all(r.margins.stable and r.phase_margin >= phase_margin for r in self.rows)

    def summary(self) -> str:
        """One line: the worst corner's margins and where it is."""
        w = self.worst
        m = w.margins
        pm = "no crossover above 3 Hz" if m.phase_margin_deg is None else f"phase margin {m.phase_margin_deg:+.1f}°"
        at = "" if m.crossover_hz is None else f" at {m.crossover_hz:.1f} Hz"
        mode = f"mode {m.mode_hz:.1f} Hz, ζ {m.mode_damping:+.3f}"
        valve = "" if self.valve_declared else " (no plant.valve: assumed the paper's first-order 10 Hz)"
        return f"loop check: worst of {len(self.rows)} corners: {pm}{at}, {mode}, at {w.corner.label()}{valve}"

    def warning(self) -> str | None:
        """The warning line when the worst phase margin is below WARN_PHASE_MARGIN or a mode grows."""
        w = self.worst
        if w.margins.stable and w.phase_margin >= WARN_PHASE_MARGIN:
            return None
        what = ("a closed-loop mode grows (a limit cycle on the rig)" if not w.margins.stable
                else f"phase margin {w.phase_margin:.1f}° < {WARN_PHASE_MARGIN:g}°")
        return (f"warning: {what} at {w.corner.label()}; the bounds θ1min, θ3min multiply k2 and k3 "
                f"(ARC_SPEC §4): run `arcgen design` for gains with margin at every corner, or narrow the bounds")

    def table(self) -> str:
        """Every corner, one line each."""
        lines = [f"{'corner':<58} {'crossover':>9} {'phase':>8} {'gain':>8} {'mode':>8} {'damping':>8}"]
        for r in self.rows:
            m = r.margins
            lines.append(f"{r.corner.label():<58} {_opt(m.crossover_hz, '{:.1f} Hz'):>9} "
                         f"{_opt(m.phase_margin_deg, '{:+.1f}°'):>8} {_opt(m.gain_margin_db, '{:.1f} dB'):>8} "
                         f"{m.mode_hz:>5.1f} Hz {m.mode_damping:>+8.3f}")
        return "\n".join(lines)

    def as_json(self) -> dict:
        """The table for the manifest, rounded to what the linearisation resolves."""
        def r(value: float | None, digits: int) -> float | None:
            return None if value is None else round(float(value), digits)

        return {
            "delay_samples": DELAY_SAMPLES, "valve_declared": self.valve_declared,
            "warn_below_deg": WARN_PHASE_MARGIN, "worst": self.worst.corner.label(),
            "corners": [{"corner": c.corner.label(), "crossover_hz": r(c.margins.crossover_hz, 1),
                         "phase_margin_deg": r(c.margins.phase_margin_deg, 1),
                         "gain_margin_db": r(c.margins.gain_margin_db, 1), "mode_hz": r(c.margins.mode_hz, 1),
                         "mode_damping": r(c.margins.mode_damping, 3)} for c in self.rows],
        }


def _opt(value: float | None, form: str) -> str:
    return "-" if value is None else form.format(value)


@dataclass(frozen=True)
class PressureLoop:
    """K = θ3·|∂α3/∂PL| [rad/s] at rest, nominal (the crossover of the loop without valve), and its two
    parts [1/s, before the factor θ3]: k3/θ3min from α3's robust term, θ̂1·|∂α2/∂x2|/θ̂3 from α̇2c."""

    gain: float
    theta3: float
    from_k3: float
    from_alpha2_rate: float


def at_rest(step, y: tuple[float, ...]) -> dict[str, tuple[float, ...]]:
    """The arrays of one call of a loaded step at rest (the reference 0) with the measurement
    `y` = (x1, x2, P1, P2) (a measured spool reads 0) and every state at its initial value."""
    arrays = {"ref": (0.0,) * step.sizes["ref"], "y": tuple(y) + (0.0,) * (step.sizes["y"] - len(y))}
    for state in step.states:
        arrays[state.name] = tuple(float(v) for v in state.init)
    return arrays


def pressure_loop(spec: ModelSpec, step) -> PressureLoop:
    """The pressure loop's gain of the loaded build `step` at nominal conditions: rest at x1 = 0,
    the rest pressures A1·P1 = A2·P2 with P1 + P2 = Ps + Pr, θ̂ = θ0; ∂α3/∂PL by a central
    difference of the step in P1, the k3 part from the gains, the α̇2c part the rest. Which gains
    and bounds set the loop: K ≈ θ3·(k3/θ3min + (kp/θ̂1 + k2/θ1min)·θ̂1/θ̂3) in the constant form."""
    p, c = spec.plant, spec.controller
    total = p.Ps + p.Pr
    p1, p2 = p.A2 * total / (p.A1 + p.A2), p.A1 * total / (p.A1 + p.A2)
    delta = 1.0e-4 * (p.Ps - p.Pr)
    high = step.step(**at_rest(step, (0.0, 0.0, p1 + delta, p2))).alpha3
    low = step.step(**at_rest(step, (0.0, 0.0, p1 - delta, p2))).alpha3
    slope = abs(float(high) - float(low)) / (2.0 * delta / spec.scaling.Sc3)
    theta3 = nominal_theta(p, spec.scaling)[2]
    from_k3 = c.k3 / c.theta[2].min
    return PressureLoop(gain=theta3 * slope, theta3=theta3, from_k3=from_k3, from_alpha2_rate=slope - from_k3)


def valves_of(spec: ModelSpec) -> tuple[tuple[ValveSpec, ...], bool]:
    """The valves to check: the model file's, or the paper's 10 Hz first-order one (declared?)."""
    return ((spec.plant.valve,), True) if spec.plant.valve is not None else ((DEFAULT_VALVE,), False)


def corners(spec: ModelSpec, valves: Sequence[ValveSpec], speeds: Sequence[float] | None = None) -> list[Corner]:
    """Every corner: θ1 × θ3 × speed × valve."""
    from arcgen.sim.experiments import moves

    cruise = moves(spec).fast[0]
    speeds = (0.0, cruise, -cruise) if speeds is None else speeds
    return [Corner(t1, t3, v, valve) for valve in valves for v in speeds
            for t1 in THETA1_CORNERS for t3 in THETA3_CORNERS]


def corner_rig(spec: ModelSpec, corner: Corner):
    """The controller's own model (6) with the corner's θ1, θ3 and valve, as a simulated plant."""
    from arcgen.hydraulics.plant import PlantConfig, valve_fields

    p, sc = spec.plant, spec.scaling
    theta1, theta3 = corner.theta(spec)
    mass = sc.Sc3 * p.A1 / theta1
    beta_e = theta3 * p.Vh * math.sqrt(sc.Sc3) / (sc.Sc4 * p.kq1)
    return PlantConfig.ideal(spec, mass=mass, beta_e=beta_e).replace(**valve_fields(corner.valve))


class CornerPlants:
    """The gain-independent part of every corner's loop (arcgen.sim.linear.LoopPlant), computed
    once: a design evaluates many gains against the same corners."""

    def __init__(self, spec: ModelSpec, corner_list: Sequence[Corner]) -> None:
        from arcgen.sim.linear import loop_plant
        from arcgen.sim.sensors import SensorConfig

        self.spec, self.corners = spec, tuple(corner_list)
        sensors, dt = SensorConfig.rig(spec), spec.controller.Ts
        self.plants = [loop_plant(spec.plant, corner_rig(spec, c), sensors, dt, c.speed) for c in self.corners]

    def margins(self, i: int, law):
        """LoopMargins of corner i for the law linearised there (arcgen.sim.linear.LawLinear)."""
        from arcgen.sim.linear import margins, with_delay

        plant = self.plants[i]
        return margins(*with_delay(*law.loop(plant), DELAY_SAMPLES), plant.dt)

    def stable(self, i: int, law) -> bool:
        """Whether corner i's closed loop has every mode inside the unit circle (no margins computed)."""
        from arcgen.sim.linear import MARGINAL, with_delay

        a, b, c = with_delay(*law.loop(self.plants[i]), DELAY_SAMPLES)
        return bool(np.all(np.abs(np.linalg.eigvals(a + np.outer(b, c))) <= 1.0 + MARGINAL))

    def law_rows(self, step) -> list:
        """`step` linearised at every corner's operating point (LawLinear; equal for corners of one
        speed and valve order, so computed once for each)."""
        from arcgen.sim.linear import law_linear

        cache: dict[tuple, object] = {}
        rows = []
        for plant in self.plants:
            key = (tuple(plant.y0), tuple(plant.ref), plant.spool)
            if key not in cache:
                cache[key] = law_linear(step, plant)
            rows.append(cache[key])
        return rows


def check_step(spec: ModelSpec, step, valves: Sequence[ValveSpec] | None = None) -> LoopCheck:
    """The margins of `step` (a loaded build of `spec`) at every corner (module docstring)."""
    declared = True
    if valves is None:
        valves, declared = valves_of(spec)
    plants = CornerPlants(spec, corners(spec, valves))
    rows = plants.law_rows(step)
    return LoopCheck(tuple(CornerMargins(c, plants.margins(i, rows[i])) for i, c in enumerate(plants.corners)),
                     valve_declared=declared)


def check_build(spec: ModelSpec, build_dir, valves: Sequence[ValveSpec] | None = None) -> LoopCheck:
    """`check_step` of the build in `build_dir` (its Python backend)."""
    from arcgen.runtime import load

    return check_step(spec, load(build_dir, backend="python"), valves)
