"""The valve step (beyond the paper; docs/valve_step.md): ARC with the servovalve as a third
backstepping step, derived.

Steps 1 and 2 are ARC_SPEC §2's, from `arcgen.symbolic.arc` unchanged (`front`); they give α3. The
paper's command becomes a virtual control and the spool position a state:

1. ud = α3/G(α3), G(a) = h1·g3 + Ac·h2·g4 on the branch of (5) picked by a ≥ 0, each ΔP̄ floored
   at dp_min/Sc3 (ARC_SPEC's inverse of (19)); xv_d = Sc4·ud.
2. z4 = us − ud, us = xs/Sc4 with xs the spool (xv_hat clamped to ±xv_max, or xv_meas).
3. u̇dc = Σ ∂ud/∂v · v̇c over x1 (ẋ1 = x2), x2 (ẋ̂2 of (9)), x3, x4 (model (6) with θ̂ for θ and the
   spool for the input, g3s, g4s on the branch of us ≥ 0), the reference x1d⁽ʲ⁾ (rate x1d⁽ʲ⁺¹⁾,
   j = 0..3) and θ̂ (the projected rate of (8), γl·τl, 0 where the projection stops it). Every
   partial comes from one reverse sweep of the chain rule over the law's named quantities
   (`Derivation.gradient`), inside the piece the current values select: the sign branch of (19),
   the dp_min floor and the stroke clamp of h1, h2 (a floored or clamped quantity has derivative 0).
4. uc = us + τv·[u̇dc − k4·z4 − (w3/w4)·θ̂3·G·z3] (cancels the cross term w3·θ̂3·G·z3·z4 of
   V4 = V3 + (w4/2)·z4²).
5. xv_raw = Sc4·uc, xv = clamp(xv_raw, ±xv_max).
6. (estimated spool) xv_hat_next = xv + (xs − xv)·exp(−Ts/τv): the lag's exact response to xv held
   over one sample.

θ̂ adapts by ARC_SPEC's (8) unchanged (step 3 adds nothing to τ); status bits, guards and fallback
are ARC_SPEC §3's, the command's saturation (bit 4) that of this xv_raw.

The law with a measured spool is a step of one state (θ̂) like the paper's, `step(ref, y,
theta_hat)` with ref = (x1d … x1d⁽⁴⁾) and y = (x1, x2, P1, P2, xv_meas); with an estimated spool
it carries two, `step(ref, y, theta_hat, xv_hat)` (`spool_state`). `arc_law` builds it when the
model file turns controller.valve_step on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from arcgen.interface import (REF_VALVE, REF_VALVE_NAMES, THETA, THETA_NAMES, XV_HAT, XV_HAT_ARRAY, XV_HAT_NAMES,
                              XV_HAT_NEXT, Y, Y_NAMES, Y_SPOOL, Y_SPOOL_NAMES)
from arcgen.ir import (COMMAND, DIAGNOSTIC, NEXT_STATE, Fallback, InputArray, OutputSpec, State, StatusBit,
                       StepDescription)
from arcgen.model import ModelSpec
from arcgen.symbolic.arc import (DIAGNOSTIC_DOCS, NEXT_NAMES, OUTPUT_NAMES, ArcLaw, Front, adaptation_function,
                                 adapted, clamp, describe, flow_gains, front, pressure_range, saturated, status_bits,
                                 step_constants)
from arcgen.symbolic.cylinder import number

VALVE_OUTPUT_NAMES = (*OUTPUT_NAMES, "z4", "xv_d")
VALVE_DIAGNOSTIC_DOCS = {
    **DIAGNOSTIC_DOCS,
    "z4": ("1", "step-3 error z4 = us - ud (scaled spool position)"),
    "xv_d": ("V", "the paper's unsaturated command Sc4*ud, the valve step's virtual control"),
}
ESTIMATED, MEASURED = "estimated", "measured"


@dataclass(frozen=True)
class ValveStepLaw(ArcLaw):
    """The valve step's law: ArcLaw's fields (ref has x1d⁽⁴⁾; y has xv_meas for a measured spool),
    the spool estimate entering the step (`xv_hat`, empty for a measured spool) and the spool source."""

    xv_hat: tuple[sp.Symbol, ...]
    spool: str


def spool_state(spec: ModelSpec) -> State:
    """The estimated spool as the step's second state: xv_hat [V], 0 initially, in ±xv_max."""
    xv_max = spec.controller.xv_max
    return State(name=XV_HAT_ARRAY, entries=XV_HAT_NAMES, init=(0.0,), min=(-xv_max,), max=(xv_max,),
                 next_outputs=XV_HAT_NEXT)


