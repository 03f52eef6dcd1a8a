"""Equation-error first pass: linear least squares on the cylinder's equations (`physics`).

1. Flow, quasi-steady segments (the paper's own method: constant-velocity moves, no leakage but
   the model file's): A·ẋ + leakage = kq·S(u·√ΔP) in each chamber → kq1, kq2.
2. Pressure dynamics, all valid samples: with kq1, kq2 from 1, the flow the valve passes and the
   flow the piston displaces differ by the compressibility term (1/βe)·V·Ṗ → 1/βe, by linear
   least squares for each valve time constant τ, τ by a bounded scalar search (a separable
   least-squares problem).
3. Force balance, samples in motion: A1·P1 − A2·P2 = m·ẍ + b·ẋ + Fc·tanh(ẋ/v_c) + F0 → m, b, Fc
   (bounded below by 0) and the constant F0.

Each equation is filtered as a whole by one Savitzky-Golay filter (`segments.FLOW_FILTER`,
`FORCE_FILTER`). Intervals: the residual variance times (XᵀX)⁻¹, inflated by the residual's
integrated autocorrelation time (the samples of a filtered equation are not independent).
Condition numbers are those of the regressor matrix with unit-norm columns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import lsq_linear, minimize_scalar

from arcgen.identify.physics import chamber_volumes, leakage_flows, orifice_roots, valve_lag
from arcgen.identify.segments import FLOW_FILTER, FORCE_FILTER, Features
from arcgen.hydraulics.model import PlantParams

TAU_RANGE = (1.0e-3, 0.1)  # s: valve time constants searched (1.6 Hz to 160 Hz)


@dataclass(frozen=True)
class Estimate:
    """One parameter: value and 1σ (SI), the stage and the data it came from."""

    name: str
    value: float
    sigma: float
    stage: str
    data: str


@dataclass
class Fit:
    """One least-squares fit: its estimates, condition number, and what the figures show."""

    title: str
    estimates: dict[str, Estimate]
    cond: float
    samples: int
    seconds: float
    rms: float
    unit: str
    series: list[dict[str, np.ndarray]] = field(default_factory=list)  # per piece: t, measured, predicted
    windows: list[WindowResidual] = field(default_factory=list)  # output error: the residual of each window
    at_bound: dict[str, str] = field(default_factory=dict)  # output error: parameter -> the bound it ended at
    valve_order: int = 1  # output error: the valve's order it chose
    order_costs: dict[int, float] = field(default_factory=dict)  # output error: the cost of each order tried
    interval_sources: dict[str, np.ndarray] = field(default_factory=dict)  # output error: variances (scaled)


@dataclass(frozen=True)
class WindowResidual:
    """The output-error residual of one window, RMS in noise σ: of x1, P1, P2 and of all three."""

    log: str
    t0: float
    x: float
    P1: float
    P2: float
    sigma_x: float  # m: the noise σ of the window's position
    sigma_p: float  # Pa: the noise σ of its pressures

    @property
    def rms(self) -> float:
        return math.sqrt((self.x**2 + self.P1**2 + self.P2**2) / 3.0)


@dataclass(frozen=True)
class Known:
    """The model file's values (NaN where `identify`), v_c of the controller's friction, and the
    valve if the model file gives one."""

    plant: PlantParams
    v_c: float
    tau: float | None = None  # s: the valve the model file gives (1/(2π·bandwidth)), None: fitted
    order: int = 1  # the given valve's order
    zeta: float | None = None  # the given second-order valve's damping

    def given(self, name: str) -> bool:
        return not math.isnan(getattr(self.plant, name))


def linear_fit(X: np.ndarray, y: np.ndarray, lower: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """θ, its covariance, the condition number and the residuals of y ≈ X·θ (θ ≥ lower)."""
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0.0] = 1.0
    Xs = X / scale
    if lower is None:
        theta_s = np.linalg.lstsq(Xs, y, rcond=None)[0]
    else:
        theta_s = lsq_linear(Xs, y, bounds=(lower * scale, np.inf), method="bvls").x
    residual = y - Xs @ theta_s
    singular = np.linalg.svd(Xs, compute_uv=False)
    cond = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    dof = max(len(y) - X.shape[1], 1)
    variance = float(residual @ residual) / dof * correlation_time(residual)
    try:
        cov_s = np.linalg.inv(Xs.T @ Xs) * variance
    except np.linalg.LinAlgError:
        cov_s = np.full((X.shape[1], X.shape[1]), np.inf)
    return theta_s / scale, cov_s / np.outer(scale, scale), cond, residual


def correlation_time(residual: np.ndarray, max_lag: int = 2000) -> float:
    """1 + 2·Σρk up to the first negative autocorrelation: how many samples count as one."""
    r = residual - residual.mean()
    n = len(r)
    if n < 4 or not np.any(r):
        return 1.0
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(r, size)
    acf = np.fft.irfft(spectrum * np.conj(spectrum), size)[: min(n, max_lag)]
    rho = acf / acf[0]
    negative = np.flatnonzero(rho[1:] < 0.0)
    stop = int(negative[0]) + 1 if negative.size else len(rho)
    return float(max(1.0, 1.0 + 2.0 * np.sum(rho[1:stop])))


def _seconds(feats: Sequence[Features], masks: Sequence[np.ndarray]) -> float:
    return float(sum(np.count_nonzero(mk) * f.piece.dt for f, mk in zip(feats, masks)))


def _logs(feats: Sequence[Features], masks: Sequence[np.ndarray]) -> int:
    return len({f.piece.name.split("[")[0] for f, mk in zip(feats, masks) if np.any(mk)})


def flow_terms(f: Features, plant: PlantParams, tau: float,
               fixed: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The flow filter applied to each term of the two chamber equations (valve lag τ).

    `fixed`, the terms that do not depend on τ from an earlier call, saves recomputing them."""
    p, dt, flt = f.piece, f.piece.dt, FLOW_FILTER
    xv = valve_lag(p.u, dt, tau)
    r1, r2 = orifice_roots(xv, p.P1, p.P2, p.Ps, p.Pr)
    if fixed is None:
        leak1, leak2 = leakage_flows(plant, p.P1, p.P2, p.Pr)
        V1, V2 = chamber_volumes(plant, f.x_f)
        fixed = {"lhs1": plant.A1 * f.v_f + flt.smooth(leak1, dt), "lhs2": plant.A2 * f.v_f + flt.smooth(leak2, dt),
                 "c1": -V1 * f.dP1_f, "c2": V2 * f.dP2_f, "V1": V1, "V2": V2}
    return {**fixed, "g1": flt.smooth(xv * r1, dt), "g2": flt.smooth(xv * r2, dt)}


