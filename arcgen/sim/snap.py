"""Smoother references: x1d and its first four (or five) derivatives, for a law that takes them.

The valve step (docs/valve_step.md) differentiates the paper's command once more per valve order,
so it takes the reference's fourth derivative (first-order valve) or fifth (second-order). A
jerk-limited move (`trajectory.JerkProfile`) has neither: its jerk jumps. `SmoothProfile` of order
n has a piecewise-constant n-th derivative, so x1d…x1d⁽ⁿ⁻¹⁾ are continuous and x1d⁽ⁿ⁾ is bounded:
order 4 is snap-limited, order 5 crackle-limited. `smoothed(profile, rise)` makes the next order
from a move by letting each jump of its top derivative rise linearly over `rise` seconds: the move
averaged over a window of `rise` (it visits the same positions at rest, `rise`/2 later, and its
speed, acceleration, jerk, … never exceed the original's). `snap_limited(jerk_profile, rise)` is
one such step from a jerk-limited move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from arcgen.sim.trajectory import JerkProfile


@dataclass(frozen=True)
class SmoothProfile:
    """x(t) whose `order`-th derivative is piecewise constant: segment i lasts `durations[i]` with
    that derivative `tops[i]`.

    It starts at rest at `x0`; before 0 and after the last segment the top derivative is zero. The
    state (x, ẋ, …, x⁽ᵒʳᵈᵉʳ⁻¹⁾) at each join is propagated with the polynomial evaluated inside a
    segment, so the values are continuous at the joins to rounding error. `evaluate(t)` returns
    shape (len(t), order + 1): x1d and its derivatives up to x1d⁽ᵒʳᵈᵉʳ⁾.
    """

    name: str
    x0: float
    durations: tuple[float, ...]
    tops: tuple[float, ...]
    order: int = 4
    starts: np.ndarray = field(init=False, repr=False, compare=False)
    knots: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.durations) != len(self.tops):
            raise ValueError("durations and the top derivative's values must have the same length")
        if any(not d >= 0 for d in self.durations):
            raise ValueError("segment durations must not be negative")
        if self.order < 1:
            raise ValueError(f"the order must be at least 1, got {self.order}")
        starts = np.concatenate(([0.0], np.cumsum(self.durations)))
        knots = np.zeros((len(self.durations) + 1, self.order))
        knots[0, 0] = self.x0
        for i, (d, top) in enumerate(zip(self.durations, self.tops)):
            knots[i + 1] = _polynomial(knots[i], top, np.asarray(d, dtype=float))[:-1]
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "knots", knots)

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    @property
    def snaps(self) -> tuple[float, ...]:
        """The snap of each segment (order 4)."""
        if self.order != 4:
            raise AttributeError("snaps: the profile is not snap-limited (order 4)")
        return self.tops

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        n = len(self.durations)
        seg = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, n)
        top = np.where((seg < n) & (t >= 0.0), np.asarray(self.tops + (0.0,))[seg], 0.0)
        return np.stack(_polynomial(self.knots[seg].T, top, t - self.starts[seg]), axis=-1)


def _polynomial(state, top, tau) -> tuple[np.ndarray, ...]:
    """(x, ẋ, …, x⁽ⁿ⁾) after `tau` of a constant n-th derivative `top` from `state` = (x … x⁽ⁿ⁻¹⁾):
    each derivative is the Taylor polynomial of the ones above it, in Horner form."""
    state = list(state)
    n = len(state)
    out = []
    for k in range(n):  # x⁽ᵏ⁾ = Σ_{j=k}^{n-1} x⁽ʲ⁾ τ^(j-k)/(j-k)! + top τ^(n-k)/(n-k)!
        value = top
        for j in range(n - 1, k - 1, -1):
            value = state[j] + tau * value / (j - k + 1)
        out.append(value)
    out.append(top + 0.0 * tau)
    return tuple(out)


def _as_smooth(profile: JerkProfile | SmoothProfile) -> SmoothProfile:
    if isinstance(profile, SmoothProfile):
        return profile
    return SmoothProfile(profile.name, profile.x0, tuple(profile.durations), tuple(profile.jerks), order=3)


def smoothed(profile: JerkProfile | SmoothProfile, rise: float, name: str | None = None) -> SmoothProfile:
    """`profile` averaged over a window of `rise` seconds: one order smoother.

    The top derivative of the average is the average of the top derivative, piecewise linear, so
    the next derivative is piecewise constant: each jump Δ of the top derivative at time s becomes
    Δ/rise on [s, s + rise]. It never exceeds max|Δ|/rise (twice the top derivative's bound/rise
    where it reverses).
    """
    if not (math.isfinite(rise) and rise > 0):
        raise ValueError(f"rise must be a positive time, got {rise!r}")
    base = _as_smooth(profile)
    tops = (0.0, *base.tops, 0.0)
    events: dict[float, float] = {}  # time -> change of the new top derivative there
    for i, s in enumerate(base.starts):
        rate = (tops[i + 1] - tops[i]) / rise
        if rate != 0.0:
            events[float(s)] = events.get(float(s), 0.0) + rate
            events[float(s) + rise] = events.get(float(s) + rise, 0.0) - rate
    durations, values, value, last = [], [], 0.0, 0.0
    for t in sorted(events):
        if t > last:
            durations.append(t - last)
            values.append(value)
        value += events[t]
        last = max(last, t)
    tail = base.duration + rise - last
    if tail > 0:
        durations.append(tail)
        values.append(0.0)
    return SmoothProfile(name=name or base.name, x0=base.x0, durations=tuple(durations), tops=tuple(values),
                         order=base.order + 1)


def snap_limited(profile: JerkProfile, rise: float, name: str | None = None) -> SmoothProfile:
    """The jerk-limited `profile` averaged over `rise` seconds: snap-limited (order 4)."""
    return smoothed(profile, rise, name)


def SnapProfile(name: str, x0: float, durations: tuple[float, ...], snaps: tuple[float, ...]) -> SmoothProfile:
    """A snap-limited profile from its segments (`SmoothProfile` of order 4)."""
    return SmoothProfile(name, x0, durations, snaps, order=4)
