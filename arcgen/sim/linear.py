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
closed-loop mode (eigenvalue of A + BC): a growing one if there is one, at any frequency, else
the one of largest modulus above 3 Hz, as a frequency and a damping ratio (negative: the mode
grows, a limit cycle in the saturating loop).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import fsolve

from arcgen.hydraulics.model import PlantParams
from arcgen.hydraulics.plant import STATE_SIZE, Plant, PlantConfig
from arcgen.sim.sensors import SensorConfig, Sensors

#: perturbation of each plant state (x1, x2, P1, P2, xs, ẋs, zf) and of the estimator's memory
PLANT_STEPS = (1.0e-6, 1.0e-5, 1.0e3, 1.0e3, 1.0e-3, 1.0e-1, 1.0e-7)
MEMORY_STEPS = {"observer": (1.0e-6, 1.0e-5, 1.0e-3), "difference": (1.0e-6, 1.0e-5, 1.0e-5)}
COMMAND_STEP = 1.0e-3  # V
MODE_FLOOR_HZ = 3.0
Y_STEPS = (1.0e-6, 1.0e-5, 1.0e3, 1.0e3)  # perturbation of the measurement x1, x2, P1, P2
Y_NAMES = ("x1", "x2", "P1", "P2")
Y_STEP = {**dict(zip(Y_NAMES, Y_STEPS)), "xv_meas": 1.0e-4}  # V: a measured spool's
STATE_STEP = 1.0e-4  # perturbation of the law's own states (a spool estimate, V)
STATE_ITERATIONS = 3  # Newton steps to the law's states' fixed point at the operating point
SPOOL = 4  # the plant state that is the spool position xs
FREQUENCY_POINTS = 300  # of L's frequency response, log-spaced from FREQUENCY_LOW_HZ to 0.49/Ts
FREQUENCY_LOW_HZ = 0.5
MARGINAL = 1.0e-9  # |z − 1| below this: a marginal mode (see margins)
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
    p1, p2, xv = _solve(equations, guess)
    state[1], state[2], state[3], state[4] = speed, p1 * 1.0e6, p2 * 1.0e6, xv
    if rig.friction == "lugre":
        state[6] = sliding / rig.sigma0
    return state


def _solve(equations, guess: list[float]) -> np.ndarray:
    """fsolve without its RuntimeWarning on stderr: a point it cannot reach is an error."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        root, _, found, message = fsolve(equations, guess, xtol=1.0e-12, full_output=True)
    if found != 1 and max(abs(v) for v in equations(root)) > 1.0e-6:
        raise ValueError(f"no steady operating point at this speed ({message.strip()})")
    return root


class _Loop:
    """One sample of the noiseless loop for many columns at once (the state perturbed per column)."""

    def __init__(self, step: Any, geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float) -> None:
        self.step, self.geometry, self.rig, self.dt = step, geometry, rig, dt
        self.sensors = noiseless(sensors)
        self.theta0 = None if step is None else np.asarray(step.theta0, dtype=float)
        self.memory_size = 0 if self.sensors.exact else 3

    def plant_sample(self, states: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next loop states with `command` held, the measurements (n, 4)) for states (R, n)."""
        n = states.shape[1]
        sensors = Sensors(self.sensors, self.dt, 2, [0] * n, self.geometry)
        sensors.memory = states[STATE_SIZE:]
        plant_state = states[:STATE_SIZE]
        y = sensors.measure(1, plant_state)
        advanced = Plant(self.geometry, [self.rig] * n).advance(0.0, plant_state, command, self.dt)
        return np.vstack((advanced, sensors.memory)), np.asarray(y, dtype=float)

    def sample(self, states: np.ndarray, ref: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next loop states with `command` held, the command the law computes) for states (n, R)."""
        advanced, y = self.plant_sample(states, command)
        n = states.shape[1]
        law = self.step.step_batch(np.tile(ref, (n, 1)), y, np.tile(self.theta0, (n, 1)))
        return advanced, np.asarray(law.xv_raw, dtype=float)

    def settled_memory(self, state: np.ndarray) -> np.ndarray:
        """The estimator's memory after SETTLE_SAMPLES of the operating point's motion."""
        if self.memory_size == 0:
            return np.zeros(0)
        return _settled_memory(self.sensors, self.dt, self.geometry, tuple(float(v) for v in state)).copy()


@functools.lru_cache(maxsize=64)
def _settled_memory(sensors: SensorConfig, dt: float, geometry: PlantParams, state: tuple[float, ...]) -> np.ndarray:
    """`_Loop.settled_memory`, kept: the corners of a loop check share their operating points."""
    estimator = Sensors(sensors, dt, SETTLE_SAMPLES, [0], geometry)
    moving = np.array(state)[:, None]
    for k in range(SETTLE_SAMPLES):
        moving[0, 0] = state[0] + state[1] * (k - SETTLE_SAMPLES + 1) * dt
        estimator.measure(k, moving)
    return estimator.memory[:, 0]


@dataclass(frozen=True)
class LoopPlant:
    """The loop without the law about an operating point: x⁺ = A·x + B·u and y = y0 + M·x for
    the deviations x of the plant's and the estimator's states (module docstring)."""

    a: np.ndarray
    b: np.ndarray
    m: np.ndarray  # (4, n): ∂y/∂x
    y0: np.ndarray  # (4,): the measurement at the operating point
    ref: np.ndarray  # (4,): the reference there (x1d = x1, ẋ1d = the speed)
    dt: float
    spool: float = 0.0  # V: the valve's spool position there (a measured spool's reading)

    def measurement(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(y, ∂y/∂x) of the measurement entries `names`: x1, x2, P1, P2 from the sensors, xv_meas the
        spool position (a servovalve with spool feedback)."""
        rows, values = [], []
        for name in names:
            if name in Y_NAMES:
                rows.append(self.m[Y_NAMES.index(name)])
                values.append(self.y0[Y_NAMES.index(name)])
            elif name == "xv_meas":
                row = np.zeros(self.m.shape[1])
                row[SPOOL] = 1.0
                rows.append(row)
                values.append(self.spool)
            else:
                raise ValueError(f"the linearised loop has no measurement {name!r}")
        return np.array(values), np.array(rows)


