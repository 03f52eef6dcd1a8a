"""The DIST of `--vary NAME=DIST`: `uniform(a,b)`, `loguniform(a,b)`, `normal(mu,sigma)`,
`choice(a,b,...)` or a number: each a decimal (SI) or, given the parameter's kind of quantity, a
quantity with units (`uniform(1.5 t, 5 t)`), read by arcgen.hydraulics.numbers and arcgen.hydraulics.units: the text is
never evaluated.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

KINDS = ("uniform", "loguniform", "normal", "choice")
_CALL = re.compile(r"^\s*([a-z]+)\s*\((.*)\)\s*$")


class DistributionError(ValueError):
    """A DIST text that cannot be used; the message is one line naming the problem."""


@dataclass(frozen=True)
class Distribution:
    """One distribution: `kind` is one of `KINDS` or "fixed"; `args` its numbers (SI)."""

    kind: str
    args: tuple[float, ...]
    text: str

    def sample(self, rng: np.random.Generator) -> float:
        """One value drawn with `rng` (a fixed number uses no random numbers)."""
        a = self.args
        if self.kind == "fixed":
            return a[0]
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        return a[int(rng.integers(len(a)))]


def _number(text: str, where: str, kind: str | None = None) -> float:
    """One value of a DIST: a finite decimal (SI), or with `kind` also a quantity with units."""
    from arcgen.hydraulics.numbers import NumberError, number, quantity

    try:
        return number(text) if kind is None else quantity(text, kind)
    except NumberError as exc:
        raise DistributionError(f"{where}: {exc}") from None


def parse(text: str, kind: str | None = None) -> Distribution:
    """The distribution a DIST text names, its values SI (with `kind`, arcgen.hydraulics.units' kind of the
    parameter, they may carry units); `DistributionError` for anything else."""
    stripped = text.strip()
    if not stripped:
        raise DistributionError("empty distribution (expected e.g. uniform(1500,5000) or a number)")
    match = _CALL.match(stripped)
    if match is None:
        if "(" in stripped or ")" in stripped:
            raise DistributionError(f"{stripped!r}: expected KIND(args) with KIND one of {', '.join(KINDS)}")
        return Distribution("fixed", (_number(stripped, "distribution", kind),), stripped)
    unit_kind = kind
    name, inner = match.groups()
    kind = name
    if kind not in KINDS:
        raise DistributionError(f"{stripped!r}: unknown distribution {kind!r} (use one of {', '.join(KINDS)})")
    parts = [p for p in inner.split(",")]
    if not inner.strip():
        parts = []
    args = tuple(_number(p, f"{name}(...)", unit_kind) for p in parts)
    if kind in ("uniform", "loguniform", "normal") and len(args) != 2:
        raise DistributionError(f"{stripped!r}: {kind} takes 2 numbers, got {len(args)}")
    if kind == "choice" and not args:
        raise DistributionError(f"{stripped!r}: choice needs at least one value")
    if kind in ("uniform", "loguniform") and not args[0] < args[1]:
        raise DistributionError(f"{stripped!r}: the lower bound must be below the upper bound")
    if kind == "loguniform" and args[0] <= 0.0:
        raise DistributionError(f"{stripped!r}: loguniform needs positive bounds")
    if kind == "normal" and args[1] < 0.0:
        raise DistributionError(f"{stripped!r}: sigma must not be negative")
    return Distribution(kind, args, stripped)
