"""The industrial motion controller of the paper: Parker's PIV&F structure (ARC_SPEC §4).

  u = SGP·e + SGI·∫e dt − SGV·ẋ + SGVF·ẋd + SGAF·ẍd,   e = x1d − x1,   |u| ≤ u_max (10 V),

in SI units: SGP [V/m], SGI [V/(m·s)], SGV and SGVF [V/(m/s)], SGAF [V/(m/s²)]; x1 and ẋ are the
measured position and the filtered velocity that the ARC also uses. Anti-windup by conditional
integration: the integrator holds while the output is saturated and e would drive it further.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import astuple, dataclass

import numpy as np

GAIN_NAMES = ("SGP", "SGI", "SGV", "SGVF", "SGAF")


@dataclass(frozen=True)
class PIVFGains:
    """The five gains, SI units (see the module docstring)."""

    SGP: float
    SGI: float
    SGV: float
    SGVF: float
    SGAF: float

    def as_array(self) -> np.ndarray:
        return np.array(astuple(self))

    @classmethod
    def from_array(cls, values: Sequence[float]) -> PIVFGains:
        return cls(*(float(v) for v in values))


class PIVF:
    """PIV&F controllers for a batch of rows, each with its own gains."""

    def __init__(self, gains: Sequence[PIVFGains], dt: float, u_max: float = 10.0) -> None:
        table = np.array([g.as_array() for g in gains]).reshape(-1, 5)
        self.sgp, self.sgi, self.sgv, self.sgvf, self.sgaf = table.T
        self.dt = dt
        self.u_max = u_max
        self.integral = np.zeros(len(table))
        self.theta: np.ndarray | None = None

    def reset(self, n: int) -> None:
        """Start n rows (the number of gain sets) from a zero integral."""
        if n != len(self.sgp):
            raise ValueError(f"{len(self.sgp)} gain sets for {n} rows")
        self.integral = np.zeros(n)

    def command(self, ref: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Valve command [V] for references (R, 4) and measurements (R, 4)."""
        e = ref[:, 0] - y[:, 0]
        feed = self.sgp * e - self.sgv * y[:, 1] + self.sgvf * ref[:, 1] + self.sgaf * ref[:, 2]
        integral = self.integral + self.dt * e
        u = feed + self.sgi * integral
        winding = (np.abs(u) > self.u_max) & (np.sign(e) == np.sign(u))
        self.integral = np.where(winding, self.integral, integral)
        u = feed + self.sgi * self.integral
        return np.clip(u, -self.u_max, self.u_max)
