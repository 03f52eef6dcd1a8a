"""The adaptive robust controller of Yao, Bu, Reedy and Chiu as a symbolic law (ARC_SPEC §2-§3).

`arc_law(spec)` builds one controller evaluation: inputs, guarded inputs, the two backstepping
steps (10)-(18), the inverse flow map (19) and the projected adaptation (8). Every derivative
(∂α2/∂x1, ∂α2/∂x2, ∂α2/∂t, ∂α2/∂θ̂, α̇2c, and through them φ3 and the Theorem-1 gains) comes
from differentiating what the previous step built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp

from arcgen.model import ModelSpec
from arcgen.symbolic.cylinder import ScaledCylinder, number
from arcgen.symbolic.derivation import Derivation

REF_NAMES = ("x1d", "dx1d", "ddx1d", "dddx1d")
Y_NAMES = ("x1", "x2", "P1", "P2")
THETA_NAMES = tuple(f"theta{i}" for i in range(1, 7))
OUTPUT_NAMES = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")


@dataclass(frozen=True)
class Flag:
    """A status bit raised when `condition` holds; `from_inputs`: it depends on inputs only."""

    bit: int
    name: str
    doc: str
    condition: sp.Basic
    from_inputs: bool


@dataclass(frozen=True)
class ArcLaw:
    """One controller evaluation, symbolic."""

    ref: tuple[sp.Symbol, ...]
    y: tuple[sp.Symbol, ...]
    theta_hat: tuple[sp.Symbol, ...]
    derivation: Derivation
    guards: dict[sp.Symbol, sp.Expr]  # clamped inputs, independent variables of the derivation
    outputs: dict[str, sp.Expr]  # OUTPUT_NAMES, then theta_next1..6
    quantities: dict[str, sp.Expr]  # internal quantities, for checks and documentation
    flags: tuple[Flag, ...]

    def expand(self, expr: sp.Expr) -> sp.Expr:
        """`expr` in the inputs alone: named quantities and guards substituted."""
        return self.derivation.expand(expr).xreplace(self.guards)


def clamp(value: sp.Expr, lo: sp.Expr, hi: sp.Expr) -> sp.Expr:
    return sp.Min(sp.Max(value, lo), hi)


def arc_law(spec: ModelSpec) -> ArcLaw:
    """Build the law of ARC_SPEC §2 for `spec`, with the safety guards of §3."""
    c = spec.controller
    cyl = ScaledCylinder.from_spec(spec)
    real = {"real": True}
    ref = sp.symbols(REF_NAMES, **real)
    y = sp.symbols(Y_NAMES, **real)
    theta_hat = sp.symbols(THETA_NAMES, **real)
    x1d, dx1d, ddx1d, dddx1d = ref
    x1, x2, P1, P2 = y

    lo = [number(t.min) for t in c.theta]
    hi = [number(t.max) for t in c.theta]
    gamma = [number(t.gamma) for t in c.theta]
    stroke_lo, stroke_hi = (number(v) for v in spec.plant.stroke)

    # Guarded inputs (§3): θ̂ projected into its bounds, x1 clamped to the stroke for h1, h2.
    th = sp.symbols([f"{n}_c" for n in THETA_NAMES], **real)
    x1c = sp.Symbol("x1_c", **real)
    guards = {x1c: clamp(x1, stroke_lo, stroke_hi)}
    guards.update({th[i]: clamp(theta_hat[i], lo[i], hi[i]) for i in range(6)})

    d = Derivation([*ref, *y, *th, x1c])
    kp, k2, k3 = number(c.kp), number(c.k2), number(c.k3)
    w2, w3 = number(c.w2), number(c.w3)
    theta1_min, theta3_min = lo[0], lo[2]
    theorem = c.gain_form == "theorem"
    theta_range_norm = number(math.sqrt(sum((t.max - t.min) ** 2 for t in c.theta)))  # ‖θM‖
    delta_d = number(c.delta_d)
    c_theta3 = [number(v) for v in c.c_theta3]
    c_phi2 = [number(math.sqrt(c.w2 * c.w3 / (2 * v))) for v in c.c_theta3]
    c_phi3 = [number(math.sqrt(c.w3 * c.w3 / (2 * v))) for v in c.c_theta3]

    x3 = d.define("x3", P1 / cyl.Sc3)
    x4 = d.define("x4", P2 / cyl.Sc3)

    # Step 1, (10)-(12).
    e1 = d.define("e1", x1 - x1d)
    z2 = d.define("z2", x2 - dx1d + kp * e1)
    x2eq_dot = d.define("x2eq_dot", ddx1d - kp * (x2 - dx1d))
    q = d.define("q", (x2eq_dot - th[1]) / th[0])
    friction = d.define("Ffc", cyl.friction(x2))
    alpha2a = d.define("alpha2a", cyl.bbar * x2 + friction + q)
    phi2 = [q, sp.S.One, sp.S.Zero, sp.S.Zero, sp.S.Zero, sp.S.Zero]
    k2s1 = k2
    if theorem:
        k2s1 = d.define("k2s1", k2 + sum((c_phi2[i] * gamma[i] * phi2[i]) ** 2 for i in range(6)))
    alpha2s2 = sp.S.Zero
    if c.eps2 is not None:
        bound2 = d.define("hbar2", theta_range_norm * sp.sqrt(sum(p**2 for p in phi2)) + delta_d)
        alpha2s2 = -bound2**2 * z2 / (4 * number(c.eps2) * theta1_min)
    alpha2 = d.define("alpha2", alpha2a - k2s1 * z2 / theta1_min + alpha2s2)

    # Step 2, (14)-(18): α̇2c by the chain rule, θ̂ held constant.
    load = d.define("net_force", cyl.net_force(x2, x3, x4))
    x2dot_hat = d.define("x2dot_hat", th[0] * load + th[1])
    partials = d.gradient(alpha2, [x1, x2, x1d, dx1d, ddx1d, *th], "alpha2")
    dalpha2_dx1 = d.define("dalpha2_dx1", partials[x1])
    dalpha2_dx2 = d.define("dalpha2_dx2", partials[x2])
    dalpha2_dt = d.define("dalpha2_dt", sum(partials[ref[j]] * ref[j + 1] for j in range(3)))
    dalpha2_dtheta = [partials[t] for t in th]
    alpha2dot_c = d.define("alpha2dot_c", dalpha2_dx1 * x2 + dalpha2_dx2 * x2dot_hat + dalpha2_dt)

    z3 = d.define("z3", x3 - cyl.Ac * x4 - alpha2)
    h1 = d.define("h1", cyl.h1(x1c))
    h2 = d.define("h2", cyl.h2(x1c))
    flow_x2 = d.define("flow_x2", (cyl.Abar1 * h1 + cyl.Abar2 * cyl.Ac * h2) * x2)
    leak_tm = d.define("leak_tm", (h1 + cyl.Ac * h2) * (x3 - x4))
    leak_1 = d.define("leak_1", h1 * (x3 - cyl.Prbar))
    leak_2 = d.define("leak_2", cyl.Ac * h2 * (x4 - cyl.Prbar))
    w_ratio = w2 / w3
    alpha3a = d.define("alpha3a", -(w_ratio * z2 * th[0] - th[2] * flow_x2 - th[3] * leak_tm
                                    - th[4] * leak_1 + th[5] * leak_2 - alpha2dot_c) / th[2])
    phi3 = [
        w_ratio * z2 - dalpha2_dx2 * load,
        -dalpha2_dx2,
        -flow_x2 + alpha3a,
        -leak_tm,
        -leak_1,
        leak_2,
    ]
    phi3 = [d.define(f"phi3_{i + 1}", p) for i, p in enumerate(phi3)]
    k3s1 = k3
    if theorem:
        k3s1 = d.define("k3s1", k3 + sum((dalpha2_dtheta[i] * c_theta3[i]) ** 2 for i in range(6))
                        + sum((c_phi3[i] * gamma[i] * phi3[i]) ** 2 for i in range(6)))
    alpha3s2 = sp.S.Zero
    if c.eps3 is not None:
        bound3 = d.define("hbar3", theta_range_norm * sp.sqrt(sum(p**2 for p in phi3))
                          + sp.Abs(dalpha2_dx2) * delta_d)
        alpha3s2 = -bound3**2 * z3 / (4 * number(c.eps3) * theta3_min)
    alpha3 = d.define("alpha3", alpha3a - k3s1 * z3 / theta3_min + alpha3s2)

    # Inverse of (19): branch by sign(α3), ΔP̄ floored at dp_min/Sc3, then saturation.
    dp1, dp2 = cyl.flow_pressure_drops(x3, x4, sp.GreaterThan(alpha3, 0))
    dp_floor = number(c.dp_min / spec.scaling.Sc3)
    g3 = d.define("g3", sp.sqrt(sp.Max(dp1, dp_floor)))
    g4 = d.define("g4", cyl.kqc * sp.sqrt(sp.Max(dp2, dp_floor)))
    u = d.define("u", alpha3 / (h1 * g3 + cyl.Ac * h2 * g4))
    xv_raw = d.define("xv_raw", cyl.Sc4 * u)
    xv_max = number(c.xv_max)
    xv = clamp(xv_raw, -xv_max, xv_max)

    # Adaptation (8): τ = τ3 = w2·φ2·z2 + w3·φ3·z3, projected explicit Euler.
    ts = number(c.Ts)
    tau = [d.define(f"tau_{i + 1}", w2 * phi2[i] * z2 + w3 * phi3[i] * z3) for i in range(6)]
    theta_next = [clamp(th[i] + ts * gamma[i] * tau[i], lo[i], hi[i]) if gamma[i] != 0 else th[i]
                  for i in range(6)]

    outputs = dict(zip(OUTPUT_NAMES, (xv, xv_raw, e1, z2, z3, alpha2, alpha3)))
    outputs.update({f"theta_next{i + 1}": theta_next[i] for i in range(6)})
    quantities = {
        "dalpha2_dx1": dalpha2_dx1, "dalpha2_dx2": dalpha2_dx2, "dalpha2_dt": dalpha2_dt,
        **{f"dalpha2_dtheta{i + 1}": dalpha2_dtheta[i] for i in range(6)},
        "alpha2dot_c": alpha2dot_c, "x2dot_hat": x2dot_hat, "alpha3a": alpha3a,
        "k2s1": k2s1, "k3s1": k3s1, "u": u, "h1": h1, "h2": h2, "g3": g3, "g4": g4,
        **{f"phi2_{i + 1}": phi2[i] for i in range(6)},
        **{f"phi3_{i + 1}": phi3[i] for i in range(6)},
        **{f"tau_{i + 1}": tau[i] for i in range(6)},
    }
    flags = (
        Flag(2, "STROKE_CLAMP", "x1 outside the stroke; h1, h2 taken at the stroke end",
             sp.Or(sp.StrictLessThan(x1, stroke_lo), sp.StrictGreaterThan(x1, stroke_hi)), True),
        Flag(4, "XV_SATURATED", "|xv_raw| > xv_max; xv clamped",
             sp.StrictGreaterThan(sp.Abs(xv_raw), xv_max), False),
        Flag(8, "THETA_CLAMPED", "theta_hat outside its bounds; projected before use",
             sp.Or(*[sp.Or(sp.StrictLessThan(theta_hat[i], lo[i]), sp.StrictGreaterThan(theta_hat[i], hi[i]))
                     for i in range(6)]), True),
    )
    return ArcLaw(ref=ref, y=y, theta_hat=theta_hat, derivation=d, guards=guards, outputs=outputs,
                  quantities=quantities, flags=flags)
