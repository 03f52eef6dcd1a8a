"""The PIV&F gains' order of magnitude from the cylinder's own hydraulics: where both tunings start.

A valve-controlled cylinder is, to a first approximation, an integrator of the valve command
(velocity ∝ command) behind the valve's lag and the hydraulic spring-mass mode:

- volts per m/s, c: at a steady speed without load, the orifice law (3) in both lands and the
  force balance A1·P1 = A2·P2 give the chamber pressures, hence u/ẋ = A1/(kq1·√(Ps − P1))
  extending and A1/(kq1·√(P1 − Pr)) retracting; c is their geometric mean;
- the hydraulic natural frequency ωh = √(βe·(A1²/V1 + A2²/V2)/m) at mid-stroke, with the
  rig's effective bulk modulus (oil, hoses and air) at mid pressure;
- the lag ahead of the cylinder, τ = the valve's (1/ωv first-order, 2ζ/ωn second-order) plus
  1.5 samples (hold and computation).

The position loop's bandwidth is bounded by the slower of the hydraulic mode and the lag,
ωb = 1/(1/ωh + τ), and the rules of thumb of a hydraulic position servo give the start:
SGP = c·ωb/6 (a loop gain of ωb/6, inside the proportional loop's ultimate gain of about ωb/5),
SGV = c/8 (velocity feedback that damps the mode), SGI = SGP·ωb (the integrator's corner at ωb),
SGVF = c + SGV (the command of the reference speed, with what the velocity feedback takes away),
SGAF = c·(τ + 0.3/ωh) (the lag's and the lightly damped mode's share of a change of speed).
These are orders of magnitude only (on the swing arm and a 63/36 mm cylinder the least-RMS gains
are within a factor of 3 of them); the searches of `tuning` and `vendor_tuning` start from them.

`coarse_substeps` is how finely the tunings' test runs integrate the rig: the fewest RK4 steps per
sample, at most the rig's own, for which the fastest rate of the rig at the tuning moves' speed
times the step is at most 1 (RK4 is stable to 2.8 and accurate to about 1e-3 per step there).
The rates: the hydraulic mode ωh, the valve's bandwidth, the LuGre bristles' σ0·v/Fc (the friction's
stiffest term while sliding at speed v), and the chambers' pressure-flow rate βe/V·∂Q/∂P of the
open valve (full command, mid pressure drop) at the smaller of the two mid-stroke volumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arcgen.hydraulics.model import PlantParams
from arcgen.sim.pid import PIVFGains
from arcgen.hydraulics.plant import Plant, PlantConfig

DELAY_SAMPLES = 1.5  # the zero-order hold's half sample and one sample of computation


@dataclass(frozen=True)
class Hydraulics:
    """What the start is made of, SI units."""

    volts_per_speed_extend: float  # V/(m/s)
    volts_per_speed_retract: float  # V/(m/s)
    omega_h: float  # rad/s: the hydraulic natural frequency at mid-stroke
    lag: float  # s: the valve's lag and the sampling delay
    omega_b: float  # rad/s: the bound on the position loop's bandwidth

    @property
    def volts_per_speed(self) -> float:
        return math.sqrt(self.volts_per_speed_extend * self.volts_per_speed_retract)


def hydraulics(geometry: PlantParams, plant: PlantConfig, dt: float) -> Hydraulics:
    """The cylinder's volts per m/s, hydraulic natural frequency and lag (module docstring)."""
    g = geometry
    ps = g.Ps if plant.Ps is None else float(plant.Ps)
    pr = g.Pr if plant.Pr is None else float(plant.Pr)
    ratio = g.A1 / g.A2
    alpha, gamma = (plant.kq1 / g.A1) ** 2, (plant.kq2 / g.A2) ** 2
    p1_extend = (alpha * ps + gamma * pr) / (alpha + gamma * ratio)  # α(Ps − P1) = γ(P1·A1/A2 − Pr)
    p1_retract = (alpha * pr + gamma * ps) / (alpha + gamma * ratio)  # α(P1 − Pr) = γ(Ps − P1·A1/A2)
    extend = g.A1 / (plant.kq1 * math.sqrt(max(ps - p1_extend, 1e-9 * (ps - pr))))
    retract = g.A1 / (plant.kq1 * math.sqrt(max(p1_retract - pr, 1e-9 * (ps - pr))))
    middle = 0.5 * (g.stroke[0] + g.stroke[1])
    v1, v2 = g.Vh1 + g.A1 * middle, g.Vh2 - g.A2 * middle
    beta = float(Plant(g, [plant]).bulk_modulus(np.array([0.5 * (ps + pr)]))[0])
    omega_h = math.sqrt(beta * (g.A1**2 / v1 + g.A2**2 / v2) / plant.mass)
    if plant.valve_hz is None:
        valve = 0.0
    elif plant.valve_order == 1:
        valve = 1.0 / (2.0 * math.pi * plant.valve_hz)
    else:
        valve = 2.0 * plant.valve_damping / (2.0 * math.pi * plant.valve_hz)
    lag = valve + DELAY_SAMPLES * dt
    return Hydraulics(extend, retract, omega_h, lag, 1.0 / (1.0 / omega_h + lag))


def coarse_substeps(geometry: PlantParams, plant: PlantConfig, dt: float, speed: float) -> int:
    """RK4 steps per sample for the tunings' test runs (module docstring)."""
    g = geometry
    h = hydraulics(geometry, plant, dt)
    rates = [h.omega_h]
    if plant.valve_hz is not None:
        rates.append(2.0 * math.pi * plant.valve_hz)
    if plant.friction == "lugre":
        rates.append(plant.sigma0 * speed / max(plant.Fc, 1e-9))
    ps = g.Ps if plant.Ps is None else float(plant.Ps)
    pr = g.Pr if plant.Pr is None else float(plant.Pr)
    middle = 0.5 * (g.stroke[0] + g.stroke[1])
    volume = min(g.Vh1 + g.A1 * middle, g.Vh2 - g.A2 * middle)
    drop = 0.25 * (ps - pr)
    flow = max(plant.kq1, plant.kq2) * plant.xv_limit / (2.0 * math.sqrt(drop))
    rates.append(plant.beta_e / volume * (flow + plant.Ctm + max(plant.Cem1, plant.Cem2)))
    return int(min(plant.substeps, max(1, math.ceil(max(rates) * dt - 1e-9))))


def start_gains(geometry: PlantParams, plant: PlantConfig, dt: float) -> PIVFGains:
    """The model-based PIV&F gains (module docstring)."""
    h = hydraulics(geometry, plant, dt)
    c = h.volts_per_speed
    sgp, sgv = c * h.omega_b / 6.0, c / 8.0
    return PIVFGains(SGP=sgp, SGI=sgp * h.omega_b, SGV=sgv, SGVF=c + sgv, SGAF=c * (h.lag + 0.3 / h.omega_h))
