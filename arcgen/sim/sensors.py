"""What the controllers see: y = (x1, x2, P1, P2) measured at each sample (paper §4).

- Position: the cylinder's LVDT with white Gaussian noise and the quantisation of a 12-bit
  A/D over the stroke. The paper states a noise level "equivalent to 1 mm"; it is read here as a
  band of about ±0.5 mm, i.e. σ = 0.25 mm.
- Velocity, two estimators (`velocity`):
  - "observer": a pressure-aided observer. The measured piston force A1·P1 − A2·P2
    divided by the model file's mass drives a kinematic model, corrected by the measured
    position, with a third state for the acceleration it cannot explain (friction, load, a
    transducer offset, the wrong mass):
      x̂' = v̂ + l1·ε,  v̂' = F/m + â + l2·ε,  â' = l3·ε,  ε = x_meas − x̂,
    all three poles at −2π·observer_hz (l1 = 3ω, l2 = 3ω², l3 = ω³), one Euler step per sample
    with that sample's position and force (so v̂ leads the true velocity by about ẍ·Ts). The force
    term carries the acceleration without lag, so the estimate is not delayed by the filtering
    the position noise needs.
  - "difference": the backward difference of the measured position filtered by a second-order
    Butterworth low-pass (bilinear, prewarped), as the paper describes for high speeds. The
    default cut-off of `SensorConfig()`, 20 Hz, is the one of `CUTOFFS` with the least open-loop
    velocity error on the fast move (`velocity_errors`); the rig's, RIG_CUTOFF_HZ = 15 Hz, is
    the closed-loop choice below.
  The rig's estimate (`SensorConfig.rig()`) was chosen by closed-loop behaviour: ARC on slow,
  slow_loaded and fast, with the first-order 10 Hz and the second-order 15 Hz, ζ = 1 valve
  (noise seed 1), for the observer at 5, 10, 20, 40 Hz and the filtered difference at each cut-off
  of `CUTOFFS`. The choice is the candidate whose largest ratio of ARC's RMS error to the best
  candidate's, over those six runs, is least (the valve model is not known, so no run may be far
  off). On the law with θ3min for βe ≥ 2e8 Pa (ARC_SPEC §4 as revised): the 15 Hz filtered
  difference, within 1.08 of the best everywhere (20 Hz: 1.14, 40 Hz: 1.32, the 10 Hz observer
  1.63). With the earlier bound βe ≥ 1e8 the second-order valve made the loop cycle with a lagging
  filter and the choice was 40 Hz (the 20 Hz filter 12.8 times worse there); with the loop's margin
  restored, the less noisy filter wins.
- Pressures: Gaussian noise and 12-bit quantisation over a 0–3000 psi (20.7 MPa) range, plus
  a constant zero offset per transducer (`pressure_offset`): on the rig the head-end transducer
  reads 0.25 % of its full scale (7.5 psi) high, the rod-end one is exact. To the controller this
  is a constant force error of A1·7.5 psi ≈ 105 N (the rig's constant force-level disturbance).

Noise is drawn per run from its own seed before the run starts, so a run sees the same noise
whatever batch it is simulated in; runs that share a seed see identical noise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from arcgen.hydraulics import velocity
from arcgen.hydraulics.model import ModelSpec, PlantParams
from arcgen.hydraulics.velocity import RIG_CUTOFF_HZ, observer_gains
from arcgen.sim.trajectory import Trajectory

PSI = 6894.757293168
CUTOFFS = (10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 70.0)  # Hz, candidates for the velocity filter
PRESSURE_FULL_SCALE = 3000.0 * PSI
VELOCITY_ESTIMATORS = ("observer", "difference")


@dataclass(frozen=True)
class SensorConfig:
    """Noise (1σ), resolution and offsets in SI units; `exact` passes the true states through."""

    position_noise: float = 0.25e-3
    position_resolution: float = 0.4 / 4096
    pressure_noise: float = 20.0e3
    pressure_resolution: float = PRESSURE_FULL_SCALE / 4096
    velocity_cutoff_hz: float = 20.0
    exact: bool = False
    velocity: str = "difference"
    observer_hz: float = 10.0
    pressure_offset: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.velocity not in VELOCITY_ESTIMATORS:
            raise ValueError(f"velocity must be one of {', '.join(VELOCITY_ESTIMATORS)}, got {self.velocity!r}")

    @classmethod
    def rig(cls, spec: ModelSpec | None = None) -> SensorConfig:
        """The simulated rig's sensors: the filtered difference at RIG_CUTOFF_HZ, the head-end
        transducer 0.25 % FS high (module docstring). `SensorConfig()`: 20 Hz and no offset.

        With `spec`, the 12-bit transducers are sized to its cylinder: the position's full scale its
        stroke, the pressures' twice its supply (the swing arm's 0.4 m and 3000 psi: the same rig), and
        the velocity estimate's cut-off is its `controller.velocity_cutoff` when it gives one; with its
        `controller.velocity_observer` the estimate is the pressure-aided observer at that bandwidth."""
        position_fs, pressure_fs = 0.4, PRESSURE_FULL_SCALE
        if spec is not None:
            # the swing arm's own values to rounding: its rig exactly (the shipped tunings are keyed by it)
            sized = (spec.plant.stroke[1] - spec.plant.stroke[0], 2.0 * spec.plant.Ps)
            position_fs, pressure_fs = (d if abs(v / d - 1.0) < 1e-9 else v
                                        for v, d in zip(sized, (position_fs, pressure_fs)))
        cutoff = RIG_CUTOFF_HZ if spec is None or spec.controller.velocity_cutoff is None else spec.controller.velocity_cutoff
        config = cls(velocity="difference", velocity_cutoff_hz=cutoff, position_resolution=position_fs / 4096,
                     pressure_resolution=pressure_fs / 4096, pressure_offset=(0.0025 * pressure_fs, 0.0))
        if spec is not None and spec.controller.velocity_observer is not None:
            return dataclasses.replace(config, velocity="observer", observer_hz=spec.controller.velocity_observer)
        return config

    @property
    def full_scales(self) -> tuple[float, float]:
        """(position, pressure) full scale of the 12-bit transducers [m, Pa]."""
        return self.position_resolution * 4096, self.pressure_resolution * 4096

    @classmethod
    def ideal(cls) -> SensorConfig:
        """Exact states, as Theorem 1 assumes."""
        return cls(exact=True)

    def describe(self) -> dict[str, object]:
        return asdict(self)


def butterworth2(cutoff_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the discrete 2nd-order Butterworth low-pass, a[0] = 1 (bilinear, prewarped): the
    coefficients of the generated estimate's (arcgen.hydraulics.velocity), as arrays."""
    b, a = velocity.butterworth2(cutoff_hz, dt)
    return np.array(b), np.array(a)


