"""Output-error refinement: simulate the measured runs and fit all parameters at once.

The logs are cut into windows of `WINDOW` seconds (multiple shooting without continuity
constraints: each window starts from the measured, smoothed state, so an open-loop simulation
of a closed-loop run cannot drift away). Every window is simulated from the logged valve command
and supply pressures by the project's plant (`arcgen.hydraulics.plant.Plant`, the simulator's) in
the structure the identification fits (`plant_configs`) — (1)-(3) with the controller's friction
law, the model file's leakage, a valve lag and the orifice law with a small laminar region for the
integrator's sake — by its classical RK4 on the log's grid, all windows together. The simulated
x1, P1, P2 are compared with the measured ones, each divided by its noise level, and
scipy.optimize.least_squares (trust-region reflective, soft-L1 loss: windows the model cannot
follow, e.g. stiction at rest, weigh less) moves the parameters, starting at the equation-error
values. Positive parameters are fitted as logarithms; b and Fc are bounded below by 0.

The refinement cannot wander: each parameter is fenced in from the equation-error value
(`FACTOR`: kq1, kq2 within ×/÷ 1.5, βe and m within ×/÷ 2.5, the friction within 4 times its
first value or a force scale) and the valve's bandwidth within `VALVE_HZ`, with a weak prior (one
σ is the fence's half-width) toward the first values; it starts from the best of several points
(`STARTS`: the valve faster and slower than the first stage found, all simulated as one batch). A parameter that ends
on a fence is reported (`Fit.at_bound`): the data push it where the model no longer explains them.
An internal leakage beyond the model file's (`Ctm`) is fitted too, with βe (whose pressure
transients tell the two apart), as a nuisance: it is reported (`trust`), never written, and it
keeps a leakage the file lacks out of βe and kq.

The valve's order is chosen from the data: the refinement runs with a first-order lag and with a
second-order valve (bandwidth and damping), and keeps the second only when its residual is lower by
more than the penalty of its extra parameter (`ORDER_PENALTY`: a BIC, the residuals being in noise
units) and by at least `MIN_GAIN` of the cost: model errors elsewhere (a friction, entrained
air) make any extra parameter lower the cost a little, and an overdamped second-order valve is a lag.
A resonant one (damping below `RESONANT`), which no lag can mimic, needs `MIN_GAIN_RESONANT` only.

Intervals (`intervals`): the largest of three variances of each parameter, so that none is
overconfident: the residual variance (inflated by the residuals' correlation time) times (JᵀJ)⁻¹;
a block bootstrap over the windows, linearised (the sandwich H⁻¹·Σ gᵦ·gᵦᵀ·H⁻¹ with gᵦ the gradient
of block b of windows): the spread the residual really has, correlated within a window; and
a leave-one-log-out jackknife, linearised in the same way: the spread between logs, which a model
error that differs from log to log (a valve, a friction, a leakage) leaves. None of them sees a
structural error that every log shares: the model's one βe, where entrained air makes the effective
bulk modulus rise with pressure, comes out low on every log alike. So βe has a model-structure
check (`pressure_split`): refitted as two moduli, one for the chambers below the median logged
pressure and one above it; when the two disagree beyond their intervals, the spread between them
is a floor under βe's σ, and a spread beyond the trust check's βe allowance is refused (`trust`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from arcgen.hydraulics.plant import STATE_SIZE, Plant, PlantConfig
from arcgen.identify.equation_error import Estimate, Fit, Known, WindowResidual, correlation_time
from arcgen.identify.physics import valve_states
from arcgen.identify.logs import IdentifyError
from arcgen.identify.segments import FLOW_FILTER, Features

WINDOW = 0.25  # s
MAX_WINDOWS = 160
MAX_STEP = 1.0e-3  # s: RK4 substeps at most this long
LAMINAR = 2.0e-3  # of Ps - Pr: the orifice law is linear below this pressure drop
STEP = 1.0e-4  # forward-difference step of the Jacobian (in log or scaled units)
MAX_EVALUATIONS = 30
FTOL, XTOL = 1e-5, 1e-4  # relative changes of the cost and of the parameters at which a fit has converged
LOG_PARAMETERS = ("kq1", "kq2", "beta_e", "m", "tau", "zeta")
ORDER = ("kq1", "kq2", "beta_e", "m", "b", "Fc", "tau", "zeta", "F0", "Ctm")
FACTOR = {"kq1": 1.5, "kq2": 1.5, "beta_e": 2.5, "m": 2.5, "tau": 4.0}  # fences around the first values
ZETA = (0.2, 2.0)  # the second-order valve's damping ratios the refinement may reach
LEAK_SCALE = 1.0e-12  # m³/(s·Pa): the unit in which the extra internal leakage is fitted
LEAK_MAX = 1.0e-10  # m³/(s·Pa): the largest extra internal leakage fitted (30 l/min at 5 MPa)
# starts besides the first stage's values: the valve's bandwidth scaled by these (and its damping)
STARTS = {1: ((1.0, None), (0.4, None), (0.7, None), (1.5, None), (2.5, None)),
          2: ((1.0, 0.7), (0.6, 1.0), (1.0, 0.4), (1.5, 0.7), (0.7, 0.5), (1.3, 1.0))}
ORDER_PENALTY = 1.0  # × ln(n) per extra parameter (BIC)
MIN_GAIN = 0.02  # the second-order valve must lower the cost by at least this fraction,
MIN_GAIN_RESONANT = 0.003  # or by this much with a resonance no lag has (damping below RESONANT)
RESONANT = 0.5
BLOCK = 1.0  # s: windows of one piece within this span form one block of the bootstrap
VALVE_HZ = (2.0, 150.0)  # the valve bandwidths the refinement may reach
FRICTION_FACTOR = 4.0
SPLIT_SIGMAS = 2.0  # βe of the low- and high-pressure halves disagreeing beyond this: the model's structure
AT_BOUND = 0.01  # a parameter within 1 % of its fence's width of a fence ended there


@dataclass
class _Group:
    """Windows of one sample period: inputs and measurements as (W, L) arrays."""

    dt: float
    substeps: int
    t: np.ndarray
    u: np.ndarray
    Ps: np.ndarray
    Pr: np.ndarray
    x: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    weight: np.ndarray  # (W, L): 1 / the noise scale of each grid sample (0 where bridged: no data)
    start: np.ndarray  # (W, 4): x, v, P1, P2 at the first sample
    pieces: list[tuple[int, int]]  # (feature index, first sample) of each window
    sigma_x: float
    sigma_p: float


def windows(feats: Sequence[Features]) -> list[_Group]:
    """Windows that lie in valid samples and hold motion or a pressure transient."""
    chosen: dict[float, list[tuple[int, int, int]]] = {}
    for i, f in enumerate(feats):
        n = max(int(round(WINDOW / f.piece.dt)), 10)
        for a in range(0, len(f.piece) - n, n):
            span = slice(a, a + n)
            if f.valid[span].all() and (f.moving[span].any() or f.transient[span].any()):
                chosen.setdefault(f.piece.dt, []).append((i, a, n))
    everything = sum(len(v) for v in chosen.values())
    keep = max(1, min(everything, MAX_WINDOWS))
    groups = []
    for dt, items in sorted(chosen.items()):
        share = max(1, round(len(items) * keep / everything))
        pick = np.unique(np.linspace(0, len(items) - 1, share).round().astype(int))
        items = [items[k] for k in pick]
        n = items[0][2]
        rows = {name: [] for name in ("t", "u", "Ps", "Pr", "x", "P1", "P2")}
        start, weight = [], []
        for i, a, _ in items:
            p, f = feats[i].piece, feats[i]
            span = slice(a, a + n)
            for name in rows:
                rows[name].append(getattr(p, name if name != "x" else "x1")[span])
            w = np.ones(n) if p.noise_scale is None else 1.0 / p.noise_scale[span]
            weight.append(np.where(p.bridged[span], 0.0, w) if p.bridged is not None else w)
            p1 = FLOW_FILTER.smooth(p.P1, dt)[a]
            p2 = FLOW_FILTER.smooth(p.P2, dt)[a]
            start.append((f.x_f[a], f.v_f[a], p1, p2))
        groups.append(_Group(
            dt=dt, substeps=max(1, math.ceil(dt / MAX_STEP - 1e-9)),
            **{k: np.array(v) for k, v in rows.items()}, weight=np.array(weight), start=np.array(start),
            pieces=[(i, a) for i, a, _ in items],
            sigma_x=max(float(np.median([feats[i].sigma_x for i, _, _ in items])), 1e-5),
            sigma_p=max(float(np.median([feats[i].sigma_p for i, _, _ in items])), 1e3)))
    return groups


def simulate(group: _Group, feats: Sequence[Features], known: Known,
             sets: Sequence[Mapping[str, float]], order: int = 1) -> np.ndarray:
    """x1, P1, P2 of every window of the group under each parameter set: (K, 3, W, L).

    The K sets are simulated as one batch (a finite-difference Jacobian costs about one run) by the
    project's plant (`arcgen.hydraulics.plant.Plant`, K·W runs: `plant_configs`), stepped on the
    log's grid with the logged command and the logged supply and return pressures held over each
    sample, its laminar region `LAMINAR` of their span. A set's `p_split`, `beta_low`, `beta_high`
    (the structure check's) make βe two moduli, beta_e·beta_low below p_split and beta_e·beta_high
    above it. Between RK4 steps the chamber pressures are held within 20 % of the span beyond Pr
    and Ps: not physics (no converged simulation of a rig comes near), a fence that keeps a trial
    the integrator cannot follow finite for the least-squares fit."""
    K = len(sets)
    W, L = group.u.shape
    configs = [c for c in plant_configs(known, sets, order) for _ in range(W)]
    beta_split = None
    if any("p_split" in p for p in sets):
        def column(name: str, default: float) -> np.ndarray:
            return np.repeat(np.array([p.get(name, default) for p in sets], dtype=float), W)

        beta = np.repeat(np.array([p["beta_e"] for p in sets], dtype=float), W)
        beta_split = (column("p_split", math.inf), beta * column("beta_low", 1.0), beta * column("beta_high", 1.0))
    plant = Plant(known.plant, configs, laminar_share=LAMINAR, beta_split=beta_split)
    s = np.zeros((STATE_SIZE, K * W))
    s[:4] = np.tile(group.start.T, (1, K))
    spool = [_spool(feats, group, p, order) for p in sets]
    s[4] = np.concatenate([xv for xv, _ in spool])
    s[5] = np.concatenate([dxv for _, dxv in spool])
    out = np.empty((3, K * W, L))
    h = group.dt / group.substeps
    u_all, Ps_all, Pr_all = (np.tile(a, (K, 1)) for a in (group.u, group.Ps, group.Pr))
    for k in range(L):
        out[:, :, k] = s[[0, 2, 3]]
        if k == L - 1:
            break
        u, Ps, Pr = u_all[:, k], Ps_all[:, k], Pr_all[:, k]
        span = Ps - Pr
        low, high = Pr - 0.2 * span, Ps + 0.2 * span
        for _ in range(group.substeps):
            s = plant.advance(0.0, s, u, h, supply=(Ps, Pr))
            np.clip(s[2], low, high, out=s[2])
            np.clip(s[3], low, high, out=s[3])
    return out.reshape(3, K, W, L).transpose(1, 0, 2, 3)


def plant_configs(known: Known, sets: Sequence[Mapping[str, float]], order: int = 1) -> list[PlantConfig]:
    """The plant of each parameter set: (1)-(3) with the controller's friction law b·v + Fc·tanh(v/v_c)
    and the constant force F0 (against +x1: load_force = −F0), the model file's leakage plus the
    set's extra internal `Ctm`, a valve of time constant τ (ωn = 1/τ; damping `zeta` when second
    order; its travel unlimited), no air, no end stops; one RK4 step an `advance` (`simulate` takes
    the group's substeps itself, the pressure fence between them). The laminar region is the
    simulation's (`LAMINAR` of the span, `simulate`)."""
    g = known.plant
    return [PlantConfig(
        mass=p["m"], friction="smooth", b=p["b"], Fc=p["Fc"], Fs=p["Fc"], v_smooth=known.v_c,
        Ctm=g.Ctm + p["Ctm"], Cem1=g.Cem1, Cem2=g.Cem2, beta_e=p["beta_e"], kq1=p["kq1"], kq2=p["kq2"],
        valve_hz=1.0 / (2.0 * math.pi * p["tau"]), valve_order=order,
        valve_damping=p["zeta"] if order == 2 else 0.7, xv_limit=math.inf, load_force=-p["F0"],
        substeps=1) for p in sets]


def _spool(feats: Sequence[Features], group: _Group, p: Mapping[str, float], order: int
           ) -> tuple[np.ndarray, np.ndarray]:
    """The spool and its rate at the start of each window of the group, from the command before it."""
    zeta = p["zeta"] if order == 2 else None
    responses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    xv, dxv = [], []
    for i, a in group.pieces:
        if i not in responses:
            responses[i] = valve_states(feats[i].piece.u, group.dt, p["tau"], zeta)
        xv.append(responses[i][0][a])
        dxv.append(responses[i][1][a])
    return np.array(xv), np.array(dxv)


@dataclass
class _Problem:
    """The refinement's unknowns and data: which parameters are free, their scales and fences."""

    feats: Sequence[Features]
    known: Known
    groups: list[_Group]
    order: int
    fixed: dict[str, float]
    free: list[str]
    force_scale: float
    b_scale: float

    def scale(self, n: str) -> float:
        return {"b": self.b_scale, "Ctm": LEAK_SCALE}.get(n, self.force_scale)

    def to_x(self, values: Mapping[str, float]) -> np.ndarray:
        return np.array([math.log(values[n]) if n in LOG_PARAMETERS else values[n] / self.scale(n)
                         for n in self.free])

    def to_values(self, x: np.ndarray) -> dict[str, float]:
        values = dict(self.fixed)
        for n, xi in zip(self.free, x):
            values[n] = math.exp(xi) if n in LOG_PARAMETERS else xi * self.scale(n)
        return values

    def residual_sets(self, xs: Sequence[np.ndarray]) -> np.ndarray:
        """Residuals (K, n) of K parameter vectors, simulated together, in noise units."""
        sets = [self.to_values(x) for x in xs]
        parts: list[list[np.ndarray]] = [[], [], []]
        for g in self.groups:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a diverging trial: checked below
                sim = simulate(g, self.feats, self.known, sets, self.order)
            for j, (measured, sigma) in enumerate(((g.x, g.sigma_x), (g.P1, g.sigma_p), (g.P2, g.sigma_p))):
                parts[j].append(((sim[:, j] - measured) * (g.weight / sigma))[:, :, 1:].reshape(len(xs), -1))
        r = np.concatenate([np.concatenate(p, axis=1) for p in parts], axis=1)
        return np.where(np.isfinite(r), r, 1e6)

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """For each residual row: its window (numbered over all groups) and its log."""
        window, log = [], []
        names = sorted({f.piece.name.split("[")[0] for f in self.feats})
        for _ in range(3):
            first = 0
            for g in self.groups:
                W, L = g.u.shape
                window.append(np.repeat(np.arange(first, first + W), L - 1))
                log.append(np.repeat([names.index(self.feats[i].piece.name.split("[")[0]) for i, _ in g.pieces],
                                     L - 1))
                first += W
        return np.concatenate(window), np.concatenate(log)

    def pressures(self) -> np.ndarray:
        """For each residual row: the measured pressure of its chamber [Pa] (NaN for the x1 rows)."""
        out = [np.full(sum(g.u.shape[0] * (g.u.shape[1] - 1) for g in self.groups), np.nan)]
        for name in ("P1", "P2"):
            out.append(np.concatenate([getattr(g, name)[:, 1:].ravel() for g in self.groups]))
        return np.concatenate(out)

    def blocks(self) -> np.ndarray:
        """The bootstrap block of each window: windows of one piece within BLOCK seconds."""
        out, number, last = [], -1, (None, -math.inf)
        for g in self.groups:
            for i, a in g.pieces:
                t = float(self.feats[i].piece.t[a])
                if i != last[0] or t - last[1] >= BLOCK:
                    number += 1
                    last = (i, t)
                out.append(number)
        return np.array(out)


@dataclass
class _Solution:
    x: np.ndarray
    cost: float  # the least-squares cost (soft-L1) of the data rows
    J: np.ndarray
    r: np.ndarray
    result: object


def _solve(problem: _Problem, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray, prior_x: np.ndarray,
           prior_sd: np.ndarray, evaluations: int) -> _Solution:
    n = len(problem.free)

    def residuals(x: np.ndarray) -> np.ndarray:
        return np.concatenate([problem.residual_sets([x])[0], (x - prior_x) / prior_sd])

    def jacobian(x: np.ndarray) -> np.ndarray:
        steps = STEP * np.maximum(1.0, np.abs(x))
        steps = np.where(x + steps > upper, -steps, steps)  # stay inside the fences
        shifted = [x] + [x + np.eye(n)[i] * steps[i] for i in range(n)]
        r = problem.residual_sets(shifted)
        return np.vstack([((r[1:] - r[0]) / steps[:, None]).T, np.diag(1.0 / prior_sd)])

    x0 = np.clip(x0, lower + 1e-6 * (upper - lower), upper - 1e-6 * (upper - lower))
    result = least_squares(residuals, x0, jac=jacobian, bounds=(lower, upper), method="trf",
                           loss="soft_l1", f_scale=3.0, max_nfev=evaluations, ftol=FTOL, xtol=XTOL)
    r = result.fun[:-n]
    z = (r / 3.0) ** 2
    cost = float(np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)) * 9.0 / 2.0)
    return _Solution(result.x, cost if np.all(np.isfinite(r)) else math.inf, result.jac[:-n], r, result)


