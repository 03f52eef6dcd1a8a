"""Which samples carry information, found from the data alone (no test protocol is assumed).

Per piece, both smoothing filters are applied once (`Features`), the noise of position and
pressures is estimated from the data, and masks mark
- `valid`: the filter is centred, the rod is clear of the stroke ends (end stops act there) and
  neither chamber is near cavitation (entrained air makes βe meaningless there); `data`: valid
  and not a grid sample bridging lost samples;
- `moving`: the speed is well above the velocity noise;
- `steady`: moving, with the valve command held long enough for any valve to settle and the
  chamber pressures steady enough that compressibility carries under 5 % of the flow (even at a
  bulk modulus as low as 1e8 Pa): the quasi-steady segments of the flow fit. Judged with a longer
  filter (`STEADY_FILTER`, 0.3 s) than the fit's: a slow move, whose speed is within the noise of
  a 50 ms velocity, is steady too;
- `accelerating`: the acceleration well above its noise (the force fit's information on m);
- `transient`: a pressure rate well above its noise (the information on βe and the valve).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation, binary_erosion

from arcgen.identify.physics import chamber_volumes, valve_lag
from arcgen.identify.signals import Filter, Piece, noise_level, quantum
from arcgen.hydraulics.model import PlantParams

FLOW_FILTER = Filter(window=0.05, order=5)
FORCE_FILTER = Filter(window=0.1, order=3)
STEADY_FILTER = Filter(window=0.3, order=3)  # only to find the quasi-steady samples (slow moves too)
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
    data: np.ndarray  # valid and not bridged (a lost sample): the samples a fit may use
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
    # the noise as logged (`signals.pieces`), or from the grid for a piece made otherwise;
    # quantisation alone leaves no 4th-difference noise: floor σ at a quantisation step's 1/√12
    sigma_x = piece.sigma_x or max(noise_level(piece.x1, dt), quantum(piece.x1) / np.sqrt(12.0), 1e-9)
    sigma_p = piece.sigma_p or max(noise_level(piece.P1, dt), noise_level(piece.P2, dt),
                                   max(quantum(piece.P1), quantum(piece.P2)) / np.sqrt(12.0), 1.0)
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

    data = valid if piece.bridged is None else valid & ~piece.bridged  # no fit uses bridged samples
    sv = sigma_x * f.noise_gain(dt, 1)
    sa = sigma_x * m.noise_gain(dt, 2)
    sdp = sigma_p * f.noise_gain(dt, 1)
    v_min = NOISE_MULTIPLE * sv
    moving = data & (np.abs(v_f) > v_min)
    # quasi-steady: judged over STEADY_FILTER's longer window, whose velocity and pressure rates are
    # 15 times less noisy than the flow filter's (a slow move's speed is above their noise)
    st = STEADY_FILTER
    long_edge = st.margin(dt)
    v_s = st.smooth(piece.x1, dt, 1)
    moving_s = data & (np.abs(v_s) > NOISE_MULTIPLE * sigma_x * st.noise_gain(dt, 1)) & (v_s * v_f > 0.0)
    moving_s[:long_edge] = moving_s[n - long_edge:] = False
    V1, V2 = chamber_volumes(plant, x_f)
    u_s = st.smooth(piece.u, dt)
    held = np.abs(u_s - st.smooth(valve_lag(piece.u, dt, SETTLE_TAU), dt)) < 0.03 * np.abs(u_s)
    held &= np.abs(f.smooth(piece.u, dt) - u_s) < 0.1 * np.abs(u_s)
    compress = np.maximum(np.abs(V1 * st.smooth(piece.P1, dt, 1)) / plant.A1,
                          np.abs(V2 * st.smooth(piece.P2, dt, 1)) / plant.A2) / BETA_LOW
    steady = moving_s & held & (compress < 0.05 * np.abs(v_s)) & (np.abs(piece.u) > 0.0)
    accelerating = data & (np.abs(a_m) > NOISE_MULTIPLE * sa) & (np.abs(v_m) > v_min)
    transient = data & (np.maximum(np.abs(dP1_f), np.abs(dP2_f)) > NOISE_MULTIPLE * sdp)
    return Features(piece=piece, sigma_x=sigma_x, sigma_p=sigma_p, x_f=x_f, v_f=v_f, dP1_f=dP1_f,
                    dP2_f=dP2_f, v_m=v_m, a_m=a_m, force_m=force_m, valid=valid, data=data, moving=moving,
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
