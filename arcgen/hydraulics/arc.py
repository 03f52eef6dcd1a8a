"""The adaptive robust controller of Yao, Bu, Reedy and Chiu as a symbolic law (ARC_SPEC §2-§3).

`arc_law(spec)` builds one controller evaluation: inputs, guarded inputs, step 1 (10)-(12),
step 2 (14)-(18), the inverse flow map (19) and the projected adaptation (8), each a function of
its own. Every derivative (∂α2/∂x1, ∂α2/∂x2, ∂α2/∂t, ∂α2/∂θ̂, α̇2c, and through them φ3 and the
Theorem-1 gains) comes from differentiating what the previous step built. The law hands over a
neutral `StepDescription` (`ArcLaw.step`): the step's interface, its named quantities, outputs
by role, status bits and fault fallback; `arcgen.codegen.ir.lower` takes it from there.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass

import sympy as sp

from arcgen.hydraulics.interface import REF, REF_NAMES, THETA, THETA_NAMES, Y, Y_NAMES
from arcgen.codegen.ir import (COMMAND, DIAGNOSTIC, INPUT_CONDITION, NEXT_STATE, NONFINITE_INPUT, NUMERIC_FAULT,
                       RESULT_CONDITION, Constant, Fallback, InputArray, OutputSpec, State, StatusBit,
                       StepDescription)
from arcgen.hydraulics.model import ModelSpec
from arcgen.hydraulics.cylinder import ScaledCylinder, number
from arcgen.hydraulics.derivation import Derivation

# The step's input arrays (names, units, order, hence its sizes) are arcgen.hydraulics.interface's.
OUTPUT_NAMES = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")
NEXT_NAMES = tuple(f"{n}_next" for n in THETA_NAMES)

DIAGNOSTIC_DOCS = {
    "xv_raw": ("V", "valve command before saturation"),
    "e1": ("m", "tracking error x1 - x1d"),
    "z2": ("m/s", "step-1 error z2 = x2 - x2eq"),
    "z3": ("1", "step-2 error z3 = x3 - Ac*x4 - alpha2 (scaled pressure)"),
    "alpha2": ("1", "virtual control alpha2 for the scaled load pressure"),
    "alpha3": ("1", "virtual control alpha3 for the load flow"),
}


@dataclass(frozen=True)
class ArcLaw:
    """One controller evaluation, symbolic, and its neutral description for `lower()`."""

    ref: tuple[sp.Symbol, ...]
    y: tuple[sp.Symbol, ...]
    theta_hat: tuple[sp.Symbol, ...]
    derivation: Derivation
    guards: dict[sp.Symbol, sp.Expr]  # clamped inputs, independent variables of the derivation
    outputs: dict[str, sp.Expr]  # OUTPUT_NAMES, then NEXT_NAMES
    quantities: dict[str, sp.Expr]  # internal quantities, for checks and documentation
    step: StepDescription

    def expand(self, expr: sp.Expr) -> sp.Expr:
        """`expr` in the inputs alone: named quantities and guards substituted."""
        return self.derivation.expand(expr).xreplace(self.guards)


@dataclass(frozen=True)
class Settings:
    """The controller section of a model file as sympy numbers (ARC_SPEC §2, §4)."""

    kp: sp.Expr
    k2: sp.Expr
    k3: sp.Expr
    w2: sp.Expr
    w3: sp.Expr
    lo: tuple[sp.Expr, ...]  # θmin of (7)
    hi: tuple[sp.Expr, ...]  # θmax of (7)
    gamma: tuple[sp.Expr, ...]  # Γ, diagonal
    theorem: bool  # Theorem 1's gains instead of the constant ones
    theta_range_norm: sp.Expr  # ‖θM‖
    delta_d: sp.Expr
    c_theta3: tuple[sp.Expr, ...]
    c_phi2: tuple[sp.Expr, ...]
    c_phi3: tuple[sp.Expr, ...]
    eps2: sp.Expr | None
    eps3: sp.Expr | None

    @classmethod
    def from_spec(cls, spec: ModelSpec) -> Settings:
        c = spec.controller
        return cls(
            kp=number(c.kp), k2=number(c.k2), k3=number(c.k3), w2=number(c.w2), w3=number(c.w3),
            lo=tuple(number(t.min) for t in c.theta), hi=tuple(number(t.max) for t in c.theta),
            gamma=tuple(number(t.gamma) for t in c.theta), theorem=c.gain_form == "theorem",
            theta_range_norm=number(math.sqrt(sum((t.max - t.min) ** 2 for t in c.theta))),
            delta_d=number(c.delta_d), c_theta3=tuple(number(v) for v in c.c_theta3),
            c_phi2=tuple(number(math.sqrt(c.w2 * c.w3 / (2 * v))) for v in c.c_theta3),
            c_phi3=tuple(number(math.sqrt(c.w3 * c.w3 / (2 * v))) for v in c.c_theta3),
            eps2=None if c.eps2 is None else number(c.eps2), eps3=None if c.eps3 is None else number(c.eps3),
        )


@dataclass(frozen=True)
class Step1:
    """Step 1's errors, virtual control α2 and regressor φ2."""

    e1: sp.Expr
    z2: sp.Expr
    alpha2: sp.Expr
    phi2: tuple[sp.Expr, ...]
    k2s1: sp.Expr


