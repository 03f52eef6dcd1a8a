"""The sampled closed loop linearised: the margins of the generated law's loop on the simulated rig.

The loop of `closed_loop.simulate` — sensors, the generated step, the zero-order hold, the plant
(1)–(3) with its valve — without noise, quantisation and transducer offsets, and with θ̂ frozen
at θ0 (Γ = diag(0.01, 0.08) adapts far too slowly to take part in a 10 Hz loop), linearised by
central differences of those very functions about an operating point:

- `speed = 0`: at rest at x1 = 0 with the rest pressures of `Plant.initial_state` (LuGre friction
  is then its bristle spring σ0 with the damping σ1 + b);
- `speed ≠ 0`: cruising through x1 = 0 at that speed, with the steady flows of the orifice law (3)
  (leakage included) and the steady sliding friction b·v + g(v)·sign(v).

The state of the sampled loop is the plant's state and the velocity estimator's memory; the loop
is broken at the valve command, so L(z) = −C(zI − A)⁻¹B is the return ratio from the command the
valve receives to the one the law computes (negative-feedback convention: the loop is stable
when L's Nyquist plot does not encircle −1). `LoopMargins` reports its last gain crossover with
the phase margin there, the gain margin at the first phase crossover above it, and the
closed-loop mode (eigenvalue of A + BC) of largest modulus above 3 Hz, as a frequency and a
damping ratio (negative: the mode grows, a limit cycle in the saturating loop).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import fsolve

from arcgen.model import PlantParams
from arcgen.sim.plant import STATE_SIZE, Plant, PlantConfig
from arcgen.sim.sensors import SensorConfig, Sensors

#: perturbation of each plant state (x1, x2, P1, P2, xs, ẋs, zf) and of the estimator's memory
PLANT_STEPS = (1.0e-6, 1.0e-5, 1.0e3, 1.0e3, 1.0e-3, 1.0e-1, 1.0e-7)
MEMORY_STEPS = {"observer": (1.0e-6, 1.0e-5, 1.0e-3), "difference": (1.0e-6, 1.0e-5, 1.0e-5)}
COMMAND_STEP = 1.0e-3  # V
MODE_FLOOR_HZ = 3.0
SETTLE_SAMPLES = 3000  # samples of the estimator on the operating point's motion before linearising


@dataclass(frozen=True)
class LoopMargins:
    """Margins of L(z) and the dominant closed-loop mode (module docstring)."""

    crossover_hz: float | None
    phase_margin_deg: float | None
    gain_margin_db: float | None
    mode_hz: float
    mode_damping: float

    @property
    def stable(self) -> bool:
        return self.mode_damping > 0.0


def noiseless(sensors: SensorConfig) -> SensorConfig:
    """The sensors without noise, quantisation and offsets (the estimator kept)."""
    return dataclasses.replace(sensors, position_noise=0.0, position_resolution=0.0, pressure_noise=0.0,
                               pressure_resolution=0.0, pressure_offset=(0.0, 0.0))


def operating_point(geometry: PlantParams, rig: PlantConfig, speed: float) -> np.ndarray:
    """The plant state (7,) at rest at x1 = 0 (speed 0) or cruising through x1 = 0 at `speed` [m/s]."""
    plant = Plant(geometry, [rig])
    state = plant.initial_state(np.zeros(1))[:, 0]
    if speed == 0.0:
        return state
    ps, pr = float(plant.Ps[0]), float(plant.Pr[0])
    g = rig.Fc + (rig.Fs - rig.Fc) * math.exp(-((speed / rig.v_stribeck) ** 2))
    sliding = math.copysign(g, speed) if rig.friction == "lugre" else g * math.tanh(speed / rig.v_smooth)
    force = rig.b * speed + sliding - rig.load_force

    def root(dp: float) -> float:
        return float(plant._root(np.array([dp]))[0])

    def equations(z: np.ndarray) -> list[float]:
        p1, p2, xv = z[0] * 1.0e6, z[1] * 1.0e6, z[2]
        into_1, out_of_2 = (ps - p1, p2 - pr) if speed > 0 else (p1 - pr, ps - p2)
        leak = rig.Ctm * (p1 - p2)
        q1 = rig.kq1 * xv * root(into_1) - rig.Cem1 * (p1 - pr) - leak
        q2 = rig.kq2 * xv * root(out_of_2) + rig.Cem2 * (p2 - pr) - leak
        return [1.0e4 * (q1 - geometry.A1 * speed), 1.0e4 * (q2 - geometry.A2 * speed),
                1.0e-3 * (geometry.A1 * p1 - geometry.A2 * p2 - force)]

    guess = [state[2] / 1.0e6, state[3] / 1.0e6, math.copysign(1.0, speed)]
    p1, p2, xv = fsolve(equations, guess, xtol=1.0e-12)
    state[1], state[2], state[3], state[4] = speed, p1 * 1.0e6, p2 * 1.0e6, xv
    if rig.friction == "lugre":
        state[6] = sliding / rig.sigma0
    return state


class _Loop:
    """One sample of the noiseless loop for many columns at once (the state perturbed per column)."""

    def __init__(self, step: Any, geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float) -> None:
        self.step, self.geometry, self.rig, self.dt = step, geometry, rig, dt
        self.sensors = noiseless(sensors)
        self.theta0 = np.asarray(step.theta0, dtype=float)
        self.memory_size = 0 if self.sensors.exact else 3

    def sample(self, states: np.ndarray, ref: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next loop states with `command` held, the command the law computes) for states (n, R)."""
        n = states.shape[1]
        sensors = Sensors(self.sensors, self.dt, 2, [0] * n, self.geometry)
        sensors.memory = states[STATE_SIZE:]
        plant_state = states[:STATE_SIZE]
        y = sensors.measure(1, plant_state)
        law = self.step.step_batch(np.tile(ref, (n, 1)), y, np.tile(self.theta0, (n, 1)))
        advanced = Plant(self.geometry, [self.rig] * n).advance(0.0, plant_state, command, self.dt)
        return np.vstack((advanced, sensors.memory)), np.asarray(law.xv_raw, dtype=float)

    def settled_memory(self, state: np.ndarray) -> np.ndarray:
        """The estimator's memory after SETTLE_SAMPLES of the operating point's motion."""
        if self.memory_size == 0:
            return np.zeros(0)
        sensors = Sensors(self.sensors, self.dt, SETTLE_SAMPLES, [0], self.geometry)
        moving = state[:, None].copy()
        for k in range(SETTLE_SAMPLES):
            moving[0, 0] = state[0] + state[1] * (k - SETTLE_SAMPLES + 1) * self.dt
            sensors.measure(k, moving)
        return sensors.memory[:, 0]


