"""Logs on a uniform time grid, and the smoothing differentiator every fit uses.

A log sampled non-uniformly is interpolated onto a grid of its median spacing (at most 1 kHz):
positions and pressures linearly, the valve command as it was held (zero-order hold, as a
controller's output is). A gap of more than `GAP_FACTOR` median spacings and `GAP_SECONDS` splits a
log into pieces; a shorter gap (lost samples) is bridged on the grid, and the grid samples inside
it (`Piece.bridged`) are no data: no fit uses them. The noise of each signal is estimated from
the samples as logged (`noise_level`, before any interpolation, which averages noise away: by
√((1 − α)² + α²) at a fraction α of the way between two samples, `Piece.noise_scale`).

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
GAP_SECONDS = 0.02  # s: a gap shorter than this is bridged, not split at
LOST = 1.5  # a spacing above this many median spacings has lost samples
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
    sigma_x: float = 0.0  # m: the noise σ of x1 as logged (0: estimate from the grid)
    sigma_p: float = 0.0  # Pa: of P1 and P2 (the larger)
    bridged: np.ndarray | None = None  # grid samples inside a gap of lost samples
    noise_scale: np.ndarray | None = None  # the noise σ of each grid sample over the logged σ

    def __len__(self) -> int:
        return len(self.t)


def pieces(log: Log, Ps: float, Pr: float) -> list[Piece]:
    """The log on uniform grids, split at gaps; Ps, Pr from the log when it has them."""
    steps = np.diff(log.t)
    spacing = float(np.median(steps))
    # two significant digits: logs of one rig share a grid, so their windows simulate as one batch
    dt = float(f"{max(spacing, 1.0 / MAX_RATE):.2g}")
    cuts = np.flatnonzero(steps > max(GAP_FACTOR * spacing, GAP_SECONDS)) + 1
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
        gap = np.diff(t) > LOST * spacing
        left = np.clip(held, 0, len(t) - 2)
        alpha = np.clip((grid - t[left]) / (t[left + 1] - t[left]), 0.0, 1.0)
        bridged = gap[left] & (alpha > 1e-9) & (alpha < 1.0 - 1e-9)
        x_raw, p1_raw, p2_raw = log.x1[a:b], log.P1[a:b], log.P2[a:b]
        sigma_x = max(noise_level(x_raw, dt), quantum(x_raw) / np.sqrt(12.0), 1e-9)
        sigma_p = max(noise_level(p1_raw, dt), noise_level(p2_raw, dt),
                      max(quantum(p1_raw), quantum(p2_raw)) / np.sqrt(12.0), 1.0)
        out.append(Piece(name=name, t=grid, dt=dt, u=log.u[a:b][held], x1=linear(log.x1, 0.0),
                         P1=linear(log.P1, 0.0), P2=linear(log.P2, 0.0), Ps=linear(log.Ps, Ps),
                         Pr=linear(log.Pr, Pr), sigma_x=sigma_x, sigma_p=sigma_p, bridged=bridged,
                         noise_scale=np.sqrt((1.0 - alpha) ** 2 + alpha**2)))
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


def quantum(values: np.ndarray) -> float:
    """The quantisation step of a signal: the most common smallest non-zero difference, 0 if none
    stands out (a signal that is not quantised)."""
    d = np.abs(np.diff(values))
    d = d[d > 0]
    if d.size == 0:
        return 0.0
    smallest = float(np.min(d))
    # quantised: every difference is a multiple of the smallest one
    ratio = d / smallest
    if np.mean(np.abs(ratio - np.round(ratio)) < 1e-3) > 0.99:
        return smallest
    return 0.0