def projected_rate(rate: sp.Expr, value: sp.Expr, lo: sp.Expr, hi: sp.Expr) -> sp.Expr:
    """The rate of the discontinuous projection of (8): `rate`, but 0 where θ̂ is at or beyond a bound
    and the rate would take it further out."""
    stopped = sp.Or(sp.And(sp.GreaterThan(value, hi), sp.StrictGreaterThan(rate, 0)),
                    sp.And(sp.LessThan(value, lo), sp.StrictLessThan(rate, 0)))
    return sp.Piecewise((sp.S.Zero, stopped), (rate, True))


def valve_step_law(spec: ModelSpec, gains: dict[str, sp.Expr] | None = None) -> ValveStepLaw:
    """The law of docs/valve_step.md for `spec` (controller.valve_step on), with ARC_SPEC §3's guards,
    and its `StepDescription`. `gains` as in `arc_law`."""
    c, v = spec.controller, spec.controller.valve_step
    if v is None:
        raise ValueError(f"{spec.source}: controller.valve_step is off; the paper's law is arc_law's")
    real = {"real": True}
    xv_max = number(c.xv_max)
    estimated = v.spool == ESTIMATED
    xv_hat = sp.symbols(XV_HAT_NAMES, **real) if estimated else ()
    xs_c = sp.Symbol("xs", **real)
    guarded = {xs_c: clamp(xv_hat[0], -xv_max, xv_max)} if estimated else {}
    # k4: the model file's, or a design's symbol (an independent variable of the derivation)
    k4 = (gains or {}).get("k4", number(v.k4))
    symbolic = (k4,) if isinstance(k4, sp.Symbol) else ()
    f = front(spec, {k: g for k, g in (gains or {}).items() if k != "k4"} or None, REF_VALVE_NAMES,
              Y_NAMES if estimated else Y_SPOOL_NAMES, guarded, (*xv_hat, *symbolic))
    cyl, g, ref, y, theta_hat, th, x1c, d = f.cyl, f.g, f.ref, f.y, f.theta_hat, f.th, f.x1c, f.derivation
    x1, x2, P1, P2 = y[:4]
    x3, x4, s1, s2, h1, h2 = f.x3, f.x4, f.s1, f.s2, f.s2.h1, f.s2.h2
    xs = xs_c if estimated else y[4]
    lo, hi = f.stroke
    w4, tau_v = number(v.w4), number(v.tau_v)

    # 1. The paper's command as the virtual control.
    g3, g4 = flow_gains(d, cyl, spec, x3, x4, sp.GreaterThan(s2.alpha3, 0))
    G = d.define("G", h1 * g3 + cyl.Ac * h2 * g4)
    ud = d.define("ud", s2.alpha3 / G)
    xv_d = d.define("xv_d", cyl.Sc4 * ud)
    # 2. The error.
    us = d.define("us", xs / cyl.Sc4)
    z4 = d.define("z4", us - ud)
    # 3. Its calculable rate: the rates of what ud depends on, then the chain rule.
    tau = adaptation_function(d, g, th, s1, s2)
    theta_rate = [d.define(f"theta{i + 1}_rate", projected_rate(g.gamma[i] * tau[i], th[i], g.lo[i], g.hi[i]))
                  if g.gamma[i] != 0 else sp.S.Zero for i in range(len(th))]
    g3s, g4s = flow_gains(d, cyl, spec, x3, x4, sp.GreaterThan(us, 0), ("g3s", "g4s"))
    x2dot_hat = s2.quantities["x2dot_hat"]
    x3dot_hat = d.define("x3dot_hat", h1 * (th[2] * (-cyl.Abar1 * x2 + g3s * us) - th[3] * (x3 - x4)
                                            - th[4] * (x3 - cyl.Prbar)))
    x4dot_hat = d.define("x4dot_hat", h2 * (th[2] * (cyl.Abar2 * x2 - g4s * us) + th[3] * (x3 - x4)
                                            - th[5] * (x4 - cyl.Prbar)))
    reference = ref[:4]
    partials = d.gradient(ud, [x1, x1c, x2, P1, P2, *reference, *th], "ud")
    in_stroke = sp.Piecewise((sp.S.Zero, sp.Or(sp.StrictLessThan(x1, lo), sp.StrictGreaterThan(x1, hi))),
                             (sp.S.One, True))
    dud_dx1 = d.define("dud_dx1", partials[x1] + partials[x1c] * in_stroke)
    dud_dx2 = d.define("dud_dx2", partials[x2])
    dud_dx3 = d.define("dud_dx3", cyl.Sc3 * partials[P1])  # x3 = P1/Sc3
    dud_dx4 = d.define("dud_dx4", cyl.Sc3 * partials[P2])
    dud_dt = d.define("dud_dt", sum(partials[reference[j]] * ref[j + 1] for j in range(len(reference))))
    dud_dtheta = [d.define(f"dud_d{t}", partials[s]) for t, s in zip(THETA_NAMES, th)]
    udot_c = d.define("udot_c", dud_dx1 * x2 + dud_dx2 * x2dot_hat + dud_dx3 * x3dot_hat + dud_dx4 * x4dot_hat
                      + dud_dt + sum(p * r for p, r in zip(dud_dtheta, theta_rate)))
    # 4. The control; 5. the command.
    uc = d.define("uc", us + tau_v * (udot_c - k4 * z4 - g.w3 / w4 * th[2] * G * s2.z3))
    xv_raw = d.define("xv_raw", cyl.Sc4 * uc)
    xv = clamp(xv_raw, -xv_max, xv_max)

    # Adaptation (8) as ARC's, held as ARC holds it (bit 32; saturation of this command if asked).
    pressure_out = pressure_range(y, number(spec.plant.Pr - c.pressure_margin), number(spec.plant.Ps + c.pressure_margin))
    hold = sp.Or(pressure_out, saturated(xv_raw, xv_max)) if c.freeze_adaptation_on_saturation else pressure_out
    theta_next = adapted(g, number(c.Ts), th, tau, hold)

    values = (xv, xv_raw, s1.e1, s1.z2, s2.z3, s1.alpha2, s2.alpha3, z4, xv_d)
    outputs = dict(zip(VALVE_OUTPUT_NAMES, values))
    outputs.update(zip(NEXT_NAMES, theta_next))
    if estimated:  # 6. the spool estimate: the lag's exact response to xv held over one sample
        outputs[XV_HAT_NEXT[0]] = xv + (xs - xv) * number(math.exp(-c.Ts / v.tau_v))
    quantities = {
        **s2.quantities, "k2s1": s1.k2s1, "h1": h1, "h2": h2, "g3": g3, "g4": g4, "G": G, "ud": ud, "us": us,
        "g3s": g3s, "g4s": g4s, "x3dot_hat": x3dot_hat, "x4dot_hat": x4dot_hat, "dud_dx1": dud_dx1,
        "dud_dx2": dud_dx2, "dud_dx3": dud_dx3, "dud_dx4": dud_dx4, "dud_dt": dud_dt,
        **{f"dud_dtheta{i + 1}": p for i, p in enumerate(dud_dtheta)},
        **{f"theta{i + 1}_rate": r for i, r in enumerate(theta_rate)},
        "udot_c": udot_c, "uc": uc, "xs": xs,
        **{f"phi2_{i + 1}": p for i, p in enumerate(s1.phi2)},
        **{f"phi3_{i + 1}": p for i, p in enumerate(s2.phi3)},
        **{f"tau_{i + 1}": p for i, p in enumerate(tau)},
    }
    status = status_bits(x1, theta_hat, xv_raw, g, f.stroke, xv_max, pressure_out)
    step = describe_valve_step(spec, f, xv_hat, outputs, status)
    return ValveStepLaw(ref=ref, y=y, theta_hat=theta_hat, derivation=d, guards=f.guards, outputs=outputs,
                        quantities=quantities, step=step, xv_hat=xv_hat, spool=v.spool)