@dataclass(frozen=True)
class Step2:
    """Step 2's error z3, virtual control α3, regressor φ3 and the quantities they came from."""

    z3: sp.Expr
    alpha3: sp.Expr
    phi3: tuple[sp.Expr, ...]
    h1: sp.Expr
    h2: sp.Expr
    quantities: dict[str, sp.Expr]


def clamp(value: sp.Expr, lo: sp.Expr, hi: sp.Expr) -> sp.Expr:
    return sp.Min(sp.Max(value, lo), hi)


def step1(d: Derivation, cyl: ScaledCylinder, g: Settings, ref, y, th) -> Step1:
    """(10)-(12): z2 = x2 − x2eq with x2eq = ẋ1d − kp·e1, α2 = α2a + α2s1 + α2s2."""
    x1d, dx1d, ddx1d = ref[:3]
    x1, x2 = y[:2]
    e1 = d.define("e1", x1 - x1d)
    z2 = d.define("z2", x2 - dx1d + g.kp * e1)
    x2eq_dot = d.define("x2eq_dot", ddx1d - g.kp * (x2 - dx1d))
    q = d.define("q", (x2eq_dot - th[1]) / th[0])
    friction = d.define("Ffc", cyl.friction(x2))
    alpha2a = d.define("alpha2a", cyl.bbar * x2 + friction + q)
    phi2 = (q, sp.S.One, sp.S.Zero, sp.S.Zero, sp.S.Zero, sp.S.Zero)
    k2s1 = g.k2
    if g.theorem:
        k2s1 = d.define("k2s1", g.k2 + sum((g.c_phi2[i] * g.gamma[i] * phi2[i]) ** 2 for i in range(len(th))))
    alpha2s2 = sp.S.Zero
    if g.eps2 is not None:
        bound2 = d.define("hbar2", g.theta_range_norm * sp.sqrt(sum(p**2 for p in phi2)) + g.delta_d)
        alpha2s2 = -bound2**2 * z2 / (4 * g.eps2 * g.lo[0])
    alpha2 = d.define("alpha2", alpha2a - k2s1 * z2 / g.lo[0] + alpha2s2)
    return Step1(e1=e1, z2=z2, alpha2=alpha2, phi2=phi2, k2s1=k2s1)