def refine(feats: Sequence[Features], known: Known, first: Mapping[str, Estimate],
           wanted: Sequence[str], orders: Sequence[int] | None = None) -> Fit:
    """All parameters at once from the equation-error values `first` (the valve always, unless the
    model file gives it); the valve's order chosen from `orders` (both unless given)."""
    plant = known.plant
    given_valve = known.tau is not None
    if orders is None:
        orders = (known.order,) if given_valve else (1, 2)
    groups = windows(feats)
    force_scale = max(plant.A1 * (plant.Ps - plant.Pr) * 0.01, 1.0)
    fits: dict[int, tuple[_Problem, _Solution, np.ndarray, np.ndarray]] = {}
    defaults = {"tau": 0.01, "F0": 0.0, "b": 0.0, "Fc": 0.0, "Ctm": 0.0, "zeta": 0.7}
    first_values = {n: first[n].value if n in first else defaults.get(n, math.nan) for n in ORDER}
    previous: dict[str, float] | None = None  # the first order's solution starts the second
    for order in sorted(orders):
        fixed = {n: getattr(plant, n) for n in ("kq1", "kq2", "beta_e", "m", "b", "Fc") if known.given(n)}
        if given_valve:
            fixed["tau"] = known.tau
            if order == 2:
                fixed["zeta"] = known.zeta
        if order == 1:
            fixed["zeta"] = math.nan
        if "beta_e" in fixed:  # the leakage is fitted with βe only: pressure transients tell them apart
            fixed["Ctm"] = 0.0
        free = [n for n in ORDER if n not in fixed]
        problem = _Problem(feats, known, groups, order, fixed, free, force_scale, force_scale / 0.1)
        start = dict(first_values)
        if order == 2 and not given_valve:
            start["tau"] /= 2.0 * start["zeta"]  # the same delay at low frequency: 2ζ/ωn = τ
        x_first = problem.to_x(start)
        lower, upper = fences(free, x_first, plant.Ctm)
        prior_sd = 0.5 * (upper - lower)
        prior_sd[~np.isfinite(prior_sd)] = 1.0
        prior_x = np.clip(x_first, lower, upper)
        base = dict(start) if previous is None else {**start, **{n: v for n, v in previous.items()
                                                                   if n not in ("tau", "zeta")}}
        if previous is not None and not given_valve:
            base["tau"] = previous["tau"] / (2.0 * start["zeta"])
        starts = []
        for speed, zeta in (STARTS[order] if "tau" in free else ((1.0, None),)):
            values = dict(base)
            values["tau"] = base["tau"] / speed
            if zeta is not None and "zeta" in free:
                values["zeta"] = zeta
                values["tau"] = base["tau"] * 2.0 * start["zeta"] / (2.0 * zeta) / speed
            starts.append(np.clip(problem.to_x(values), lower, upper))
        # the starts simulated as one batch; the least-squares fit goes on from the best
        scout = problem.residual_sets(starts)
        z = (scout / 3.0) ** 2
        best = int(np.argmin(np.sum(np.sqrt(1.0 + z), axis=1)))
        solution = _solve(problem, starts[best], lower, upper, prior_x, prior_sd, MAX_EVALUATIONS)
        fits[order] = (problem, solution, lower, upper)
        previous = problem.to_values(solution.x)
    order_costs = {order: sol.cost for order, (_, sol, _, _) in fits.items()}
    chosen = min(fits)
    if 2 in fits and 1 in fits:
        n = max(len(fits[1][1].r), 2)
        c1, c2 = order_costs[1], order_costs[2]
        zeta = fits[2][0].to_values(fits[2][1].x).get("zeta", math.nan)
        gain = MIN_GAIN if not zeta < RESONANT else MIN_GAIN_RESONANT
        # the cost is in noise units: twice its drop is the χ² of the extra parameter (BIC: > ln n)
        if c2 < c1 * (1.0 - gain) and 2.0 * (c1 - c2) > ORDER_PENALTY * math.log(n):
            chosen = 2
    problem, solution, lower, upper = fits[chosen]
    return _finish(problem, solution, lower, upper, order_costs)


