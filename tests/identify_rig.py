"""Simulated rigs for the identification tests: the project's own nonlinear plant (LuGre friction,
entrained air, laminar orifices, end stops, a lagging valve) under a simple position controller,
logged the way a rig logs: noisy, quantised sensors at a non-uniform sample rate.

A rig is drawn from a seed (`random_rig`); its parameters are the truth the tests compare with.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from arcgen.hydraulics.model import PlantParams
from arcgen.hydraulics.plant import Plant, PlantConfig
from arcgen.sim.trajectory import point_to_point

PSI = 6894.757293168
KQ1 = 0.1820 * 0.0254**3 / math.sqrt(PSI)  # the swing arm's nominal flow gains, SI
KQ2 = 0.1886 * 0.0254**3 / math.sqrt(PSI)


@dataclass(frozen=True)
class Rig:
    """The true plant, its sensors and its sampling."""

    plant: PlantConfig
    sigma_x: float
    x_step: float
    sigma_p: float
    p_step: float
    rate: float
    jitter: float
    seed: int


def random_rig(seed: int, valve_hz: float | None = None, sigma_x: float | None = None,
               sigma_p: float | None = None) -> Rig:
    """A rig drawn from `seed`; `valve_hz`, `sigma_x`, `sigma_p` override the draws."""
    rng = np.random.default_rng(seed)
    kq1 = KQ1 * rng.uniform(0.7, 1.3)
    fc = rng.uniform(100.0, 400.0)
    plant = PlantConfig(
        mass=rng.uniform(1500.0, 3000.0), friction="lugre", b=rng.uniform(300.0, 2000.0), Fc=fc,
        Fs=fc * rng.uniform(1.1, 1.5), v_stribeck=0.01, sigma0=5.0e5, sigma1=2.0e3,
        Ctm=rng.uniform(0.0, 3.0e-13), Cem1=1.0e-14, Cem2=1.0e-14, beta_e=rng.uniform(1.6e8, 4.0e8),
        air_fraction=rng.uniform(0.001, 0.01), kq1=kq1, kq2=kq1 * KQ2 / KQ1 * rng.uniform(0.9, 1.1),
        p_laminar=1.0e4, valve_hz=rng.uniform(10.0, 20.0), valve_order=1, xv_limit=10.0,
        end_stops=True)
    draws = rng.uniform(size=5)
    rate = 200.0 + 800.0 * draws[3]
    # RK4 steps of at most 0.6 ms: the bristles of the LuGre friction are the stiffest part
    plant = replace(plant, substeps=math.ceil(1.2 / (rate * 6.0e-4)))
    if valve_hz is not None:
        plant = replace(plant, valve_hz=valve_hz)
    return Rig(plant=plant,
               sigma_x=sigma_x if sigma_x is not None else 0.05e-3 + 0.25e-3 * draws[0],
               x_step=0.4 / 4096 if draws[1] < 0.5 else 0.4 / 65536,
               sigma_p=sigma_p if sigma_p is not None else 5.0e3 + 25.0e3 * draws[2],
               p_step=3000.0 * PSI / 4096,
               rate=rate, jitter=0.2 * draws[4], seed=seed)


@dataclass(frozen=True)
class Program:
    """What the rig runs for one log: u = kff·ẋd + kp·(xd − x) + extra(t), clamped to ±10 V."""

    name: str
    duration: float
    reference: Callable[[np.ndarray], np.ndarray]  # t -> (xd, ẋd)
    extra: Callable[[np.ndarray], np.ndarray] = lambda t: np.zeros_like(t)
    kp: float = 200.0


def moves(name: str, vmax: float, amax: float, positions: Sequence[float] = (-0.15, 0.15, -0.15),
          dwell: float = 0.6) -> Program:
    """Jerk-limited point-to-point moves under the position loop."""
    profile = point_to_point(name, tuple(positions), vmax=vmax, amax=amax, jmax=10.0 * amax,
                             dwell=dwell, dwell_start=0.3)
    return Program(name, profile.duration, lambda t: profile.evaluate(t)[:, :2])


def chirp(name: str, duration: float, amplitude: float = 0.03, f0: float = 0.3, f1: float = 4.0) -> Program:
    """A position chirp about the middle of the stroke."""
    k = (f1 - f0) / duration

    def reference(t: np.ndarray) -> np.ndarray:
        phase = 2.0 * math.pi * (f0 * t + 0.5 * k * t * t)
        w = 2.0 * math.pi * (f0 + k * t)
        ramp = np.minimum(t / 0.5, 1.0)
        return np.stack((amplitude * ramp * np.sin(phase), amplitude * ramp * w * np.cos(phase)), axis=-1)

    return Program(name, duration, reference)


def pulses(name: str, duration: float, amplitude: float = 2.0, width: float = 0.15) -> Program:
    """Open-loop valve pulses of alternating sign on top of a weak centring loop."""
    period = 4.0 * width

    def extra(t: np.ndarray) -> np.ndarray:
        phase = np.mod(t, 2.0 * period)
        return np.where(phase < width, amplitude, np.where((phase >= period) & (phase < period + width),
                                                           -amplitude, 0.0))

    return Program(name, duration, lambda t: np.zeros((len(t), 2)), extra, kp=40.0)


def standard_programs() -> list[Program]:
    """Closed-loop moves at three speeds, brisk starts and stops, a chirp and valve pulses."""
    return [
        moves("slow", 0.05, 0.5),
        moves("medium", 0.15, 1.5),
        moves("fast", 0.3, 3.0, dwell=0.4),
        chirp("chirp", 6.0),
        pulses("pulses", 4.0),
    ]


def short_programs() -> list[Program]:
    """The same kinds of motion in about 4 s each (what the tests can afford to simulate)."""
    return [
        moves("slow", 0.07, 0.7, positions=(-0.05, 0.05, -0.05), dwell=0.3),
        moves("medium", 0.15, 1.5, positions=(-0.12, 0.12, -0.12), dwell=0.3),
        moves("fast", 0.3, 3.0, positions=(-0.15, 0.15, -0.15), dwell=0.3),
        chirp("chirp", 4.0),
        pulses("pulses", 3.0),
    ]


def record(rig: Rig, geometry: PlantParams, programs: Sequence[Program]) -> list[dict[str, np.ndarray]]:
    """Run every program on the rig (one batch, one clock) and return the logs as columns."""
    rng = np.random.default_rng(rig.seed + 1000)
    duration = max(p.duration for p in programs)
    period = 1.0 / rig.rate
    steps = period * (1.0 + rig.jitter * rng.uniform(-1.0, 1.0, int(duration / period * 1.3) + 10))
    t = np.concatenate(([0.0], np.cumsum(steps)))
    t = t[t <= duration]
    n, r = len(t), len(programs)
    plant = Plant(geometry, [rig.plant] * r)
    refs = np.stack([p.reference(t) for p in programs])  # (R, N, 2)
    extras = np.stack([p.extra(t) for p in programs])
    kp = np.array([p.kp for p in programs])
    kff = geometry.A1 / (KQ1 * math.sqrt(0.5 * (geometry.Ps - geometry.Pr)))
    state = plant.initial_state(refs[:, 0, 0])
    noise = rng.standard_normal((3, r, n))
    out = np.empty((4, r, n))
    for k in range(n):
        x = _quantise(state[0] + rig.sigma_x * noise[0, :, k], rig.x_step)
        p1 = _quantise(state[2] + rig.sigma_p * noise[1, :, k], rig.p_step)
        p2 = _quantise(state[3] + rig.sigma_p * noise[2, :, k], rig.p_step)
        u = np.clip(kff * refs[:, k, 1] + kp * (refs[:, k, 0] - x) + extras[:, k], -10.0, 10.0)
        out[:, :, k] = (u, x, p1, p2)
        if k + 1 < n:
            state = plant.advance(t[k], state, u, t[k + 1] - t[k])
    logs = []
    for i, p in enumerate(programs):
        keep = t <= p.duration
        logs.append({"t": t[keep], "u": out[0, i, keep], "x1": out[1, i, keep], "P1": out[2, i, keep],
                     "P2": out[3, i, keep]})
    return logs


def _quantise(value: np.ndarray, step: float) -> np.ndarray:
    return np.round(value / step) * step


def write_log(path: Path, columns: dict[str, np.ndarray], order: Sequence[str] = ("t", "u", "x1", "P1", "P2")) -> Path:
    """A log as a rig writes it: a header, then one row per sample."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(order)
        for row in zip(*(columns[c] for c in order)):
            writer.writerow([repr(float(v)) for v in row])
    return path


