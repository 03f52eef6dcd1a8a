"""Tuning of the PIV&F gains: a seeded search over all five gains, frozen afterwards.

The paper's motion controller was tuned by the vendor's procedure; here the gains are those
that minimise the RMS tracking error of the slow move at nominal mass on the simulated plant,
with the same sensors, noise and trajectory the comparison uses. The search runs in log10 of
the gains: first the cross-entropy method (each generation draws `population` gain sets from a
normal distribution, seeded, simulates them together, and refits the distribution to the
`elite` best), then a compass search from the best set found. Everything is deterministic for a
given seed.

Results are cached as JSON keyed by a hash of everything that determines them (cylinder,
true plant, sensors, trajectory, Ts, settings). `pid_tuned.json` next to this module holds the
results for the shipped example, so that a first run does not have to repeat the search.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from arcgen.model import PlantParams
from arcgen.sim.closed_loop import Run, simulate
from arcgen.sim.pid import GAIN_NAMES, PIVF, PIVFGains
from arcgen.sim.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.shipped import lookup, shipped, store
from arcgen.sim.trajectory import JerkProfile

COMMITTED = "pid_tuned.json"
PROCEDURE = (
    "Search in log10 of all five gains (SGP, SGI, SGV, SGVF, SGAF) for the least RMS tracking error "
    "on the slow move at nominal mass, with the same plant, sensors and noise as the comparison: a "
    "seeded cross-entropy search (each generation simulates a population of gain sets and refits a "
    "normal distribution to the best few), then a compass search (±step on each gain, step halved "
    "when nothing improves). The best set is frozen for all experiments."
)


@dataclass(frozen=True)
class TuningSettings:
    """Search settings; bounds are log10 of the SI gains in the order of `GAIN_NAMES`."""

    seed: int = 1
    population: int = 24
    elite: int = 6
    generations: int = 14
    log10_lower: tuple[float, ...] = (1.0, 0.0, -1.0, 0.0, -2.0)
    log10_upper: tuple[float, ...] = (4.5, 4.5, 3.0, 3.0, 1.0)
    min_spread: float = 0.02
    polish_step: float = 0.1
    polish_min_step: float = 0.005
    polish_iterations: int = 14


@dataclass(frozen=True)
class TuningResult:
    """The frozen gains and how they were found."""

    key: str
    gains: PIVFGains
    rms_mm: float
    evaluations: int
    history_mm: tuple[float, ...]
    settings: TuningSettings
    noise_seed: int
    trajectory: str
    procedure: str = field(default=PROCEDURE, compare=False)

    def to_json(self) -> dict[str, object]:
        out = asdict(self)
        out["gains"] = asdict(self.gains)
        return out

    @classmethod
    def from_json(cls, data: dict) -> TuningResult:
        settings = TuningSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["settings"].items()})
        return cls(key=data["key"], gains=PIVFGains(**data["gains"]), rms_mm=data["rms_mm"],
                   evaluations=data["evaluations"], history_mm=tuple(data["history_mm"]),
                   settings=settings, noise_seed=data["noise_seed"], trajectory=data["trajectory"],
                   procedure=data["procedure"])


def tuning_key(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, trajectory: JerkProfile,
               dt: float, u_max: float, settings: TuningSettings, noise_seed: int) -> str:
    """A hash of every input of `tune_pid`."""
    blob = {
        # the cylinder only (optional keys unset: as before); the valve tuned against is the rig's
        "geometry": {k: v for k, v in asdict(geometry).items() if v is not None and k != "valve"},
        "plant": plant.describe(), "sensors": sensors.describe(),
        "trajectory": [trajectory.x0, list(trajectory.durations), list(trajectory.jerks)],
        "dt": dt, "u_max": u_max, "settings": asdict(settings), "noise_seed": noise_seed,
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


def rms_errors(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, trajectory: JerkProfile,
               dt: float, u_max: float, gains: list[PIVFGains], noise_seed: int) -> np.ndarray:
    """RMS tracking error [m] of each gain set on the trajectory; inf where the run diverged."""
    runs = [Run("tuning", "PID", trajectory, plant, noise_seed) for _ in gains]
    logs = simulate(runs, {"PID": PIVF(gains, dt, u_max)}, geometry, sensors, dt)
    return np.array([math.inf if log.diverged else float(np.sqrt(np.mean(log.error**2))) for log in logs])


def tune_pid(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, trajectory: JerkProfile,
             dt: float, u_max: float, settings: TuningSettings, noise_seed: int,
             progress: Callable[[str], None] | None = None) -> TuningResult:
    """The PIV&F gains with the least RMS error: cross-entropy search, then compass polish.

    Phase 1 (global): `generations` of the cross-entropy method (module docstring). Phase 2
    (local): from the best set, try ±step on each log10-gain (all ten in one batch), move to the
    best improvement, halve the step when none improves, stop below `polish_min_step`.
    """
    def evaluate(candidates: np.ndarray) -> np.ndarray:
        gains = [PIVFGains.from_array(10.0**c) for c in candidates]
        return rms_errors(geometry, plant, sensors, trajectory, dt, u_max, gains, noise_seed)

    def report(stage: str) -> None:
        history.append(best_rms * 1e3)
        if progress is not None:
            progress(f"PID tuning: {stage}, best RMS error {best_rms * 1e3:.4f} mm")

    rng = np.random.default_rng(settings.seed)
    lower, upper = np.array(settings.log10_lower), np.array(settings.log10_upper)
    mean, spread = (lower + upper) / 2.0, (upper - lower) / 4.0
    best_x, best_rms = mean, math.inf
    history: list[float] = []
    evaluations = 0
    for generation in range(settings.generations):
        draws = rng.standard_normal((settings.population - 1, len(GAIN_NAMES)))
        candidates = np.vstack((mean, np.clip(mean + spread * draws, lower, upper)))
        rms = evaluate(candidates)
        evaluations += len(candidates)
        order = np.argsort(rms, kind="stable")
        if rms[order[0]] < best_rms:
            best_rms, best_x = float(rms[order[0]]), candidates[order[0]]
        elite = candidates[order[: settings.elite]]
        mean = elite.mean(axis=0)
        spread = np.maximum(elite.std(axis=0), settings.min_spread)
        report(f"generation {generation + 1}/{settings.generations}")
    step = settings.polish_step
    directions = np.vstack((np.eye(len(GAIN_NAMES)), -np.eye(len(GAIN_NAMES))))
    for iteration in range(settings.polish_iterations):
        if step < settings.polish_min_step:
            break
        candidates = np.clip(best_x + step * directions, lower, upper)
        rms = evaluate(candidates)
        evaluations += len(candidates)
        i = int(np.argmin(rms))
        if rms[i] < best_rms:
            best_rms, best_x = float(rms[i]), candidates[i]
        else:
            step /= 2.0
        report(f"polish {iteration + 1} (step {step:g} decades)")
    key = tuning_key(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed)
    return TuningResult(key=key, gains=PIVFGains.from_array(10.0**best_x), rms_mm=best_rms * 1e3,
                        evaluations=evaluations, history_mm=tuple(history),
                        settings=settings, noise_seed=noise_seed, trajectory=trajectory.name)


def committed_results() -> dict[str, dict]:
    """The results shipped with the package, by key."""
    return shipped(COMMITTED)


def cached_or_tuned(cache_dir: Path, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig,
                    trajectory: JerkProfile, dt: float, u_max: float, settings: TuningSettings,
                    noise_seed: int, retune: bool = False,
                    progress: Callable[[str], None] | None = None) -> tuple[TuningResult, str]:
    """The tuning result for these inputs and where it came from ("committed", "cache", "tuned").

    A fresh result is written to `cache_dir/pid_<key>.json`.
    """
    key = tuning_key(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed)
    path = cache_dir / f"pid_{key}.json"
    found = None if retune else lookup(key, COMMITTED, path)
    if found is not None:
        return TuningResult.from_json(found[0]), found[1]
    result = tune_pid(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed, progress)
    store(result.to_json(), path)
    return result, "tuned"