class Sensors:
    """Measurements of R runs for `n_steps` samples of period dt; one seed per run.

    `model` (the model file's cylinder: A1, A2, m) is needed by the observer.
    """

    def __init__(self, config: SensorConfig, dt: float, n_steps: int, seeds: Sequence[int],
                 model: PlantParams | None = None) -> None:
        self.config = config
        self.dt = dt
        self.n = len(seeds)
        self.b, self.a = butterworth2(config.velocity_cutoff_hz, dt)
        if config.exact:
            return
        self.observer = config.velocity == "observer"
        if self.observer:
            if model is None:
                raise ValueError("the velocity observer needs the model's A1, A2 and m")
            self.gains = observer_gains(config.observer_hz)
            self.area = (model.A1, model.A2)
            self.inv_mass = 1.0 / model.m
            self.estimate = np.zeros((3, self.n))
        self.offset = np.array(config.pressure_offset, dtype=float)[:, None]
        noise = np.empty((3, self.n, n_steps))
        for i, seed in enumerate(seeds):
            rng = np.random.default_rng(seed)
            noise[:, i, :] = rng.standard_normal((3, n_steps))
        self.position_noise = noise[0] * config.position_noise
        self.pressure_noise = noise[1:] * config.pressure_noise
        self.previous = np.zeros(self.n)
        self.z1 = np.zeros(self.n)
        self.z2 = np.zeros(self.n)

    @property
    def memory(self) -> np.ndarray:
        """The velocity estimator's state between samples, (3, R): the observer's (x̂, v̂, â), or
        the filtered difference's (previous position, z1, z2); (0, R) for exact sensors."""
        if self.config.exact:
            return np.zeros((0, self.n))
        if self.observer:
            return self.estimate.copy()
        return np.stack((self.previous, self.z1, self.z2))

    @memory.setter
    def memory(self, value: np.ndarray) -> None:
        if self.config.exact:
            return
        value = np.array(value, dtype=float).reshape(3, self.n)
        if self.observer:
            self.estimate[:] = value
        else:
            self.previous, self.z1, self.z2 = value[0], value[1], value[2]

    @staticmethod
    def _quantise(value: np.ndarray, step: float) -> np.ndarray:
        return np.round(value / step) * step if step > 0 else value

    def measure(self, k: int, state: np.ndarray) -> np.ndarray:
        """y at sample k from the true state (6, R): shape (R, 4)."""
        if self.config.exact:
            return state[:4].T.copy()
        c = self.config
        x = self._quantise(state[0] + self.position_noise[:, k], c.position_resolution)
        pressures = self._quantise(state[2:4] + self.offset + self.pressure_noise[:, :, k], c.pressure_resolution)
        v = self._observe(k, x, pressures) if self.observer else self._difference(k, x)
        return np.stack((x, v, pressures[0], pressures[1]), axis=-1)

    def _difference(self, k: int, x: np.ndarray) -> np.ndarray:
        """Backward difference through the Butterworth low-pass (direct form II transposed)."""
        if k == 0:
            self.previous = x
        diff = (x - self.previous) / self.dt
        self.previous = x
        b, a = self.b, self.a
        v = b[0] * diff + self.z1
        self.z1 = b[1] * diff - a[1] * v + self.z2
        self.z2 = b[2] * diff - a[2] * v
        return v

    def _observe(self, k: int, x: np.ndarray, pressures: np.ndarray) -> np.ndarray:
        """One Euler step of the pressure-aided observer (module docstring) with this sample's
        position and force; returns the updated v̂ (the estimate for the coming interval)."""
        est = self.estimate
        if k == 0:
            est[0] = x
        l1, l2, l3 = self.gains
        error = x - est[0]
        force = self.area[0] * pressures[0] - self.area[1] * pressures[1]
        dt = self.dt
        est[0] = est[0] + dt * (est[1] + l1 * error)
        est[1] = est[1] + dt * (force * self.inv_mass + est[2] + l2 * error)
        est[2] = est[2] + dt * (l3 * error)
        return est[1].copy()


