"""Snap-limited references: x1d and its first four derivatives, for a law that takes x1d⁽⁴⁾.

The valve step (docs/valve_step.md) differentiates the paper's command once more, so it takes the
reference's fourth derivative. A jerk-limited move (`trajectory.JerkProfile`) has none: its jerk
jumps. `SnapProfile` is the next one up, piecewise-constant snap, so x1d…x1d⁽³⁾ are continuous and
x1d⁽⁴⁾ is bounded. `snap_limited(profile, rise)` makes one from a jerk-limited move by letting
each jump of the jerk rise linearly over `rise` seconds: the move is the jerk-limited one
averaged over a window of `rise` (so it visits the same positions at rest, `rise`/2 later, and
its speed, acceleration and jerk never exceed the original's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from arcgen.sim.trajectory import JerkProfile


@dataclass(frozen=True)
class SnapProfile:
    """x(t) with piecewise-constant snap: segment i lasts `durations[i]` with snap `snaps[i]`.

    It starts at rest at `x0`; before 0 and after the last segment the snap is zero. The state
    (x, ẋ, ẍ, x⁽³⁾) at each join is propagated with the polynomial evaluated inside a segment,
    so the values are continuous at the joins to rounding error. `evaluate(t)` returns shape
    (len(t), 5): x1d, ẋ1d, ẍ1d, x1d⁽³⁾, x1d⁽⁴⁾.
    """

    name: str
    x0: float
    durations: tuple[float, ...]
    snaps: tuple[float, ...]
    starts: np.ndarray = field(init=False, repr=False, compare=False)
    knots: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.durations) != len(self.snaps):
            raise ValueError("durations and snaps must have the same length")
        if any(not d >= 0 for d in self.durations):
            raise ValueError("segment durations must not be negative")
        starts = np.concatenate(([0.0], np.cumsum(self.durations)))
        knots = np.zeros((len(self.durations) + 1, 4))
        knots[0, 0] = self.x0
        for i, (d, s) in enumerate(zip(self.durations, self.snaps)):
            knots[i + 1] = _polynomial(knots[i], s, np.asarray(d, dtype=float))[:4]
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "knots", knots)

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        n = len(self.durations)
        seg = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, n)
        snap = np.where((seg < n) & (t >= 0.0), np.asarray(self.snaps + (0.0,))[seg], 0.0)
        return np.stack(_polynomial(self.knots[seg].T, snap, t - self.starts[seg]), axis=-1)


def _polynomial(state, snap, tau) -> tuple[np.ndarray, ...]:
    """(x, ẋ, ẍ, x⁽³⁾, x⁽⁴⁾) after `tau` of constant `snap` from `state` = (x, ẋ, ẍ, x⁽³⁾)."""
    x, v, a, j = state
    return (x + tau * (v + tau * (a / 2.0 + tau * (j / 6.0 + tau * snap / 24.0))),
            v + tau * (a + tau * (j / 2.0 + tau * snap / 6.0)),
            a + tau * (j + tau * snap / 2.0),
            j + tau * snap,
            snap + 0.0 * tau)


def snap_limited(profile: JerkProfile, rise: float, name: str | None = None) -> SnapProfile:
    """`profile` averaged over a window of `rise` seconds: its jerk ramps over `rise` at each jump.

    The jerk of the average is the average of the jerk, piecewise linear, so the snap is
    piecewise constant: each jump Δj of the jerk at time s becomes snap Δj/rise on [s, s + rise].
    The snap never exceeds max|Δj|/rise (2·jmax/rise where the jerk reverses).
    """
    if not (math.isfinite(rise) and rise > 0):
        raise ValueError(f"rise must be a positive time, got {rise!r}")
    jerks = (0.0, *profile.jerks, 0.0)
    steps = [(float(s), (jerks[i + 1] - jerks[i]) / rise) for i, s in enumerate(profile.starts)]
    events: dict[float, float] = {}  # time -> change of snap there
    for s, rate in steps:
        if rate != 0.0:
            events[s] = events.get(s, 0.0) + rate
            events[s + rise] = events.get(s + rise, 0.0) - rate
    times = sorted(events)
    durations, snaps, snap, last = [], [], 0.0, 0.0
    for t in times:
        if t > last:
            durations.append(t - last)
            snaps.append(snap)
        snap += events[t]
        last = max(last, t)
    tail = profile.duration + rise - last
    if tail > 0:
        durations.append(tail)
        snaps.append(0.0)
    return SnapProfile(name=name or profile.name, x0=profile.x0, durations=tuple(durations), snaps=tuple(snaps))
