"""The velocity estimate the design assumes, as a step function of its own: `<name>_velocity`.

The controller's y[1] is not measured: the DAQ estimates it, and the loop's margins depend on how
(`arcgen design`, `sim`, `sweep` and `tune` all assume the model file's estimate). So the build
writes that estimate too, from the same IR as the controller, and the DAQ runs it before the
controller's step:

- `controller.velocity_observer: F` — the pressure-aided observer. The measured piston force
  A1·P1 − A2·P2 divided by the model file's mass m drives a kinematic model, corrected by the
  measured position, with a third state for the acceleration it cannot explain:
      x̂' = v̂ + l1·ε,  v̂' = F/m + â + l2·ε,  â' = l3·ε,  ε = x_meas − x̂,
  all three poles at −2π·F (l1 = 3ω, l2 = 3ω², l3 = ω³), one explicit Euler step per sample with
  that sample's position and pressures; the output is the updated v̂.
- otherwise the filtered difference: the backward difference of the measured position through a
  second-order Butterworth low-pass (bilinear, prewarped) at `controller.velocity_cutoff`, or the
  simulated rig's RIG_CUTOFF_HZ when the model file gives none.

Its state is `est_hat` (the observer's x̂, v̂, â, or the filter's previous position and its two
delays) and a flag `started`, 0 in the initial state: the first sample takes its own position
as the previous one (so the estimate starts at rest, as arcgen.sim.sensors does at sample 0).
After a non-finite input or result the estimate is 0 and the state is kept (projected into its
bounds), as the controller's fallback does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from arcgen.hydraulics.model import ModelSpec

if TYPE_CHECKING:
    from arcgen.codegen.ir import StepDescription

RIG_CUTOFF_HZ = 15.0  # Hz: the simulated rig's filtered difference (arcgen.sim.sensors' closed-loop choice)
SUFFIX = "_velocity"  # the estimate's build is `<model name>_velocity` (no model's name ends so: COMPANION_SUFFIXES)
V_MAX = 10.0  # m/s: bound of the velocity entries of the state (applied after a fault only)
A_MAX = 1.0e4  # m/s²: bound of the observer's acceleration entry (after a fault only)


def observer_gains(hz: float) -> tuple[float, float, float]:
    """(l1, l2, l3) placing the observer's three poles at −2π·hz."""
    w = 2.0 * math.pi * hz
    return 3.0 * w, 3.0 * w * w, w**3


