"""Draw k of a sweep: its rig parameters and noise seed, from (seed S, k) alone.

Each value comes from its own stream, `SeedSequence(S, spawn_key=(k, crc32(NAME)))`, and the
noise seed from `SeedSequence(S, spawn_key=(k,))`. So draw k does not depend on N, on the batch
it runs in, on the scheduler, nor on the other parameters varied (adding a `--vary` leaves the
other columns as they were). A value outside the parameter's valid range (a normal's tail) is
drawn again from the same stream, so this too is a function of (S, k, NAME) only.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.sweep.distributions import Distribution, DistributionError, parse
from arcgen.sim.rig import PARAMETERS

MAX_REDRAWS = 1000


class VaryError(ValueError):
    """A `--vary` that cannot be used; the message is one line."""


@dataclass(frozen=True)
class Vary:
    """`--vary NAME=DIST`."""

    name: str
    dist: Distribution

    @property
    def text(self) -> str:
        return f"{self.name}={self.dist.text}"


@dataclass(frozen=True)
class Draw:
    """Draw `index`: the varied values in `--vary` order, and the seed of its sensor noise."""

    index: int
    values: tuple[tuple[str, float], ...]
    noise_seed: int

    def as_dict(self) -> dict[str, float]:
        return dict(self.values)


def parse_vary(text: str) -> Vary:
    """NAME=DIST, checked against the rig's parameters and their valid ranges."""
    name, sep, dist_text = text.partition("=")
    name = name.strip()
    if not sep:
        raise VaryError(f"--vary {text!r}: expected NAME=DIST")
    if name not in PARAMETERS:
        raise VaryError(f"--vary {text!r}: unknown parameter {name!r} (one of {', '.join(PARAMETERS)})")
    param = PARAMETERS[name]
    try:
        dist = parse(dist_text, param.kind)
    except DistributionError as exc:
        raise VaryError(f"--vary {name}: {exc}") from None
    if dist.kind == "normal":
        checked = (dist.args[0],)
    elif dist.kind in ("uniform", "loguniform"):
        low, high = dist.args
        checked = (high,) if low == param.lower else (low, high)  # an open end is drawn with probability 0
    else:
        checked = dist.args
    if not all(param.valid(v) for v in checked):
        what = "the mean" if dist.kind == "normal" else "every value"
        raise VaryError(f"--vary {name}={dist.text}: {what} must be {param.range_text()} [{param.unit}]")
    return Vary(name, dist)


def parse_varies(texts: Sequence[str]) -> tuple[Vary, ...]:
    varies = tuple(parse_vary(t) for t in texts)
    names = [v.name for v in varies]
    for name in names:
        if names.count(name) > 1:
            raise VaryError(f"--vary {name}: given more than once")
    return varies


def _stream(seed: int, k: int, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(k, zlib.crc32(name.encode()))))


def draw(seed: int, k: int, varies: Sequence[Vary]) -> Draw:
    """Draw k (module docstring)."""
    values = []
    for vary in varies:
        rng = _stream(seed, k, vary.name)
        param = PARAMETERS[vary.name]
        for _ in range(MAX_REDRAWS):
            value = vary.dist.sample(rng)
            if param.valid(value):
                break
        else:
            raise VaryError(f"--vary {vary.text}: no valid value in {MAX_REDRAWS} draws")
        values.append((vary.name, value))
    noise = int(np.random.SeedSequence(seed, spawn_key=(k,)).generate_state(1)[0])
    return Draw(k, tuple(values), noise)


def draws(seed: int, n: int, varies: Sequence[Vary]) -> list[Draw]:
    return [draw(seed, k, varies) for k in range(n)]
