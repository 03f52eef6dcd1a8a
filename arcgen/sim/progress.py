"""Progress of `arcgen sim`'s long phases on stderr: one-line messages and tqdm bars with an ETA.

A `Meter` is what a long computation reports to: `say(text)` for a message, `bar(desc, total)`
for a progress bar over `total` units of estimated work. The closed loop reports the fraction of
its samples done (`ClosedLoop.run`'s `progress`); `Bar.part(units)` turns that into the bar's
progress for a batch worth `units` of the total. `loop_cost` estimates a batch's CPU time, so that
the bar of a phase made of batches of different sizes still moves at the pace of the work and its
ETA holds. A quiet meter prints nothing.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import TextIO

from tqdm import tqdm

BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}{postfix}"


def loop_cost(n_steps: int, substeps: int, rows: int) -> float:
    """Estimated CPU time [ms] of one closed-loop batch: per sample, a fixed cost per RK4 step
    and a small one per row (measured on the rig's plant with a PID)."""
    return n_steps * (0.1 + 0.45 * substeps + rows * 0.001 * (1 + substeps))


class Bar:
    """One tqdm bar (or nothing, when the meter is quiet)."""

    def __init__(self, desc: str, total: float, stream: TextIO | None, enabled: bool) -> None:
        self.total = max(float(total), 1e-9)
        self._done = 0.0
        self._bar = tqdm(total=self.total, desc=desc, file=stream if stream is not None else sys.stderr,
                         disable=not enabled, bar_format=BAR_FORMAT, dynamic_ncols=True, leave=True,
                         mininterval=0.5) if enabled else None

    def advance(self, units: float) -> None:
        self._set(self._done + units)

    def part(self, units: float) -> Callable[[float], None]:
        """A `progress(fraction)` callback for a piece of the work worth `units`."""
        base = self._done

        def show(fraction: float) -> None:
            self._set(base + min(max(fraction, 0.0), 1.0) * units)

        return show

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def _set(self, done: float) -> None:
        done = min(done, self.total)
        if self._bar is not None and done > self._done:
            self._bar.update(done - self._done)
        self._done = max(done, self._done)

    def close(self) -> None:
        if self._bar is not None:
            self._set(self.total)
            self._bar.close()


class Meter:
    """Messages and bars of one command; `enabled` False: silent. `say`: where messages go
    instead of stderr (no bars are drawn then, the caller prints its own way)."""

    def __init__(self, enabled: bool = True, say: Callable[[str], None] | None = None,
                 stream: TextIO | None = None) -> None:
        self.enabled = enabled
        self._say = say
        self._stream = stream
        self.bars = enabled and say is None

    def say(self, text: str) -> None:
        if not self.enabled:
            return
        if self._say is not None:
            self._say(text)
        else:
            tqdm.write(text, file=self._stream if self._stream is not None else sys.stderr)

    @contextlib.contextmanager
    def bar(self, desc: str, total: float) -> Iterator[Bar]:
        bar = Bar(desc, total, self._stream, self.bars)
        try:
            yield bar
        finally:
            bar.close()


QUIET = Meter(enabled=False)


def meter_of(progress: Callable[[str], None] | Meter | None) -> Meter:
    """A Meter for the `progress` argument of the tunings: a Meter itself, a message callback
    (messages only, as before bars existed), or None (silent)."""
    if progress is None:
        return QUIET
    if isinstance(progress, Meter):
        return progress
    return Meter(say=progress)