def loop_plant(geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float,
               speed: float = 0.0) -> LoopPlant:
    """`LoopPlant` of the sampled loop at rest (speed 0) or cruising at `speed` [m/s]."""
    loop = _Loop(None, geometry, rig, sensors, dt)
    state = operating_point(geometry, rig, speed)
    x0 = np.concatenate((state, loop.settled_memory(state)))
    steps = np.array(PLANT_STEPS + (() if loop.memory_size == 0 else MEMORY_STEPS[loop.sensors.velocity]))
    n = len(x0)
    columns = np.tile(x0[:, None], (1, 2 * n + 3))
    for i in range(n):
        columns[i, 2 * i] += steps[i]
        columns[i, 2 * i + 1] -= steps[i]
    command = np.full(2 * n + 3, state[4])
    command[2 * n] += COMMAND_STEP
    command[2 * n + 1] -= COMMAND_STEP
    advanced, y = loop.plant_sample(columns, command)
    a = (advanced[:, 0:2 * n:2] - advanced[:, 1:2 * n:2]) / (2.0 * steps)
    m = ((y[0:2 * n:2] - y[1:2 * n:2]) / (2.0 * steps)[:, None]).T
    b = (advanced[:, 2 * n] - advanced[:, 2 * n + 1]) / (2.0 * COMMAND_STEP)
    return LoopPlant(a=a, b=b, m=m, y0=y[2 * n], ref=np.array([state[0], speed, 0.0, 0.0]), dt=dt,
                     spool=float(state[SPOOL]))