def butterworth2(cutoff_hz: float, dt: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(b, a) of the discrete 2nd-order Butterworth low-pass, a[0] = 1 (bilinear, prewarped)."""
    k = math.tan(math.pi * cutoff_hz * dt)
    norm = 1.0 + math.sqrt(2.0) * k + k * k
    b = (k * k / norm, 2.0 * k * k / norm, k * k / norm)
    a = (1.0, 2.0 * (k * k - 1.0) / norm, (1.0 - math.sqrt(2.0) * k + k * k) / norm)
    return b, a


def estimate_kind(spec: ModelSpec) -> tuple[str, float, str]:
    """("observer" | "difference", its bandwidth or cut-off [Hz], the model file's key that set it
    or the word "default")."""
    c = spec.controller
    if c.velocity_observer is not None:
        return "observer", c.velocity_observer, "controller.velocity_observer"
    if c.velocity_cutoff is not None:
        return "difference", c.velocity_cutoff, "controller.velocity_cutoff"
    return "difference", RIG_CUTOFF_HZ, "default"


def velocity_law(spec: ModelSpec) -> StepDescription:
    """The model file's velocity estimate as a step: `step(meas, est_hat)` → v (module docstring)."""
    # the symbols, imported here: the simulations take only the coefficients above, without sympy
    import sympy as sp

    from arcgen.codegen.ir import (COMMAND, DIAGNOSTIC, NEXT_STATE, NONFINITE_INPUT, NUMERIC_FAULT, Constant,
                                   Fallback, InputArray, OutputSpec, State, StatusBit, StepDescription)
    from arcgen.hydraulics.cylinder import number

    kind, hz, key = estimate_kind(spec)
    real = {"real": True}
    x, p1, p2 = meas = sp.symbols("x_meas P1 P2", **real)
    dt = spec.controller.Ts
    lo, hi = spec.plant.stroke
    span = hi - lo
    started = sp.Symbol("started", **real)
    first = sp.StrictLessThan(started, sp.Rational(1, 2))
    defs: list[tuple[sp.Symbol, sp.Expr]] = []

    def define(name: str, expr: sp.Expr) -> sp.Symbol:
        symbol = sp.Symbol(name, **real)
        defs.append((symbol, expr))
        return symbol

    if kind == "observer":
        entries = ("x_hat", "v_hat", "a_hat")
        units = ("m", "m/s", "m/s^2")
        x_hat, v_hat, a_hat = state = sp.symbols(entries, **real)
        l1, l2, l3 = (number(g) for g in observer_gains(hz))
        a1, a2, inv_m = (number(v) for v in (spec.plant.A1, spec.plant.A2, 1.0 / spec.plant.m))
        h = number(dt)
        x0 = define("x_start", sp.Piecewise((x, first), (x_hat, True)))
        error = define("error", x - x0)
        force = define("force", a1 * p1 - a2 * p2)
        v = define("v_new", v_hat + h * (force * inv_m + a_hat + l2 * error))
        nexts = (x0 + h * (v_hat + l1 * error), v, a_hat + h * (l3 * error))
        bounds = ((lo - span, hi + span), (-V_MAX, V_MAX), (-A_MAX, A_MAX))
        what = (f"pressure-aided observer, poles at -2*pi*{hz:g} Hz (l1 = {l1}, l2 = {l2}, l3 = {l3} "
                f"in 1/s, 1/s^2, 1/s^3), force A1*P1 - A2*P2 over the model's mass {spec.plant.m!r} kg")
        docs = ("position estimate", "velocity estimate", "unexplained acceleration estimate")
        diagnostic = ("innovation", error, "m", "the measured position less the position estimate")
    else:
        entries = ("x_prev", "z1", "z2")
        units = ("m", "m/s", "m/s")
        x_prev, z1, z2 = state = sp.symbols(entries, **real)
        (b0, b1, b2), (_, a1, a2) = butterworth2(hz, dt)
        previous = define("x_start", sp.Piecewise((x, first), (x_prev, True)))
        step = define("dx", x - previous)  # named: 1/Ts would otherwise be distributed over the difference
        diff = define("diff", step / number(dt))
        v = define("v_new", number(b0) * diff + z1)
        nexts = (x, number(b1) * diff - number(a1) * v + z2, number(b2) * diff - number(a2) * v)
        bounds = ((lo - span, hi + span), (-V_MAX, V_MAX), (-V_MAX, V_MAX))
        what = (f"backward difference of the measured position through a 2nd-order Butterworth low-pass "
                f"at {hz:g} Hz (bilinear, prewarped; b = {b0!r}, {b1!r}, {b2!r}; a = 1, {a1!r}, {a2!r})")
        docs = ("the previous sample's measured position", "the filter's first delay", "the filter's second delay")
        diagnostic = ("difference", diff, "m/s", "the unfiltered backward difference of the measured position")
    names = (*entries, "started")
    next_names = tuple(f"{n}_next" for n in names)
    est_hat = (*state, started)
    outputs = [OutputSpec("v", v, "m/s", "the velocity estimate for this sample (the controller's y[1])", COMMAND),
               OutputSpec(*diagnostic, DIAGNOSTIC)]
    outputs += [OutputSpec(n, e, u, f"{d} for the next sample", NEXT_STATE)
                for n, e, u, d in zip(next_names, (*nexts, sp.S.One), (*units, "1"), (*docs, "1 once started"))]
    return StepDescription(
        name=f"{spec.name}{SUFFIX}",
        title="velocity estimate of the controller's y[1] (the one its loop check, design and simulations assume)",
        source=spec.source,
        description=(("estimate", what), ("set by", key), ("controller.Ts", repr(dt)),
                     ("plant.stroke", repr(spec.plant.stroke))),
        inputs=(InputArray("meas", meas, ("m", "Pa", "Pa"),
                           "measurement: position x1, chamber pressures P1 (head), P2 (rod)"),
                InputArray("est_hat", est_hat, (*units, "1"),
                           f"estimator state for this sample: {', '.join(names)} (started 0 before the first sample)")),
        definitions=tuple(defs),
        finite_when_inputs_are=frozenset(),
        outputs=tuple(outputs),
        status=(StatusBit(1, "NONFINITE_INPUT", "an input was NaN or infinite; v = 0, state kept", NONFINITE_INPUT),
                StatusBit(2, "NUMERIC_FAULT", "the estimate was not finite; v = 0, state kept", NUMERIC_FAULT)),
        fallback=Fallback(outputs=(("v", 0.0), (diagnostic[0], 0.0))),
        constants=(Constant("Ts", dt, "s", "sample period"),),
        state=State(name="est_hat", entries=names, init=(0.0,) * len(names),
                    min=(*(b[0] for b in bounds), 0.0), max=(*(b[1] for b in bounds), 1.0), next_outputs=next_names),
    )