def step2(d: Derivation, cyl: ScaledCylinder, g: Settings, ref, y, th, x1c, x3, x4, s1: Step1) -> Step2:
    """(14)-(18): α̇2c by the chain rule with θ̂ held constant, z3 = x3 − Ac·x4 − α2,
    α3 = α3a + α3s1 + α3s2."""
    x1, x2 = y[:2]
    load = d.define("net_force", cyl.net_force(x2, x3, x4))
    x2dot_hat = d.define("x2dot_hat", th[0] * load + th[1])
    partials = d.gradient(s1.alpha2, [x1, x2, *ref[:3], *th], "alpha2")
    dalpha2_dx1 = d.define("dalpha2_dx1", partials[x1])
    dalpha2_dx2 = d.define("dalpha2_dx2", partials[x2])
    dalpha2_dt = d.define("dalpha2_dt", sum(partials[ref[j]] * ref[j + 1] for j in range(3)))
    dalpha2_dtheta = [partials[t] for t in th]
    alpha2dot_c = d.define("alpha2dot_c", dalpha2_dx1 * x2 + dalpha2_dx2 * x2dot_hat + dalpha2_dt)

    z3 = d.define("z3", x3 - cyl.Ac * x4 - s1.alpha2)
    h1 = d.define("h1", cyl.h1(x1c))
    h2 = d.define("h2", cyl.h2(x1c))
    flow_x2 = d.define("flow_x2", (cyl.Abar1 * h1 + cyl.Abar2 * cyl.Ac * h2) * x2)
    leak_tm = d.define("leak_tm", (h1 + cyl.Ac * h2) * (x3 - x4))
    leak_1 = d.define("leak_1", h1 * (x3 - cyl.Prbar))
    leak_2 = d.define("leak_2", cyl.Ac * h2 * (x4 - cyl.Prbar))
    w_ratio = g.w2 / g.w3
    alpha3a = d.define("alpha3a", -(w_ratio * s1.z2 * th[0] - th[2] * flow_x2 - th[3] * leak_tm
                                    - th[4] * leak_1 + th[5] * leak_2 - alpha2dot_c) / th[2])
    phi3 = (w_ratio * s1.z2 - dalpha2_dx2 * load, -dalpha2_dx2, -flow_x2 + alpha3a, -leak_tm, -leak_1, leak_2)
    phi3 = tuple(d.define(f"phi3_{i + 1}", p) for i, p in enumerate(phi3))
    k3s1 = g.k3
    if g.theorem:
        k3s1 = d.define("k3s1", g.k3 + sum((dalpha2_dtheta[i] * g.c_theta3[i]) ** 2 for i in range(len(th)))
                        + sum((g.c_phi3[i] * g.gamma[i] * phi3[i]) ** 2 for i in range(len(th))))
    alpha3s2 = sp.S.Zero
    if g.eps3 is not None:
        bound3 = d.define("hbar3", g.theta_range_norm * sp.sqrt(sum(p**2 for p in phi3))
                          + sp.Abs(dalpha2_dx2) * g.delta_d)
        alpha3s2 = -bound3**2 * z3 / (4 * g.eps3 * g.lo[2])
    alpha3 = d.define("alpha3", alpha3a - k3s1 * z3 / g.lo[2] + alpha3s2)
    quantities = {
        "dalpha2_dx1": dalpha2_dx1, "dalpha2_dx2": dalpha2_dx2, "dalpha2_dt": dalpha2_dt,
        **{f"dalpha2_d{t}": p for t, p in zip(THETA_NAMES, dalpha2_dtheta)},
        "alpha2dot_c": alpha2dot_c, "x2dot_hat": x2dot_hat, "alpha3a": alpha3a, "k3s1": k3s1,
    }
    return Step2(z3=z3, alpha3=alpha3, phi3=phi3, h1=h1, h2=h2, quantities=quantities)


def flow_gains(d: Derivation, cyl: ScaledCylinder, spec: ModelSpec, x3, x4, opening: sp.Basic,
               names: tuple[str, str] = ("g3", "g4")) -> tuple[sp.Expr, sp.Expr]:
    """g3 = √ΔP̄1, g4 = kqc·√ΔP̄2 of (5) on the branch `opening` (a condition: u ≥ 0), each ΔP̄
    floored at dp_min/Sc3 (the one numerical guard in the law itself), named `names`."""
    dp1, dp2 = cyl.flow_pressure_drops(x3, x4, opening)
    dp_floor = number(spec.controller.dp_min / spec.scaling.Sc3)
    g3 = d.define(names[0], sp.sqrt(sp.Max(dp1, dp_floor)))
    g4 = d.define(names[1], cyl.kqc * sp.sqrt(sp.Max(dp2, dp_floor)))
    return g3, g4


def flow_inverse(d: Derivation, cyl: ScaledCylinder, spec: ModelSpec, x3, x4, s2: Step2) -> dict[str, sp.Expr]:
    """The inverse of (19): u = α3/(h1·g3 + Ac·h2·g4), branch by sign(α3), ΔP̄ floored at
    dp_min/Sc3; xv = Sc4·u, saturated to ±xv_max."""
    g3, g4 = flow_gains(d, cyl, spec, x3, x4, sp.GreaterThan(s2.alpha3, 0))
    u = d.define("u", s2.alpha3 / (s2.h1 * g3 + cyl.Ac * s2.h2 * g4))
    xv_raw = d.define("xv_raw", cyl.Sc4 * u)
    xv_max = number(spec.controller.xv_max)
    return {"g3": g3, "g4": g4, "u": u, "xv_raw": xv_raw, "xv": clamp(xv_raw, -xv_max, xv_max)}


