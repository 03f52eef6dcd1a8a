"""Tuning of the PIV&F gains: a bounded, batched, seeded least-RMS search, frozen afterwards.

The paper's motion controller was tuned by the vendor's procedure (`vendor_tuning`); `PID_best`
has the gains that minimise the RMS tracking error of the slow move at nominal mass on the
simulated plant, with the same sensors, noise and trajectory the comparison uses. Coarse to fine,
with a number of closed-loop simulations fixed by the settings whatever the cylinder, each batch
one call of the closed loop for a whole population:

0. start: the gains' order of magnitude from the cylinder's hydraulics (`pid_start`). The search
   runs in z = log10 of (SGP, SGI/SGP, SGV, SGVF − SGV, SGAF) (the integrator's corner and the net
   velocity feed-forward are far less correlated with the other gains than SGI and SGVF), in a box
   of `log10_span` decades either side of the start;
1. coarse: `scipy.optimize.differential_evolution` (fixed seed, `vectorized=True`: a generation of
   `population` candidates is one batch) from an initial population of the start, half drawn about
   it and half spread over the box, for `generations` generations. A candidate is judged on the
   trajectory's rest-to-rest motions run side by side, each from rest with `piece_lead` s before it
   and `piece_tail` s after it, its cruise cut to `piece_cruise` s (the cut part's squared error taken
   as that of the kept cruise's second half), integrated with `pid_start.coarse_substeps` RK4 steps
   per sample; the squared error, divided by the whole trajectory's sample count, estimates the
   whole run's RMS error (the long dwells left out are taken as error-free);
2. fine: the same evolution continued on the whole trajectory, from the `elite` best distinct
   coarse candidates, for `fine_generations` generations; the least RMS error seen there wins.

The coarse stage ranks candidates only roughly (its estimate and the whole run's RMS differ by
some 10 %), which the fine stage, on the real objective, sorts out. Results are cached as JSON
keyed by a hash of everything that determines them (cylinder, true plant, sensors, trajectory, Ts,
settings, procedure). `pid_tuned.json` next to this module holds the result for the shipped
example, so that a first run does not have to repeat the search; `arcgen.sim.user_cache` keeps
the others, for every output folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize

from arcgen.hydraulics.model import PlantParams
from arcgen.sim import user_cache
from arcgen.sim.closed_loop import Run, RunLog, simulate
from arcgen.sim.pid import GAIN_NAMES, PIVF, PIVFGains
from arcgen.sim.pid_start import coarse_substeps, start_gains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.progress import Meter, loop_cost, meter_of
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.shipped import shipped
from arcgen.sim.trajectory import JerkProfile, Trajectory

COMMITTED = "pid_tuned.json"
PROCEDURE_TAG = "de-coarse-fine-2"
PROCEDURE = (
    "Coarse to fine in log10 of the five gains (searched as SGP, SGI/SGP, SGV, SGVF − SGV, SGAF), for the least RMS "
    "tracking error on the slow move at nominal mass with the same plant, sensors and noise as the comparison. "
    "Start: the gains' order of magnitude from the cylinder's volts per m/s, hydraulic natural frequency and lag "
    "(arcgen.sim.pid_start); the search box spans decades either side of it. Coarse: scipy's differential "
    "evolution (fixed seed, one batched closed-loop simulation per generation) on the move's rest-to-rest motions "
    "run side by side with short dwells and shortened cruises. Fine: the evolution continued on the whole move "
    "from the best coarse candidates. Both stages integrate the rig with the fewest RK4 steps per sample that "
    "resolve its fastest mode (one on the swing arm). The best set is frozen for all experiments. The best "
    "errors listed after each generation are the coarse stage's estimates, then the fine stage's RMS errors."
)


@dataclass(frozen=True)
class TuningSettings:
    """Search settings (module docstring). `log10_lower`, `log10_upper` are not inputs: a result's
    settings hold in them log10 of the least and greatest value of each gain (order of `GAIN_NAMES`)
    in the box it searched."""

    seed: int = 1
    population: int = 60  # candidates per generation of the coarse stage (one batch)
    generations: int = 3  # generations of the coarse stage after its initial population
    elite: int = 48  # the fine stage's population: the coarse stage's best distinct candidates
    fine_generations: int = 1  # generations of the fine stage after its initial population
    log10_span: tuple[float, ...] = (0.7, 0.5, 0.7, 0.2, 0.5)  # decades either side of the start, in z
    log10_lower: tuple[float, ...] | None = None
    log10_upper: tuple[float, ...] | None = None
    piece_lead: float = 0.5  # s at rest before each motion in the coarse stage
    piece_tail: float = 1.0  # s at rest after it (at most the trajectory's own rest)
    piece_cruise: float | None = 1.0  # s: each cruise cut to this in the coarse stage (None: kept whole)
    coarse_substeps: int | None = None  # RK4 steps per sample; None: pid_start.coarse_substeps
    fine_substeps: int | None = None  # RK4 steps per sample in the fine stage; None: the coarse stage's
    init_spread: float = 0.2  # decades: half the initial population is drawn about the start, half over the box
    strategy: str = "best1bin"
    mutation: tuple[float, float] = (0.3, 0.8)
    recombination: float = 0.9

    def __post_init__(self) -> None:
        if (self.population < 5 or self.elite < 5 or min(self.generations, self.fine_generations) < 0
                or (self.coarse_substeps or 1) < 1 or (self.fine_substeps or 1) < 1):
            raise ValueError("tuning settings: population and elite >= 5, generations >= 0, substeps >= 1")

    def bounds(self, start: PIVFGains) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of the search in z (SEARCH_NAMES) around the model-based start."""
        centre = to_search(start)
        span = np.array(self.log10_span, dtype=float)
        return centre - span, centre + span