def truth(rig: Rig) -> dict[str, float]:
    """The values the identification should find, SI; the valve's bandwidth in Hz."""
    p = rig.plant
    return {"kq1": p.kq1, "kq2": p.kq2, "beta_e": p.beta_e, "m": p.mass, "b": p.b, "Fc": p.Fc,
            "valve_hz": float(p.valve_hz) if p.valve_hz is not None else math.inf,
            "valve_order": p.valve_order, "valve_damping": p.valve_damping}


# The held-out rig: the roundtrip test's rig (seed 9173) with five properties changed, each
# of which also makes a one-property variant (`variant_rig`).
BASE_SEED = 9173
VARIANTS = ("valve", "noise", "leakage", "clock", "plant")


def variant_rig(changes: Sequence[str] = VARIANTS) -> tuple[Rig, float]:
    """The base rig with the named properties changed, and the share of samples its logs lose:
    - valve: a faster, second-order valve (30 Hz, damping 0.55) where the draw has a first-order one;
    - noise: twice the sensor noise;
    - leakage: an internal leakage of 1e-12 m³/(s·Pa) (0.3 l/min at 5 MPa) the model file lacks;
    - clock: timestamps with 35 % jitter, and 1 % of the samples lost (single ones and bursts);
    - plant: another mass (×1.4), flow gains (kq1 ×0.8, kq2 ×0.75) and friction (b ×2, Fc ×1.5)."""
    unknown = set(changes) - set(VARIANTS)
    if unknown:
        raise ValueError(f"unknown rig changes {sorted(unknown)}")
    rig = random_rig(BASE_SEED)
    p = rig.plant
    lost = 0.0
    if "valve" in changes:
        p = replace(p, valve_order=2, valve_hz=30.0, valve_damping=0.55)
    if "noise" in changes:
        rig = replace(rig, sigma_x=2.0 * rig.sigma_x, sigma_p=2.0 * rig.sigma_p)
    if "leakage" in changes:
        p = replace(p, Ctm=1.0e-12)
    if "clock" in changes:
        rig = replace(rig, jitter=0.35)
        lost = 0.01
    if "plant" in changes:
        p = replace(p, mass=1.4 * p.mass, kq1=0.8 * p.kq1, kq2=0.75 * p.kq2, b=2.0 * p.b, Fc=1.5 * p.Fc,
                    Fs=1.5 * p.Fs)
    return replace(rig, plant=p), lost


def lose_samples(columns: dict[str, np.ndarray], share: float, seed: int) -> dict[str, np.ndarray]:
    """The log with about `share` of its rows lost: half as single samples, half in bursts of 2-8."""
    if share <= 0.0:
        return columns
    rng = np.random.default_rng(seed)
    n = len(columns["t"])
    keep = np.ones(n, dtype=bool)
    keep[rng.choice(n, int(0.5 * share * n), replace=False)] = False
    while np.count_nonzero(~keep) < share * n:
        start = int(rng.integers(1, n - 10))
        keep[start:start + int(rng.integers(2, 9))] = False
    keep[0] = keep[-1] = True
    return {k: v[keep] for k, v in columns.items()}