def adaptation(d: Derivation, g: Settings, ts: sp.Expr, th, s1: Step1, s2: Step2,
               hold: sp.Basic = sp.false) -> tuple[list, list]:
    """(8): τ = τ3 = w2·φ2·z2 + w3·φ3·z3, θ̂next = Proj(θ̂ + Ts·Γ·τ) by explicit Euler.

    Where `hold` is true (beyond the paper: a measured pressure outside its plausible range,
    `pressure_range`, or, when the model file asks for it, a saturated command, `saturated`),
    θ̂next = θ̂ (projected) for that step. Returns (τ, θ̂next)."""
    tau = adaptation_function(d, g, th, s1, s2)
    return tau, adapted(g, ts, th, tau, hold)


def adaptation_function(d: Derivation, g: Settings, th, s1: Step1, s2: Step2) -> list[sp.Expr]:
    """τ = τ3 = w2·φ2·z2 + w3·φ3·z3 of (8), each entry named."""
    return [d.define(f"tau_{i + 1}", g.w2 * s1.phi2[i] * s1.z2 + g.w3 * s2.phi3[i] * s2.z3) for i in range(len(th))]


def adapted(g: Settings, ts: sp.Expr, th, tau, hold: sp.Basic = sp.false) -> list[sp.Expr]:
    """θ̂next = Proj(θ̂ + Ts·Γ·τ) of (8) by explicit Euler, θ̂ where γ = 0 (see `adaptation`)."""
    return [projected_update(th[i] + ts * g.gamma[i] * tau[i], g.lo[i], g.hi[i], hold, th[i])
            if g.gamma[i] != 0 else th[i] for i in range(len(th))]


DBL_MAX = sp.Float(sys.float_info.max, 17)


def projected_update(update: sp.Expr, lo: sp.Expr, hi: sp.Expr, hold: sp.Basic = sp.false,
                     held: sp.Expr | None = None) -> sp.Expr:
    """Proj(θ̂ + Ts·Γ·τ) of (8), but the update itself where it is not finite: a clamp would turn an
    infinite τ into a bound and hide it, while a non-finite next estimate is a numeric fault (θ̂
    kept, ARC_SPEC §3). |u| <= DBL_MAX is false exactly for ±Inf and NaN. Where `hold` is true the
    finite update is not taken: the next estimate is `held` (the projected θ̂); a non-finite update
    stays a numeric fault even then, since it says the law's arithmetic overflowed at this point."""
    projected = clamp(update, lo, hi)
    if hold is not sp.false:
        projected = sp.Piecewise((held, hold), (projected, True))
    return sp.Piecewise((projected, sp.Abs(update) <= DBL_MAX), (update, True))


def pressure_range(y, lo: sp.Expr, hi: sp.Expr) -> sp.Basic:
    """A measured chamber pressure P1 or P2 outside [lo, hi] = [Pr − margin, Ps + margin]
    (`controller.pressure_margin`, default 5 % of Ps − Pr; beyond the paper, not in ARC_SPEC §3).

    Why this margin: noise, a transducer's zero offset and the one-sample pressure ripple are a
    fraction of a percent of Ps − Pr and stay far inside it (ARC_SPEC §3 keeps them legal; the
    dp_min floor, 1 %, covers them in the flow inverse). Below Pr by 5 % is below vacuum for any
    gauge Pr ≥ 0 with Ps − Pr ≥ 2 bar: no chamber can read that. Above Ps by 5 % a chamber can only
    be on a pressure spike of an overrunning load, where (5) has no valid branch (ΔP̄1 = P̄s − x3 < 0)
    and the law's model is wrong anyway. So the reading is a broken wire, a scaling or unit slip, a
    saturated transducer or a spike (10·Ps, −1e6 Pa gauge are the probe's examples).

    What the law does then: the bit is raised; θ̂next = θ̂ (projected), because the regressors φ2, φ3
    and the errors z3 that adapt θ̂ by (8) are built from the implausible reading and would move θ̂
    by a wrong amount in one step; the command is computed as usual (the flow inverse (19) floors
    ΔP̄ at dp_min and |xv| ≤ xv_max holds), because a sudden xv = 0 is itself a step input to a
    moving axis; whether to stop is the caller's decision, which the bit lets it make."""
    P1, P2 = y[2], y[3]
    return sp.Or(*(sp.Or(sp.StrictLessThan(p, lo), sp.StrictGreaterThan(p, hi)) for p in (P1, P2)))


