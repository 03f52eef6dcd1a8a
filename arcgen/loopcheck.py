"""The build-time loop check: is the generated law's pressure loop too fast for the valve?

The law neglects the servovalve. Its inner loop drives the scaled load pressure PL = x3 − Ac·x4
through the flow inverse (19): the plant's PL changes at θ3·α3 (the inverse cancels the flow
gains), and α3 falls as PL rises, so the loop's gain is

    K = θ3 · |∂α3/∂PL|                                                           [rad/s]

at nominal conditions (rest at x1 = 0, the rest pressures A1·P1 = A2·P2 with P1 + P2 = Ps + Pr,
θ̂ = θ0, θ3 the model file's nominal value). Two terms set ∂α3/∂PL in the constant-gain form:
k3/θ3min from α3's robust term, and θ̂1·|∂α2/∂x2|/θ̂3 from α̇2c, where ∂α2/∂x2 = −kp/θ̂1 −
k2/θ1min; so the assumed bounds θ1min and θ3min set the loop's speed as much as the gains do.
∂α3/∂PL is taken by a central difference of the generated Python step in P1, the first term
analytically from the gains, the second as the rest.

When `plant.valve_bandwidth` is given and K exceeds it (2π·f, rad/s), a loop that fast runs
through a valve that cannot follow it: `arcgen build` prints one warning line and still builds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from arcgen.model import ModelSpec, nominal_theta


@dataclass(frozen=True)
class PressureLoop:
    """K = θ3·|∂α3/∂PL| [rad/s] and its two parts [1/s, before the factor θ3]."""

    gain: float
    theta3: float
    from_k3: float
    from_alpha2_rate: float


def pressure_loop(spec: ModelSpec, build_dir: Path) -> PressureLoop:
    """The pressure loop's gain of the build in `build_dir` at nominal conditions (module docstring)."""
    from arcgen.runtime import load

    step = load(build_dir, backend="python")
    p, c = spec.plant, spec.controller
    total = p.Ps + p.Pr
    p1 = p.A2 * total / (p.A1 + p.A2)
    p2 = p.A1 * total / (p.A1 + p.A2)
    ref = (0.0, 0.0, 0.0, 0.0)
    theta0 = [float(v) for v in step.theta0]
    delta = 1.0e-4 * (p.Ps - p.Pr)
    high = step.step(theta_hat=theta0, ref=ref, y=(0.0, 0.0, p1 + delta, p2)).alpha3
    low = step.step(theta_hat=theta0, ref=ref, y=(0.0, 0.0, p1 - delta, p2)).alpha3
    slope = abs(float(high) - float(low)) / (2.0 * delta / spec.scaling.Sc3)
    theta3 = nominal_theta(p, spec.scaling)[2]
    from_k3 = c.k3 / c.theta[2].min
    return PressureLoop(gain=theta3 * slope, theta3=theta3, from_k3=from_k3, from_alpha2_rate=slope - from_k3)


def warning(spec: ModelSpec, build_dir: Path, model_name: str) -> str | None:
    """The one-line warning when the pressure loop is faster than `plant.valve_bandwidth`, else None."""
    bandwidth = spec.plant.valve_bandwidth
    if bandwidth is None:
        return None
    loop = pressure_loop(spec, build_dir)
    valve = 2.0 * math.pi * bandwidth
    if loop.gain <= valve:
        return None
    c = spec.controller
    return (f"arcgen: warning: {model_name}: the pressure loop's gain θ3·|∂α3/∂PL| ≈ {loop.gain:.0f} rad/s "
            f"({loop.gain / (2 * math.pi):.1f} Hz) exceeds plant.valve_bandwidth = {bandwidth:g} Hz "
            f"({valve:.0f} rad/s); θ3 = {loop.theta3:.4g} times {loop.from_k3:.0f} 1/s from "
            f"k3/θ3min = {c.k3:g}/{c.theta[2].min:.5g} and {loop.from_alpha2_rate:.0f} 1/s from "
            f"θ̂1·|∂α2/∂x2|/θ̂3 (kp = {c.kp:g}, k2/θ1min = {c.k2:g}/{c.theta[0].min:.5g}); lower k3, k2, kp "
            f"or raise θ3min, θ1min")
