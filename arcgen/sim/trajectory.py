"""Reference trajectories: x1d and the three derivatives the controller takes (ARC_SPEC §2).

Three kinds:

- `JerkProfile`: piecewise-constant jerk, so x1d, ẋ1d, ẍ1d and x1d⁽³⁾ are exact polynomials;
  `point_to_point` builds the jerk-limited 7-segment moves of the paper's Fig. 3 from it.
- `Sinusoid`: x1d = c − A·cos(ωt), which starts at rest.
- `SampledTrajectory`: values on a time grid, e.g. read from a CSV file by `from_csv`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from arcgen.hydraulics.numbers import CellError, csv_rows, table


class Trajectory(Protocol):
    """A reference: `evaluate(t)` returns shape (len(t), 4) = (x1d, ẋ1d, ẍ1d, x1d⁽³⁾)."""

    name: str
    duration: float

    def evaluate(self, t: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class JerkProfile:
    """x(t) with piecewise-constant jerk: segment i lasts `durations[i]` with jerk `jerks[i]`.

    It starts at rest at `x0`. Before 0 and after the last segment the jerk is zero (a profile
    built by `point_to_point` is at rest there). The state at each join is propagated with the
    same polynomial that is evaluated inside a segment, so values are continuous at the joins
    to rounding error.
    """

    name: str
    x0: float
    durations: tuple[float, ...]
    jerks: tuple[float, ...]
    starts: np.ndarray = field(init=False, repr=False, compare=False)
    knots: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.durations) != len(self.jerks):
            raise ValueError("durations and jerks must have the same length")
        if any(d < 0 for d in self.durations):
            raise ValueError("segment durations must not be negative")
        starts = np.concatenate(([0.0], np.cumsum(self.durations)))
        knots = np.zeros((len(self.durations) + 1, 3))
        knots[0] = (self.x0, 0.0, 0.0)
        for i, (d, j) in enumerate(zip(self.durations, self.jerks)):
            knots[i + 1] = _propagate(knots[i], j, d)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "knots", knots)

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    @property
    def joins(self) -> np.ndarray:
        """Times where the jerk may change (segment boundaries)."""
        return self.starts.copy()

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        n = len(self.durations)
        # Segment index: n (the tail after the last join) beyond the end; before 0, segment 0 is
        # evaluated with zero jerk from the start state.
        seg = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, n)
        jerk = np.where((seg < n) & (t >= 0.0), np.asarray(self.jerks + (0.0,))[seg], 0.0)
        tau = t - self.starts[seg]
        x, v, a = self.knots[seg].T
        out = np.empty(t.shape + (4,))
        out[..., 0] = x + tau * (v + tau * (a / 2.0 + tau * jerk / 6.0))
        out[..., 1] = v + tau * (a + tau * jerk / 2.0)
        out[..., 2] = a + tau * jerk
        out[..., 3] = jerk
        return out


def _propagate(state: np.ndarray, jerk: float, tau: float) -> np.ndarray:
    x, v, a = state
    return np.array((
        x + tau * (v + tau * (a / 2.0 + tau * jerk / 6.0)),
        v + tau * (a + tau * jerk / 2.0),
        a + tau * jerk,
    ))


def move_segments(distance: float, vmax: float, amax: float, jmax: float) -> tuple[list[float], list[float]]:
    """The 7 constant-jerk segments of a rest-to-rest move over `distance` (signed).

    Jerk ±jmax for Tj, then constant acceleration for Ta, the mirror image for deceleration, and
    a cruise of Tv at the peak velocity v in between. The peak velocity is vmax when the
    distance allows it, else the largest v whose speed-up and slow-down cover the distance:
    the speed-up over v takes 2·√(v/jmax) (amax not reached, v < amax²/jmax) or
    v/amax + amax/jmax, and covers v times half that time, so the no-cruise distance is
    D(v) = 2·v^1.5/√jmax or v²/amax + v·amax/jmax.
    """
    if min(vmax, amax, jmax) <= 0:
        raise ValueError("vmax, amax and jmax must be positive")
    d = abs(distance)
    sign = 1.0 if distance >= 0 else -1.0
    v_knee = amax * amax / jmax  # peak velocity at which amax is just reached

    def speed_up(v: float) -> tuple[float, float]:
        if v <= v_knee:
            return math.sqrt(v / jmax), 0.0
        return amax / jmax, v / amax - amax / jmax

    tj, ta = speed_up(vmax)
    v = vmax
    if vmax * (2.0 * tj + ta) > d:  # vmax is not reached: no cruise
        v = (d * math.sqrt(jmax) / 2.0) ** (2.0 / 3.0)
        if v > v_knee:
            r = amax / jmax
            v = amax / 2.0 * (-r + math.sqrt(r * r + 4.0 * d / amax))
        tj, ta = speed_up(v)
    tv = max(d / v - (2.0 * tj + ta), 0.0) if v > 0 else 0.0
    j = sign * (v / (tj * (tj + ta)) if tj > 0 else 0.0)  # = jmax up to rounding
    durations = [tj, ta, tj, tv, tj, ta, tj]
    jerks = [j, 0.0, -j, 0.0, -j, 0.0, j]
    return durations, jerks


def point_to_point(
    name: str,
    positions: tuple[float, ...],
    vmax: float,
    amax: float,
    jmax: float,
    dwell: float,
    dwell_start: float | None = None,
    dwell_end: float | None = None,
) -> JerkProfile:
    """Rest-to-rest moves through `positions`, with `dwell` seconds at rest after each move.

    `dwell_start` (default `dwell`) is the time at rest at `positions[0]` before the first move,
    `dwell_end` (default `dwell`) the time at rest after the last one.
    """
    durations = [dwell if dwell_start is None else dwell_start]
    jerks = [0.0]
    for a, b in itertools.pairwise(positions):
        seg_d, seg_j = move_segments(b - a, vmax, amax, jmax)
        durations += seg_d + [dwell]
        jerks += seg_j + [0.0]
    if dwell_end is not None:
        durations[-1] = dwell_end
    return JerkProfile(name=name, x0=positions[0], durations=tuple(durations), jerks=tuple(jerks))


@dataclass(frozen=True)
class Step:
    """x1d = x0 until `at`, then x0 + height, derivatives 0: the step a servo tuner commands."""

    name: str
    x0: float
    height: float
    at: float
    duration: float

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape + (4,))
        out[..., 0] = self.x0 + np.where(t >= self.at, self.height, 0.0)
        return out


@dataclass(frozen=True)
class Sinusoid:
    """x1d = offset − amplitude·cos(2π·frequency·t): at rest at offset − amplitude when t = 0; with its
    first five derivatives (the valve step's law takes up to x1d⁽⁵⁾; the paper's the first four columns)."""

    name: str
    offset: float
    amplitude: float
    frequency: float
    duration: float

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        w = 2.0 * math.pi * self.frequency
        c, s = np.cos(w * t), np.sin(w * t)
        a = self.amplitude
        return np.stack((self.offset - a * c, a * w * s, a * w**2 * c, -a * w**3 * s, -a * w**4 * c, a * w**5 * s),
                        axis=-1)


@dataclass(frozen=True)
class SampledTrajectory:
    """Reference values on a time grid; `evaluate` interpolates each column linearly."""

    name: str
    t: np.ndarray
    values: np.ndarray
    method: str = field(default="given", compare=False)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float) + self.t[0]
        return np.stack([np.interp(t, self.t, self.values[:, i]) for i in range(self.values.shape[1])], axis=-1)


def gaussian_derivatives(x: np.ndarray, dt: float, sigma: float, order: int = 3) -> np.ndarray:
    """x and its first `order` derivatives (3 to 5), smoothed with a Gaussian kernel of width `sigma` [s].

    Convolution with a Gaussian commutes with differentiation, so the derivatives are those of
    one smooth (C∞) curve: the samples convolved with g and its derivatives g⁽ⁿ⁾ = (−1)ⁿ·Heₙ(τ/σ)·g/σⁿ
    (cut at ±4σ). Sampling and truncation spoil their moments, so each g⁽ⁿ⁾ has its moments below n
    removed by a polynomial multiple of g (g'' must not see a constant, g''' not a ramp, ...) and is
    then scaled to be exact on tⁿ/n!. The ends are extended with constant values (the reference is
    taken to be at rest before and after the data). scipy.ndimage.gaussian_filter1d(order=k) samples
    the same kernels without the moment corrections: cut at 4σ, its third derivative of t³/6 is off by
    a factor of hundreds (tested). Orders 4 and 5 are the valve step's x1d⁽⁴⁾, x1d⁽⁵⁾.
    """
    if order not in (3, 4, 5):
        raise ValueError(f"order must be 3, 4 or 5, got {order}")
    half = math.ceil(4.0 * sigma / dt)
    tau = np.arange(-half, half + 1) * dt
    g = np.exp(-0.5 * (tau / sigma) ** 2)
    g /= g.sum()
    kernels = [g, *(_derivative_kernel(n, tau, sigma, g) for n in range(1, order + 1))]
    padded = np.concatenate((np.full(half, x[0]), x, np.full(half, x[-1])))
    out = [np.convolve(padded, k, mode="valid") for k in kernels]
    return np.stack(out, axis=-1)


def _derivative_kernel(n: int, tau: np.ndarray, sigma: float, g: np.ndarray) -> np.ndarray:
    """g⁽ⁿ⁾ sampled, blind to every polynomial of degree below n and exact on tⁿ/n!."""
    s = tau / sigma
    kernel = (-1.0) ** n * np.polynomial.hermite_e.hermeval(s, [0.0] * n + [1.0]) * g / sigma**n
    powers = np.stack([s**j for j in range(n)], axis=1)  # in τ/σ: the moment equations stay well scaled
    kernel = kernel + g * (powers @ np.linalg.solve(powers.T @ (g[:, None] * powers), -(powers.T @ kernel)))
    return kernel / (np.sum(kernel * (-tau) ** n) / math.factorial(n))


PLAN_COLUMNS = ["t", "x1d", "dx1d", "ddx1d", "dddx1d"]


def from_csv(path: str | Path, dt: float, sigma: float | None = None, order: int = 3) -> SampledTrajectory:
    """Read a trajectory from a CSV with a header row: columns t,x or t,x,dx,ddx,dddx (SI), or the
    same named as the step's reference (t,x1d or t,x1d,dx1d,ddx1d,dddx1d, as `arcgen identify --plan`
    writes them).

    With all five columns the values are used as given. With t,x only, x is resampled linearly
    onto a uniform grid of step `dt` and x with its first `order` derivatives are taken from
    Gaussian-kernel smoothing (`gaussian_derivatives`; order 4 or 5 for the valve step's law, which
    takes x1d⁽⁴⁾ and with a second-order valve x1d⁽⁵⁾); `sigma` defaults to the larger of 10 ms and
    twice the median sample spacing of the file, which removes the corners of the linear resampling.
    A file of five columns gives three derivatives: asked for more, a one-line ValueError.
    """
    path = Path(path)
    every = csv_rows(path, "trajectory")  # as logs are read: UTF-8, a BOM allowed, one-line errors
    rows, lines = [row for _, row in every], [line for line, _ in every]
    if not rows:
        raise ValueError(f"{path}: empty trajectory file")
    header = [h.strip().lower() for h in rows[0]]
    if header not in (["t", "x"], ["t", "x", "dx", "ddx", "dddx"], ["t", "x1d"], PLAN_COLUMNS):
        raise ValueError(f"{path}: header must be 't,x' or 't,x,dx,ddx,dddx' (or the reference names "
                         f"'t,x1d,dx1d,ddx1d,dddx1d' of `arcgen identify --plan`), got {','.join(rows[0])!r}")
    body = [(line, row) for line, row in zip(lines[1:], rows[1:]) if row]
    for line, row in body:
        if len(row) != len(header):
            raise ValueError(f"{path}:{line}: {len(row)} fields, need {len(header)} numbers")
    try:  # the cells are numbers as every file arcgen reads has them (arcgen.hydraulics.numbers): finite ASCII decimals
        data = table([row for _, row in body]) if body else np.empty((0, len(header)))
    except CellError as exc:
        raise ValueError(f"{path}:{body[exc.row][0]}: column {header[exc.column]}: {exc}") from None
    if len(data) < 2:
        raise ValueError(f"{path}: need at least two rows of {len(header)} numbers")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{path}: values must be finite")
    t = data[:, 0]
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{path}: times must increase strictly")
    name = path.stem
    if len(header) == 5:
        if order > 3:
            raise ValueError(f"{path}: this law takes x1d's derivatives up to order {order} (the valve step's), "
                             "a file of t,x,dx,ddx,dddx gives three: give t,x and they are taken from its smoothing")
        return SampledTrajectory(name=name, t=t, values=data[:, 1:], method="given")
    spacing = float(np.median(np.diff(t)))
    sigma = max(0.01, 2.0 * spacing) if sigma is None else sigma
    grid = t[0] + np.arange(math.floor((t[-1] - t[0]) / dt + 1e-9) + 1) * dt
    values = gaussian_derivatives(np.interp(grid, t, data[:, 1]), dt, sigma, order)
    return SampledTrajectory(name=name, t=grid, values=values,
                             method=f"Gaussian-kernel smoothing, sigma = {sigma * 1e3:.3g} ms")
