"""`arcgen tune`: ARC gains chosen to minimise the p95 RMS error over a sweep.

The search runs over the natural logarithms of the listed gains (kp, k2, k3 of (10)–(19), and
the adaptation rates γ1 … γ6 of Γ), each within two decades of the model file's value. Every
candidate is the ARC generated from the model with those gains, evaluated as a sweep of the same
draws, noise and scheduler for every candidate. In the compiled loop the listed gains
are run-time inputs of the ARC step (arcgen.sweep.batch): its law is derived and compiled once for
the whole search, each candidate changes numbers only.

The draws a candidate is scored on are few but chosen to stand for many (`tuning_draws`): among the
sweep's first P draws (`--pick-from`, 256 by default) the N of `--draws` that cover the box they were
drawn in — the draw nearest each corner of the varied parameters' box (in ranks), the centre's, then
the farthest from those taken. The corners are where the limits bind (the heaviest arm on the slowest
valve saturates it, the lightest on the slowest cycles), so the p95 over the N covering draws is close
to their worst and above the p95 of the P draws: the margin on the limits is the selection's, no other
is added. The first P draws are the first P of any sweep of the same seed, so `--validate-draws P`
scores the chosen gains over exactly the draws the N were picked from.

The cost (`--objective p95`, the default) is the p95 over the draws of the RMS tracking error of the
worst experiment (the largest of the experiments' p95). With `--objective survival` it is what the
draws miss of surviving instead: the mean over the draws of how far the worst experiment's RMS exceeds
the survival limit (`--limit-mm`), each draw's excess capped at one limit (a draw far beyond it, or
diverged, counts as one that just fails, so that hopeless draws do not steer the search), plus
SURVIVAL_TIE × the p95 (among candidates that lose no draw, the better tracking). The p95 is set by
the worst 5 % of the draws, often draws no gains save; the survival cost by the draws near the limit.
Either way a candidate with a diverged draw or whose p95 saturated fraction exceeds the limit costs
INFEASIBLE plus its violation. Optimisers (scipy.optimize): Nelder–Mead from the model's
gains (deterministic; the first simplex steps each log-gain by SIMPLEX_STEP), or differential
evolution seeded with --seed, whose generations are evaluated as one map over the cluster.
Nelder–Mead runs until it converges — the simplex within XTOL in every log-gain (2 %) and its costs
within FTOL_MM of each other — or until the budget of candidate sweeps is spent; the result says
which. On the swing arm's paper sweep (docs/robustness.md) 12 covering draws of 256 converge in
about 130 candidate sweeps, and the gains hold their limits on all 256 draws where the first 32
draws' did not.

The sweep's draws need not reach the corners of the controller's own θ bounds (the lightest arm, the
softest oil), where a fast gain set loses its margin; with `--phase-margin` (`MarginCheck`) a candidate
must also hold that phase margin at every corner of `arcgen design`'s check (arcgen.sim.design:
the θ1 and θ3 bounds × speeds × the model file's valve, linearised): one that does not costs
2·INFEASIBLE plus its shortfall in degrees and is not swept.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.stats import rankdata

from arcgen.hydraulics.interface import THETA_NAMES
from arcgen.hydraulics.model import ModelSpec
from arcgen.hydraulics.gains import VALVE_GAINS
from arcgen.hydraulics.gains import value as gain_value
from arcgen.hydraulics.gains import with_values
from arcgen.sweep.batch import BatchTask, RunRecord, run_batch
from arcgen.sweep.draws import Draw, draws
from arcgen.sweep.execute import Executor
from arcgen.sweep.sweep import SweepSpec, batch_size, tasks_of

# k4, k5: the valve step's (controller.valve_step; k5 with a second-order valve), beyond the paper
TUNABLE = ("kp", "k2", "k3", *VALVE_GAINS, *(f"gamma{i}" for i, _ in enumerate(THETA_NAMES, 1)))
DEFAULT_TUNE = ("kp", "k2", "k3", "gamma1", "gamma2")
METHODS = ("nelder-mead", "differential-evolution")
OBJECTIVES = ("p95", "survival")  # the cost of a feasible candidate (module docstring)
SURVIVAL_TIE = 0.01  # the p95's weight in the survival cost
SPAN = math.log(100.0)  # each log-gain within two decades of the model's
INFEASIBLE = 1.0e3  # mm: added to the cost of a candidate with a diverged draw or too much saturation
XTOL = 0.02  # Nelder–Mead has converged when its simplex spans less than this in every log-gain ...
FTOL_MM = 0.005  # ... and its costs differ by less than this
SIMPLEX_STEP = 0.5  # Nelder–Mead's first simplex: the start and each log-gain once this much above it
DEFAULT_BUDGET = 200  # candidate sweeps at most: a cap, convergence ends the search first
DEFAULT_POOL = 256  # the tuned draws are chosen among the first this many (tuning_draws)


def tuning_draws(sweep: SweepSpec, n: int) -> tuple[Draw, ...]:
    """The `n` draws a tune scores every candidate on, chosen among the sweep's `n_draws` (the pool) to
    cover the box they were drawn in: deterministic, a function of the pool alone.

    Each varied parameter that varies within the pool is replaced by its rank in the pool scaled to
    [0, 1] (so a mass, a bandwidth and a ±5 % scale weigh alike, whatever their distributions). If the
    2^d corners of that box fit in n − 1, the pool's draw nearest each corner is taken first (in the
    corners' binary order), then the draw nearest the centre; the rest, one at a time, is the draw
    farthest from every one taken (maximin), ties to the lower index. With more corners than that, the
    centre's draw and maximin alone. The draws are returned in index order, as they are in the pool: a
    tune on them validated on the pool's draws or more has the tuned ones among those validated.
    """
    pool = draws(sweep.seed, sweep.n_draws, sweep.varies)
    if n >= len(pool):
        return tuple(pool)
    values = np.array([[v for _, v in d.values] for d in pool], dtype=float).reshape(len(pool), -1)
    varying = [j for j in range(values.shape[1]) if np.ptp(values[:, j]) > 0]
    if not varying:
        return tuple(pool[:n])
    ranks = np.column_stack([_ranks(values[:, j]) for j in varying])
    d = ranks.shape[1]
    chosen: list[int] = []

    def nearest(point: np.ndarray) -> int:
        distance = np.linalg.norm(ranks - point, axis=1)
        distance[chosen] = np.inf
        return int(np.argmin(distance))

    if 2 ** d <= n - 1:
        for corner in range(2 ** d):
            chosen.append(nearest(np.array([(corner >> (d - 1 - j)) & 1 for j in range(d)], dtype=float)))
    chosen.append(nearest(np.full(d, 0.5)))
    gap = np.min(np.linalg.norm(ranks[:, None, :] - ranks[None, chosen, :], axis=2), axis=1)
    while len(chosen) < n:
        gap[chosen] = -np.inf
        k = int(np.argmax(gap))
        chosen.append(k)
        gap = np.minimum(gap, np.linalg.norm(ranks - ranks[k], axis=1))
    return tuple(pool[k] for k in sorted(chosen))


def _ranks(column: np.ndarray) -> np.ndarray:
    """Each value's rank among the column's scaled to [0, 1], equal values sharing their mean rank."""
    return (rankdata(column, method="average") - 1.0) / (len(column) - 1)


class TuneError(ValueError):
    """A tuning request that cannot be carried out; one line."""


def parse_gains(text: str, spec: ModelSpec) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise TuneError("--tune: name at least one of " + ", ".join(TUNABLE))
    for name in names:
        if name not in TUNABLE:
            raise TuneError(f"--tune: unknown gain {name!r} (use {', '.join(TUNABLE)})")
        if names.count(name) > 1:
            raise TuneError(f"--tune: {name} given more than once")
        valve = spec.controller.valve_step
        if name in VALVE_GAINS and (valve is None or (name == "k5" and valve.order != 2)):
            raise TuneError(f"--tune {name}: a gain of the valve step's " + ("step 4, which only a second-order valve "
                            "has" if valve is not None else "(controller.valve_step), which this model file has off"))
        if not gain_value(spec, name) > 0:
            raise TuneError(f"--tune {name}: the model's value is {gain_value(spec, name):g}; the search over "
                            "log-gains needs a positive start (set it in the model file)")
    return names


@dataclass(frozen=True)
class Score:
    """A candidate's figures over the sweep (ARC)."""

    p95_rms_mm: float
    diverged: int
    p95_saturated: float
    survived: float
    excess_mm: float = math.inf  # mean over the draws of the worst RMS beyond the limit, capped at the limit

    def cost(self, max_saturation: float, objective: str = "p95") -> float:
        if self.diverged == 0 and self.p95_saturated <= max_saturation:
            if objective == "survival":
                return self.excess_mm + SURVIVAL_TIE * self.p95_rms_mm
            return self.p95_rms_mm
        return INFEASIBLE + 10.0 * self.diverged + 100.0 * max(0.0, self.p95_saturated - max_saturation) \
            + min(self.p95_rms_mm, INFEASIBLE)


