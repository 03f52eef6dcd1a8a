"""A parameter the logs cannot identify is refused, naming the motion that is missing.

Two tests per parameter: the logs must hold the motion that carries its information (found by
`segments`, with thresholds set by the noise of the logs themselves), and the fit must pin it
down (relative ±2σ interval below `MAX_RELATIVE_2SIGMA`; b and Fc, which may truly be near 0, are
judged by the friction force they stand for, against the force noise).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from arcgen.identify.equation_error import Estimate
from arcgen.identify.segments import Features

MIN_STEADY = 0.1  # s of constant-speed motion for kq1, kq2
MIN_ACCELERATION = 0.1  # s of acceleration above the noise for m
MIN_TRANSIENT = 0.05  # s of pressure transients above the noise for beta_e
MIN_DIRECTION = 0.1  # s of motion each way for Fc
MIN_SPEED_RATIO = 1.5  # the 90th percentile of speed over the 10th, for b
MAX_RELATIVE_2SIGMA = {"kq1": 0.2, "kq2": 0.2, "beta_e": 0.5, "m": 0.5}


def _seconds(feats: Sequence[Features], mask_of) -> float:
    return float(sum(np.count_nonzero(mask_of(f)) * f.piece.dt for f in feats))


def missing_motion(feats: Sequence[Features], wanted: Sequence[str]) -> dict[str, str]:
    """For each wanted parameter whose information the logs lack: what motion is missing."""
    out: dict[str, str] = {}
    steady = _seconds(feats, lambda f: f.steady)
    moving = _seconds(feats, lambda f: f.moving)
    v_min = max(f.thresholds["velocity"] for f in feats)
    for name in ("kq1", "kq2"):
        if name in wanted and steady < MIN_STEADY:
            what = "no motion" if moving < MIN_STEADY else f"only {steady:.2f} s of motion at constant speed"
            out[name] = (f"{what} with the valve open (need {MIN_STEADY:g} s at a steady speed above "
                         f"{v_min * 1e3:.2g} mm/s; record constant-velocity moves)")
    if "m" in wanted:
        accel = _seconds(feats, lambda f: f.accelerating)
        if accel < MIN_ACCELERATION:
            a_min = max(f.thresholds["acceleration"] for f in feats)
            out["m"] = (f"no acceleration above the noise (|a| > {a_min:.2g} m/s² for {accel:.2f} s, "
                        f"need {MIN_ACCELERATION:g} s; record brisk starts and stops)")
    if "beta_e" in wanted:
        transient = _seconds(feats, lambda f: f.transient)
        if transient < MIN_TRANSIENT:
            rate = max(f.thresholds["pressure_rate"] for f in feats)
            out["beta_e"] = (f"no pressure transients above the noise (|dP/dt| > {rate:.2g} Pa/s for "
                             f"{transient:.2f} s, need {MIN_TRANSIENT:g} s; record brisk starts and stops "
                             f"or valve steps)")
    if "Fc" in wanted:
        ways = [_seconds(feats, lambda f, s=s: f.moving & (s * f.v_f > 0)) for s in (1.0, -1.0)]
        if min(ways) < MIN_DIRECTION:
            out["Fc"] = (f"motion in one direction only ({ways[0]:.2f} s extending, {ways[1]:.2f} s "
                         f"retracting, need {MIN_DIRECTION:g} s each way; record moves both ways)")
    if "b" in wanted:
        speeds = np.concatenate([np.abs(f.v_f[f.moving]) for f in feats]) if moving else np.zeros(0)
        ratio = float(np.percentile(speeds, 90) / np.percentile(speeds, 10)) if speeds.size > 10 else 1.0
        if ratio < MIN_SPEED_RATIO:
            out["b"] = (f"motion at one speed only (the 90th percentile of speed is {ratio:.2f}× the 10th, "
                        f"need {MIN_SPEED_RATIO:g}×; record moves at several speeds)")
    return out


def poorly_determined(estimates: Mapping[str, Estimate], wanted: Sequence[str]) -> dict[str, str]:
    """Parameters whose ±2σ interval is too wide to be worth writing."""
    out = {}
    for name, limit in MAX_RELATIVE_2SIGMA.items():
        e = estimates.get(name)
        if name in wanted and e is not None:
            relative = 2.0 * e.sigma / abs(e.value) if e.value != 0 and math.isfinite(e.value) else math.inf
            if not relative <= limit:
                out[name] = (f"the fit leaves it uncertain (±2σ is {100 * relative:.0f} % of the estimate, "
                             f"the limit is {100 * limit:.0f} %); record more of the motion it needs")
    return out


def refusal(problems: Mapping[str, str]) -> str:
    """One line naming every parameter the logs cannot identify, with the reason."""
    return "the logs cannot identify " + "; ".join(f"plant.{k}: {v}" for k, v in problems.items())
