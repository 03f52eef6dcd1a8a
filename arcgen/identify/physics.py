"""The cylinder's equations as the identification writes them (paper (1)-(3), ARC_SPEC §1).

Flows (3): for xv ≥ 0, Q1 = kq1·xv·√(Ps − P1) and Q2 = kq2·xv·√(P2 − Pr); for xv < 0,
Q1 = kq1·xv·√(P1 − Pr) and Q2 = kq2·xv·√(Ps − P2); xv is the spool opening in volts (the
controller's command after the valve's lag). Chambers (2), V1 = Vh1 + A1·x1, V2 = Vh2 − A2·x1:
  A1·ẋ + Ctm·(P1 − P2) + Cem1·(P1 − Pr) = kq1·g1 − (1/βe)·V1·Ṗ1
  A2·ẋ + Ctm·(P1 − P2) − Cem2·(P2 − Pr) = kq2·g2 + (1/βe)·V2·Ṗ2
with g1 = xv·√ΔP1, g2 = xv·√ΔP2. Load (1): A1·P1 − A2·P2 = m·ẍ + b·ẋ + Fc·tanh(ẋ/v_c) + F0,
where F0 (a constant force, e.g. a load's weight; −m·dn in (1)) is fitted but not written.
The valve (not in the controller's model): a first-order lag τ·ẋv = u − xv.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from arcgen.model import PlantParams


def orifice_roots(xv: np.ndarray, P1: np.ndarray, P2: np.ndarray, Ps: np.ndarray,
                  Pr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """√ΔP1, √ΔP2 of (3) for the sign of xv (pressure drops below 0 count as 0)."""
    opening = xv >= 0.0
    d1 = np.where(opening, Ps - P1, P1 - Pr)
    d2 = np.where(opening, P2 - Pr, Ps - P2)
    return np.sqrt(np.maximum(d1, 0.0)), np.sqrt(np.maximum(d2, 0.0))


def valve_lag(u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """The spool xv of a first-order valve of time constant τ under the held command u.

    Exact for a zero-order hold: xv[k+1] = xv[k] + (1 − e^(−dt/τ))·(u[k] − xv[k]); xv[0] = u[0]
    (the log starts with the spool where the command is)."""
    if tau <= 0.0:
        return u.copy()
    a = float(np.exp(-dt / tau))
    out, _ = lfilter([0.0, 1.0 - a], [1.0, -a], u, zi=[u[0]])
    return out


def chamber_volumes(plant: PlantParams, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """V1 = Vh1 + A1·x1, V2 = Vh2 − A2·x1 of (2)."""
    return plant.Vh1 + plant.A1 * x1, plant.Vh2 - plant.A2 * x1


def leakage_flows(plant: PlantParams, P1: np.ndarray, P2: np.ndarray,
                  Pr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The known leakage terms of the two chamber equations (left-hand sides above)."""
    internal = plant.Ctm * (P1 - P2)
    return internal + plant.Cem1 * (P1 - Pr), internal - plant.Cem2 * (P2 - Pr)
