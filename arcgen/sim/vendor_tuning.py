"""The motion controller tuned the way a technician tunes it with the vendor's servo tuner.

The paper's PIV&F gains were "obtained by strictly following the gain tuning process stated in
the Servo Tuner User Guide". That guide's process, as a technician carries it out on a
hydraulic axis, with the scope trace of a small position step or of a trapezoidal move:

1. Proportional gain. All gains at 0, then SGP raised step by step (×1.25) on 10 mm position
   steps until the response rings without dying out (1 s after the step the position still
   swings to and fro, by more than 5 % of the step); SGP is set to half that ultimate gain.
2. Velocity feedback. SGV raised step by step (×1.5) until the step's overshoot is at most
   5 %, keeping the first value that gets there.
3. Proportional gain again. With that damping, SGP raised step by step (×1.25) while the step
   still settles (no ringing) with at most 5 % overshoot, and the last such value kept; or, if
   the step is not clean yet, lowered step by step until it is.
4. Integral gain. SGI raised step by step (×2) while the step keeps at most 10 % overshoot
   and no ringing; the last such value is halved (the guide's margin against load changes).
5. Velocity feed-forward. On a trapezoidal move out and back (−0.15 → +0.15 → −0.15 m at
   0.1 m/s, 0.2 m/s², the axis's own stroke), SGVF chosen on a grid so that the following error
   during the constant-velocity parts is closest to zero in both directions (the larger of the
   two mean following errors is the least): a single-rod cylinder needs more volts per m/s
   retracting than extending (A2/(kq2·√(Ps − P2)) against A1/(kq1·√(Ps − P1)): on the swing arm
   at 0.1 m/s, 26.5 against 18.9 V/(m/s) by the orifice law), so one SGVF can null only one
   direction, and the technician balances the two on the trace.
6. Acceleration feed-forward. On the same move, SGAF chosen on a grid for the least peak
   error during the acceleration and deceleration parts of both directions.

The technician judges the trace, not a figure of merit over the experiments; the gains are
then frozen. Here each step is one batch of simulations of the candidate gains on the
simulated rig, judged on the true position (the technician's averaging eye). Results are
cached by a hash of the rig, the sensors and the settings; `pid_vendor.json` next to this
module holds the result for the shipped example.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from arcgen.model import PlantParams
from arcgen.sim.closed_loop import Run, RunLog, simulate
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.sim.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.shipped import lookup, shipped, store
from arcgen.sim.trajectory import JerkProfile, Step, point_to_point

COMMITTED = "pid_vendor.json"


@dataclass(frozen=True)
class VendorSettings:
    """The technician's test moves and acceptance limits (module docstring)."""

    step: float = 0.01  # m
    step_record: float = 1.5  # s after the step
    ringing: float = 0.05  # of the step: oscillation left 1 s after the step
    overshoot_pd: float = 0.05
    overshoot_pid: float = 0.10
    sgp_start: float = 10.0
    sgp_ratio: float = 1.25
    sgp_steps: int = 36
    sgp_retune_steps: int = 8  # rungs up and down in step 3
    sgv_start: float = 0.05
    sgv_ratio: float = 1.5
    sgv_steps: int = 24
    sgi_start: float = 1.0
    sgi_ratio: float = 2.0
    sgi_steps: int = 16
    feedforward_grid: int = 25
    sgaf_max: float = 2.0  # V/(m/s²)
    move: tuple[float, ...] = (-0.15, 0.15, -0.15)  # m, the trapezoidal moves of steps 5 and 6
    seed: int = 1


@dataclass(frozen=True)
class VendorTuning:
    """The gains and what each step of the procedure found, in words for the report."""

    key: str
    gains: PIVFGains
    log: tuple[str, ...]

    def to_json(self) -> dict[str, object]:
        return {"key": self.key, "gains": asdict(self.gains), "log": list(self.log)}

    @classmethod
    def from_json(cls, data: dict) -> VendorTuning:
        return cls(key=data["key"], gains=PIVFGains(**data["gains"]), log=tuple(data["log"]))


def procedure_text() -> str:
    """Steps 1–6 of the module docstring, as markdown for the report."""
    doc = __doc__ or ""
    start = doc.index("1. Proportional gain")
    end = doc.index("The technician judges")
    return doc[start:end].strip()


def tuning_move(settings: VendorSettings) -> JerkProfile:
    """The trapezoidal move of steps 5 and 6."""
    return point_to_point("tuner", settings.move, vmax=0.1, amax=0.2, jmax=2.0, dwell=0.5)


def vendor_key(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float, u_max: float,
               settings: VendorSettings) -> str:
    """A hash of every input of `tune_vendor`."""
    # the cylinder only: the valve the tuning runs is the rig's (plant.describe()); a model file's
    # plant.valve is the controller's assumption and keyed as before it existed
    cylinder = {**{k: v for k, v in asdict(geometry).items() if k != "valve"}, "valve_bandwidth": None}
    blob = {"geometry": cylinder, "plant": plant.describe(), "sensors": sensors.describe(), "dt": dt,
            "u_max": u_max, "settings": asdict(settings), "procedure": "vendor-2"}
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


