"""`arcgen identify --plan MODEL.yaml --out DIR`: reference trajectories that excite every parameter.

Each CSV has the columns t,x1d,dx1d,ddx1d,dddx1d (SI, at the model's Ts), for any position
controller of the rig to follow:
- `moves_slow.csv`, `moves_medium.csv`, `moves_fast.csv`: jerk-limited point-to-point moves over
  70 % of the stroke, centred, both ways, at 15 %, 40 % and 80 % of the stroke per second (but
  at least 0.05, 0.075 and 0.1 m/s: slower, a position loop on a real seal sticks and slips and
  holds no constant speed), each reaching its speed in 0.1 s, with as many passes as give 6 s of
  constant speed (at least 4): long constant-speed stretches at several speeds (kq1, kq2, b),
  both directions (Fc), brisk starts and stops (m, and the pressure transients for beta_e);
- `chirp.csv`: a position sine sweeping 0.3 to 2 Hz at 5 % of the stroke (beta_e, the valve lag).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from arcgen.codegen.files import write_into
from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.trajectory import point_to_point

SPEEDS = {"slow": 0.15, "medium": 0.4, "fast": 0.8}  # stroke lengths per second
MIN_SPEED = 0.05  # m/s: slower, a closed loop on a real seal sticks and slips (no constant speed)
STEADY = 6.0  # s: the constant-speed time each run holds at least (more passes when the stroke is short)
RAMP = 0.1  # s to reach the speed
TRAVEL = 0.7  # of the stroke
CHIRP = (0.3, 2.0, 12.0, 0.05)  # Hz from, Hz to, duration s, amplitude (of the stroke)
DWELL = 1.0  # s at rest between moves

README = """# Recording logs for `arcgen identify`

Files here: {files}.

1. Run each trajectory on the rig under any position controller (its reference is x1d; the other
   columns are its derivatives, for a controller with feed-forward). The moves stay inside
   {lo:.4g} m .. {hi:.4g} m; if your controller cannot follow the fast one, it is still useful:
   the identification uses what the cylinder did, not what was asked.
2. Log, from the start of each run to its end, one row per control sample (at least 200 Hz; a
   non-uniform sample rate is fine), with a header row and the columns
   `t,u,x1,P1,P2` in SI: time [s], the valve command [V] as it was sent, the rod position [m],
   the head-end and rod-end chamber pressures [Pa, on the model file's scale (gauge if Pr is
   0)]. Optional: `Ps`, `Pr` (measured supply and return pressure), `x2`. Log the sensors raw,
   not filtered: the identification does its own smoothing.
3. Open-loop valve pulses (short steps of the command, alternating in sign, with the rod clear of
   the stroke ends) add information on the valve and the bulk modulus, if the rig allows them.
4. Then:

       arcgen identify {model} moves_*.csv chirp.csv --out {stem}_identified.yaml --report report
       arcgen build {stem}_identified.yaml

A parameter the logs cannot identify is refused, naming the motion that is missing.
"""


def write_plan(spec: ModelSpec, out: Path, model_name: str = "MODEL.yaml") -> list[Path]:
    """Write the trajectories and README.md into the output folder `out` (arcgen.codegen.files: all at once,
    never through a link, never over a file arcgen did not write there); returns the files written."""
    lo, hi = spec.plant.stroke
    length = hi - lo
    centre = 0.5 * (lo + hi)
    half = 0.5 * TRAVEL * length
    ts = spec.controller.Ts
    files: dict[str, str] = {}
    for name, fraction in SPEEDS.items():
        vmax = max(fraction * length, MIN_SPEED * (1.0 + 0.5 * list(SPEEDS).index(name)))
        amax = vmax / RAMP
        per_pass = max(2.0 * half / vmax - RAMP, 0.1)
        passes = max(4, math.ceil(STEADY / per_pass))
        ends = [centre - half if k % 2 == 0 else centre + half for k in range(passes + 1)]
        profile = point_to_point(name, tuple(ends), vmax=vmax, amax=amax, jmax=10.0 * amax,
                                 dwell=DWELL, dwell_start=DWELL)
        t = np.arange(int(round(profile.duration / ts)) + 1) * ts
        files[f"moves_{name}.csv"] = _csv(t, profile.evaluate(t))
    f0, f1, duration, amplitude = CHIRP
    t = np.arange(int(round(duration / ts)) + 1) * ts
    files["chirp.csv"] = _csv(t, chirp(t, centre, amplitude * length, f0, f1, duration))
    files["README.md"] = README.format(files=", ".join(files), lo=centre - half, hi=centre + half,
                                       model=model_name, stem=Path(model_name).stem)
    return write_into(out, files)


def chirp(t: np.ndarray, centre: float, amplitude: float, f0: float, f1: float, duration: float) -> np.ndarray:
    """x1d = c + A·w(t)·sin φ(t), φ = 2π(f0·t + k·t²/2), with a smooth 1 s fade-in and fade-out
    w(t) (so the reference starts and ends at rest); x1d and its three derivatives, exact."""
    k = (f1 - f0) / duration
    phase = 2.0 * math.pi * (f0 * t + 0.5 * k * t * t)
    dphase = 2.0 * math.pi * (f0 + k * t)
    ddphase = 2.0 * math.pi * k
    s, c = np.sin(phase), np.cos(phase)
    # y = sin φ and its derivatives
    y = (s, dphase * c, ddphase * c - dphase**2 * s, -3.0 * dphase * ddphase * s - dphase**3 * c)
    w = _fade(t, duration)
    # Leibniz: (w·y)^(n) = Σ C(n, j) w^(j) y^(n−j)
    out = np.empty((len(t), 4))
    for n in range(4):
        out[:, n] = sum(math.comb(n, j) * w[j] * y[n - j] for j in range(n + 1))
    out *= amplitude
    out[:, 0] += centre
    return out


def _fade(t: np.ndarray, duration: float, ramp: float = 1.0) -> list[np.ndarray]:
    """w(t): 0 → 1 over the first second, 1 → 0 over the last, by the smoothstep 6s⁵ − 15s⁴ + 10s³
    (continuous to the second derivative); w and its first three derivatives."""
    rising = np.clip(t / ramp, 0.0, 1.0)
    falling = np.clip((duration - t) / ramp, 0.0, 1.0)
    out = [np.ones_like(t), np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)]
    for s, sign, active in ((rising, 1.0, t < ramp), (falling, -1.0, t > duration - ramp)):
        p = (6 * s**5 - 15 * s**4 + 10 * s**3, (30 * s**4 - 60 * s**3 + 30 * s**2) / ramp * sign,
             (120 * s**3 - 180 * s**2 + 60 * s) / ramp**2, (360 * s**2 - 360 * s + 60) / ramp**3 * sign)
        for j in range(4):
            out[j] = np.where(active, p[j], out[j])
    return out


def _csv(t: np.ndarray, values: np.ndarray) -> str:
    handle = io.StringIO()
    writer = csv.writer(handle, lineterminator="\n")
    writer.writerow(("t", "x1d", "dx1d", "ddx1d", "dddx1d"))
    for ti, row in zip(t, values):
        writer.writerow([f"{ti:.6f}", *(f"{v:.9g}" for v in row)])
    return handle.getvalue()