def _finish(problem: _Problem, solution: _Solution, lower: np.ndarray, upper: np.ndarray,
            order_costs: Mapping[int, float]) -> Fit:
    free, feats, groups = problem.free, problem.feats, problem.groups
    values = problem.to_values(solution.x)
    J, r = solution.J, solution.r
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J)) and np.max(np.abs(r), initial=0.0) < 1e6):
        raise IdentifyError("the output-error refinement simulated a run that diverged (a NaN or an overflow): "
                            "the logs contradict the model; check the columns and their units")
    at_bound = {}
    for i, n in enumerate(free):
        width = upper[i] - lower[i]
        if not np.isfinite(width) or (n in ("b", "Fc") and solution.x[i] - lower[i] < AT_BOUND * width):
            continue  # b, Fc ≥ 0 is physics, not a fence
        if n == "Ctm" and solution.x[i] - lower[i] < AT_BOUND * width:
            continue  # no leakage at all is physics too
        for side, edge in (("lower", lower[i]), ("upper", upper[i])):
            if abs(solution.x[i] - edge) < AT_BOUND * width:
                at_bound[n] = f"its {side} bound {_shown(n, problem.to_values(_replaced(solution.x, i, edge))[n])}"
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0.0] = 1.0
    singular = np.linalg.svd(J / norms, compute_uv=False)
    cond = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    window_of, log_of = problem.rows()
    cov, sources = intervals(J, r, len(free), problem.blocks()[window_of], log_of)
    if "beta_e" in free:  # the model-structure check: βe fitted on low- and on high-pressure chambers
        i = free.index("beta_e")
        split = pressure_split(problem, values, r)
        sources["pressure split"] = np.array(split)
        if split[4] ** 2 > cov[i, i]:  # the spread the constant βe cannot explain: a floor under its variance
            scale = np.ones(len(free))
            scale[i] = split[4] / math.sqrt(max(cov[i, i], 1e-300))
            cov = cov * np.outer(scale, scale)
    seconds = sum(g.u.size * g.dt for g in groups)
    used = len({feats[i].piece.name.split("[")[0] for g in groups for i, _ in g.pieces})
    data = f"{sum(len(g.u) for g in groups)} windows of {WINDOW:g} s ({seconds:.1f} s) of {used} log(s)"
    estimates = {}
    for i, n in enumerate(free):
        sd = math.sqrt(max(cov[i, i], 0.0))
        sd *= values[n] if n in LOG_PARAMETERS else problem.scale(n)
        estimates[n] = Estimate(n, values[n], sd, "output error", data)
    for n in ("tau", "zeta"):
        if n in problem.fixed and math.isfinite(problem.fixed[n]):
            estimates[n] = Estimate(n, problem.fixed[n], 0.0, "given", "the model file")
    series, per_window = [], []
    for g in groups:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            sx, s1, s2 = simulate(g, feats, problem.known, [values], problem.order)[0]
        series.append({"t": g.t, "x": g.x, "x_sim": sx, "P1": g.P1, "P1_sim": s1, "P2": g.P2, "P2_sim": s2})
        count = np.maximum(np.count_nonzero(g.weight[:, 1:], axis=1), 1)
        rx, r1, r2 = (np.sqrt(np.sum(((a - b) * (g.weight / s))[:, 1:] ** 2, axis=1) / count)
                      for a, b, s in ((sx, g.x, g.sigma_x), (s1, g.P1, g.sigma_p), (s2, g.P2, g.sigma_p)))
        for w, (i, a) in enumerate(g.pieces):
            piece = feats[i].piece
            per_window.append(WindowResidual(piece.name.split("[")[0], float(piece.t[a]), float(rx[w]),
                                             float(r1[w]), float(r2[w]), g.sigma_x, g.sigma_p))
    rms = float(np.sqrt(np.mean(r * r)))
    title = f"output error (all parameters, {'first' if problem.order == 1 else 'second'}-order valve)"
    return Fit(title, estimates, cond, len(r) // 3, seconds, rms, "noise σ", series, per_window, at_bound,
               problem.order, dict(order_costs), sources)