def score(records: Sequence[RunRecord], limit_mm: float) -> Score:
    experiments = list(dict.fromkeys(r.experiment for r in records))
    p95 = max(float(np.percentile([r.metric("rms_error_mm") for r in records if r.experiment == e], 95))
              for e in experiments)
    saturated = max(float(np.percentile([r.metric("saturated_fraction") for r in records if r.experiment == e], 95))
                    for e in experiments)
    worst: dict[int, float] = {}
    for r in records:
        value = math.inf if r.metric("diverged") else r.metric("rms_error_mm")
        worst[r.draw] = max(worst.get(r.draw, -math.inf), value)
    survived = float(np.mean([w <= limit_mm for w in worst.values()]))
    excess = float(np.mean([min(max(w - limit_mm, 0.0), limit_mm) for w in worst.values()]))
    return Score(p95, int(sum(r.metric("diverged") for r in records)), saturated, survived, excess)


@dataclass(frozen=True)
class Candidate:
    gains: dict[str, float]
    score: Score
    cost: float
    records: tuple[RunRecord, ...]


@dataclass(frozen=True)
class TuneResult:
    before: Candidate
    after: Candidate
    evaluations: int
    method: str
    history: tuple[float, ...]
    converged: bool = False  # the optimiser met its tolerance (else the budget ended the search)
    draws: tuple[int, ...] = ()  # the indices of the draws tuned on (tuning_draws)