def flow_fit(feats: Sequence[Features], known: Known) -> Fit:
    """Stage 1: kq1, kq2 from the quasi-steady samples (u held, pressures steady: xv = u)."""
    plant = known.plant
    masks = [f.steady for f in feats]
    terms = [flow_terms(f, plant, 0.0) for f in feats]
    estimates: dict[str, Estimate] = {}
    conds, rms, series = [], [], [{"t": f.piece.t[mk]} for f, mk in zip(feats, masks)]
    seconds = _seconds(feats, masks)
    data = f"{seconds:.2f} s of constant-speed motion in {_logs(feats, masks)} log(s)"
    for chamber in ("1", "2"):
        name = f"kq{chamber}"
        X = np.concatenate([tm["g" + chamber][mk] for tm, mk in zip(terms, masks)])[:, None]
        y = np.concatenate([tm["lhs" + chamber][mk] for tm, mk in zip(terms, masks)])
        for s, tm, mk in zip(series, terms, masks):
            s["measured" + chamber] = tm["lhs" + chamber][mk]
        if not known.given(name) and len(y) > 1 and np.any(X):
            theta, cov, cond, res = linear_fit(X, y)
            estimates[name] = Estimate(name, float(theta[0]), math.sqrt(cov[0, 0]), "equation error", data)
            conds.append(cond)
            rms.append(float(np.sqrt(np.mean(res**2))))
            k = float(theta[0])
        else:
            k = getattr(plant, name)
        for s, tm, mk in zip(series, terms, masks):
            s["predicted" + chamber] = k * tm["g" + chamber][mk] if math.isfinite(k) else s["measured" + chamber] * np.nan
    return Fit("flow, quasi-steady (kq1, kq2)", estimates, max(conds, default=1.0),
               int(sum(np.count_nonzero(mk) for mk in masks)), seconds, max(rms, default=0.0), "m³/s", series)