@dataclass(frozen=True)
class TuningResult:
    """The frozen gains and how they were found; `settings` holds the bounds searched. `history_mm`:
    the best after each batch, the coarse stage's estimates first (its initial population and each
    generation), then the fine stage's RMS errors on the whole trajectory (the last is `rms_mm`)."""

    key: str
    gains: PIVFGains
    rms_mm: float
    evaluations: int
    history_mm: tuple[float, ...]
    settings: TuningSettings
    noise_seed: int
    trajectory: str
    procedure: str = field(default=PROCEDURE, compare=False)
    start: PIVFGains | None = None  # the model-based start

    def to_json(self) -> dict[str, object]:
        out = asdict(self)
        out["gains"] = asdict(self.gains)
        out["start"] = None if self.start is None else asdict(self.start)
        return out

    @classmethod
    def from_json(cls, data: dict) -> TuningResult:
        settings = TuningSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["settings"].items()})
        start = data.get("start")
        return cls(key=data["key"], gains=PIVFGains(**data["gains"]), rms_mm=data["rms_mm"],
                   evaluations=data["evaluations"], history_mm=tuple(data["history_mm"]),
                   settings=settings, noise_seed=data["noise_seed"], trajectory=data["trajectory"],
                   procedure=data["procedure"], start=None if start is None else PIVFGains(**start))