def saturated(xv_raw: sp.Expr, xv_max: sp.Expr) -> sp.Basic:
    """|xv_raw| > xv_max: the valve command is clamped (status bit 4).

    With `controller.freeze_adaptation_on_saturation: true` (beyond the paper, default false) the
    adaptation (8) also holds θ̂ then (θ̂next = θ̂, projected). Why: while the valve is at its limit
    the law's command is not what the plant receives, so z3 and with it τ = w2·φ2·z2 + w3·φ3·z3 grow
    with an error the command cannot remove, and (8) integrates it into θ̂ as if a parameter were
    wrong: the windup of θ̂2 (the disturbance estimate) that the rig shows on the fast move with a
    1000 psi supply (peak 3.6 m/s², 0.36 with the key, on an earlier rig; docs/beyond-the-paper.md). Holding θ̂ for those samples is the usual anti-windup of
    adaptive control; the projection keeps θ̂ bounded either way, so this trades speed of learning
    for not learning from saturated samples."""
    return sp.StrictGreaterThan(sp.Abs(xv_raw), xv_max)


def status_bits(x1, theta_hat, xv_raw, g: Settings, stroke, xv_max, pressure_out: sp.Basic
                ) -> tuple[StatusBit, ...]:
    """Every status bit of the step and what it means (ARC_SPEC §3), the same in every backend."""
    lo, hi = stroke
    return (
        StatusBit(1, "NONFINITE_INPUT", "an input was NaN or infinite; xv = 0, state kept", NONFINITE_INPUT),
        StatusBit(2, "STROKE_CLAMP", "x1 outside the stroke; h1, h2 taken at the stroke end", INPUT_CONDITION,
                  sp.Or(sp.StrictLessThan(x1, lo), sp.StrictGreaterThan(x1, hi))),
        StatusBit(4, "XV_SATURATED", "|xv_raw| > xv_max; xv clamped", RESULT_CONDITION, saturated(xv_raw, xv_max)),
        StatusBit(8, "THETA_CLAMPED", "theta_hat outside its bounds; projected before use", INPUT_CONDITION,
                  sp.Or(*[sp.Or(sp.StrictLessThan(theta_hat[i], g.lo[i]), sp.StrictGreaterThan(theta_hat[i], g.hi[i]))
                          for i in range(len(theta_hat))])),
        StatusBit(16, "NUMERIC_FAULT", "the law gave a non-finite value; xv = 0, state kept", NUMERIC_FAULT),
        StatusBit(32, "PRESSURE_RANGE", "P1 or P2 outside [Pr - margin, Ps + margin]; theta_hat held, xv computed",
                  INPUT_CONDITION, pressure_out),
    )


def law_gains(spec: ModelSpec, named: dict[str, sp.Expr]) -> dict[str, object]:
    """`arc_law`'s `gains` for gains by name (arcgen.hydraulics.gains: kp … k5, gamma<i>): the rates
    gamma<i> given as entries of the tuple Γ, the others the model file's."""
    gains: dict[str, object] = {n: v for n, v in named.items() if not n.startswith("gamma")}
    if any(n.startswith("gamma") for n in named):
        gains["gamma"] = tuple(named.get(f"gamma{i}", g) for i, g in enumerate(Settings.from_spec(spec).gamma, 1))
    return gains


