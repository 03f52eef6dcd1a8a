"""Output-error refinement: simulate the measured runs and fit all parameters at once.

The logs are cut into windows of `WINDOW` seconds (multiple shooting without continuity
constraints: each window starts from the measured, smoothed state, so an open-loop simulation
of a closed-loop run cannot drift away). Every window is simulated from the logged valve command
with the model of `physics` — (1)-(3) with the controller's friction law, the model file's
leakage, a first-order valve and the orifice law with a small laminar region for the
integrator's sake — by classical RK4 on the log's grid, all windows together. The simulated
x1, P1, P2 are compared with the measured ones, each divided by its noise level, and
scipy.optimize.least_squares (trust-region reflective, soft-L1 loss: windows the model cannot
follow, e.g. stiction at rest, weigh less) moves the parameters, starting at the equation-error
values. Positive parameters are fitted as logarithms; b and Fc are bounded below by 0.

The refinement cannot wander: each parameter is fenced in from the equation-error value
(`FACTOR`: kq1, kq2 within ×/÷ 1.5, βe and m within ×/÷ 2.5, the friction within 4 times its
first value or a force scale) and the valve's bandwidth within `VALVE_HZ`, with a weak prior (one
σ is the fence's half-width) toward the first values. A parameter that ends on a fence is
reported (`Fit.at_bound`): the data push it where the model no longer explains them.

Intervals: the residual variance, inflated by the residuals' correlation time, times (JᵀJ)⁻¹ at
the solution; the condition number is that of J with unit-norm columns.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from arcgen.identify.equation_error import Estimate, Fit, Known, WindowResidual, correlation_time
from arcgen.identify.physics import valve_lag
from arcgen.identify.logs import IdentifyError
from arcgen.identify.segments import FLOW_FILTER, Features

WINDOW = 0.25  # s
MAX_WINDOWS = 160
MAX_STEP = 1.0e-3  # s: RK4 substeps at most this long
LAMINAR = 2.0e-3  # of Ps - Pr: the orifice law is linear below this pressure drop
STEP = 1.0e-4  # forward-difference step of the Jacobian (in log or scaled units)
MAX_EVALUATIONS = 30
LOG_PARAMETERS = ("kq1", "kq2", "beta_e", "m", "tau")
ORDER = ("kq1", "kq2", "beta_e", "m", "b", "Fc", "tau", "F0")
FACTOR = {"kq1": 1.5, "kq2": 1.5, "beta_e": 2.5, "m": 2.5, "tau": 4.0}  # fences around the first values
VALVE_HZ = (2.0, 150.0)  # the valve bandwidths the refinement may reach
FRICTION_FACTOR = 4.0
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
        start = []
        for i, a, _ in items:
            p, f = feats[i].piece, feats[i]
            span = slice(a, a + n)
            for name in rows:
                rows[name].append(getattr(p, name if name != "x" else "x1")[span])
            p1 = FLOW_FILTER.smooth(p.P1, dt)[a]
            p2 = FLOW_FILTER.smooth(p.P2, dt)[a]
            start.append((f.x_f[a], f.v_f[a], p1, p2))
        groups.append(_Group(
            dt=dt, substeps=max(1, math.ceil(dt / MAX_STEP - 1e-9)),
            **{k: np.array(v) for k, v in rows.items()}, start=np.array(start),
            pieces=[(i, a) for i, a, _ in items],
            sigma_x=max(float(np.median([feats[i].sigma_x for i, _, _ in items])), 1e-5),
            sigma_p=max(float(np.median([feats[i].sigma_p for i, _, _ in items])), 1e3)))
    return groups


def simulate(group: _Group, feats: Sequence[Features], known: Known,
             sets: Sequence[Mapping[str, float]]) -> np.ndarray:
    """x1, P1, P2 of every window of the group under each parameter set: (K, 3, W, L).

    The K sets are simulated as one batch (a finite-difference Jacobian costs about one run)."""
    plant = known.plant
    A1, A2 = plant.A1, plant.A2
    K = len(sets)
    W, L = group.u.shape

    def column(name: str) -> np.ndarray:
        return np.repeat(np.array([p[name] for p in sets], dtype=float), W)

    inv_m, beta, tau = 1.0 / column("m"), column("beta_e"), column("tau")
    kq1, kq2, b, Fc, F0 = (column(n) for n in ("kq1", "kq2", "b", "Fc", "F0"))
    inv_vc = 1.0 / known.v_c
    s = np.empty((5, K * W))
    s[:4] = np.tile(group.start.T, (1, K))
    s[4] = np.concatenate([[valve_lag(feats[i].piece.u, group.dt, p["tau"])[a] for i, a in group.pieces]
                           for p in sets])
    out = np.empty((3, K * W, L))
    h = group.dt / group.substeps
    u_all, Ps_all, Pr_all = (np.tile(a, (K, 1)) for a in (group.u, group.Ps, group.Pr))

    for k in range(L):
        out[:, :, k] = s[[0, 2, 3]]
        if k == L - 1:
            break
        u, Ps, Pr = u_all[:, k], Ps_all[:, k], Pr_all[:, k]
        lam2 = (LAMINAR * (Ps - Pr)) ** 2
        span = Ps - Pr
        low, high = Pr - 0.2 * span, Ps + 0.2 * span

        def f(st: np.ndarray) -> np.ndarray:
            x, v, P1, P2, xv = st
            opening = xv >= 0.0
            d1 = np.where(opening, Ps - P1, P1 - Pr)
            d2 = np.where(opening, P2 - Pr, Ps - P2)
            q1 = kq1 * xv * d1 / np.sqrt(np.sqrt(d1 * d1 + lam2))
            q2 = kq2 * xv * d2 / np.sqrt(np.sqrt(d2 * d2 + lam2))
            internal = plant.Ctm * (P1 - P2)
            d = np.empty_like(st)
            d[0] = v
            d[1] = (A1 * P1 - A2 * P2 - b * v - Fc * np.tanh(v * inv_vc) - F0) * inv_m
            d[2] = beta / (plant.Vh1 + A1 * x) * (q1 - A1 * v - internal - plant.Cem1 * (P1 - Pr))
            d[3] = beta / (plant.Vh2 - A2 * x) * (A2 * v - q2 + internal - plant.Cem2 * (P2 - Pr))
            d[4] = (u - xv) / tau
            return d

        for _ in range(group.substeps):
            k1 = f(s)
            k2 = f(s + 0.5 * h * k1)
            k3 = f(s + 0.5 * h * k2)
            k4 = f(s + h * k3)
            s = s + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
            np.clip(s[2], low, high, out=s[2])
            np.clip(s[3], low, high, out=s[3])
    return out.reshape(3, K, W, L).transpose(1, 0, 2, 3)


def refine(feats: Sequence[Features], known: Known, first: Mapping[str, Estimate],
           wanted: Sequence[str]) -> Fit:
    """All parameters at once from the equation-error values `first` (tau always, unless given)."""
    plant = known.plant
    fixed = {n: getattr(plant, n) for n in ("kq1", "kq2", "beta_e", "m", "b", "Fc") if known.given(n)}
    defaults = {"tau": 0.01, "F0": 0.0, "b": 0.0, "Fc": 0.0}
    start = {n: first[n].value if n in first else defaults.get(n, math.nan) for n in ORDER}
    if known.tau is not None:
        fixed["tau"] = known.tau
    free = [n for n in ORDER if n not in fixed]
    groups = windows(feats)
    force_scale = max(plant.A1 * (plant.Ps - plant.Pr) * 0.01, 1.0)
    b_scale = force_scale / 0.1

    def to_x(values: Mapping[str, float]) -> np.ndarray:
        out = []
        for n in free:
            v = values[n]
            if n in LOG_PARAMETERS:
                out.append(math.log(v))
            else:
                out.append(v / (b_scale if n == "b" else force_scale))
        return np.array(out)

    def to_values(x: np.ndarray) -> dict[str, float]:
        values = dict(fixed)
        for n, xi in zip(free, x):
            if n in LOG_PARAMETERS:
                values[n] = math.exp(xi)
            else:
                values[n] = xi * (b_scale if n == "b" else force_scale)
        return values

    def residual_sets(xs: Sequence[np.ndarray]) -> np.ndarray:
        """Residuals (K, n) of K parameter vectors, simulated together."""
        sets = [to_values(x) for x in xs]
        parts: list[list[np.ndarray]] = [[], [], []]
        for g in groups:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a diverging trial: checked below
                sim = simulate(g, feats, known, sets)
            for j, (measured, sigma) in enumerate(((g.x, g.sigma_x), (g.P1, g.sigma_p), (g.P2, g.sigma_p))):
                parts[j].append(((sim[:, j] - measured) / sigma)[:, :, 1:].reshape(len(xs), -1))
        r = np.concatenate([np.concatenate(p, axis=1) for p in parts], axis=1)
        return np.where(np.isfinite(r), r, 1e6)

    def residuals(x: np.ndarray) -> np.ndarray:
        return residual_sets([x])[0]

    def jacobian(x: np.ndarray) -> np.ndarray:
        steps = STEP * np.maximum(1.0, np.abs(x))
        shifted = [x] + [x + np.eye(len(x))[i] * steps[i] for i in range(len(x))]
        r = residual_sets(shifted)
        return ((r[1:] - r[0]) / steps[:, None]).T

    x0 = to_x(start)
    lower, upper = fences(free, x0)
    inset = 1e-6 * (upper - lower)
    x0 = np.clip(x0, lower + inset, upper - inset)
    prior_sd = 0.5 * (upper - lower)
    prior_sd[~np.isfinite(prior_sd)] = 1.0
    prior_x = x0.copy()

    def with_prior(x: np.ndarray) -> np.ndarray:
        return np.concatenate([residuals(x), (x - prior_x) / prior_sd])

    def jacobian_with_prior(x: np.ndarray) -> np.ndarray:
        return np.vstack([jacobian(x), np.diag(1.0 / prior_sd)])

    result = least_squares(with_prior, x0, jac=jacobian_with_prior, bounds=(lower, upper), method="trf",
                           loss="soft_l1", f_scale=3.0, max_nfev=MAX_EVALUATIONS)
    values = to_values(result.x)
    J = result.jac[: -len(free)]
    r = result.fun[: -len(free)]
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J)) and np.max(np.abs(r), initial=0.0) < 1e6):
        raise IdentifyError("the output-error refinement simulated a run that diverged (a NaN or an overflow): "
                            "the logs contradict the model; check the columns and their units")
    at_bound = {}
    for i, n in enumerate(free):
        width = upper[i] - lower[i]
        if not np.isfinite(width) or (n in ("b", "Fc") and result.x[i] - lower[i] < AT_BOUND * width):
            continue  # b, Fc ≥ 0 is physics, not a fence
        for side, edge in (("lower", lower[i]), ("upper", upper[i])):
            if abs(result.x[i] - edge) < AT_BOUND * width:
                at_bound[n] = f"its {side} bound {_shown(n, to_values(_replaced(result.x, i, edge))[n])}"
    norms = np.linalg.norm(J, axis=0)
    norms[norms == 0.0] = 1.0
    singular = np.linalg.svd(J / norms, compute_uv=False)
    cond = float(singular[0] / singular[-1]) if singular[-1] > 0 else math.inf
    dof = max(len(r) - len(free), 1)
    variance = float(r @ r) / dof * correlation_time(r)
    Js = J / norms
    cov = np.linalg.pinv(Js.T @ Js, rcond=1e-12) / np.outer(norms, norms) * variance
    seconds = sum(g.u.size * g.dt for g in groups)
    used = len({feats[i].piece.name.split("[")[0] for g in groups for i, _ in g.pieces})
    data = f"{sum(len(g.u) for g in groups)} windows of {WINDOW:g} s ({seconds:.1f} s) of {used} log(s)"
    estimates = {}
    for i, n in enumerate(free):
        sd = math.sqrt(max(cov[i, i], 0.0))
        if n in LOG_PARAMETERS:
            sd *= values[n]
        else:
            sd *= b_scale if n == "b" else force_scale
        estimates[n] = Estimate(n, values[n], sd, "output error", data)
    for n, v in fixed.items():
        if n == "tau":
            estimates[n] = Estimate(n, v, 0.0, "given", "the model file")
    series, per_window = [], []
    for g in groups:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            sx, s1, s2 = simulate(g, feats, known, [values])[0]
        series.append({"t": g.t, "x": g.x, "x_sim": sx, "P1": g.P1, "P1_sim": s1, "P2": g.P2, "P2_sim": s2})
        rx, r1, r2 = (np.sqrt(np.mean(((a - b) / s)[:, 1:] ** 2, axis=1))
                      for a, b, s in ((sx, g.x, g.sigma_x), (s1, g.P1, g.sigma_p), (s2, g.P2, g.sigma_p)))
        for w, (i, a) in enumerate(g.pieces):
            piece = feats[i].piece
            per_window.append(WindowResidual(piece.name.split("[")[0], float(piece.t[a]), float(rx[w]),
                                             float(r1[w]), float(r2[w]), g.sigma_x, g.sigma_p))
    rms = float(np.sqrt(np.mean(r * r)))
    return Fit("output error (all parameters)", estimates, cond, len(r) // 3, seconds, rms,
               "noise σ", series, per_window, at_bound)


def fences(free: Sequence[str], x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The refinement's bounds (in its own units: logarithms, scaled forces) around the first values."""
    lower, upper = [], []
    for n, x in zip(free, x0):
        if n == "tau":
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
    if name == "tau":
        return f"{1e3 * value:.3g} ms (a {1.0 / (2.0 * math.pi * value):.3g} Hz valve)"
    return f"{value:.4g}"