def intervals(J: np.ndarray, r: np.ndarray, p: int, block: np.ndarray, log: np.ndarray
              ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The covariance of the parameters: for each, the largest of the Jacobian's, the block
    bootstrap's (linearised: a sandwich over blocks of windows) and the leave-one-log-out
    jackknife's (linearised) variances. Returns it and the three variances' diagonals."""
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0.0] = 1.0
    Js = J / norms
    H = np.linalg.pinv(Js.T @ Js, rcond=1e-12)
    dof = max(len(r) - p, 1)
    jacobian = H * (float(r @ r) / dof * correlation_time(r))
    gradients = Js * r[:, None]
    out = {"jacobian": np.diag(jacobian)}
    covs = [jacobian]
    for name, labels in (("bootstrap", block), ("jackknife", log)):
        groups = np.unique(labels)
        G = len(groups)
        if G < 3:
            continue
        g = np.stack([gradients[labels == k].sum(axis=0) for k in groups])  # (G, p)
        if name == "bootstrap":
            meat = (g - g.mean(axis=0)).T @ (g - g.mean(axis=0)) * G / (G - 1)
            cov = H @ meat @ H * max(1.0, G / max(G - p, 1))
        else:
            shifts = g @ H  # each log's pull on the parameters (one Gauss-Newton step without it)
            d = shifts - shifts.mean(axis=0)
            cov = d.T @ d * (G - 1) / G
        out[name] = np.diag(cov)
        covs.append(cov)
    variance = np.max(np.stack([np.diag(c) for c in covs]), axis=0)
    scale = np.sqrt(variance / np.maximum(np.diag(jacobian), 1e-300))
    cov = jacobian * np.outer(scale, scale)  # the Jacobian's correlations, the largest variances
    return cov / np.outer(norms, norms), {k: v / norms**2 for k, v in out.items()}


def pressure_split(problem: _Problem, values: Mapping[str, float], r: np.ndarray) -> tuple[float, ...]:
    """The model-structure check of βe: the model's one βe replaced by two, one for a chamber below
    the median logged chamber pressure and one above it, fitted (one Gauss-Newton step from the
    refined βe, the other parameters at their refined values, sensitivities simulated) on the same
    windows: (log βe low, log βe high relative to the refined, σ low, σ high, spread, the median
    pressure [Pa]). A constant βe finds the halves alike; entrained air, whose compliance falls with pressure, makes the low half's
    lower. The spread is |high − low| when they disagree beyond `SPLIT_SIGMAS` σ of their difference
    (else 0): the variation of the effective modulus over the logged pressures that the one βe cannot
    represent. It is a floor under βe's σ, a Type-B term taken from the data by the rule the two
    stages' difference follows (`pipeline._widened`): two estimates that weight the data differently
    differ by the structural error, and the refined value, a weighted mean of the halves' moduli,
    errs by as much (the oil's own modulus lies beyond the stiffer half's: on the 'plant' variant of
    `identify_rig` the refined βe is 6 % low with the halves 9 % apart; half the spread as σ left one
    of ten drawn rigs, 6 % low with the halves 5 % apart, outside its interval). The sensitivities
    are simulated, not taken from the rows' pressures: a pressure transient's misfit at one sample
    is the modulus's effect along the whole path that led to it."""
    pressure = problem.pressures()
    rows = np.isfinite(pressure)
    middle = float(np.median(pressure[rows]))
    base = {**values, "p_split": middle}
    sets = [base, {**base, "beta_low": math.exp(STEP)}, {**base, "beta_high": math.exp(STEP)}]
    parts: list[list[np.ndarray]] = [[], [], []]
    for g in problem.groups:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            sim = simulate(g, problem.feats, problem.known, sets, problem.order)
        for j, sigma in ((0, g.sigma_x), (1, g.sigma_p), (2, g.sigma_p)):
            parts[j].append((sim[:, j] * (g.weight / sigma))[:, :, 1:].reshape(len(sets), -1))
    y = np.concatenate([np.concatenate(p, axis=1) for p in parts], axis=1)
    A = ((y[1:] - y[0]) / STEP).T  # (n, 2): the rows' sensitivities to the low and the high βe
    if not (np.all(np.isfinite(A)) and A.shape[0] == len(r)):
        return (0.0, 0.0, math.inf, math.inf, 0.0, middle)
    w = (1.0 + (r / 3.0) ** 2) ** -0.25  # the soft-L1 loss's weights, as in the refinement
    Aw, rw = A * w[:, None], r * w
    H = np.linalg.pinv(Aw.T @ Aw, rcond=1e-12)
    shift = -H @ (Aw.T @ rw)
    rest = rw + Aw @ shift
    cov = H * (float(rest @ rest) / max(len(rest) - 2, 1) * correlation_time(rest))
    low, high = float(shift[0]), float(shift[1])
    sd = math.sqrt(max(cov[0, 0] + cov[1, 1] - 2.0 * cov[0, 1], 0.0))
    disagree = abs(high - low) > SPLIT_SIGMAS * sd
    return (low, high, math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1]), abs(high - low) if disagree else 0.0,
            middle)