def tasks_on(sweep: SweepSpec, chosen: Sequence[Draw], workers: int) -> list[BatchTask]:
    """The sweep's batches of the `chosen` draws (rather than its first n_draws), batched as
    arcgen.sweep.sweep batches as many."""
    template = tasks_of(dataclasses.replace(sweep, n_draws=1), 1)[0]
    size = batch_size(dataclasses.replace(sweep, n_draws=len(chosen)), workers)
    return [dataclasses.replace(template, draws=tuple(chosen[i:i + size])) for i in range(0, len(chosen), size)]


class MarginCheck:
    """The least phase margin a candidate must hold at every corner of `arcgen design`'s check of the
    model (arcgen.sim.design.Search: its corner plants and the law with symbolic gains, made once). The
    tuned adaptation rates `names` are gains of that law too: the valve step's command depends on Γ."""

    def __init__(self, spec: ModelSpec, target: float, names: Sequence[str] = ()) -> None:
        from arcgen.sim.design import Search, design_valves

        self.target = target
        rates = [n for n in names if n.startswith("gamma")] if spec.controller.valve_step is not None else []
        self.search = Search(spec, design_valves(spec, None, None, None)[0], rates)

    def _gains(self, spec: ModelSpec) -> dict[str, float]:
        return {n: float(gain_value(spec, n)) for n in self.search.gains}

    def shortfall(self, spec: ModelSpec) -> float:
        """0 when the gains of `spec` hold the target at every corner, else the degrees missing at the
        worst corner; where a closed-loop mode grows, 90 + the target + 1000 × its negative damping ratio
        (graded, so that a search finds its way back to damped modes)."""
        check = self.search.table(self._gains(spec))  # every corner linearised once, failing or not
        if check.passes(self.target):
            return 0.0
        worst = check.worst
        if not worst.margins.stable:
            return 90.0 + self.target + 1000.0 * max(-worst.margins.mode_damping, 0.0)
        return max(self.target - worst.phase_margin, 1e-6)

    def worst_margin(self, spec: ModelSpec) -> float | None:
        """The worst corner's phase margin of the gains of `spec` (None where a mode grows)."""
        worst = self.search.table(self._gains(spec)).worst
        return worst.phase_margin if worst.margins.stable else None


