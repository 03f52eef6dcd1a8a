"""Logs on a uniform time grid, and the smoothing differentiator every fit uses.

A log sampled non-uniformly is interpolated onto a grid of its median spacing (at most 1 kHz):
positions and pressures linearly, the valve command as it was held (zero-order hold, as a
controller's output is). A gap of more than `GAP_FACTOR` median spacings splits a log into pieces.

Derivatives come from a Savitzky-Golay filter (a local least-squares polynomial, scipy's
`savgol_filter`); each equation is filtered as a whole with one filter, its derivatives and its
other terms alike (`Filter.smooth`), so that the filter's lag and attenuation cancel between the
two sides.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_coeffs

from arcgen.identify.logs import Log

GAP_FACTOR = 5.0
MAX_RATE = 1000.0  # Hz: faster logs are resampled to 1 kHz
MIN_PIECE = 0.3  # s: shorter pieces between gaps are dropped


@dataclass(frozen=True)
class Piece:
    """A stretch of one log on a uniform grid of step dt; Ps, Pr are arrays (measured or given)."""

    name: str
    t: np.ndarray
    dt: float
    u: np.ndarray
    x1: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Ps: np.ndarray
    Pr: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def pieces(log: Log, Ps: float, Pr: float) -> list[Piece]:
    """The log on uniform grids, split at gaps; Ps, Pr from the log when it has them."""
    steps = np.diff(log.t)
    spacing = float(np.median(steps))
    # two significant digits: logs of one rig share a grid, so their windows simulate as one batch
    dt = float(f"{max(spacing, 1.0 / MAX_RATE):.2g}")
    cuts = np.flatnonzero(steps > GAP_FACTOR * spacing) + 1
    out = []
    bounds = [0, *cuts.tolist(), len(log.t)]
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        t = log.t[a:b]
        if len(t) < 2 or t[-1] - t[0] < MIN_PIECE:
            continue
        grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1) * dt
        held = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)

        def linear(column: np.ndarray | None, default: float, a: int = a, b: int = b, t: np.ndarray = t,
                   grid: np.ndarray = grid) -> np.ndarray:
            if column is None:
                return np.full(len(grid), default)
            return np.interp(grid, t, column[a:b])

        name = log.name if len(bounds) == 2 else f"{log.name}[{k + 1}]"
        out.append(Piece(name=name, t=grid, dt=dt, u=log.u[a:b][held], x1=linear(log.x1, 0.0),
                         P1=linear(log.P1, 0.0), P2=linear(log.P2, 0.0), Ps=linear(log.Ps, Ps),
                         Pr=linear(log.Pr, Pr)))
    return out


@dataclass(frozen=True)
class Filter:
    """A smoothing kernel s of `window` seconds and its derivatives, all from one kernel.

    s is the double integral of the Savitzky-Golay second-derivative kernel of polynomial order
    `order` (order 3: the biweight (1 − (k/h)²)²), so that its second central difference is that
    kernel exactly: the smoothed value of a signal, its first and its second derivative are
    s∗y, s∗Δy and s∗Δ²y, with Δ, Δ² the central differences (exact to (ω·dt)²/6). One filter on
    every term of an equation, its derivatives included: m·ẍ and the force that causes it see the
    same gain and phase. (Savitzky-Golay's own smoothing and derivative filters of one window
    differ: at 5 Hz its 0.1 s cubic passes 0.98 of a force but 0.83 of an acceleration, which
    biases a mass fitted to them 10-20 % high.)"""

    window: float
    order: int = 3

    def length(self, dt: float) -> int:
        """Odd number of samples of the Savitzky-Golay kernel covering the window (at least order + 3)."""
        n = int(round(self.window / dt))
        n = max(n, self.order + 3)
        return n + 1 - n % 2

    def kernel(self, dt: float, deriv: int = 0) -> np.ndarray:
        """The convolution kernel of the smoothed value (deriv 0) or its deriv-th derivative."""
        return _kernels(self.length(dt), self.order, float(dt))[deriv]

    def smooth(self, values: np.ndarray, dt: float, deriv: int = 0) -> np.ndarray:
        """The filtered values (deriv = 0) or their deriv-th time derivative; the ends (`margin`)
        from the signal continued by odd reflection."""
        kernel = self.kernel(dt, deriv)
        half = len(kernel) // 2
        if len(values) <= half:
            raise ValueError("piece shorter than the filter")
        padded = np.pad(np.asarray(values, dtype=float), half, mode="reflect", reflect_type="odd")
        return np.convolve(padded, kernel, mode="valid")

    def noise_gain(self, dt: float, deriv: int) -> float:
        """σ of the filter's output for unit white noise at its input (the norm of its kernel)."""
        kernel = self.kernel(dt, deriv)
        return float(np.sqrt(np.sum(kernel * kernel)))

    def margin(self, dt: float) -> int:
        """Samples at each end where the filter is not centred: excluded from the fits."""
        return len(self.kernel(dt)) // 2


@functools.lru_cache(maxsize=64)
def _kernels(n: int, order: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, s' and s'' (length n + 2, centred) from the Savitzky-Golay second-derivative kernel."""
    h2 = savgol_coeffs(n, order, deriv=2, delta=dt, use="conv")
    s = np.zeros(n + 2)
    s[1:n + 1] = np.cumsum(np.cumsum(h2))[: n] * dt * dt
    s[1:n + 1] = np.concatenate(([0.0], s[1:n]))  # centred: the double sum lags by one sample
    s /= s.sum()
    d1 = np.zeros_like(s)
    d1[1:-1] = (s[2:] - s[:-2]) / (2.0 * dt)
    d1[0], d1[-1] = s[1] / (2.0 * dt), -s[-2] / (2.0 * dt)
    d2 = np.zeros_like(s)
    d2[1:-1] = (s[2:] - 2.0 * s[1:-1] + s[:-2]) / (dt * dt)
    d2[0], d2[-1] = s[1] / (dt * dt), s[-2] / (dt * dt)
    for k in (s, d1, d2):
        k.setflags(write=False)
    return s, d1, d2


def noise_level(values: np.ndarray, dt: float) -> float:
    """σ of the white noise on a signal: from its fourth differences, which suppress any smooth
    motion (the variance of a 4th difference of white noise is 70σ²); outliers beyond 5 robust
    standard deviations (transients) are left out."""
    d4 = np.diff(values, 4)
    if d4.size == 0:
        return 0.0
    spread = 1.4826 * np.median(np.abs(d4 - np.median(d4)))
    inliers = d4[np.abs(d4 - np.median(d4)) <= 5.0 * spread] if spread > 0 else d4
    return float(np.std(inliers) / np.sqrt(70.0))
