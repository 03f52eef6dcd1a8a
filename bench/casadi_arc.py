"""The ARC law of ARC_SPEC.md written in CasADi SX: the peer the generated step is benchmarked against.

Written from ARC_SPEC.md alone.  The model's numbers enter as SX constants, so CasADi folds them
while the expression graph is built; every partial derivative of alpha2 comes from CasADi's
algorithmic differentiation (`ca.jacobian`), and the C code from CasADi's own code generator.

Step function (`step_function`): inputs ref[4] = (x1d, dx1d, ddx1d, dddx1d), y[4] = (x1, x2, P1, P2),
theta_hat[6]; outputs xv, xv_raw, e1, z2, z3, alpha2, alpha3, theta_next[6] and status (a real).
Status bits: 1 NONFINITE_INPUT, 2 STROKE_CLAMP, 4 XV_SATURATED, 8 THETA_CLAMPED, 16 NUMERIC_FAULT,
32 PRESSURE_RANGE (P1 or P2 outside [Pr - margin, Ps + margin]: θ̂ held, the command computed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from arcgen.hydraulics.model import ModelSpec

NONFINITE_INPUT = 1
STROKE_CLAMP = 2
XV_SATURATED = 4
THETA_CLAMPED = 8
NUMERIC_FAULT = 16
PRESSURE_RANGE = 32

STEP_INPUTS = ("ref", "y", "theta_hat")
STEP_OUTPUTS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3", "theta_next", "status")
ALPHA2_INPUTS = ("x1", "x2", "x1d", "dx1d", "ddx1d", "theta")
ALPHA2_OUTPUTS = ("alpha2", "d_x1", "d_x2", "d_x1d", "d_dx1d", "d_ddx1d", "d_theta")


@dataclass(frozen=True)
class Constants:
    """The numbers of the law, folded from a model (ARC_SPEC §1, §2), SI and scaled units."""

    ac: float
    kqc: float
    a1_bar: float
    a2_bar: float
    b_bar: float
    fc_bar: float
    ps_bar: float
    pr_bar: float
    dp_min_bar: float
    vh: float
    vh1: float
    vh2: float
    a1: float
    a2: float
    sc3: float
    sc4: float
    stroke: tuple[float, float]
    ts: float
    kp: float
    k2: float
    k3: float
    w2: float
    w3: float
    theorem: bool
    eps2: float | None
    eps3: float | None
    delta_d: float
    c_theta3: tuple[float, ...]
    v_c: float
    xv_max: float
    pressure_range: tuple[float, float]  # [Pr - margin, Ps + margin], SI
    freeze: bool  # freeze_adaptation_on_saturation: theta held while |xv_raw| > xv_max
    theta_init: tuple[float, ...]
    theta_min: tuple[float, ...]
    theta_max: tuple[float, ...]
    gamma: tuple[float, ...]

    @property
    def norm_theta_m(self) -> float:
        """‖θM‖ = ‖θmax − θmin‖ (Euclidean, all six entries)."""
        return math.sqrt(sum((hi - lo) ** 2 for lo, hi in zip(self.theta_min, self.theta_max)))


def constants(spec: ModelSpec) -> Constants:
    """The law's constants of a validated model."""
    p, s, c = spec.plant, spec.scaling, spec.controller
    flow_scale = p.kq1 * s.Sc4 * math.sqrt(s.Sc3)
    return Constants(
        ac=p.A2 / p.A1,
        kqc=p.kq2 / p.kq1,
        a1_bar=p.A1 / flow_scale,
        a2_bar=p.A2 / flow_scale,
        b_bar=p.b / (s.Sc3 * p.A1),
        fc_bar=p.Fc / (s.Sc3 * p.A1),
        ps_bar=p.Ps / s.Sc3,
        pr_bar=p.Pr / s.Sc3,
        dp_min_bar=c.dp_min / s.Sc3,
        vh=p.Vh,
        vh1=p.Vh1,
        vh2=p.Vh2,
        a1=p.A1,
        a2=p.A2,
        sc3=s.Sc3,
        sc4=s.Sc4,
        stroke=p.stroke,
        ts=c.Ts,
        kp=c.kp,
        k2=c.k2,
        k3=c.k3,
        w2=c.w2,
        w3=c.w3,
        theorem=c.gain_form == "theorem",
        eps2=c.eps2,
        eps3=c.eps3,
        delta_d=c.delta_d,
        c_theta3=tuple(c.c_theta3),
        v_c=c.v_c,
        xv_max=c.xv_max,
        pressure_range=(p.Pr - c.pressure_margin, p.Ps + c.pressure_margin),
        freeze=c.freeze_adaptation_on_saturation,
        theta_init=tuple(t.init for t in c.theta),
        theta_min=tuple(t.min for t in c.theta),
        theta_max=tuple(t.max for t in c.theta),
        gamma=tuple(t.gamma for t in c.theta),
    )


