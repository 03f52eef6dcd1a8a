"""Which samples carry information, found from the data alone (no test protocol is assumed).

Per piece, both smoothing filters are applied once (`Features`), the noise of position and
pressures is estimated from the data, and masks mark
- `valid`: the filter is centred, the rod is clear of the stroke ends (end stops act there) and
  neither chamber is near cavitation (entrained air makes βe meaningless there);
- `moving`: the speed is well above the velocity noise;
- `steady`: moving, with the valve command held long enough for any valve to settle and the
  chamber pressures steady enough that compressibility carries under 5 % of the flow (even at a
  bulk modulus as low as 1e8 Pa): the quasi-steady segments of the flow fit;
- `accelerating`: the acceleration well above its noise (the force fit's information on m);
- `transient`: a pressure rate well above its noise (the information on βe and the valve).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation, binary_erosion

from arcgen.identify.physics import chamber_volumes, valve_lag
from arcgen.identify.signals import Filter, Piece, noise_level
from arcgen.model import PlantParams

FLOW_FILTER = Filter(window=0.05, order=5)
FORCE_FILTER = Filter(window=0.1, order=3)
STROKE_MARGIN = 0.03  # fraction of the stroke kept clear of each end
CAVITATION_MARGIN = 0.03  # fraction of Ps - Pr: chambers closer than this to Pr are not used
BETA_LOW = 1.0e8  # Pa: the lowest bulk modulus the quasi-steady test allows for
SETTLE_TAU = 0.05  # s: a valve slower than 3 Hz would not count the command as held
NOISE_MULTIPLE = 5.0  # "well above the noise"


@dataclass
class Features:
    """One piece through both filters (f: flow filter, m: force filter) and its masks."""

    piece: Piece
    sigma_x: float
    sigma_p: float
    # flow filter
    x_f: np.ndarray
    v_f: np.ndarray
    dP1_f: np.ndarray
    dP2_f: np.ndarray
    # force filter
    v_m: np.ndarray
    a_m: np.ndarray
    force_m: np.ndarray
    valid: np.ndarray
    moving: np.ndarray
    steady: np.ndarray
    accelerating: np.ndarray
    transient: np.ndarray
    thresholds: dict[str, float]


def features(piece: Piece, plant: PlantParams) -> Features:
    """Filter one piece and mark its informative samples."""
    dt = piece.dt
    f, m = FLOW_FILTER, FORCE_FILTER
    n = len(piece)
    # quantisation alone leaves no 4th-difference noise: floor σ at a quantisation step's 1/√12
    sigma_x = max(noise_level(piece.x1, dt), _step(piece.x1) / np.sqrt(12.0), 1e-9)
    sigma_p = max(noise_level(piece.P1, dt), noise_level(piece.P2, dt),
                  max(_step(piece.P1), _step(piece.P2)) / np.sqrt(12.0), 1.0)
    x_f = f.smooth(piece.x1, dt)
    v_f = f.smooth(piece.x1, dt, 1)
    dP1_f = f.smooth(piece.P1, dt, 1)
    dP2_f = f.smooth(piece.P2, dt, 1)
    v_m = m.smooth(piece.x1, dt, 1)
    a_m = m.smooth(piece.x1, dt, 2)
    force_m = m.smooth(plant.A1 * piece.P1 - plant.A2 * piece.P2, dt)

    lo, hi = plant.stroke
    margin = STROKE_MARGIN * (hi - lo)
    span = piece.Ps - piece.Pr
    clear = (piece.x1 > lo + margin) & (piece.x1 < hi - margin)
    clear &= (piece.P1 > piece.Pr + CAVITATION_MARGIN * span) & (piece.P2 > piece.Pr + CAVITATION_MARGIN * span)
    edge = m.margin(dt)
    centred = np.zeros(n, dtype=bool)
    centred[edge:n - edge] = True
    valid = centred & _shrink(clear, edge)

    sv = sigma_x * f.noise_gain(dt, 1)
    sa = sigma_x * m.noise_gain(dt, 2)
    sdp = sigma_p * f.noise_gain(dt, 1)
    v_min = NOISE_MULTIPLE * sv
    moving = valid & (np.abs(v_f) > v_min)
    V1, V2 = chamber_volumes(plant, x_f)
    u_f = f.smooth(piece.u, dt)
    held = np.abs(u_f - f.smooth(valve_lag(piece.u, dt, SETTLE_TAU), dt)) < 0.03 * np.abs(u_f)
    compress = np.maximum(np.abs(V1 * dP1_f) / plant.A1, np.abs(V2 * dP2_f) / plant.A2) / BETA_LOW
    steady = moving & held & (compress < 0.05 * np.abs(v_f)) & (np.abs(piece.u) > 0.0)
    accelerating = valid & (np.abs(a_m) > NOISE_MULTIPLE * sa) & (np.abs(v_m) > v_min)
    transient = valid & (np.maximum(np.abs(dP1_f), np.abs(dP2_f)) > NOISE_MULTIPLE * sdp)
    return Features(piece=piece, sigma_x=sigma_x, sigma_p=sigma_p, x_f=x_f, v_f=v_f, dP1_f=dP1_f,
                    dP2_f=dP2_f, v_m=v_m, a_m=a_m, force_m=force_m, valid=valid, moving=moving,
                    steady=steady, accelerating=accelerating, transient=transient,
                    thresholds={"velocity": v_min, "acceleration": NOISE_MULTIPLE * sa,
                                "pressure_rate": NOISE_MULTIPLE * sdp})


def _shrink(mask: np.ndarray, samples: int) -> np.ndarray:
    """Samples whose whole ±`samples` neighbourhood is in the mask."""
    if samples <= 0:
        return mask
    return binary_erosion(mask, structure=np.ones(2 * samples + 1, dtype=bool), border_value=1)


def grow(mask: np.ndarray, samples: int) -> np.ndarray:
    """Samples within ±`samples` of the mask."""
    if samples <= 0:
        return mask
    return binary_dilation(mask, structure=np.ones(2 * samples + 1, dtype=bool))


def _step(values: np.ndarray) -> float:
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
