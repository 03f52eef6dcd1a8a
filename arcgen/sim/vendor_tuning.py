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
5. Velocity feed-forward. On a slow trapezoidal move out and back over most of the axis's stroke
   (sized to the cylinder: below), SGVF chosen on a grid so that the following error during the
   constant-velocity parts is closest to zero in both directions (the larger of the two mean
   following errors is the least): a single-rod cylinder needs more volts per m/s retracting than
   extending (A2/(kq2·√(Ps − P2)) against A1/(kq1·√(Ps − P1)) by the orifice law), so one SGVF can
   null only one direction, and the technician balances the two on the trace.
6. Acceleration feed-forward. On the same move, SGAF chosen on a grid for the least peak
   error during the acceleration and deceleration parts of both directions.

The technician judges the trace, not a figure of merit over the experiments; the gains are
then frozen. Here each step is one batch of simulations of the candidate gains on the
simulated rig, judged on the true position (the technician's averaging eye): 143 simulated tests
in six batches, whatever the cylinder. Where the guide says "from a small value", the ladders
start from the cylinder's own scales (`arcgen.sim.pid_start`: its volts per m/s c and the bound ωb
on the loop's bandwidth): SGP from c·ωb/40, SGV from c/400, SGI from c·ωb²/8000, SGAF's grid up to
four times the model's acceleration feed-forward, each rounded down to 1, 2 or 5 times a power of
ten (on the swing arm 10 V/m, 0.05 V/(m/s), 1 V/(m·s) and 2 V/(m/s²)), so that the ladders span the
ultimate gain of any cylinder. The trapezoidal move is the paper's −0.15 → +0.15 → −0.15 m when it
fits the stroke with 5 % to spare at each end (else ±75 % of the half stroke about its middle), at
the paper's 0.1 m/s (a quarter of the valve's no-load speed when 0.1 m/s is more than 30 % of it),
accelerating at the speed per 0.5 s; on the swing arm at 0.1 m/s the orifice law asks 26.5 V/(m/s)
retracting against 18.9 extending.
The tests are integrated with the fewest RK4 steps per sample that resolve the rig's fastest mode
(`pid_start.coarse_substeps`: one on the swing arm, where the rig's three give the same gains).
Results are cached by a hash of the rig, the sensors, the settings and the procedure;
`pid_vendor.json` next to this module holds the result for the shipped example.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from arcgen.hydraulics.model import PlantParams
from arcgen.sim import user_cache
from arcgen.sim.closed_loop import Run, RunLog, simulate
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.sim.pid_start import coarse_substeps, hydraulics
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.progress import Bar, Meter, loop_cost, meter_of
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.shipped import shipped
from arcgen.sim.trajectory import JerkProfile, Step, point_to_point

COMMITTED = "pid_vendor.json"
PROCEDURE_TAG = "vendor-3"
PAPER_MOVE = (-0.15, 0.15, -0.15)  # m: the swing arm's trapezoidal move (the paper's positions)
MOVE_SHARE = 0.75  # of the half stroke: the move's amplitude about the stroke's middle when the paper's does not fit
TUNING_SPEED = 0.1  # m/s: the trapezoidal move's cruise speed (the paper's slow move), unless the valve is slower


@dataclass(frozen=True)
class VendorSettings:
    """The technician's test moves and acceptance limits (module docstring)."""

    step: float = 0.01  # m
    step_record: float = 1.5  # s after the step
    ringing: float = 0.05  # of the step: oscillation left 1 s after the step
    overshoot_pd: float = 0.05
    overshoot_pid: float = 0.10
    sgp_start: float | None = None  # V/m; None: from the cylinder (module docstring)
    sgp_ratio: float = 1.25
    sgp_steps: int = 36
    sgp_retune_steps: int = 8  # rungs up and down in step 3
    sgv_start: float | None = None  # V/(m/s); None: from the cylinder
    sgv_ratio: float = 1.5
    sgv_steps: int = 24
    sgi_start: float | None = None  # V/(m·s); None: from the cylinder
    sgi_ratio: float = 2.0
    sgi_steps: int = 16
    feedforward_grid: int = 25
    sgaf_max: float | None = None  # V/(m/s²); None: from the cylinder (module docstring)
    move: tuple[float, ...] | None = None  # m, the trapezoidal moves of steps 5 and 6; None: from the stroke
    seed: int = 1
    speed: float | None = None  # m/s, the move's cruise speed (amax = speed/0.5 s, jmax = amax/0.1 s); None: from the valve
    substeps: int | None = None  # RK4 steps per sample of the tests; None: pid_start.coarse_substeps

    def resolved(self, geometry: PlantParams, plant: PlantConfig, dt: float) -> VendorSettings:
        """The settings with every None filled in from the cylinder (module docstring)."""
        h = hydraulics(geometry, plant, dt)
        c, wb = h.volts_per_speed, h.omega_b
        lo, hi = geometry.stroke
        margin = 0.05 * (hi - lo)
        if all(lo + margin <= x <= hi - margin for x in PAPER_MOVE):
            move = PAPER_MOVE
        else:
            middle, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * MOVE_SHARE
            move = (round(middle - half, 6), round(middle + half, 6), round(middle - half, 6))
        no_load = plant.xv_limit / max(h.volts_per_speed_extend, h.volts_per_speed_retract)
        values = {
            "sgp_start": floor_125(c * wb / 40.0), "sgv_start": floor_125(c / 400.0),
            "sgi_start": floor_125(c * wb * wb / 8000.0),
            "sgaf_max": floor_125(4.0 * c * (h.lag + 0.3 / h.omega_h)),
            "move": move, "speed": TUNING_SPEED if TUNING_SPEED <= 0.3 * no_load else float(f"{0.25 * no_load:.2g}"),
            "substeps": coarse_substeps(geometry, plant, dt, TUNING_SPEED),
        }
        return replace(self, **{k: v for k, v in values.items() if getattr(self, k) is None})


def floor_125(value: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above `value` (a technician's round number)."""
    decade = 10.0 ** math.floor(math.log10(value) + 1e-12)
    return max(m * decade for m in (1.0, 2.0, 5.0) if m * decade <= value * (1 + 1e-12))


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
    """The trapezoidal move of steps 5 and 6 (`settings.move` given or resolved)."""
    if settings.move is None or settings.speed is None:
        raise ValueError("the vendor settings' move is not resolved (VendorSettings.resolved)")
    v = settings.speed
    return point_to_point("tuner", settings.move, vmax=v, amax=v / 0.5, jmax=v / 0.05, dwell=0.5)


def vendor_key(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float, u_max: float,
               settings: VendorSettings) -> str:
    """A hash of every input of `tune_vendor`."""
    # the cylinder only: the valve the tuning runs is the rig's (plant.describe()); a model file's
    # plant.valve is the controller's assumption and keyed as before it existed
    cylinder = {**{k: v for k, v in asdict(geometry).items() if k != "valve"}, "valve_bandwidth": None}
    blob = {"geometry": cylinder, "plant": plant.describe(), "sensors": sensors.describe(), "dt": dt,
            "u_max": u_max, "settings": asdict(settings), "procedure": PROCEDURE_TAG}
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


class _Rig:
    """Runs batches of candidate gains on one rig."""

    def __init__(self, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float, u_max: float,
                 settings: VendorSettings, bar: Bar | None = None) -> None:
        self.settings = settings.resolved(geometry, plant, dt)
        self.geometry, self.sensors, self.dt, self.u_max = geometry, sensors, dt, u_max
        self.plant = replace(plant, substeps=self.settings.substeps)
        self.simulations = 0
        self.bar = bar

    def cost(self, trajectories: Sequence, rows: int) -> float:
        """The estimated cost of a batch of `rows` runs of the longest of `trajectories` (progress)."""
        return loop_cost(max(round(t.duration / self.dt) + 1 for t in trajectories), self.plant.substeps, rows)

    def run(self, trajectory, gains: Sequence[PIVFGains]) -> list[RunLog]:
        return self.run_pieces([trajectory], gains)[0]

    def run_pieces(self, pieces: Sequence, gains: Sequence[PIVFGains]) -> list[list[RunLog]]:
        """One batch: every gain set on every piece; the logs by piece, then by gain set."""
        runs = [Run("tuner", "PID", piece, self.plant, self.settings.seed) for piece in pieces for _ in gains]
        self.simulations += len(gains)
        progress = None if self.bar is None else self.bar.part(self.cost(pieces, len(runs)))
        with np.errstate(all="ignore"):  # a diverging test is frozen and judged as ringing
            logs = simulate(runs, {"PID": PIVF(list(gains) * len(pieces), self.dt, self.u_max)}, self.geometry,
                            self.sensors, self.dt, progress)
        return [logs[k * len(gains):(k + 1) * len(gains)] for k in range(len(pieces))]

    def step_test(self) -> Step:
        at = 0.2
        return Step("step", 0.0, self.settings.step, at, at + self.settings.step_record)

    def steps(self, gains: Sequence[PIVFGains]) -> list[tuple[float, bool]]:
        """(overshoot as a fraction of the step, rings) of each gain set's step response."""
        s = self.settings
        step = self.step_test()
        at = step.at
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
                settings: VendorSettings, progress: Callable[[str], None] | Meter | None = None) -> VendorTuning:
    """Steps 1–6 of the module docstring on the simulated rig: six batches of simulations."""
    meter = meter_of(progress)
    key = vendor_key(geometry, plant, sensors, dt, u_max, settings)
    probe = _Rig(geometry, plant, sensors, dt, u_max, settings)
    s = probe.settings
    step = [probe.step_test()]
    total = (probe.cost(step, s.sgp_steps) + probe.cost(step, s.sgv_steps)
             + probe.cost(step, 1 + 2 * s.sgp_retune_steps) + probe.cost(step, s.sgi_steps)
             + 2 * probe.cost([tuning_move(s)], s.feedforward_grid))
    log: list[str] = []
    with meter.bar("PID tuning (vendor procedure)", total) as bar:
        rig = _Rig(geometry, plant, sensors, dt, u_max, settings, bar)

        def note(text: str) -> None:
            log.append(text)
            bar.note(text.split(":")[0])
            meter.say(f"PID (vendor procedure): {text}")

        gains = _procedure(rig, s, geometry, plant, dt, note)
        note(f"{rig.simulations} simulated tests in all")
    return VendorTuning(key=key, gains=gains, log=tuple(log))


def _procedure(rig: _Rig, s: VendorSettings, geometry: PlantParams, plant: PlantConfig, dt: float,
               note: Callable[[str], None]) -> PIVFGains:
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
    last = -1
    while last + 1 < len(ladder) and results[last + 1][0] <= s.overshoot_pid and not results[last + 1][1]:
        last += 1
    sgi = float(ladder[last]) / 2.0 if last >= 0 else 0.0
    note(f"4. SGI raised ×{s.sgi_ratio:g} from {s.sgi_start:g} V/(m·s) while the step keeps ≤ "
         f"{100 * s.overshoot_pid:g} % overshoot and settles: last clean SGI = "
         f"{ladder[last] if last >= 0 else 0.0:.4g}, set to half, {sgi:.4g} V/(m·s)")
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
    return PIVFGains(sgp, sgi, sgv, sgvf, sgaf)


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


def cached_or_tuned(cache_dir: Path | None, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig,
                    dt: float, u_max: float, settings: VendorSettings, retune: bool = False,
                    progress: Callable[[str], None] | Meter | None = None) -> tuple[VendorTuning, str]:
    """The vendor-style tuning for this rig and where it came from ("committed", "cache", "tuned").
    `cache_dir` None: the user's cache (`arcgen.sim.user_cache`), shared by every output folder."""
    key = vendor_key(geometry, plant, sensors, dt, u_max, settings)
    meter = meter_of(progress)
    return user_cache.cached(key, COMMITTED, f"pid_vendor_{key}.json", cache_dir, retune, VendorTuning.from_json,
                             lambda: tune_vendor(geometry, plant, sensors, dt, u_max, settings, meter),
                             VendorTuning.to_json, meter.say)


def known(cache_dir: Path | None, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, dt: float,
          u_max: float, settings: VendorSettings,
          say: Callable[[str], None] | None = None) -> tuple[VendorTuning, str] | None:
    """The shipped or cached vendor-style tuning for this rig, or None; never tunes."""
    key = vendor_key(geometry, plant, sensors, dt, u_max, settings)
    return user_cache.find(key, COMMITTED, f"pid_vendor_{key}.json", cache_dir, VendorTuning.from_json, say)