def velocity_errors(trajectory: Trajectory, config: SensorConfig, dt: float, seed: int,
                    cutoffs: Sequence[float]) -> dict[float, float]:
    """RMS error [m/s] of the filtered-difference velocity estimate for each cut-off [Hz].

    The cylinder is taken to follow the reference exactly, so the error is the estimator's own:
    noise let through plus the lag of the filter. Used to choose the cut-off without reference
    to any controller (the one with the least error on the fast move).
    """
    t = np.arange(round(trajectory.duration / dt) + 1) * dt
    ref = trajectory.evaluate(t)
    out = {}
    for cutoff in cutoffs:
        c = dataclasses.replace(config, velocity="difference", velocity_cutoff_hz=cutoff)
        sensors = Sensors(c, dt, len(t), [seed])
        # the measured positions of every sample at once, then the filter sample by sample on floats:
        # the operations of `measure`, in its order
        x = sensors._quantise(ref[:, 0] + sensors.position_noise[0], c.position_resolution).tolist()
        (b0, b1, b2), (_, a1, a2) = sensors.b.tolist(), sensors.a.tolist()
        previous, z1, z2 = x[0], 0.0, 0.0
        estimate = np.empty(len(t))
        for k, xk in enumerate(x):
            diff = (xk - previous) / dt
            previous = xk
            v = b0 * diff + z1
            z1 = b1 * diff - a1 * v + z2
            z2 = b2 * diff - a2 * v
            estimate[k] = v
        out[cutoff] = float(np.sqrt(np.mean((estimate - ref[:, 1]) ** 2)))
    return out