def arc_law(spec: ModelSpec, gains: dict[str, sp.Expr] | None = None) -> ArcLaw:
    """Build the law of ARC_SPEC §2 for `spec`, with the safety guards of §3.

    `gains` replaces some of kp, k2, k3 (or `gamma`, the tuple Γ) by other expressions (symbols: the
    law as a function of its gains, which `arcgen design` evaluates and `arcgen tune`'s compiled loop
    takes as run-time inputs; a build never passes it).

    With `controller.valve_step` on (beyond the paper), the law is the valve step's of
    docs/valve_step.md: `arcgen.hydraulics.valve_step.valve_step_law`."""
    c = spec.controller
    if c.valve_step is not None:
        from arcgen.hydraulics.valve_step import valve_step_law

        return valve_step_law(spec, gains)
    f = front(spec, gains)
    cyl, g, ref, y, theta_hat, guards, d = f.cyl, f.g, f.ref, f.y, f.theta_hat, f.guards, f.derivation
    x1, x3, x4, th, stroke, s1, s2 = y[0], f.x3, f.x4, f.th, f.stroke, f.s1, f.s2
    flow = flow_inverse(d, cyl, spec, x3, x4, s2)
    pressure_out = pressure_range(y, number(spec.plant.Pr - c.pressure_margin),
                                  number(spec.plant.Ps + c.pressure_margin))
    hold = pressure_out
    if c.freeze_adaptation_on_saturation:
        hold = sp.Or(pressure_out, saturated(flow["xv_raw"], number(c.xv_max)))
    tau, theta_next = adaptation(d, g, number(c.Ts), th, s1, s2, hold=hold)

    values = (flow["xv"], flow["xv_raw"], s1.e1, s1.z2, s2.z3, s1.alpha2, s2.alpha3)
    outputs = dict(zip(OUTPUT_NAMES, values))
    outputs.update(zip(NEXT_NAMES, theta_next))
    quantities = {
        **s2.quantities, "k2s1": s1.k2s1, "u": flow["u"], "h1": s2.h1, "h2": s2.h2, "g3": flow["g3"],
        "g4": flow["g4"],
        **{f"phi2_{i + 1}": p for i, p in enumerate(s1.phi2)},
        **{f"phi3_{i + 1}": p for i, p in enumerate(s2.phi3)},
        **{f"tau_{i + 1}": p for i, p in enumerate(tau)},
    }
    status = status_bits(x1, theta_hat, flow["xv_raw"], g, stroke, number(c.xv_max), pressure_out)
    step = describe_step(spec, ref, y, theta_hat, guards, d, outputs, status)
    return ArcLaw(ref=ref, y=y, theta_hat=theta_hat, derivation=d, guards=guards, outputs=outputs,
                  quantities=quantities, step=step)


@dataclass(frozen=True)
class Front:
    """Steps 1 and 2 of a law over its guarded inputs: what every law of this package starts from."""

    cyl: ScaledCylinder
    g: Settings
    ref: tuple[sp.Symbol, ...]
    y: tuple[sp.Symbol, ...]
    theta_hat: tuple[sp.Symbol, ...]
    th: tuple[sp.Symbol, ...]  # θ̂ projected into its bounds
    x1c: sp.Symbol  # x1 clamped to the stroke
    stroke: tuple[sp.Expr, sp.Expr]
    guards: dict[sp.Symbol, sp.Expr]
    derivation: Derivation
    x3: sp.Expr
    x4: sp.Expr
    s1: Step1
    s2: Step2


def front(spec: ModelSpec, gains: dict[str, sp.Expr] | None = None, ref_names: tuple[str, ...] = REF_NAMES,
          y_names: tuple[str, ...] = Y_NAMES, guarded: dict[sp.Symbol, sp.Expr] | None = None,
          variables: tuple[sp.Symbol, ...] = ()) -> Front:
    """Inputs, guards (§3) and steps 1 and 2 (§2) of `spec`'s law. `ref_names`, `y_names`: the
    reference and measurement entries (arcgen.hydraulics.interface's tables; the first four of each are §2's);
    `guarded`: more guards after §3's, `variables`: more inputs, both independent variables of the
    derivation (a law that takes more inputs than §2's)."""
    cyl = ScaledCylinder.from_spec(spec)
    g = Settings.from_spec(spec)
    if gains:
        g = dataclasses.replace(g, **gains)
    real = {"real": True}
    ref = sp.symbols(ref_names, **real)
    y = sp.symbols(y_names, **real)
    theta_hat = sp.symbols(THETA_NAMES, **real)
    x1, _, P1, P2 = y[:4]
    stroke = tuple(number(v) for v in spec.plant.stroke)

    # Guarded inputs (§3): θ̂ projected into its bounds, x1 clamped to the stroke for h1, h2.
    th = sp.symbols([f"{n}_c" for n in THETA_NAMES], **real)
    x1c = sp.Symbol("x1_c", **real)
    guards = {x1c: clamp(x1, *stroke)}
    guards.update({th[i]: clamp(theta_hat[i], g.lo[i], g.hi[i]) for i in range(len(th))})
    guards.update(guarded or {})

    # a gain given as a symbol (or a Γ with symbols among its entries) is an independent variable
    symbolic = [s for v in (gains or {}).values() for s in (v if isinstance(v, tuple) else (v,))
                if isinstance(s, sp.Symbol)]
    d = Derivation([*ref, *y, *variables, *th, x1c, *(guarded or {}), *symbolic])
    x3 = d.define("x3", P1 / cyl.Sc3)  # the scaled states of (4)
    x4 = d.define("x4", P2 / cyl.Sc3)
    s1 = step1(d, cyl, g, ref, y, th)
    s2 = step2(d, cyl, g, ref, y, th, x1c, x3, x4, s1)
    return Front(cyl=cyl, g=g, ref=ref, y=y, theta_hat=theta_hat, th=th, x1c=x1c, stroke=stroke, guards=guards,
                 derivation=d, x3=x3, x4=x4, s1=s1, s2=s2)