def _friction(k: Constants, x2: ca.SX) -> ca.SX:
    """F̄fc(x2) = Fc/(Sc3·A1)·tanh(x2/v_c), the smooth Coulomb term."""
    return k.fc_bar * ca.tanh(x2 / k.v_c)


@dataclass(frozen=True)
class Step1:
    """The quantities of step 1 (ARC_SPEC §2) as SX expressions."""

    e1: ca.SX
    z2: ca.SX
    q: ca.SX
    phi2: ca.SX
    alpha2: ca.SX


def _step1(k: Constants, x1: ca.SX, x2: ca.SX, x1d: ca.SX, dx1d: ca.SX, ddx1d: ca.SX, th: ca.SX) -> Step1:
    """Step 1 of ARC_SPEC §2: α2 = α2a − k2s1·z2/θ1min + α2s2."""
    e1 = x1 - x1d
    z2 = x2 - dx1d + k.kp * e1
    x2eq_dot = ddx1d - k.kp * (x2 - dx1d)
    q = (x2eq_dot - th[1]) / th[0]
    alpha2a = k.b_bar * x2 + _friction(k, x2) + q
    phi2 = ca.vertcat(q, 1.0, 0.0, 0.0, 0.0, 0.0)
    k2s1 = k.k2
    if k.theorem:
        c_phi2 = ca.DM([math.sqrt(k.w2 * k.w3 / (2.0 * ct)) for ct in k.c_theta3])
        k2s1 = k2s1 + ca.sumsqr(c_phi2 * ca.DM(k.gamma) * phi2)
    alpha2 = alpha2a - k2s1 * z2 / k.theta_min[0]
    if k.eps2 is not None:
        h2 = k.norm_theta_m * ca.norm_2(phi2) + k.delta_d
        alpha2 = alpha2 - h2**2 * z2 / (4.0 * k.eps2 * k.theta_min[0])
    return Step1(e1=e1, z2=z2, q=q, phi2=phi2, alpha2=alpha2)


def _alpha2_partials(alpha2: ca.SX, wrt: list[ca.SX], th: ca.SX) -> list[ca.SX]:
    """∂α2/∂x1, ∂α2/∂x2, ∂α2/∂x1d, ∂α2/∂ẋ1d, ∂α2/∂ẍ1d (scalars) and ∂α2/∂θ̂ (6) by AD."""
    grad = ca.jacobian(alpha2, ca.vertcat(*wrt, th))
    return [grad[0, i] for i in range(len(wrt))] + [grad[0, len(wrt):].T]


def alpha2_function(spec: ModelSpec) -> ca.Function:
    """α2 and its partial derivatives by CasADi's AD.

    Inputs x1, x2, x1d, dx1d, ddx1d (scalars) and theta (6, taken as within its bounds); outputs
    alpha2, d_x1, d_x2, d_x1d, d_dx1d, d_ddx1d (scalars) and d_theta (6).
    """
    k = constants(spec)
    args = [ca.SX.sym(n) for n in ALPHA2_INPUTS[:5]]
    th = ca.SX.sym("theta", 6)
    alpha2 = _step1(k, *args, th).alpha2
    return ca.Function("alpha2_ad", [*args, th], [alpha2, *_alpha2_partials(alpha2, args, th)],
                       list(ALPHA2_INPUTS), list(ALPHA2_OUTPUTS))


