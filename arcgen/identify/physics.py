"""The cylinder's equations as the identification writes them (paper (1)-(3), ARC_SPEC §1).

Flows (3): for xv ≥ 0, Q1 = kq1·xv·√(Ps − P1) and Q2 = kq2·xv·√(P2 − Pr); for xv < 0,
Q1 = kq1·xv·√(P1 − Pr) and Q2 = kq2·xv·√(Ps − P2); xv is the spool opening in volts (the
controller's command after the valve's lag). Chambers (2), V1 = Vh1 + A1·x1, V2 = Vh2 − A2·x1:
  A1·ẋ + Ctm·(P1 − P2) + Cem1·(P1 − Pr) = kq1·g1 − (1/βe)·V1·Ṗ1
  A2·ẋ + Ctm·(P1 − P2) − Cem2·(P2 − Pr) = kq2·g2 + (1/βe)·V2·Ṗ2
with g1 = xv·√ΔP1, g2 = xv·√ΔP2. Load (1): A1·P1 − A2·P2 = m·ẍ + b·ẋ + Fc·tanh(ẋ/v_c) + F0,
where F0 (a constant force, e.g. a load's weight; −m·dn in (1)) is fitted but not written.
The valve (not in the controller's model): a first-order lag τ·ẋv = u − xv, or a second-order one
ẍv = ωn²·(u − xv) − 2ζ·ωn·ẋv with ωn = 1/τ (τ = 1/(2π·bandwidth) for both orders).

These are the equation-error stage's forms: regressors linear in the parameters (xv·√ΔP for the
flow gains, the square-root law without a laminar region) and the valve's exact zero-order-hold
response (the spool of a window's start). The output-error refinement simulates the project's
plant (`arcgen.hydraulics.plant`) instead of restating (1)-(3).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter, lfilter_zi

from arcgen.hydraulics.model import PlantParams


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


def valve_states(u: np.ndarray, dt: float, tau: float, zeta: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The spool xv and its rate under the held command u: first order (zeta None) or second order
    (ωn = 1/τ, damping zeta), exact for a zero-order hold, starting at rest where the command is."""
    if zeta is None:
        xv = valve_lag(u, dt, tau)
        return xv, (u - xv) / tau if tau > 0 else np.zeros_like(u)
    Ad, Bd = _second_order_hold(dt / tau, zeta)
    Bd = Bd / np.array([1.0, tau])  # the rate in units of 1/s
    Ad = Ad * np.array([[1.0, tau], [1.0 / tau, 1.0]])
    a = np.array([1.0, -(Ad[0, 0] + Ad[1, 1]), Ad[0, 0] * Ad[1, 1] - Ad[0, 1] * Ad[1, 0]])
    # x[k] = C·adj(zI − Ad)·Bd/det(zI − Ad)·u: the spool (C = e1) and its rate (C = e2)
    numerators = (np.array([0.0, Bd[0], Ad[0, 1] * Bd[1] - Ad[1, 1] * Bd[0]]),
                  np.array([0.0, Bd[1], Ad[1, 0] * Bd[0] - Ad[0, 0] * Bd[1]]))
    return tuple(lfilter(b, a, u, zi=lfilter_zi(b, a) * u[0])[0] for b in numerators)


def _second_order_hold(h: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """e^(A·h) and ∫e^(A·s)ds·B of ẍ = u − x − 2ζẋ (time in units of 1/ωn): Taylor series with
    scaling and squaring (the matrix is 2×2, h is small)."""
    A = np.array([[0.0, 1.0], [-1.0, -2.0 * zeta]])
    squarings = max(0, int(math.ceil(math.log2(max(h * (1.0 + 2.0 * zeta), 1e-12) / 0.1))))
    step = h / 2**squarings
    M = A * step
    E, term = np.eye(2), np.eye(2)
    for k in range(1, 12):
        term = term @ M / k
        E = E + term
    # ∫0^h e^(As) ds = A⁻¹(e^(Ah) − I); B = (0, 1)
    for _ in range(squarings):
        E = E @ E
    return E, np.linalg.solve(A, (E - np.eye(2)) @ np.array([0.0, 1.0]))


def chamber_volumes(plant: PlantParams, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """V1 = Vh1 + A1·x1, V2 = Vh2 − A2·x1 of (2)."""
    return plant.Vh1 + plant.A1 * x1, plant.Vh2 - plant.A2 * x1


def leakage_flows(plant: PlantParams, P1: np.ndarray, P2: np.ndarray,
                  Pr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The known leakage terms of the two chamber equations (left-hand sides above)."""
    internal = plant.Ctm * (P1 - P2)
    return internal + plant.Cem1 * (P1 - Pr), internal - plant.Cem2 * (P2 - Pr)