class _Rig:
    """Runs batches of candidate gains on one rig."""

    def __init__(self, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float, u_max: float,
                 settings: VendorSettings) -> None:
        self.geometry, self.plant, self.sensors = geometry, plant, sensors
        self.dt, self.u_max, self.settings = dt, u_max, settings
        self.simulations = 0

    def run(self, trajectory, gains: Sequence[PIVFGains]) -> list[RunLog]:
        runs = [Run("tuner", "PID", trajectory, self.plant, self.settings.seed) for _ in gains]
        self.simulations += len(runs)
        return simulate(runs, {"PID": PIVF(list(gains), self.dt, self.u_max)}, self.geometry, self.sensors, self.dt)

    def steps(self, gains: Sequence[PIVFGains]) -> list[tuple[float, bool]]:
        """(overshoot as a fraction of the step, rings) of each gain set's step response."""
        s = self.settings
        at = 0.2
        step = Step("step", 0.0, s.step, at, at + s.step_record)
        out = []
        for log in self.run(step, gains):
            x = log.state[:, 0] / s.step
            after = log.t >= at
            late = log.t >= at + 1.0
            if log.diverged:
                out.append((np.inf, True))
                continue
            overshoot = max(float(np.max(x[after])) - 1.0, 0.0)
            tail = x[late] - np.mean(x[late])
            crossings = int(np.count_nonzero(np.diff(np.sign(tail)) != 0))
            out.append((overshoot, crossings >= 4 and float(np.ptp(tail)) > s.ringing))
        return out


def _ladder(start: float, ratio: float, n: int) -> np.ndarray:
    return start * ratio ** np.arange(n)


def tune_vendor(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float, u_max: float,
                settings: VendorSettings, progress: Callable[[str], None] | None = None) -> VendorTuning:
    """Steps 1–6 of the module docstring on the simulated rig."""
    s = settings
    rig = _Rig(geometry, plant, sensors, dt, u_max, s)
    log: list[str] = []

    def note(text: str) -> None:
        log.append(text)
        if progress is not None:
            progress(f"PID (vendor procedure): {text}")

    zero = PIVFGains(0.0, 0.0, 0.0, 0.0, 0.0)
    # 1. the ultimate proportional gain
    ladder = _ladder(s.sgp_start, s.sgp_ratio, s.sgp_steps)
    results = rig.steps([replace(zero, SGP=float(k)) for k in ladder])
    ringing = [k for k, (_, rings) in zip(ladder, results) if rings]
    ultimate = float(ringing[0]) if ringing else float(ladder[-1])
    sgp = ultimate / 2.0
    note(f"1. SGP raised ×{s.sgp_ratio:g} from {s.sgp_start:g} V/m: the step rings from SGP = {ultimate:.4g} V/m"
         + ("" if ringing else " (the top of the ladder: no ringing seen)") + f"; SGP set to half, {sgp:.4g} V/m")
    # 2. velocity feedback until the overshoot is gone
    ladder = _ladder(s.sgv_start, s.sgv_ratio, s.sgv_steps)
    results = rig.steps([replace(zero, SGP=sgp, SGV=float(k)) for k in ladder])
    ok = [k for k, (over, rings) in zip(ladder, results) if over <= s.overshoot_pd and not rings]
    sgv = float(ok[0]) if ok else float(ladder[int(np.argmin([r[0] for r in results]))])
    note(f"2. SGV raised ×{s.sgv_ratio:g} from {s.sgv_start:g} V/(m/s): overshoot ≤ {100 * s.overshoot_pd:g} % "
         f"from SGV = {sgv:.4g} V/(m/s)" + ("" if ok else " (never reached: least overshoot kept)"))
    # 3. proportional gain again, as far as the step stays clean (lower if it is not clean yet)
    half = s.sgp_retune_steps
    ladder = sgp * s.sgp_ratio ** np.arange(-half, half + 1)
    results = rig.steps([replace(zero, SGP=float(k), SGV=sgv) for k in ladder])
    clean = [over <= s.overshoot_pd and not rings for over, rings in results]
    k = half
    if clean[k]:
        while k + 1 < len(ladder) and clean[k + 1]:
            k += 1
    else:
        while k > 0 and not clean[k]:
            k -= 1
    sgp = float(ladder[k])
    note(f"3. SGP moved ×{s.sgp_ratio:g} per step with that SGV (up while the step settles with ≤ "
         f"{100 * s.overshoot_pd:g} % overshoot, down until it does): SGP = {sgp:.4g} V/m")
    # 4. integral gain, halved from the last clean value
    ladder = _ladder(s.sgi_start, s.sgi_ratio, s.sgi_steps)
    results = rig.steps([PIVFGains(sgp, float(k), sgv, 0.0, 0.0) for k in ladder])
    clean = -1
    while clean + 1 < len(ladder) and results[clean + 1][0] <= s.overshoot_pid and not results[clean + 1][1]:
        clean += 1
    sgi = float(ladder[clean]) / 2.0 if clean >= 0 else 0.0
    note(f"4. SGI raised ×{s.sgi_ratio:g} from {s.sgi_start:g} V/(m·s) while the step keeps ≤ "
         f"{100 * s.overshoot_pid:g} % overshoot and settles: last clean SGI = "
         f"{ladder[clean] if clean >= 0 else 0.0:.4g}, set to half, {sgi:.4g} V/(m·s)")
    # 5. velocity feed-forward: no following error at constant velocity
    move = tuning_move(s)
    moves = range(len(s.move) - 1)
    t_cruise = [_segment_mask(move, dt, 3, k) for k in moves]
    t_accel = np.logical_or.reduce([_segment_mask(move, dt, seg, k) for k in moves for seg in (1, 5)])
    grid = np.linspace(0.0, 3.0 * _sgvf_estimate(geometry, plant, sgv), s.feedforward_grid)
    logs = rig.run(move, [PIVFGains(sgp, sgi, sgv, float(k), 0.0) for k in grid])
    following = [[float(np.mean(log.error[mask])) for mask in t_cruise] if not log.diverged else [np.inf]
                 for log in logs]
    worst = [max(abs(e) for e in errors) for errors in following]
    best = int(np.argmin(worst))
    sgvf = float(grid[best])
    note(f"5. SGVF on a {len(grid)}-point grid 0–{grid[-1]:.4g} V/(m/s) on the trapezoidal move out and back: "
         f"SGVF = {sgvf:.4g} V/(m/s), mean following error at constant velocity "
         + ", ".join(f"{1e3 * e:+.3f}" for e in following[best]) + " mm (one per direction)")
    # 6. acceleration feed-forward: least peak error while accelerating
    grid = np.linspace(0.0, s.sgaf_max, s.feedforward_grid)
    logs = rig.run(move, [PIVFGains(sgp, sgi, sgv, sgvf, float(k)) for k in grid])
    peak = [float(np.max(np.abs(log.error[t_accel]))) if not log.diverged else np.inf for log in logs]
    sgaf = float(grid[int(np.argmin(peak))])
    note(f"6. SGAF on a {len(grid)}-point grid 0–{grid[-1]:g} V/(m/s²) on the same move: SGAF = {sgaf:.4g} "
         f"V/(m/s²), peak error while accelerating {1e3 * min(peak):.3f} mm")
    note(f"{rig.simulations} simulated tests in all")
    key = vendor_key(geometry, plant, sensors, dt, u_max, settings)
    return VendorTuning(key=key, gains=PIVFGains(sgp, sgi, sgv, sgvf, sgaf), log=tuple(log))


