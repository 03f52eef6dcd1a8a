"""The valve step (beyond the paper; docs/valve_step.md): ARC with the servovalve as a third
backstepping step, derived.

Steps 1 and 2 are ARC_SPEC §2's, from `arcgen.hydraulics.arc` unchanged (`front`); they give α3. The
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
4. α4 = u̇dc − k4·z4 − (w3/w4)·θ̂3·G·z3, the desired scaled spool velocity (cancels the cross term
   w3·θ̂3·G·z3·z4 of V4 = V3 + (w4/2)·z4²). First-order valve: uc = us + τv·α4.
   Second-order valve (step 4): z5 = vs − α4 with vs = ẋs/Sc4; α̇4c by the same reverse sweep over
   the quantities of step 3 (the reference to x1d⁽⁴⁾, rate x1d⁽⁵⁾) and the spool us (rate vs);
   uc = us + (2ζ/ωv)·vs + (1/ωv²)·[α̇4c − k5·z5 − (w4/w5)·z4] (cancels w4·z4·z5 of
   V5 = V4 + (w5/2)·z5²).
5. xv_raw = Sc4·uc, xv = clamp(xv_raw, ±xv_max).
6. (estimated spool) first order xv_hat_next = xv + (xs − xv)·exp(−Ts/τv); second order
   (xs, ẋs)_next = Φ·(xs, ẋs) + (1 − Φ11, −Φ21)·xv with Φ = exp(A·Ts) computed at derivation time,
   each entry clamped (±xv_max, ±2·ωv·xv_max): the lag's exact response to xv held over one sample.

θ̂ adapts by ARC_SPEC's (8) unchanged (step 3 adds nothing to τ); status bits, guards and fallback
are ARC_SPEC §3's, the command's saturation (bit 4) that of this xv_raw.

The law with a measured spool is a step of one state (θ̂) like the paper's, `step(ref, y,
theta_hat)` with ref = (x1d … x1d⁽⁴⁾) and y = (x1, x2, P1, P2, xv_meas); with an estimated spool
it carries two, `step(ref, y, theta_hat, xv_hat)` (`spool_state`); with a second-order valve
(estimated spool only) ref runs to x1d⁽⁵⁾ and xv_hat has two entries (xs_hat, dxs_hat). `arc_law`
builds it when the model file turns controller.valve_step on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from arcgen.hydraulics.interface import (REF_VALVE, REF_VALVE2, REF_VALVE2_NAMES, REF_VALVE_NAMES, THETA, THETA_NAMES, XV_HAT,
                              XV_HAT2, XV_HAT2_NAMES, XV_HAT2_NEXT, XV_HAT_ARRAY, XV_HAT_NAMES, XV_HAT_NEXT, Y, Y_NAMES,
                              Y_SPOOL, Y_SPOOL_NAMES)
from arcgen.codegen.ir import (COMMAND, DIAGNOSTIC, NEXT_STATE, Fallback, InputArray, OutputSpec, State, StatusBit,
                       StepDescription)
from arcgen.hydraulics.model import ModelSpec
from arcgen.hydraulics.arc import (DIAGNOSTIC_DOCS, NEXT_NAMES, OUTPUT_NAMES, ArcLaw, Front, adaptation_function,
                                 adapted, clamp, describe, flow_gains, front, pressure_range, saturated, status_bits,
                                 step_constants)
from arcgen.hydraulics.cylinder import number

VALVE_OUTPUT_NAMES = (*OUTPUT_NAMES, "z4", "xv_d", "alpha4")
VALVE2_OUTPUT_NAMES = (*VALVE_OUTPUT_NAMES, "z5")  # a second-order valve: step 4's error too
VALVE_DIAGNOSTIC_DOCS = {
    **DIAGNOSTIC_DOCS,
    "z4": ("1", "step-3 error z4 = us - ud (scaled spool position)"),
    "xv_d": ("V", "the paper's unsaturated command Sc4*ud, the valve step's virtual control"),
    "alpha4": ("1/s", "desired scaled spool velocity alpha4, step 3's virtual control"),
    "z5": ("1/s", "step-4 error z5 = vs - alpha4 (scaled spool velocity)"),
}
ESTIMATED, MEASURED = "estimated", "measured"


@dataclass(frozen=True)
class ValveStepLaw(ArcLaw):
    """The valve step's law: ArcLaw's fields (ref has x1d⁽⁴⁾; y has xv_meas for a measured spool),
    the spool estimate entering the step (`xv_hat`, empty for a measured spool) and the spool source."""

    xv_hat: tuple[sp.Symbol, ...]
    spool: str


def spool_state(spec: ModelSpec) -> State:
    """The estimated spool as the step's second state: xv_hat [V], 0 initially, in ±xv_max; with a
    second-order valve two entries, the position xs_hat [V] in ±xv_max and its rate dxs_hat [V/s] in
    ±2·ωv·xv_max, both 0 initially."""
    xv_max = spec.controller.xv_max
    v = spec.controller.valve_step
    if v.order == 2:
        rate_max = spool_rate_bound(spec)
        return State(name=XV_HAT_ARRAY, entries=XV_HAT2_NAMES, init=(0.0, 0.0), min=(-xv_max, -rate_max),
                     max=(xv_max, rate_max), next_outputs=XV_HAT2_NEXT)
    return State(name=XV_HAT_ARRAY, entries=XV_HAT_NAMES, init=(0.0,), min=(-xv_max,), max=(xv_max,),
                 next_outputs=XV_HAT_NEXT)


def spool_rate_bound(spec: ModelSpec) -> float:
    """The bound of the estimated spool rate, 2·ωv·xv_max [V/s] (second-order valve)."""
    return 2.0 * spec.controller.valve_step.omega_v * spec.controller.xv_max


def spool_transition(spec: ModelSpec) -> tuple[tuple[float, float], tuple[float, float]]:
    """Φ = exp(A·Ts), A = [[0, 1], [−ωv², −2ζ·ωv]]: the second-order valve's exact transition over one
    sample (the command held), computed numerically at derivation time."""
    from scipy.linalg import expm

    v = spec.controller.valve_step
    a = [[0.0, 1.0], [-v.omega_v**2, -2.0 * v.zeta * v.omega_v]]
    phi = expm([[x * spec.controller.Ts for x in row] for row in a])
    return (float(phi[0][0]), float(phi[0][1])), (float(phi[1][0]), float(phi[1][1]))


def projected_rate(rate: sp.Expr, value: sp.Expr, lo: sp.Expr, hi: sp.Expr) -> sp.Expr:
    """The rate of the discontinuous projection of (8): `rate`, but 0 where θ̂ is at or beyond a bound
    and the rate would take it further out."""
    stopped = sp.Or(sp.And(sp.GreaterThan(value, hi), sp.StrictGreaterThan(rate, 0)),
                    sp.And(sp.LessThan(value, lo), sp.StrictLessThan(rate, 0)))
    return sp.Piecewise((sp.S.Zero, stopped), (rate, True))


def valve_step_law(spec: ModelSpec, gains: dict[str, sp.Expr] | None = None) -> ValveStepLaw:
    """The law of docs/valve_step.md for `spec` (controller.valve_step on), with ARC_SPEC §3's guards,
    and its `StepDescription`. `gains` as in `arc_law`, and k4 (and with a second-order valve k5)
    too: the model file's value, or a design's symbol."""
    c, v = spec.controller, spec.controller.valve_step
    if v is None:
        raise ValueError(f"{spec.source}: controller.valve_step is off; the paper's law is arc_law's")
    second = v.order == 2
    if second and v.spool != ESTIMATED:
        raise ValueError(f"{spec.source}: a second-order valve's step 4 needs the spool's rate: spool estimated")
    gains = dict(gains or {})
    if not second and "k5" in gains:
        raise ValueError(f"{spec.source}: k5 is the gain of step 4, which a first-order valve has not")
    real = {"real": True}
    xv_max = number(c.xv_max)
    estimated = v.spool == ESTIMATED
    xv_hat = sp.symbols(XV_HAT2_NAMES if second else XV_HAT_NAMES, **real) if estimated else ()
    xs_c = sp.Symbol("xs", **real)
    guarded = {xs_c: clamp(xv_hat[0], -xv_max, xv_max)} if estimated else {}
    if second:  # the spool's rate, clamped to its bound
        dxs_c = sp.Symbol("dxs", **real)
        rate_max = number(spool_rate_bound(spec))
        guarded[dxs_c] = clamp(xv_hat[1], -rate_max, rate_max)
    # k4 (k5): the model file's, or a design's symbol (an independent variable of the derivation)
    k4 = gains.pop("k4", number(v.k4))
    k5 = gains.pop("k5", number(v.k5)) if second else None
    symbolic = tuple(k for k in (k4, k5) if isinstance(k, sp.Symbol))
    f = front(spec, gains or None, REF_VALVE2_NAMES if second else REF_VALVE_NAMES,
              Y_NAMES if estimated else Y_SPOOL_NAMES, guarded, (*xv_hat, *symbolic))
    cyl, g, ref, y, theta_hat, th, x1c, d = f.cyl, f.g, f.ref, f.y, f.theta_hat, f.th, f.x1c, f.derivation
    x1, x2, P1, P2 = y[:4]
    x3, x4, s1, s2, h1, h2 = f.x3, f.x4, f.s1, f.s2, f.s2.h1, f.s2.h2
    xs = xs_c if estimated else y[4]
    lo, hi = f.stroke
    w4 = number(v.w4)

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
    in_stroke = sp.Piecewise((sp.S.Zero, sp.Or(sp.StrictLessThan(x1, lo), sp.StrictGreaterThan(x1, hi))),
                             (sp.S.One, True))

    def calculable_rate(quantity: sp.Expr, name: str, rate_name: str, reference: tuple,
                        spool_rate: sp.Expr | None) -> tuple[sp.Expr, dict[str, sp.Expr]]:
        """Σ ∂q/∂v·v̇c over x1, x2, x3, x4, the reference entries `reference` (rate: the next entry),
        θ̂ (its projected rate) and, given its rate, the spool us: the partials from one reverse
        sweep (`Derivation.gradient`), each named d{name}_d…, and the rate, named `rate_name`."""
        spool = [xs] if spool_rate is not None else []
        partials = d.gradient(quantity, [x1, x1c, x2, P1, P2, *reference, *th, *spool], name)
        named = {
            "x1": d.define(f"d{name}_dx1", partials[x1] + partials[x1c] * in_stroke),
            "x2": d.define(f"d{name}_dx2", partials[x2]),
            "x3": d.define(f"d{name}_dx3", cyl.Sc3 * partials[P1]),  # x3 = P1/Sc3
            "x4": d.define(f"d{name}_dx4", cyl.Sc3 * partials[P2]),
            "t": d.define(f"d{name}_dt", sum(partials[reference[j]] * ref[j + 1] for j in range(len(reference)))),
            **{t: d.define(f"d{name}_d{t}", partials[s]) for t, s in zip(THETA_NAMES, th)},
        }
        rate = (named["x1"] * x2 + named["x2"] * x2dot_hat + named["x3"] * x3dot_hat + named["x4"] * x4dot_hat
                + named["t"] + sum(named[t] * r for t, r in zip(THETA_NAMES, theta_rate)))
        if spool_rate is not None:
            named["us"] = d.define(f"d{name}_dus", cyl.Sc4 * partials[xs])  # us = xs/Sc4
            rate += named["us"] * spool_rate
        return d.define(rate_name, rate), named

    udot_c, dud = calculable_rate(ud, "ud", "udot_c", ref[:4], None)
    # 4. The desired spool velocity α4; the control: first order uc = us + τv·α4, second order step 4.
    desired = udot_c - k4 * z4 - g.w3 / w4 * th[2] * G * s2.z3
    if second:
        alpha4 = d.define("alpha4", desired)  # step 4: the spool velocity's error, the rate of α4, uc through the lag's second order
        zeta, omega_v = number(v.zeta), number(v.omega_v)
        vs = d.define("vs", dxs_c / cyl.Sc4)
        z5 = d.define("z5", vs - alpha4)
        alpha4dot_c, dalpha4 = calculable_rate(alpha4, "alpha4", "alpha4dot_c", ref[:5], vs)
        uc = d.define("uc", us + 2 * zeta / omega_v * vs
                      + (alpha4dot_c - k5 * z5 - w4 / number(v.w5) * z4) / omega_v**2)
    else:  # uc written out as before α4 was named, and α4 = (uc − us)/τv from it: the command is
        # evaluated exactly as it always was (a named α4 inside uc would let the common-subexpression
        # pass regroup θ̂3·G·z3 and move xv by an ulp or so)
        uc = d.define("uc", us + number(v.tau_v) * desired)
        alpha4 = d.define("alpha4", (uc - us) / number(v.tau_v))
    xv_raw = d.define("xv_raw", cyl.Sc4 * uc)
    xv = clamp(xv_raw, -xv_max, xv_max)

    # Adaptation (8) as ARC's, held as ARC holds it (bit 32; saturation of this command if asked).
    pressure_out = pressure_range(y, number(spec.plant.Pr - c.pressure_margin), number(spec.plant.Ps + c.pressure_margin))
    hold = sp.Or(pressure_out, saturated(xv_raw, xv_max)) if c.freeze_adaptation_on_saturation else pressure_out
    theta_next = adapted(g, number(c.Ts), th, tau, hold)

    values = (xv, xv_raw, s1.e1, s1.z2, s2.z3, s1.alpha2, s2.alpha3, z4, xv_d, alpha4)
    outputs = dict(zip(VALVE_OUTPUT_NAMES, values))
    if second:
        outputs["z5"] = z5
    outputs.update(zip(NEXT_NAMES, theta_next))
    if estimated and not second:  # 6. the spool estimate: the lag's exact response to xv held over one sample
        outputs[XV_HAT_NEXT[0]] = xv + (xs - xv) * number(math.exp(-c.Ts / v.tau_v))
    elif estimated:  # (xs, ẋs)_next = Φ·(xs, ẋs) + (1 − Φ11, −Φ21)·xv, each entry clamped to its bounds
        (p11, p12), (p21, p22) = spool_transition(spec)
        position = number(p11) * xs + number(p12) * dxs_c + number(1.0 - p11) * xv
        rate = number(p21) * xs + number(p22) * dxs_c - number(p21) * xv
        outputs[XV_HAT2_NEXT[0]] = clamp(position, -xv_max, xv_max)
        outputs[XV_HAT2_NEXT[1]] = clamp(rate, -rate_max, rate_max)
    quantities = {
        **s2.quantities, "k2s1": s1.k2s1, "h1": h1, "h2": h2, "g3": g3, "g4": g4, "G": G, "ud": ud, "us": us,
        "g3s": g3s, "g4s": g4s, "x3dot_hat": x3dot_hat, "x4dot_hat": x4dot_hat,
        **{f"dud_d{k}": dud[k] for k in ("x1", "x2", "x3", "x4", "t")},
        **{f"dud_dtheta{i + 1}": dud[t] for i, t in enumerate(THETA_NAMES)},
        **{f"theta{i + 1}_rate": r for i, r in enumerate(theta_rate)},
        "udot_c": udot_c, "alpha4": alpha4, "uc": uc, "xs": xs,
        **{f"phi2_{i + 1}": p for i, p in enumerate(s1.phi2)},
        **{f"phi3_{i + 1}": p for i, p in enumerate(s2.phi3)},
        **{f"tau_{i + 1}": p for i, p in enumerate(tau)},
    }
    if second:
        quantities.update({"vs": vs, "z5": z5, "alpha4dot_c": alpha4dot_c, "dxs": dxs_c,
                           **{f"dalpha4_d{k}": dalpha4[k] for k in ("x1", "x2", "x3", "x4", "t", "us")},
                           **{f"dalpha4_dtheta{i + 1}": dalpha4[t] for i, t in enumerate(THETA_NAMES)}})
    status = status_bits(x1, theta_hat, xv_raw, g, f.stroke, xv_max, pressure_out)
    step = describe_valve_step(spec, f, xv_hat, outputs, status)
    return ValveStepLaw(ref=ref, y=y, theta_hat=theta_hat, derivation=d, guards=f.guards, outputs=outputs,
                        quantities=quantities, step=step, xv_hat=xv_hat, spool=v.spool)


def describe_valve_step(spec: ModelSpec, f: Front, xv_hat: tuple[sp.Symbol, ...], outputs: dict[str, sp.Expr],
                        status: tuple[StatusBit, ...]) -> StepDescription:
    """The valve step's law as a neutral step description: `step(ref, y, theta_hat)` with θ̂ as its
    state for a measured spool; with an estimated one, `step(ref, y, theta_hat, xv_hat)` with the two
    states θ̂ and xv_hat (`spool_state`: one entry, or two with a second-order valve)."""
    c = spec.controller
    estimated = bool(xv_hat)
    second = c.valve_step.order == 2
    names = VALVE2_OUTPUT_NAMES if second else VALVE_OUTPUT_NAMES
    states = [State(name="theta_hat", entries=THETA_NAMES, init=tuple(t.init for t in c.theta),
                    min=tuple(t.min for t in c.theta), max=tuple(t.max for t in c.theta), next_outputs=NEXT_NAMES)]
    if estimated:
        states.append(spool_state(spec))
    out = [OutputSpec("xv", outputs["xv"], "V", f"the valve command for this sample, saturated to +-{c.xv_max} V",
                      COMMAND)]
    out += [OutputSpec(n, outputs[n], *VALVE_DIAGNOSTIC_DOCS[n], DIAGNOSTIC) for n in names[1:]]
    out += [OutputSpec(n, outputs[n], u, f"estimate of {t} for the next sample", NEXT_STATE)
            for n, (t, u) in zip(NEXT_NAMES, THETA)]
    y_table = Y if estimated else Y_SPOOL
    ref_table = REF_VALVE2 if second else REF_VALVE
    inputs = [
        InputArray("ref", f.ref, tuple(u for _, u in ref_table),
                   f"reference x1d and its first {'five' if second else 'four'} time derivatives"),
        InputArray("y", f.y, tuple(u for _, u in y_table),
                   "measurement: position, velocity, chamber pressures P1 (head), P2 (rod)"
                   + ("" if estimated else ", spool position xv_meas")),
        InputArray("theta_hat", f.theta_hat, tuple(u for _, u in THETA),
                   "parameter estimate theta_hat of (6) for this sample"),
    ]
    if estimated and not second:
        inputs.append(InputArray(XV_HAT_ARRAY, xv_hat, tuple(u for _, u in XV_HAT),
                                 "spool position estimate xv_hat for this sample"))
        out.append(OutputSpec(XV_HAT_NEXT[0], outputs[XV_HAT_NEXT[0]], "V",
                              "estimate of the spool position for the next sample", NEXT_STATE))
    elif estimated:
        inputs.append(InputArray(XV_HAT_ARRAY, xv_hat, tuple(u for _, u in XV_HAT2),
                                 "spool estimate for this sample: position xs_hat and its rate dxs_hat"))
        out += [OutputSpec(XV_HAT2_NEXT[0], outputs[XV_HAT2_NEXT[0]], "V",
                           "estimate of the spool position for the next sample", NEXT_STATE),
                OutputSpec(XV_HAT2_NEXT[1], outputs[XV_HAT2_NEXT[1]], "V/s",
                           "estimate of the spool's rate for the next sample", NEXT_STATE)]
    return StepDescription(
        name=spec.name,
        title="adaptive robust controller step with the valve step (Yao, Bu, Reedy, Chiu; docs/valve_step.md) "
              "for a single-rod cylinder",
        source=spec.source,
        description=describe(spec),
        inputs=tuple(inputs),
        definitions=(*f.guards.items(), *f.derivation.definitions.items()),
        finite_when_inputs_are=frozenset(f.guards),
        outputs=tuple(out),
        status=status,
        fallback=Fallback(outputs=tuple((n, 0.0) for n in names), maps=spool_fallback(spec) if estimated else ()),
        constants=step_constants(spec),
        states=tuple(states),
    )


def spool_fallback(spec: ModelSpec) -> tuple[tuple[str, tuple[tuple[float, ...], ...]], ...]:
    """The spool estimate after a fault (docs/valve_step.md, Safety): the lag's exact response over
    one sample to the xv = 0 the step then sends, from the estimate clamped to its bounds: first
    order ·exp(−Ts/τv), second order Φ·(xs, ẋs)."""
    v = spec.controller.valve_step
    if v.order == 2:
        return ((XV_HAT_ARRAY, spool_transition(spec)),)
    return ((XV_HAT_ARRAY, ((math.exp(-spec.controller.Ts / v.tau_v),),)),)