@dataclass(frozen=True)
class LawLinear:
    """The law linearised about an operating point, as a sampled controller: the command it
    computes u = ky·y + ks·s and the next value of its own states s⁺ = gy·y + gs·s, for deviations
    of the measurement entries `y_names` and of the states besides θ̂ (a spool estimate; θ̂ is
    frozen at θ0, module docstring). A law without such states has ks, gy, gs empty."""

    y_names: tuple[str, ...]
    ky: np.ndarray  # (ny,)
    ks: np.ndarray  # (ns,)
    gy: np.ndarray  # (ns, ny)
    gs: np.ndarray  # (ns, ns)

    def loop(self, plant: LoopPlant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of the loop broken at the valve command: the plant's and the law's states."""
        _, m = plant.measurement(self.y_names)
        ns = len(self.ks)
        if ns == 0:
            return plant.a, plant.b, self.ky @ m
        n = plant.a.shape[0]
        a = np.block([[plant.a, np.zeros((n, ns))], [self.gy @ m, self.gs]])
        return a, np.concatenate((plant.b, np.zeros(ns))), np.concatenate((self.ky @ m, self.ks))


def _evaluate(step: Any, arrays: dict[str, np.ndarray], states: list) -> tuple[np.ndarray, list[np.ndarray]]:
    """(xv_raw, [each state's next value]) of rows of `arrays`."""
    result = step.step_batch(**arrays)
    nexts = [np.asarray(getattr(result, f"{s.name}_next"), dtype=float).reshape(len(arrays["y"]), -1)
             for s in states]
    return np.asarray(result.xv_raw, dtype=float), nexts


def law_linear(step: Any, plant: LoopPlant) -> LawLinear:
    """`step` (a loaded build, or anything with its `input_names`, `entries`, `states`, `theta0` and
    `step_batch`, such as arcgen.sim.design's law at given gains) linearised at the operating point's
    measurement, θ̂ = its θ0: by central differences in each measurement
    entry and in each of its own states (those after θ̂), about the states' fixed point there."""
    names, states = step.input_names, list(step.states)[1:]
    theta = np.asarray(step.theta0, dtype=float)
    y_names = tuple(step.entries["y"])
    y0, _ = plant.measurement(y_names)
    ref_size = len(step.entries["ref"])
    ref = np.concatenate((plant.ref, np.zeros(ref_size - len(plant.ref))))
    sizes = [len(np.atleast_1d(s.init)) for s in states]
    ny, ns = len(y0), sum(sizes)
    y_steps = np.array([Y_STEP.get(n, 1.0e-4) for n in y_names])
    s_steps = np.full(ns, STATE_STEP)

    def columns(s0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """xv_raw and the next states at (y0, s0) and ± each step (rows: base, then pairs)."""
        rows = 1 + 2 * (ny + ns)
        y = np.tile(y0, (rows, 1))
        s = np.tile(s0, (rows, 1))
        for i in range(ny):
            y[1 + 2 * i, i] += y_steps[i]
            y[2 + 2 * i, i] -= y_steps[i]
        for j in range(ns):
            s[1 + 2 * (ny + j), j] += s_steps[j]
            s[2 + 2 * (ny + j), j] -= s_steps[j]
        arrays = {"ref": np.tile(ref, (rows, 1)), "y": y, "theta_hat": np.tile(theta, (rows, 1))}
        start = 0
        for state, size in zip(states, sizes):
            arrays[state.name] = s[:, start:start + size]
            start += size
        xv, nexts = _evaluate(step, {n: arrays[n] for n in names}, states)
        return xv, (np.hstack(nexts) if nexts else np.zeros((rows, 0)))

    steps = np.concatenate((y_steps, s_steps))
    s0 = np.concatenate([np.atleast_1d(np.asarray(st.init, dtype=float)) for st in states]) if states else np.zeros(0)
    for k in range(STATE_ITERATIONS + 1 if ns else 1):
        xv, nxt = columns(s0)
        dxv = (xv[1::2] - xv[2::2]) / (2.0 * steps)
        dnext = ((nxt[1::2] - nxt[2::2]) / (2.0 * steps)[:, None]).T  # (ns, ny + ns)
        if k < STATE_ITERATIONS and ns:
            # the law's own states at their fixed point for this measurement, s = f(y0, s): Newton
            s0 = s0 + np.linalg.solve(np.eye(ns) - dnext[:, ny:], nxt[0] - s0)
    return LawLinear(y_names, dxv[:ny], dxv[ny:], dnext[:, :ny], dnext[:, ny:])


def with_delay(a: np.ndarray, b: np.ndarray, c: np.ndarray, delay: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) with `delay` samples between the law's command and the valve (a shift register)."""
    for _ in range(delay):
        n = len(a)
        a = np.block([[a, b[:, None]], [np.zeros((1, n + 1))]])
        b = np.concatenate((np.zeros(n), [1.0]))
        c = np.concatenate((c, [0.0]))
    return a, b, c


def linearise(step: Any, geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float,
              speed: float = 0.0, delay: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the sampled loop broken at the valve command (module docstring)."""
    plant = loop_plant(geometry, rig, sensors, dt, speed)
    return with_delay(*law_linear(step, plant).loop(plant), delay)


def frequency_grid(dt: float) -> np.ndarray:
    """The angular frequencies [rad/s] of L's frequency response: FREQUENCY_LOW_HZ to 0.49/Ts."""
    return 2.0 * math.pi * np.geomspace(FREQUENCY_LOW_HZ, 0.49 / dt, FREQUENCY_POINTS)


def return_ratio(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float):
    """L(z) = −C(zI − A)⁻¹B as a python-control discrete-time state-space system."""
    import control

    return control.ss(a, b[:, None], -c[None, :], 0.0, dt)


def frequency_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float, name: str | None = None):
    """L(e^{jωTs}) on `frequency_grid` as a python-control FRD. Evaluated through A's eigenvectors,
    L = −Σ (C·v_i)(w_i·B)/(z − λ_i), when they are well conditioned (20× faster than python-control's
    per-frequency solve, the same to 1e-9 of |L|); by python-control otherwise."""
    import control

    omega = frequency_grid(dt)
    values, vectors = np.linalg.eig(a)
    if np.linalg.cond(vectors) < 1.0e8:
        z = np.exp(1j * omega * dt)
        weights = -(c @ vectors) * np.linalg.solve(vectors, b)
        return control.frd(weights @ (1.0 / (z[None, :] - values[:, None])), omega, dt=dt, name=name)
    return control.frd(return_ratio(a, b, c, dt), omega, name=name)


def margins(a: np.ndarray, b: np.ndarray, c: np.ndarray, dt: float) -> LoopMargins:
    """Margins of L(z) = −C(zI − A)⁻¹B and the dominant closed-loop mode above MODE_FLOOR_HZ."""
    import control

    response = frequency_response(a, b, c, dt)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(response, returnall=True)
    floor = 2.0 * math.pi * MODE_FLOOR_HZ
    poles = np.linalg.eigvals(a + np.outer(b, c))
    # a mode at z = 1 to rounding is a conserved quantity no input reaches (a state this rig does not
    # have, such as a first-order valve's spool rate; without leakage, the chambers' common pressure
    # level at rest): marginal, neither growing nor a mode of the loop
    poles = poles[np.abs(poles - 1.0) > MARGINAL]
    growing = poles[np.abs(poles) > 1.0 + MARGINAL]
    stable = len(growing) == 0
    # python-control's margin at a crossover is 180° + ∠L wrapped to (−180°, 180°]. Of a stable loop
    # the margin that matters is the phase lag that would bring L to −1 there, (180° + ∠L) mod 360°:
    # a crossover at ∠L = +70° (the model-based terms' lead at a light arm) is 250° from instability,
    # not −110°. An unstable loop keeps the signed value (the lead it lacks).
    crossings = [(float(p) % 360.0 if stable else float(p), float(w)) for p, w in
                 zip(np.atleast_1d(pm), np.atleast_1d(wgc)) if math.isfinite(w) and w >= floor]
    crossover = phase_margin = gain_margin = None
    if crossings:
        phase_margin, w = min(crossings)
        crossover = w / (2.0 * math.pi)
        above = [(float(wp), float(g)) for g, wp in zip(np.atleast_1d(gm), np.atleast_1d(wpc))
                 if math.isfinite(wp) and wp > w and g > 0]
        if above:
            gain_margin = float(20.0 * math.log10(min(above)[1]))
    oscillating = poles[np.angle(poles) > 2.0 * math.pi * MODE_FLOOR_HZ * dt]
    if len(growing):
        poles = growing
    elif len(oscillating):
        poles = oscillating
    z = poles[int(np.argmax(np.abs(poles)))]
    s = np.log(z) / dt
    damping = float(-s.real / abs(s)) if abs(s) > 0.0 else 0.0  # z = 1: an integrator, marginal
    return LoopMargins(crossover_hz=crossover, phase_margin_deg=phase_margin, gain_margin_db=gain_margin,
                       mode_hz=float(abs(s.imag) / (2.0 * math.pi)), mode_damping=damping)


def loop_margins(step: Any, geometry: PlantParams, rig: PlantConfig, sensors: SensorConfig, dt: float,
                 speed: float = 0.0, delay: int = 0) -> LoopMargins:
    """`margins` of the loop linearised at rest (speed 0) or cruising at `speed` [m/s]."""
    return margins(*linearise(step, geometry, rig, sensors, dt, speed, delay), dt)