def _segment_mask(move: JerkProfile, dt: float, segment: int, motion: int = 0) -> np.ndarray:
    """Samples inside segment `segment` of the move's 7-segment motion number `motion` (1:
    speed-up, 3: cruise, 5: slow-down; each motion is 7 segments and a dwell), trimmed by 20 %
    of it at both ends."""
    n = round(move.duration / dt) + 1
    t = np.arange(n) * dt
    first = 8 * motion
    start, end = move.starts[first + 1 + segment], move.starts[first + 2 + segment]
    if segment in (1, 5):  # the speed-up and slow-down with their jerk phases
        start, end = move.starts[first + segment], move.starts[first + segment + 3]
    margin = 0.2 * (end - start)
    return (t >= start + margin) & (t <= end - margin)


def _sgvf_estimate(geometry: PlantParams, plant: PlantConfig, sgv: float) -> float:
    """SGV plus the volts per m/s of the valve at half supply pressure: the centre of the grid
    a technician would scan (the valve's flow gain is on its data sheet)."""
    dp = 0.5 * (geometry.Ps - geometry.Pr)
    return sgv + geometry.A1 / (plant.kq1 * np.sqrt(dp))


def committed_results() -> dict[str, dict]:
    """The results shipped with the package, by key."""
    return shipped(COMMITTED)


def cached_or_tuned(cache_dir: Path, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float,
                    u_max: float, settings: VendorSettings, retune: bool = False,
                    progress: Callable[[str], None] | None = None) -> tuple[VendorTuning, str]:
    """The vendor-style tuning for this rig and where it came from ("committed", "cache", "tuned")."""
    key = vendor_key(geometry, plant, sensors, dt, u_max, settings)
    path = cache_dir / f"pid_vendor_{key}.json"
    found = None if retune else lookup(key, COMMITTED, path)
    if found is not None:
        return VendorTuning.from_json(found[0]), found[1]
    result = tune_vendor(geometry, plant, sensors, dt, u_max, settings, progress)
    store(result.to_json(), path)
    return result, "tuned"