def describe_step(spec: ModelSpec, ref, y, theta_hat, guards, d: Derivation, outputs: dict[str, sp.Expr],
                  status: tuple[StatusBit, ...]) -> StepDescription:
    """The law as a neutral step description: `step(ref, y, theta_hat)` with θ̂ as its state."""
    c = spec.controller
    out = [OutputSpec("xv", outputs["xv"], "V", f"the valve command for this sample, saturated to +-{c.xv_max} V",
                      COMMAND)]
    out += [OutputSpec(n, outputs[n], *DIAGNOSTIC_DOCS[n], DIAGNOSTIC) for n in OUTPUT_NAMES[1:]]
    out += [OutputSpec(n, outputs[n], u, f"estimate of {t} for the next sample", NEXT_STATE)
            for n, (t, u) in zip(NEXT_NAMES, THETA)]
    return StepDescription(
        name=spec.name,
        title="adaptive robust controller step (Yao, Bu, Reedy, Chiu) for a single-rod cylinder",
        source=spec.source,
        description=describe(spec),
        inputs=(
            InputArray("ref", ref, tuple(u for _, u in REF), "reference x1d and its first three time derivatives"),
            InputArray("y", y, tuple(u for _, u in Y),
                       "measurement: position, velocity, chamber pressures P1 (head), P2 (rod)"),
            InputArray("theta_hat", theta_hat, tuple(u for _, u in THETA),
                       "parameter estimate theta_hat of (6) for this sample"),
        ),
        state=State(name="theta_hat", entries=THETA_NAMES, init=tuple(t.init for t in c.theta),
                    min=tuple(t.min for t in c.theta), max=tuple(t.max for t in c.theta), next_outputs=NEXT_NAMES),
        definitions=(*guards.items(), *d.definitions.items()),
        finite_when_inputs_are=frozenset(guards),
        outputs=tuple(out),
        status=status,
        fallback=Fallback(outputs=tuple((n, 0.0) for n in OUTPUT_NAMES)),
        constants=step_constants(spec),
    )


def step_constants(spec: ModelSpec) -> tuple[Constant, ...]:
    """The named constants of the step, for the generated files and their loaders."""
    c = spec.controller
    return (Constant("Ts", c.Ts, "s", "sample period"),
            Constant("xv_max", c.xv_max, "V", "valve command limit"),
            Constant("stroke_min", spec.plant.stroke[0], "m", "stroke, lower end"),
            Constant("stroke_max", spec.plant.stroke[1], "m", "stroke, upper end"),
            Constant("pressure_min", spec.plant.Pr - c.pressure_margin, "Pa",
                     "plausible measured pressure, lower end (PRESSURE_RANGE)"),
            Constant("pressure_max", spec.plant.Ps + c.pressure_margin, "Pa",
                     "plausible measured pressure, upper end (PRESSURE_RANGE)"))


def describe(spec: ModelSpec) -> tuple[tuple[str, str], ...]:
    """Every value of the model file, SI, as `section.key` = text; an option beyond the paper that is
    off (false, or no valve_step) and a setting not given (velocity_cutoff, velocity_observer) are left out (a build
    without them is byte for byte the build from before they existed)."""
    rows: list[tuple[str, str]] = []
    for section in ("plant", "scaling", "controller"):
        for key, value in vars(getattr(spec, section)).items():
            if value is False or (key in ("valve_step", "velocity_cutoff", "velocity_observer") and value is None):
                continue
            if key == "valve_step":
                rows.append((f"{section}.{key}", value.describe()))
            elif key == "theta":
                for i, t in enumerate(value):
                    rows.append((f"controller.theta{i + 1}", ", ".join(f"{k} {v!r}" for k, v in vars(t).items())))
            else:
                rows.append((f"{section}.{key}", repr(value)))
    return tuple(rows)
