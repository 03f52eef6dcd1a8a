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

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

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
    """A Savitzky-Golay filter of `window` seconds and polynomial order `order`."""

    window: float
    order: int = 3

    def length(self, dt: float) -> int:
        """Odd number of samples covering the window (at least order + 2)."""
        n = int(round(self.window / dt))
        n = max(n, self.order + 2)
        return n + 1 - n % 2

    def smooth(self, values: np.ndarray, dt: float, deriv: int = 0) -> np.ndarray:
        """The filtered values (deriv = 0) or their deriv-th time derivative."""
        n = self.length(dt)
        if len(values) < n:
            raise ValueError("piece shorter than the filter")
        return savgol_filter(values, n, self.order, deriv=deriv, delta=dt, mode="interp")

    def noise_gain(self, dt: float, deriv: int) -> float:
        """σ of the filter's output for unit white noise at its input (the norm of its kernel)."""
        n = self.length(dt)
        impulse = np.zeros(n)
        impulse[n // 2] = 1.0
        kernel = savgol_filter(impulse, n, self.order, deriv=deriv, delta=dt, mode="constant")
        return float(np.sqrt(np.sum(kernel * kernel)))

    def margin(self, dt: float) -> int:
        """Samples at each end where the filter is not centred: excluded from the fits."""
        return self.length(dt) // 2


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