class Tuner:
    """Evaluates candidates as sweeps on one executor and remembers the best."""

    def __init__(self, sweep: SweepSpec, names: tuple[str, ...], executor: Executor, max_saturation: float,
                 limit_mm: float, say: Callable[[str], None], draws: Sequence[Draw] | None = None,
                 margin: MarginCheck | None = None, objective: str = "p95") -> None:
        # in the compiled loop the tuned gains are inputs of ARC's step: derived and compiled once
        self.sweep = dataclasses.replace(sweep, controllers=("ARC",),
                                         runtime_gains=names if sweep.loop == "compiled" else ())
        self.draws = tuple(draws) if draws is not None else tuple(tuning_draws(self.sweep, self.sweep.n_draws))
        self.names = names
        self.executor = executor
        self.max_saturation = max_saturation
        self.limit_mm = limit_mm
        self.objective = objective
        self.say = say
        self.start = np.log([gain_value(sweep.spec, n) for n in names])
        self.margin = margin
        self.evaluated: list[Candidate] = []
        self._cache: dict[tuple[float, ...], Candidate] = {}

    def gains_of(self, x: np.ndarray) -> dict[str, float]:
        return {n: float(math.exp(v)) for n, v in zip(self.names, x)}

    def records(self, xs: Sequence[np.ndarray]) -> list[tuple[RunRecord, ...]]:
        """The sweep of each of `xs`, all batches of all of them in one map."""
        tasks, owners = [], []
        for j, x in enumerate(xs):
            candidate = dataclasses.replace(self.sweep, spec=with_values(self.sweep.spec, self.gains_of(x)))
            for task in tasks_on(candidate, self.draws, self.executor.n_workers):
                tasks.append(task)
                owners.append(j)
        n = len(self.evaluated)
        results = self.executor.map(run_batch, tasks, f"candidates {n + 1}–{n + len(xs)}") if tasks else []
        return [tuple(r for o, res in zip(owners, results) if o == j for r in res.records) for j in range(len(xs))]

    def evaluate(self, xs: Sequence[np.ndarray], sweep_all: bool = False) -> list[Candidate]:
        """Every new candidate's sweep (`records`); with a margin check, only of those that hold it (or of
        all, `sweep_all`: the start, which the result compares against)."""
        fresh = [x for x in xs if tuple(x) not in self._cache]
        shortfalls = [0.0 if self.margin is None else
                      self.margin.shortfall(with_values(self.sweep.spec, self.gains_of(x))) for x in fresh]
        swept = [j for j, short in enumerate(shortfalls) if sweep_all or short == 0.0]
        found = dict(zip(swept, self.records([fresh[j] for j in swept])))
        for j, x in enumerate(fresh):
            records = found.get(j, ())
            s = score(records, self.limit_mm) if records else Score(math.inf, 0, math.inf, 0.0)
            cost = (s.cost(self.max_saturation, self.objective) if shortfalls[j] == 0.0
                    else 2.0 * INFEASIBLE + shortfalls[j])
            c = Candidate(self.gains_of(x), s, cost, records)
            self._cache[tuple(x)] = c
            self.evaluated.append(c)
            gains = ", ".join(f"{k} = {v:.4g}" for k, v in c.gains.items())
            short = f"{shortfalls[j]:.3g}° short of the margin" if shortfalls[j] > 0.0 else ""
            if records:
                self.say(f"tune {len(self.evaluated)}: {gains}: p95 RMS {s.p95_rms_mm:.4g} mm, {s.diverged} diverged, "
                         f"p95 saturated {s.p95_saturated:.3f}, survived {s.survived:.0%}" + (f"; {short}" if short else ""))
            else:
                self.say(f"tune {len(self.evaluated)}: {gains}: {short}, not swept")
        return [self._cache[tuple(x)] for x in xs]

    def best(self) -> Candidate:
        return min(self.evaluated, key=lambda c: c.cost)