def describe_valve_step(spec: ModelSpec, f: Front, xv_hat: tuple[sp.Symbol, ...], outputs: dict[str, sp.Expr],
                        status: tuple[StatusBit, ...]) -> StepDescription:
    """The valve step's law as a neutral step description: `step(ref, y, theta_hat)` with θ̂ as its
    state for a measured spool; with an estimated one, `step(ref, y, theta_hat, xv_hat)` with the two
    states θ̂ and xv_hat (`spool_state`)."""
    c = spec.controller
    estimated = bool(xv_hat)
    states = [State(name="theta_hat", entries=THETA_NAMES, init=tuple(t.init for t in c.theta),
                    min=tuple(t.min for t in c.theta), max=tuple(t.max for t in c.theta), next_outputs=NEXT_NAMES)]
    if estimated:
        states.append(spool_state(spec))
    out = [OutputSpec("xv", outputs["xv"], "V", f"the valve command for this sample, saturated to +-{c.xv_max} V",
                      COMMAND)]
    out += [OutputSpec(n, outputs[n], *VALVE_DIAGNOSTIC_DOCS[n], DIAGNOSTIC) for n in VALVE_OUTPUT_NAMES[1:]]
    out += [OutputSpec(n, outputs[n], u, f"estimate of {t} for the next sample", NEXT_STATE)
            for n, (t, u) in zip(NEXT_NAMES, THETA)]
    y_table = Y if estimated else Y_SPOOL
    inputs = [
        InputArray("ref", f.ref, tuple(u for _, u in REF_VALVE), "reference x1d and its first four time derivatives"),
        InputArray("y", f.y, tuple(u for _, u in y_table),
                   "measurement: position, velocity, chamber pressures P1 (head), P2 (rod)"
                   + ("" if estimated else ", spool position xv_meas")),
        InputArray("theta_hat", f.theta_hat, tuple(u for _, u in THETA),
                   "parameter estimate theta_hat of (6) for this sample"),
    ]
    if estimated:
        inputs.append(InputArray(XV_HAT_ARRAY, xv_hat, tuple(u for _, u in XV_HAT),
                                 "spool position estimate xv_hat for this sample"))
        out.append(OutputSpec(XV_HAT_NEXT[0], outputs[XV_HAT_NEXT[0]], "V",
                              "estimate of the spool position for the next sample", NEXT_STATE))
    rows = describe(spec)
    if c.valve_step.note:
        rows = (*rows, ("note", c.valve_step.note))
    return StepDescription(
        name=spec.name,
        title="adaptive robust controller step with the valve step (Yao, Bu, Reedy, Chiu; docs/valve_step.md) "
              "for a single-rod cylinder",
        source=spec.source,
        description=rows,
        inputs=tuple(inputs),
        definitions=(*f.guards.items(), *f.derivation.definitions.items()),
        finite_when_inputs_are=frozenset(f.guards),
        outputs=tuple(out),
        status=status,
        fallback=Fallback(outputs=tuple((n, 0.0) for n in VALVE_OUTPUT_NAMES)),
        constants=step_constants(spec),
        states=tuple(states),
    )