def fences(free: Sequence[str], x0: np.ndarray, Ctm: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The refinement's bounds (in its own units: logarithms, scaled forces) around the first values."""
    lower, upper = [], []
    for n, x in zip(free, x0):
        if n == "zeta":
            lo, hi = math.log(ZETA[0]), math.log(ZETA[1])
        elif n == "Ctm":  # the total internal leakage Ctm + extra from 0 to LEAK_MAX
            lo, hi = -Ctm / LEAK_SCALE, LEAK_MAX / LEAK_SCALE
        elif n == "tau":
            fast, slow = (math.log(1.0 / (2.0 * math.pi * hz)) for hz in reversed(VALVE_HZ))
            lo, hi = max(x - math.log(FACTOR[n]), fast), min(x + math.log(FACTOR[n]), slow)
            if lo >= hi:  # a first value outside the plausible range: the range alone
                lo, hi = fast, slow
        elif n in LOG_PARAMETERS:
            lo, hi = x - math.log(FACTOR[n]), x + math.log(FACTOR[n])
        elif n == "F0":
            lo, hi = x - FRICTION_FACTOR * max(abs(x), 1.0), x + FRICTION_FACTOR * max(abs(x), 1.0)
        else:  # b, Fc (scaled): from 0 to a few times the first value or the scale
            lo, hi = 0.0, FRICTION_FACTOR * max(x, 1.0)
        lower.append(lo)
        upper.append(hi)
    return np.array(lower), np.array(upper)


def _replaced(x: np.ndarray, i: int, value: float) -> np.ndarray:
    out = x.copy()
    out[i] = value
    return out


def _shown(name: str, value: float) -> str:
    if name == "Ctm":
        return f"{value:.3g} m³/(s·Pa)"
    if name == "tau":
        return f"{1e3 * value:.3g} ms (a {1.0 / (2.0 * math.pi * value):.3g} Hz valve)"
    return f"{value:.4g}"