def _finite(v: ca.SX) -> ca.SX:
    """1 where v is neither NaN nor ±Inf (a NaN fails every comparison)."""
    return ca.fabs(v) < math.inf


def _not_nan(v: ca.SX) -> ca.SX:
    """1 where v is not NaN."""
    return v <= math.inf


def _all(flags: list[ca.SX]) -> ca.SX:
    """Logical and of the flags."""
    out = flags[0]
    for f in flags[1:]:
        out = ca.logic_and(out, f)
    return out


def _any(flags: list[ca.SX]) -> ca.SX:
    """Logical or of the flags."""
    out = flags[0]
    for f in flags[1:]:
        out = ca.logic_or(out, f)
    return out


def _clamp(v: ca.SX, lo: float, hi: float) -> ca.SX:
    """v clamped to [lo, hi] with fmin/fmax (C99 semantics: a NaN v gives lo)."""
    return ca.fmin(ca.fmax(v, lo), hi)


def step_function(spec: ModelSpec, name: str | None = None) -> ca.Function:
    """The full controller step of ARC_SPEC §2 with the safety behaviour of §3 as a `ca.Function`."""
    k = constants(spec)
    ref = ca.SX.sym("ref", 4)
    y = ca.SX.sym("y", 4)
    theta_hat = ca.SX.sym("theta_hat", 6)
    x1d, dx1d, ddx1d, dddx1d = ca.vertsplit(ref)
    x1, x2, p1, p2 = ca.vertsplit(y)
    lo, hi = k.theta_min, k.theta_max
    # The law is written for an estimate within its bounds, th; the clamped theta_hat is put in last.
    th = ca.SX.sym("theta_c", 6)

    # step 1 and the partials of alpha2 by AD
    s1 = _step1(k, x1, x2, x1d, dx1d, ddx1d, th)
    alpha2, z2 = s1.alpha2, s1.z2
    d_x1, d_x2, d_x1d, d_dx1d, d_ddx1d, d_theta = _alpha2_partials(alpha2, [x1, x2, x1d, dx1d, ddx1d], th)

    # step 2; h1, h2 at the position clamped to the stroke
    x3 = p1 / k.sc3
    x4 = p2 / k.sc3
    x1_h = _clamp(x1, *k.stroke)
    h1 = k.vh / (k.vh1 + k.a1 * x1_h)
    h2 = k.vh / (k.vh2 - k.a2 * x1_h)
    load = x3 - k.ac * x4 - k.b_bar * x2 - _friction(k, x2)
    x2dot_hat = th[0] * load + th[1]
    dalpha2_dt = d_x1d * dx1d + d_dx1d * ddx1d + d_ddx1d * dddx1d
    alpha2dot_c = d_x1 * x2 + d_x2 * x2dot_hat + dalpha2_dt
    z3 = x3 - k.ac * x4 - alpha2
    w23 = k.w2 / k.w3
    flow = (k.a1_bar * h1 + k.a2_bar * k.ac * h2) * x2
    leak_tm = (h1 + k.ac * h2) * (x3 - x4)
    leak_1 = h1 * (x3 - k.pr_bar)
    leak_2 = k.ac * h2 * (x4 - k.pr_bar)
    alpha3a = -(1.0 / th[2]) * (w23 * z2 * th[0] - th[2] * flow - th[3] * leak_tm - th[4] * leak_1
                                + th[5] * leak_2 - alpha2dot_c)
    phi3 = ca.vertcat(w23 * z2 - d_x2 * load, -d_x2, -flow + alpha3a, -leak_tm, -leak_1, leak_2)
    k3s1 = k.k3
    if k.theorem:
        c_phi3 = ca.DM([math.sqrt(k.w3 * k.w3 / (2.0 * ct)) for ct in k.c_theta3])
        k3s1 = k3s1 + ca.sumsqr(d_theta * ca.DM(k.c_theta3)) + ca.sumsqr(c_phi3 * ca.DM(k.gamma) * phi3)
    alpha3 = alpha3a - k3s1 * z3 / k.theta_min[2]
    if k.eps3 is not None:
        h3 = k.norm_theta_m * ca.norm_2(phi3) + ca.fabs(d_x2) * k.delta_d
        alpha3 = alpha3 - h3**2 * z3 / (4.0 * k.eps3 * k.theta_min[2])

    # inverse flow map (19) on the branch of (5) with sign(u) = sign(alpha3)
    extend = alpha3 >= 0.0
    dp1 = ca.if_else(extend, k.ps_bar - x3, x3 - k.pr_bar)
    dp2 = ca.if_else(extend, x4 - k.pr_bar, k.ps_bar - x4)
    g3 = ca.sqrt(ca.fmax(dp1, k.dp_min_bar))
    g4 = k.kqc * ca.sqrt(ca.fmax(dp2, k.dp_min_bar))
    u = alpha3 / (h1 * g3 + k.ac * h2 * g4)
    xv_raw = k.sc4 * u
    xv = _clamp(xv_raw, -k.xv_max, k.xv_max)

    # adaptation (8): Euler step and discontinuous projection; gamma = 0 is not adapted
    tau = k.w2 * s1.phi2 * z2 + k.w3 * phi3 * z3
    updates = {i: th[i] + k.ts * k.gamma[i] * tau[i] for i in range(6) if k.gamma[i] != 0.0}
    p_low, p_high = k.pressure_range
    pressure_out = _any([ca.logic_or(p < p_low, p > p_high) for p in (p1, p2)])
    hold = ca.logic_or(pressure_out, ca.fabs(xv_raw) > k.xv_max) if k.freeze else pressure_out
    theta_law = ca.vertcat(*(ca.if_else(hold, th[i], _clamp(updates[i], lo[i], hi[i])) if i in updates
                             else th[i] for i in range(6)))

    # safety (ARC_SPEC §3 as pinned): non-finite input, numeric fault, flags
    finite_in = _all([_finite(v) for v in ca.vertsplit(ca.vertcat(ref, y, theta_hat))])
    finite_out = _all([_finite(v) for v in (xv_raw, s1.e1, z2, z3, alpha2, alpha3)]
                      + [_not_nan(v) for v in updates.values()])
    ok = ca.logic_and(finite_in, finite_out)
    theta_out = _any([ca.logic_or(theta_hat[i] < lo[i], theta_hat[i] > hi[i]) for i in range(6)])
    stroke_out = ca.logic_or(x1 < k.stroke[0], x1 > k.stroke[1])
    input_flags = (ca.if_else(stroke_out, STROKE_CLAMP, 0) + ca.if_else(theta_out, THETA_CLAMPED, 0)
                   + ca.if_else(pressure_out, PRESSURE_RANGE, 0))
    status = ca.if_else(
        finite_in,
        ca.if_else(finite_out, input_flags + ca.if_else(ca.fabs(xv_raw) > k.xv_max, XV_SATURATED, 0),
                   NUMERIC_FAULT + input_flags),
        NONFINITE_INPUT,
    )
    theta_keep = ca.vertcat(*(ca.if_else(_finite(theta_hat[i]), th[i], k.theta_init[i]) for i in range(6)))
    outputs = [ca.if_else(ok, v, 0.0) for v in (xv, xv_raw, s1.e1, z2, z3, alpha2, alpha3)]
    theta_next = ca.if_else(ok, theta_law, ca.if_else(finite_in, th, theta_keep))
    th_c = ca.vertcat(*(_clamp(theta_hat[i], lo[i], hi[i]) for i in range(6)))
    results = ca.substitute([*outputs, theta_next, status], [th], [th_c])
    return ca.Function(name or f"casadi_{spec.name}", [ref, y, theta_hat], results,
                       list(STEP_INPUTS), list(STEP_OUTPUTS))


def generate_c(spec: ModelSpec, directory: str | Path, name: str | None = None) -> tuple[Path, ca.Function]:
    """Write the step's C code with CasADi's code generator (`<name>.c` and `<name>.h`).

    Returns the path of the C file and the function it implements (its C symbol is `name`).
    """
    f = step_function(spec, name)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{f.name()}.c", {"with_header": True})
    gen.add(f)
    gen.generate(f"{directory}/")
    return directory / f"{f.name()}.c", f