def linearise(step: Any, geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float,
              speed: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the sampled loop broken at the valve command (module docstring)."""
    loop = _Loop(step, geometry, rig, sensors, dt)
    state = operating_point(geometry, rig, speed)
    x0 = np.concatenate((state, loop.settled_memory(state)))
    steps = np.array(PLANT_STEPS + (() if loop.memory_size == 0 else MEMORY_STEPS[loop.sensors.velocity]))
    n = len(x0)
    columns = np.tile(x0[:, None], (1, 2 * n + 2))
    for i in range(n):
        columns[i, 2 * i] += steps[i]
        columns[i, 2 * i + 1] -= steps[i]
    command = np.full(2 * n + 2, state[4])
    command[2 * n] += COMMAND_STEP
    command[2 * n + 1] -= COMMAND_STEP
    ref = np.array([state[0], speed, 0.0, 0.0])
    advanced, law = loop.sample(columns, ref, command)
    a = (advanced[:, 0:2 * n:2] - advanced[:, 1:2 * n:2]) / (2.0 * steps)
    c = (law[0:2 * n:2] - law[1:2 * n:2]) / (2.0 * steps)
    b = (advanced[:, 2 * n] - advanced[:, 2 * n + 1]) / (2.0 * COMMAND_STEP)
    return a, b, c


def margins(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float) -> LoopMargins:
    """Margins of L(z) = −C(zI − A)⁻¹B and the dominant closed-loop mode above MODE_FLOOR_HZ."""
    n = len(a)
    freqs = np.linspace(0.2, min(0.45 / dt, 100.0), 8000)
    eye = np.eye(n)
    loop = np.array([-(c @ np.linalg.solve(np.exp(2j * math.pi * f * dt) * eye - a, b)) for f in freqs])
    magnitude = np.abs(loop)
    down = np.nonzero((magnitude[:-1] >= 1.0) & (magnitude[1:] < 1.0))[0]
    crossover = phase_margin = gain_margin = None
    if len(down):
        j = down[-1]
        crossover = float(freqs[j])
        phase_margin = float(np.degrees(np.angle(-loop[j])))  # the angle from −1 to L, in (−180, 180]
        above = [k for k in range(j, len(freqs) - 1)
                 if loop[k].imag * loop[k + 1].imag <= 0.0 and loop[k].real < 0.0]
        if above:
            gain_margin = float(-20.0 * math.log10(magnitude[above[0]]))
    poles = np.linalg.eigvals(a + np.outer(b, c))
    oscillating = poles[np.angle(poles) > 2.0 * math.pi * MODE_FLOOR_HZ * dt]
    if len(oscillating):
        poles = oscillating
    z = poles[int(np.argmax(np.abs(poles)))]
    s = np.log(z) / dt
    damping = float(-s.real / abs(s)) if abs(s) > 0.0 else 0.0  # z = 1: an integrator, marginal
    return LoopMargins(crossover_hz=crossover, phase_margin_deg=phase_margin, gain_margin_db=gain_margin,
                       mode_hz=float(abs(s.imag) / (2.0 * math.pi)), mode_damping=damping)


def loop_margins(step: Any, geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float,
                 speed: float = 0.0) -> LoopMargins:
    """`margins` of the loop linearised at rest (speed 0) or cruising at `speed` [m/s]."""
    return margins(*linearise(step, geometry, rig, sensors, dt, speed), dt)