def tune(sweep: SweepSpec, names: tuple[str, ...], executor: Executor, method: str, budget: int,
         max_saturation: float, limit_mm: float, say: Callable[[str], None], n_draws: int | None = None,
         margin: MarginCheck | None = None, objective: str = "p95") -> TuneResult:
    """The gains of least cost (module docstring; `objective` one of OBJECTIVES) within `budget` candidate
    sweeps, each over the `n_draws` draws of `tuning_draws` among the sweep's (all of them if None); with
    `margin`, among the gains that hold its phase margin at every corner."""
    chosen = tuning_draws(sweep, sweep.n_draws if n_draws is None else n_draws)
    tuner = Tuner(sweep, names, executor, max_saturation, limit_mm, say, chosen, margin, objective)
    before = tuner.evaluate([tuner.start], sweep_all=True)[0]
    bounds = optimize.Bounds(tuner.start - SPAN, tuner.start + SPAN)
    if method == "nelder-mead":
        simplex = np.vstack([tuner.start, tuner.start + SIMPLEX_STEP * np.eye(len(names))])
        found = optimize.minimize(lambda x: tuner.evaluate([x])[0].cost, tuner.start, method="Nelder-Mead",
                                  bounds=bounds, options={"initial_simplex": simplex, "maxfev": max(1, budget - 1),
                                                          "xatol": XTOL, "fatol": FTOL_MM})
        converged = bool(found.success)
    else:
        population = max(5, 2 * len(names))
        generations = max(1, (budget - 1) // population - 1)

        def costs(xt: np.ndarray) -> np.ndarray:
            return np.array([c.cost for c in tuner.evaluate(list(np.atleast_2d(xt.T)))])

        found = optimize.differential_evolution(
            costs, bounds, seed=sweep.seed, popsize=1, init=_initial_population(tuner.start, population, sweep.seed),
            maxiter=generations, polish=False, vectorized=True, updating="deferred", tol=0.0, atol=FTOL_MM)
        converged = bool(found.success)
    best = tuner.best()
    if not best.records:  # no candidate held the margin: the least short of it, swept for the report
        records = tuner.records([np.log([best.gains[n] for n in names])])[0]
        best = dataclasses.replace(best, score=score(records, limit_mm), records=records)
    return TuneResult(before=before, after=best, evaluations=len(tuner.evaluated), method=method,
                      history=tuple(c.cost for c in tuner.evaluated), converged=converged,
                      draws=tuple(d.index for d in chosen))


def validate(sweep: SweepSpec, gains: dict[str, float], n_draws: int, executor: Executor, limit_mm: float) -> Score:
    """The score of ARC with `gains` over the sweep's first `n_draws` draws (those it was tuned on among
    them when they were picked from no more): whether the tuned result holds beyond the draws the search saw."""
    from arcgen.sweep.sweep import run_sweep

    check = dataclasses.replace(sweep, spec=with_values(sweep.spec, gains), n_draws=n_draws, controllers=("ARC",))
    return score(run_sweep(check, executor, f"validation, {n_draws} draws").records, limit_mm)


def _initial_population(start: np.ndarray, size: int, seed: int) -> np.ndarray:
    """The model's gains and size − 1 others, log-uniform within one decade of them (seeded)."""
    rng = np.random.default_rng(seed)
    others = start + rng.uniform(-math.log(10.0), math.log(10.0), (size - 1, len(start)))
    return np.vstack([start, others])