def tuning_key(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, trajectory: JerkProfile,
               dt: float, u_max: float, settings: TuningSettings, noise_seed: int) -> str:
    """A hash of every input of `tune_pid` and of its procedure."""
    blob = {
        # the cylinder only (optional keys unset); the valve tuned against is the rig's
        "geometry": {k: v for k, v in asdict(geometry).items() if v is not None and k != "valve"},
        "plant": plant.describe(), "sensors": sensors.describe(),
        # a jerk-limited move by its jerks (the keys of the tunings already cached), a smoother one
        # (arcgen.sim.snap) by its order and top derivative
        "trajectory": [trajectory.x0, list(trajectory.durations),
                       *([list(trajectory.jerks)] if hasattr(trajectory, "jerks")
                         else [f"order {trajectory.order}", list(trajectory.tops)])],
        "dt": dt, "u_max": u_max, "settings": asdict(settings), "noise_seed": noise_seed,
        "procedure": PROCEDURE_TAG,
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


def rms_errors(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, trajectory: Trajectory,
               dt: float, u_max: float, gains: list[PIVFGains], noise_seed: int,
               progress: Callable[[float], None] | None = None) -> np.ndarray:
    """RMS tracking error [m] of each gain set on the trajectory (one batch); inf where the run diverged."""
    runs = [Run("tuning", "PID", trajectory, plant, noise_seed) for _ in gains]
    with np.errstate(all="ignore"):  # a diverging run is frozen and reported as inf
        logs = simulate(runs, {"PID": PIVF(gains, dt, u_max)}, geometry, sensors, dt, progress)
    return np.array([math.inf if log.diverged else float(np.sqrt(np.mean(log.error**2))) for log in logs])


@dataclass(frozen=True)
class Piece:
    """One rest-to-rest motion of a trajectory, from rest, with its cruise shortened: `removed` s of
    cruise left out, whose squared error is taken as that of `window` (the kept cruise's last part,
    times in the piece) — a cruise's following error settles to a constant."""

    trajectory: JerkProfile
    removed: float = 0.0
    window: tuple[float, float] | None = None


def rest_to_rest_pieces(trajectory: Trajectory, lead: float, tail: float,
                        cruise: float | None = None) -> list[Piece]:
    """The trajectory's motions between rests, each a profile from rest with at most `lead` s of
    the rest before it and `tail` s of the rest after it, and each cruise (constant speed) cut to at
    most `cruise` s; one piece, the trajectory itself, when it is not a JerkProfile or has no rest
    between motions."""
    if not isinstance(trajectory, JerkProfile):
        return [Piece(trajectory)]  # type: ignore[arg-type]
    knots, d, j = trajectory.knots, trajectory.durations, trajectory.jerks
    scale = max(1.0, float(np.max(np.abs(knots[:, 1:]))))
    still = [bool(np.all(np.abs(knots[i, 1:]) <= 1e-12 * scale)) for i in range(len(d) + 1)]
    rest = [j[i] == 0.0 and still[i] for i in range(len(d))]
    motions: list[tuple[int, int]] = []
    i = 0
    while i < len(d):
        if rest[i]:
            i += 1
            continue
        first = i
        while i < len(d) and not rest[i]:
            i += 1
        motions.append((first, i))
    if len(motions) < 2:
        return [Piece(trajectory)]
    pieces: list[Piece] = []
    for n, (first, end) in enumerate(motions):
        before = min(d[first - 1], lead) if first > 0 else 0.0
        after = min(d[end], tail) if end < len(d) else 0.0
        durations, removed, window, t = [before], 0.0, None, before
        for k in range(first, end):
            length = d[k]
            steady = j[k] == 0.0 and abs(knots[k, 2]) <= 1e-12 * scale and not still[k]
            if steady and cruise is not None and length > cruise:
                removed += length - cruise
                length = cruise
                window = (t + 0.5 * length, t + length)
            durations.append(length)
            t += length
        durations.append(after)
        pieces.append(Piece(JerkProfile(f"{trajectory.name}:{n + 1}", float(knots[first, 0]), tuple(durations),
                                        (0.0, *j[first:end], 0.0)), removed, window))
    return pieces


def _piece_sse(log: RunLog, piece: Piece, dt: float) -> float:
    """The squared error of a piece's run, with its left-out cruise's share (module docstring)."""
    e2 = log.error**2
    total = float(np.sum(e2))
    if piece.window is not None and piece.removed > 0.0:
        inside = (log.t >= piece.window[0]) & (log.t <= piece.window[1])
        total += float(np.mean(e2[inside])) * piece.removed / dt
    return total


def _peak_speed(trajectory: Trajectory, dt: float) -> float:
    t = np.arange(round(trajectory.duration / dt) + 1) * dt
    return float(np.max(np.abs(trajectory.evaluate(t)[:, 1])))


def _latin_hypercube(rng: np.random.Generator, n: int, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    strata = np.stack([rng.permutation(n) for _ in lower], axis=1)
    return lower + (strata + rng.random((n, len(lower)))) / n * (upper - lower)


# The search runs in z = log10 of these (module docstring).
SEARCH_NAMES = ("SGP", "SGI/SGP", "SGV", "SGVF-SGV", "SGAF")


def to_search(gains: PIVFGains) -> np.ndarray:
    """z of a gain set (SEARCH_NAMES); SGVF must exceed SGV."""
    net = gains.SGVF - gains.SGV
    return np.log10([gains.SGP, gains.SGI / gains.SGP, gains.SGV, net if net > 0 else 1e-12, gains.SGAF])


def from_search(z: np.ndarray) -> PIVFGains:
    sgp, corner, sgv, net, sgaf = 10.0 ** np.asarray(z, dtype=float)
    return PIVFGains(SGP=float(sgp), SGI=float(sgp * corner), SGV=float(sgv), SGVF=float(sgv + net),
                     SGAF=float(sgaf))


def gain_ranges(lower: np.ndarray, upper: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """log10 of each gain's least and greatest value in the search box of z."""
    lo, hi = 10.0 ** np.asarray(lower), 10.0 ** np.asarray(upper)
    least = (lo[0], lo[0] * lo[1], lo[2], lo[2] + lo[3], lo[4])
    greatest = (hi[0], hi[0] * hi[1], hi[2], hi[2] + hi[3], hi[4])
    return tuple(float(np.log10(v)) for v in least), tuple(float(np.log10(v)) for v in greatest)


def tune_pid(geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig, trajectory: JerkProfile,
             dt: float, u_max: float, settings: TuningSettings, noise_seed: int,
             progress: Callable[[str], None] | Meter | None = None) -> TuningResult:
    """The PIV&F gains with the least RMS error on `trajectory`: model-based start, differential
    evolution on the shortened motions, continued on the whole trajectory (module docstring).

    The closed-loop simulations are fixed by the settings: `population` × (generations + 1) in
    generations + 1 coarse batches, then `elite` × (fine_generations + 1) in fine_generations + 1 batches.
    """
    meter = meter_of(progress)
    s = settings
    start = start_gains(geometry, plant, dt)
    lower, upper = s.bounds(start)
    bounds = list(zip(lower, upper))
    z_start = np.clip(to_search(start), lower, upper)
    pieces = rest_to_rest_pieces(trajectory, s.piece_lead, s.piece_tail, s.piece_cruise)
    substeps = s.coarse_substeps or coarse_substeps(geometry, plant, dt, _peak_speed(trajectory, dt))
    coarse_plant = dataclasses.replace(plant, substeps=substeps)
    fine_plant = dataclasses.replace(plant, substeps=s.fine_substeps or substeps)
    n_full = round(trajectory.duration / dt) + 1
    piece_steps = max(round(p.trajectory.duration / dt) + 1 for p in pieces)
    coarse_cost = loop_cost(piece_steps, substeps, s.population * len(pieces))
    fine_cost = loop_cost(n_full, fine_plant.substeps, s.elite)
    total = (s.generations + 1) * coarse_cost + (s.fine_generations + 1) * fine_cost
    coarse_seen: list[tuple[float, np.ndarray]] = []
    fine_seen: list[tuple[float, np.ndarray]] = []
    history: list[float] = []

    def de(objective: Callable[[np.ndarray], np.ndarray], init: np.ndarray, generations: int) -> None:
        optimize.differential_evolution(
            objective, bounds, strategy=s.strategy, init=init, maxiter=generations, popsize=1, tol=0.0, atol=0.0,
            mutation=s.mutation, recombination=s.recombination, polish=False, vectorized=True,
            updating="deferred", rng=s.seed)

    with meter.bar("PID_best tuning", total) as bar:
        def coarse(columns: np.ndarray) -> np.ndarray:
            candidates = np.atleast_2d(np.asarray(columns).T)
            gains = [from_search(z) for z in candidates]
            runs = [Run("tuning", "PID", p.trajectory, coarse_plant, noise_seed) for _ in gains for p in pieces]
            rows = [g for g in gains for _ in pieces]
            with np.errstate(all="ignore"):  # a diverging candidate is frozen and costs inf
                logs = simulate(runs, {"PID": PIVF(rows, dt, u_max)}, geometry, sensors, dt, bar.part(coarse_cost))
            sse = np.zeros(len(gains))
            for i, log in enumerate(logs):
                sse[i // len(pieces)] += math.inf if log.diverged else _piece_sse(log, pieces[i % len(pieces)], dt)
            rms = np.sqrt(sse / n_full)
            coarse_seen.extend(zip(rms.tolist(), candidates.copy()))
            history.append(min(r for r, _ in coarse_seen) * 1e3)
            bar.note(f"coarse {len(history)}/{s.generations + 1}, estimated best RMS {history[-1]:.4f} mm")
            return rms

        def fine(columns: np.ndarray) -> np.ndarray:
            candidates = np.atleast_2d(np.asarray(columns).T)
            rms = rms_errors(geometry, fine_plant, sensors, trajectory, dt, u_max,
                             [from_search(z) for z in candidates], noise_seed, bar.part(fine_cost))
            fine_seen.extend(zip(rms.tolist(), candidates.copy()))
            history.append(min(r for r, _ in fine_seen) * 1e3)
            bar.note(f"fine {len(fine_seen) // s.elite}/{s.fine_generations + 1}, best RMS {history[-1]:.4f} mm")
            return rms

        rng = np.random.default_rng(s.seed)
        near = (s.population - 1) // 2
        init = np.vstack((z_start, np.clip(z_start + s.init_spread * rng.standard_normal((near, len(z_start))),
                                           lower, upper),
                          _latin_hypercube(rng, s.population - 1 - near, lower, upper)))
        de(coarse, init, s.generations)
        elite: list[np.ndarray] = []
        for _, z in sorted(coarse_seen, key=lambda item: item[0]):
            if not any(np.array_equal(z, e) for e in elite):
                elite.append(z)
            if len(elite) == s.elite:
                break
        while len(elite) < s.elite:  # fewer distinct candidates than the elite: the start's neighbours
            elite.append(np.clip(z_start + s.init_spread * rng.standard_normal(len(z_start)), lower, upper))
        de(fine, np.array(elite), s.fine_generations)
    best_rms, best_z = min(fine_seen, key=lambda item: item[0])
    key = tuning_key(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed)
    least, greatest = gain_ranges(lower, upper)
    searched = dataclasses.replace(settings, log10_lower=least, log10_upper=greatest)
    result = TuningResult(key=key, gains=from_search(best_z), rms_mm=float(best_rms) * 1e3,
                          evaluations=len(coarse_seen) + len(fine_seen), history_mm=tuple(history),
                          settings=searched, noise_seed=noise_seed, trajectory=trajectory.name, start=start)
    meter.say(f"PID_best tuning: RMS error {result.rms_mm:.4f} mm on {trajectory.name} after "
              f"{result.evaluations} simulations")
    return result


def committed_results() -> dict[str, dict]:
    """The results shipped with the package, by key."""
    return shipped(COMMITTED)


def cached_or_tuned(cache_dir: Path | None, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig,
                    trajectory: JerkProfile, dt: float, u_max: float, settings: TuningSettings,
                    noise_seed: int, retune: bool = False,
                    progress: Callable[[str], None] | Meter | None = None) -> tuple[TuningResult, str]:
    """The tuning result for these inputs and where it came from ("committed", "cache", "tuned").

    `cache_dir` None: the user's cache (`arcgen.sim.user_cache`), shared by every output folder.
    A fresh result is written there as `pid_<key>.json`.
    """
    key = tuning_key(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed)
    meter = meter_of(progress)
    return user_cache.cached(
        key, COMMITTED, f"pid_{key}.json", cache_dir, retune, TuningResult.from_json,
        lambda: tune_pid(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed, meter),
        TuningResult.to_json, meter.say)


def known(cache_dir: Path | None, geometry: PlantParams, plant: PlantConfig, sensors: SensorConfig,
          trajectory: JerkProfile, dt: float, u_max: float, settings: TuningSettings, noise_seed: int,
          say: Callable[[str], None] | None = None) -> tuple[TuningResult, str] | None:
    """The shipped or cached result for these inputs, or None; never tunes."""
    key = tuning_key(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed)
    return user_cache.find(key, COMMITTED, f"pid_{key}.json", cache_dir, TuningResult.from_json, say)


def not_run(trajectory: JerkProfile, noise_seed: int) -> TuningResult:
    """A stand-in for the report when PID_best is left out of a run and no result is known."""
    nan = math.nan
    settings = dataclasses.replace(TuningSettings(), log10_lower=(nan,) * len(GAIN_NAMES),
                                   log10_upper=(nan,) * len(GAIN_NAMES))
    return TuningResult(key="-", gains=PIVFGains(nan, nan, nan, nan, nan), rms_mm=nan, evaluations=0,
                        history_mm=(), settings=settings, noise_seed=noise_seed, trajectory=trajectory.name,
                        procedure="Not tuned: `--controllers` left PID_best out of this run, and no tuning of this "
                                  "rig was shipped or cached.")