def pressure_fit(feats: Sequence[Features], known: Known, kq1: float, kq2: float) -> Fit:
    """Stage 2: 1/βe (linear) and the valve's τ (scalar search) from the chamber equations."""
    plant = known.plant
    masks = [f.data for f in feats]
    fixed_beta = known.given("beta_e")

    fixed = [flow_terms(f, plant, 0.0) for f in feats]

    def system(tau: float) -> tuple[np.ndarray, np.ndarray, list[dict[str, np.ndarray]]]:
        terms = [flow_terms(f, plant, tau, fx) for f, fx in zip(feats, fixed)]
        rows_y, rows_x = [], []
        for tm, mk in zip(terms, masks):
            rows_y += [(tm["lhs1"][mk] - kq1 * tm["g1"][mk]) / plant.A1,
                       (tm["lhs2"][mk] - kq2 * tm["g2"][mk]) / plant.A2]
            rows_x += [tm["c1"][mk] / plant.A1, tm["c2"][mk] / plant.A2]
        return np.concatenate(rows_x)[:, None], np.concatenate(rows_y), terms

    def solve(tau: float) -> tuple[float, float, float, float, np.ndarray, list[dict[str, np.ndarray]]]:
        X, y, terms = system(tau)
        if fixed_beta:
            inv_beta = 1.0 / plant.beta_e
            res = y - X[:, 0] * inv_beta
            return inv_beta, 0.0, 1.0, float(res @ res), res, terms
        theta, cov, cond, res = linear_fit(X, y)
        return float(theta[0]), math.sqrt(cov[0, 0]), cond, float(res @ res), res, terms

    if known.tau is not None:
        tau = known.tau
    else:
        grid = np.geomspace(*TAU_RANGE, 11)
        costs = [solve(t)[3] for t in grid]
        best = int(np.argmin(costs))
        lo, hi = np.log(grid[max(best - 1, 0)]), np.log(grid[min(best + 1, len(grid) - 1)])
        result = minimize_scalar(lambda s: solve(math.exp(s))[3], bounds=(lo, hi), method="bounded",
                                 options={"xatol": 5e-3})
        tau = math.exp(result.x)
    inv_beta, sigma_inv, cond, _, res, terms = solve(tau)
    seconds = _seconds(feats, masks)
    transient = _seconds(feats, [f.transient for f in feats])
    data = f"pressure transients ({transient:.2f} s) within {seconds:.1f} s of {_logs(feats, masks)} log(s)"
    estimates: dict[str, Estimate] = {}
    if not fixed_beta:
        beta = 1.0 / inv_beta if inv_beta > 0 else math.inf
        estimates["beta_e"] = Estimate("beta_e", beta, sigma_inv * beta * beta, "equation error", data)
    if known.tau is None:
        estimates["tau"] = Estimate("tau", tau, math.nan, "equation error", data)
    series = []
    for f, tm, mk in zip(feats, terms, masks):
        series.append({"t": f.piece.t[mk], "measured1": f.dP1_f[mk], "measured2": f.dP2_f[mk],
                       "predicted1": (kq1 * tm["g1"][mk] - tm["lhs1"][mk]) / (tm["V1"][mk] * inv_beta),
                       "predicted2": (tm["lhs2"][mk] - kq2 * tm["g2"][mk]) / (tm["V2"][mk] * inv_beta)})
    return Fit("pressure dynamics (beta_e, valve lag)", estimates, cond,
               int(sum(np.count_nonzero(mk) for mk in masks)), seconds, float(np.sqrt(np.mean(res**2))),
               "m/s (flow ÷ area)", series)


FORCE_NAMES = ("m", "b", "Fc", "F0")


def force_fit(feats: Sequence[Features], known: Known) -> Fit:
    """Stage 3: m, b, Fc ≥ 0 and the constant F0 from the force balance in motion."""
    plant = known.plant
    masks = [f.data & (np.abs(f.v_m) > f.thresholds["velocity"]) for f in feats]
    columns = {name: [] for name in FORCE_NAMES}
    ys = []
    for f, mk in zip(feats, masks):
        dt = f.piece.dt
        friction = FORCE_FILTER.smooth(np.tanh(f.v_m / known.v_c), dt)
        cols = {"m": f.a_m, "b": f.v_m, "Fc": friction, "F0": np.ones_like(f.v_m)}
        y = f.force_m.copy()
        for name in FORCE_NAMES[:3]:
            if known.given(name):
                y -= getattr(plant, name) * cols[name]
        for name in FORCE_NAMES:
            columns[name].append(cols[name][mk])
        ys.append(y[mk])
    free = [n for n in FORCE_NAMES if n == "F0" or not known.given(n)]
    X = np.stack([np.concatenate(columns[n]) for n in free], axis=1)
    y = np.concatenate(ys)
    lower = np.array([-np.inf if n == "F0" else 0.0 for n in free])
    seconds = _seconds(feats, masks)
    accel = _seconds(feats, [f.accelerating for f in feats])
    data = f"{accel:.2f} s of acceleration within {seconds:.1f} s of motion in {_logs(feats, masks)} log(s)"
    if len(y) <= len(free):
        return Fit("force balance (m, b, Fc)", {}, math.inf, len(y), seconds, 0.0, "N", [])
    theta, cov, cond, res = linear_fit(X, y, lower)
    estimates = {n: Estimate(n, float(v), math.sqrt(max(cov[i, i], 0.0)), "equation error", data)
                 for i, (n, v) in enumerate(zip(free, theta))}
    series, start = [], 0
    for f, yk, mk in zip(feats, ys, masks):
        stop = start + len(yk)
        series.append({"t": f.piece.t[mk], "measured": f.force_m[mk],
                       "predicted": f.force_m[mk] - res[start:stop]})
        start = stop
    return Fit("force balance (m, b, Fc)", estimates, cond, len(y), seconds,
               float(np.sqrt(np.mean(res**2))), "N", series)
