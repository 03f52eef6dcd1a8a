"""Hand-written reference implementation of the single-rod hydraulic ARC law.

The law is the discontinuous-projection adaptive robust controller of Yao, Bu,
Reedy and Chiu, "Adaptive Robust Motion Control of Single-Rod Hydraulic
Actuators: Theory and Experiments", equations (5)-(19), exactly as pinned by
ARC_SPEC.md sections 1-3 (which override the paper where they differ).

Everything is plain Python floats and ``math``.  All partial derivatives of the
virtual control alpha2 (10) needed by step 2, (15)-(18), are written out by
hand with the chain rule; no numerical differentiation is used here.

Notation: ``thN`` is the estimate theta_hat_N, ``dx1d, ddx1d, dddx1d`` are the
first three time derivatives of the reference x1d, ``*_bar`` are the scaled
constants of (4).  Units are SI throughout the model dictionary (m, m^2, m^3,
Pa, kg, s, V, and kq in m^3/(s*V*sqrt(Pa))); the scaled states are
x3 = P1/Sc3, x4 = P2/Sc3 and the scaled input is u = xv/Sc4.

Safety behaviour (ARC_SPEC section 3, as pinned by the project):

* status bit 1  NONFINITE_INPUT: some input is NaN or +-Inf; outputs are zero and
  theta_next is the clamped estimate (or the initial value where the estimate
  itself is not finite).
* status bit 2  STROKE_CLAMP: x1 strictly outside the stroke; h1, h2 are
  evaluated at the clamped position, everything else uses the measured x1.
* status bit 4  XV_SATURATED: |xv_raw| > xv_max.
* status bit 8  THETA_CLAMPED: some entry of the given estimate is strictly
  outside [theta_min, theta_max]; the law uses the clamped estimate.
* status bit 16 NUMERIC_FAULT: inputs finite but one of xv_raw, e1, z2, z3,
  alpha2, alpha3 or a theta_next entry is not finite; outputs are zero and
  theta_next is the clamped estimate.
* status bit 32 PRESSURE_RANGE (beyond the paper and ARC_SPEC): P1 or P2
  strictly outside [Pr - margin, Ps + margin], margin = controller
  pressure_margin (default 5 % of Ps - Pr).  The command is computed as usual;
  theta_next is the clamped estimate (adaptation held for this step), unless
  the unheld update is not finite, which stays a NUMERIC_FAULT.

Option (beyond the paper): with controller freeze_adaptation_on_saturation
true, theta_next is also the clamped estimate in a step whose command
saturates (|xv_raw| > xv_max), the same way.

Adaptation (8) is evaluated in IEEE arithmetic as
``clamp(theta_c + Ts*gamma*tau, theta_min, theta_max)`` with a clamp that lets
NaN through (a NaN update is a NUMERIC_FAULT, an infinite one stops at the
bound), except that a parameter with gamma = 0 is not adapted at all: its next
value is the clamped estimate, whatever tau is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

#: Unit conversions used by :func:`paper_model`.
INCH = 0.0254
PSI = 6894.757293168361

STATUS_NONFINITE_INPUT = 1
STATUS_STROKE_CLAMP = 2
STATUS_XV_SATURATED = 4
STATUS_THETA_CLAMPED = 8
STATUS_NUMERIC_FAULT = 16
STATUS_PRESSURE_RANGE = 32

THETA_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "theta6")
N_THETA = len(THETA_NAMES)
N_REF = 4  # x1d, dx1d, ddx1d, dddx1d
N_MEAS = 4  # x1, x2, P1, P2

_SCALAR_OUTPUTS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")
_SCALAR_INTERNALS = (
    "dalpha2_dx1",
    "dalpha2_dx2",
    "dalpha2_dt",
    "alpha2dot_c",
    "x2dot_hat",
    "k2s1",
    "k3s1",
    "alpha3a",
    "u",
    "h1",
    "h2",
    "g3",
    "g4",
)
_VECTOR_INTERNALS = ("dalpha2_dtheta", "phi2", "phi3", "tau")


def _opt(table: dict, key: str, default: float) -> float:
    """Return ``table[key]`` as a float, or ``default`` if absent or None."""
    value = table.get(key)
    return default if value is None else float(value)


def _clamp(value: float, lo: float, hi: float) -> float:
    """Clamp ``value`` to ``[lo, hi]``; a NaN passes through unchanged."""
    if value < lo:
        return lo
    if value > hi:
        return hi
    return value


def _reference_volume(plant: dict) -> float:
    """Return the reference volume Vh = (Vh1*A2 + Vh2*A1)/(A1 + A2) (ARC_SPEC 1).

    It is the volume of each chamber at the position where V1 = V2; with
    Vh1 = Vh2 it is the paper's Vh of (4).
    """
    a1, a2 = plant["A1"], plant["A2"]
    return (plant["Vh1"] * a2 + plant["Vh2"] * a1) / (a1 + a2)


def nominal_theta(model: dict) -> list[float]:
    """Return the nominal parameters theta1..theta6 of (6) from plant and scaling.

    theta1 = Sc3*A1/m, theta2 = dn = 0 (no nominal disturbance in the plant
    data), theta3 = beta_e*Sc4*kq1/(Vh*sqrt(Sc3)), theta4 = Ctm*beta_e/Vh,
    theta5 = Cem1*beta_e/Vh, theta6 = Cem2*beta_e/Vh (ARC_SPEC 1; the PDF's (4)
    prints sqrt(Sc3*Vh), Vh*sqrt(Sc3) is right).
    """
    plant, scaling = model["plant"], model["scaling"]
    sc3, sc4 = float(scaling["Sc3"]), float(scaling["Sc4"])
    beta_e = float(plant["beta_e"])
    vh = _reference_volume(plant)
    return [
        sc3 * plant["A1"] / plant["m"],
        0.0,
        beta_e * sc4 * plant["kq1"] / (vh * math.sqrt(sc3)),
        plant["Ctm"] * beta_e / vh,
        plant["Cem1"] * beta_e / vh,
        plant["Cem2"] * beta_e / vh,
    ]


@dataclass(frozen=True)
class _Law:
    """Constants of the law derived from a model dictionary (ARC_SPEC 1, 2)."""

    # plant and scaling (ARC_SPEC 1)
    a1: float
    a2: float
    vh1: float
    vh2: float
    vh: float  # reference volume
    ac: float  # Ac = A2/A1
    kqc: float  # kqc = kq2/kq1
    a1_bar: float  # A1/(kq1*Sc4*sqrt(Sc3))
    a2_bar: float  # A2/(kq1*Sc4*sqrt(Sc3))
    b_bar: float  # b/(Sc3*A1)
    fc_bar: float  # Fc/(Sc3*A1)
    ps_bar: float  # Ps/Sc3
    pr_bar: float  # Pr/Sc3
    sc3: float
    sc4: float
    stroke_min: float
    stroke_max: float
    # controller (ARC_SPEC 2)
    ts: float
    kp: float
    k2: float
    k3: float
    w2: float
    w3: float
    theorem: bool  # gain_form == "theorem"
    eps2: float | None  # None: alpha2s2 = 0
    eps3: float | None  # None: alpha3s2 = 0
    delta_d: float
    c_theta3: tuple[float, ...]
    v_c: float
    dp_min_bar: float  # dp_min/Sc3
    xv_max: float
    p_low: float  # Pr - pressure_margin: a measured pressure below is implausible
    p_high: float  # Ps + pressure_margin: a measured pressure above is implausible
    freeze: bool  # freeze_adaptation_on_saturation: hold theta while |xv_raw| > xv_max
    theta_min: tuple[float, ...]
    theta_max: tuple[float, ...]
    theta_init: tuple[float, ...]
    gamma: tuple[float, ...]
    norm_theta_m: float  # ||theta_max - theta_min||


def _eps(table: dict, key: str) -> float | None:
    """Return an optional eps, or None (term is 0) if absent, None or not positive."""
    value = table.get(key)
    if value is None or float(value) <= 0.0:
        return None
    return float(value)


def _law(model: dict) -> _Law:
    """Collect the constants of the law from ``model`` with the project defaults."""
    plant, scaling, ctrl = model["plant"], model["scaling"], model["controller"]
    sc3, sc4 = float(scaling["Sc3"]), float(scaling["Sc4"])
    a1, a2 = float(plant["A1"]), float(plant["A2"])
    kq1 = float(plant["kq1"])
    ps, pr = float(plant["Ps"]), float(plant["Pr"])
    flow_scale = kq1 * sc4 * math.sqrt(sc3)
    spec = ctrl["theta"]
    tmin, tmax, tinit, gamma = [], [], [], []
    for name, nominal in zip(THETA_NAMES, nominal_theta(model), strict=True):
        entry = spec[name]
        tmin.append(float(entry["min"]))
        tmax.append(float(entry["max"]))
        tinit.append(_opt(entry, "init", nominal))
        gamma.append(_opt(entry, "gamma", 0.0))
    c_theta3 = ctrl.get("c_theta3")
    c_theta3 = (1.0,) * N_THETA if c_theta3 is None else tuple(float(c) for c in c_theta3)
    gain_form = ctrl["gain_form"]
    if gain_form not in ("constant", "theorem"):
        msg = f"unknown gain_form {gain_form!r}"
        raise ValueError(msg)
    return _Law(
        a1=a1,
        a2=a2,
        vh1=float(plant["Vh1"]),
        vh2=float(plant["Vh2"]),
        vh=_reference_volume(plant),
        ac=a2 / a1,
        kqc=float(plant["kq2"]) / kq1,
        a1_bar=a1 / flow_scale,
        a2_bar=a2 / flow_scale,
        b_bar=float(plant["b"]) / (sc3 * a1),
        fc_bar=float(plant["Fc"]) / (sc3 * a1),
        ps_bar=ps / sc3,
        pr_bar=pr / sc3,
        sc3=sc3,
        sc4=sc4,
        stroke_min=float(plant["stroke"][0]),
        stroke_max=float(plant["stroke"][1]),
        ts=float(ctrl["Ts"]),
        kp=float(ctrl["kp"]),
        k2=float(ctrl["k2"]),
        k3=float(ctrl["k3"]),
        w2=float(ctrl["w2"]),
        w3=float(ctrl["w3"]),
        theorem=gain_form == "theorem",
        eps2=_eps(ctrl, "eps2"),
        eps3=_eps(ctrl, "eps3"),
        delta_d=_opt(ctrl, "delta_d", 0.0),
        c_theta3=c_theta3,
        v_c=_opt(ctrl, "v_c", 0.01),
        dp_min_bar=_opt(ctrl, "dp_min", 0.01 * (ps - pr)) / sc3,
        xv_max=_opt(ctrl, "xv_max", 10.0),
        p_low=pr - _opt(ctrl, "pressure_margin", 0.05 * (ps - pr)),
        p_high=ps + _opt(ctrl, "pressure_margin", 0.05 * (ps - pr)),
        freeze=bool(ctrl.get("freeze_adaptation_on_saturation", False)),
        theta_min=tuple(tmin),
        theta_max=tuple(tmax),
        theta_init=tuple(tinit),
        gamma=tuple(gamma),
        norm_theta_m=math.sqrt(sum((hi - lo) * (hi - lo) for lo, hi in zip(tmin, tmax, strict=True))),
    )


@dataclass(frozen=True)
class _Alpha2:
    """alpha2 of (10) with its hand-derived partial derivatives."""

    e1: float
    z2: float
    q: float  # first entry of phi2 (12)
    ffc: float  # Ffc_bar(x2)
    k2s1: float
    alpha2: float
    d_x1: float
    d_x2: float
    d_x1d: float
    d_dx1d: float
    d_ddx1d: float
    d_theta: tuple[float, ...]


def _alpha2(law: _Law, y12: tuple[float, float], ref: Sequence[float], th12: tuple[float, float]) -> _Alpha2:
    """Evaluate step 1 of the design, (10)-(12), and the partials of alpha2.

    With y12 = (x1, x2), ref = (x1d, dx1d, ddx1d, ...) and th12 = (th1, th2):

        alpha2 = b_bar*x2 + Ffc_bar(x2) + q - K(q)*z2,
        q      = (dx2eq - th2)/th1                (first entry of phi2, (12))
        K(q)   = k2s1(q)/theta1_min [+ h2(q)^2/(4*eps2*theta1_min)]

    where, in the theorem form, k2s1 = k2 + sum_l (c_phi2_l*gamma_l*phi2_l)^2
    = k2 + a_q*q^2 + a_one, and the eps2 bound is h2 = ||theta_M||*||phi2|| + delta_d
    with ||phi2|| = sqrt(q^2 + 1).

    Chain rule, for every argument v:

        d(alpha2)/dv = [v = x2]*(b_bar + Ffc_bar'(x2)) + G*dq/dv - K*dz2/dv,
        G = 1 - z2*dK/dq   (the sensitivity of alpha2 to q at fixed z2),

    with dz2/dx1 = kp, dz2/dx2 = 1, dz2/dx1d = -kp, dz2/ddx1d = -1 and
    dq/dx2 = -kp/th1, dq/d(dx1d) = kp/th1, dq/d(ddx1d) = 1/th1,
    dq/dth1 = -q/th1, dq/dth2 = -1/th1; all other partials of q and z2 are 0,
    and alpha2 does not depend on th3..th6.
    """
    x1, x2 = y12
    x1d, dx1d, ddx1d = ref[0], ref[1], ref[2]
    th1, th2 = th12
    th1_min = law.theta_min[0]
    kp = law.kp

    # (12): tracking errors and the equivalent acceleration dx2eq
    e1 = x1 - x1d
    z2 = x2 - dx1d + kp * e1
    dx2eq = ddx1d - kp * (x2 - dx1d)
    q = (dx2eq - th2) / th1

    # smooth Coulomb friction Ffc_bar(x2) = Fc/(Sc3*A1)*tanh(x2/v_c) and its slope
    t = math.tanh(x2 / law.v_c)
    ffc = law.fc_bar * t
    dffc_dx2 = law.fc_bar * (1.0 - t * t) / law.v_c

    # k2s1 of (10) and dk2s1/dq
    if law.theorem:
        # c_phi2_l^2 = w2*w3/(2*c_theta3_l); phi2 = [q, 1, 0, 0, 0, 0]
        a_q = law.w2 * law.w3 / (2.0 * law.c_theta3[0]) * law.gamma[0] * law.gamma[0]
        a_one = law.w2 * law.w3 / (2.0 * law.c_theta3[1]) * law.gamma[1] * law.gamma[1]
        k2s1 = law.k2 + a_q * q * q + a_one
        dk2s1_dq = 2.0 * a_q * q
    else:
        k2s1 = law.k2
        dk2s1_dq = 0.0

    # total robust gain K (alpha2s1 + alpha2s2 = -K*z2) and dK/dq
    gain = k2s1 / th1_min
    dgain_dq = dk2s1_dq / th1_min
    if law.eps2 is not None:
        norm_phi2 = math.sqrt(q * q + 1.0)
        bound = law.norm_theta_m * norm_phi2 + law.delta_d  # h2 of (11)
        dbound_dq = law.norm_theta_m * q / norm_phi2
        scale = 4.0 * law.eps2 * th1_min
        gain += bound * bound / scale
        dgain_dq += 2.0 * bound * dbound_dq / scale

    # (10): alpha2 = alpha2a + alpha2s1 + alpha2s2
    alpha2 = law.b_bar * x2 + ffc + q - gain * z2

    sens_q = 1.0 - z2 * dgain_dq  # G
    return _Alpha2(
        e1=e1,
        z2=z2,
        q=q,
        ffc=ffc,
        k2s1=k2s1,
        alpha2=alpha2,
        d_x1=-gain * kp,
        d_x2=law.b_bar + dffc_dx2 - sens_q * kp / th1 - gain,
        d_x1d=gain * kp,
        d_dx1d=sens_q * kp / th1 + gain,
        d_ddx1d=sens_q / th1,
        d_theta=(-sens_q * q / th1, -sens_q / th1, 0.0, 0.0, 0.0, 0.0),
    )


def _nonfinite_result(law: _Law, theta_hat: Sequence[float]) -> dict:
    """Build the result of the NONFINITE_INPUT path (status 1, zero outputs)."""
    theta_next = [
        _clamp(th, lo, hi) if math.isfinite(th) else init
        for th, lo, hi, init in zip(theta_hat, law.theta_min, law.theta_max, law.theta_init, strict=True)
    ]
    result: dict = dict.fromkeys(_SCALAR_OUTPUTS, 0.0)
    result.update(dict.fromkeys(_SCALAR_INTERNALS, math.nan))
    result.update({name: [math.nan] * N_THETA for name in _VECTOR_INTERNALS})
    result["dalpha2_dref"] = [math.nan] * 3
    result["theta_next"] = theta_next
    result["status"] = STATUS_NONFINITE_INPUT
    return result


def _law_outputs(law: _Law, ref: Sequence[float], y: Sequence[float], theta_c: Sequence[float]) -> dict:
    """Evaluate steps 1 and 2, (9)-(19), and the adaptation (8) at a finite point.

    ``theta_c`` is the estimate already clamped to its bounds.  Returns every
    output and internal of :func:`reference_step` except ``xv`` and ``status``.
    """
    dx1d, ddx1d, dddx1d = ref[1], ref[2], ref[3]
    x1, x2, p1, p2 = y
    x3, x4 = p1 / law.sc3, p2 / law.sc3
    th1, th2, th3, th4, th5, th6 = theta_c

    # h1, h2 of (4) at the position clamped to the stroke (safety rule)
    x1_h = _clamp(x1, law.stroke_min, law.stroke_max)
    h1 = law.vh / (law.vh1 + law.a1 * x1_h)
    h2 = law.vh / (law.vh2 - law.a2 * x1_h)

    # step 1, (10)-(12)
    a2s = _alpha2(law, (x1, x2), ref, (th1, th2))
    z2, alpha2 = a2s.z2, a2s.alpha2
    phi2 = [a2s.q, 1.0, 0.0, 0.0, 0.0, 0.0]

    # (9): calculable part of dx2/dt
    load = x3 - law.ac * x4 - law.b_bar * x2 - a2s.ffc  # x3 - Ac*x4 - b_bar*x2 - Ffc_bar
    x2dot_hat = th1 * load + th2

    # (15): calculable part of d(alpha2)/dt; d/dt acts through the reference only
    dalpha2_dt = a2s.d_x1d * dx1d + a2s.d_dx1d * ddx1d + a2s.d_ddx1d * dddx1d
    alpha2dot_c = a2s.d_x1 * x2 + a2s.d_x2 * x2dot_hat + dalpha2_dt

    # z3 = P_L - alpha2 with P_L = x3 - Ac*x4
    z3 = x3 - law.ac * x4 - alpha2

    # (16): model-compensation part alpha3a
    flow_x2 = (law.a1_bar * h1 + law.a2_bar * law.ac * h2) * x2
    leak_tm = (h1 + law.ac * h2) * (x3 - x4)
    leak_1 = h1 * (x3 - law.pr_bar)
    leak_2 = law.ac * h2 * (x4 - law.pr_bar)
    w_ratio = law.w2 / law.w3
    bracket = w_ratio * z2 * th1 - th3 * flow_x2 - th4 * leak_tm - th5 * leak_1 + th6 * leak_2 - alpha2dot_c
    alpha3a = -bracket / th3

    # (18): regressor phi3
    phi3 = [
        w_ratio * z2 - a2s.d_x2 * load,
        -a2s.d_x2,
        -flow_x2 + alpha3a,
        -leak_tm,
        -leak_1,
        leak_2,
    ]

    # (16): k3s1
    k3s1 = law.k3
    if law.theorem:
        for i in range(N_THETA):
            c_phi3_sq = law.w3 * law.w3 / (2.0 * law.c_theta3[i])  # c_phi3_i^2
            grad = a2s.d_theta[i] * law.c_theta3[i]  # d(alpha2)/d(th_i) * c_theta3_i
            adapt = law.gamma[i] * phi3[i]  # gamma_i * phi3_i
            k3s1 += grad * grad + c_phi3_sq * adapt * adapt

    # (16), (17): alpha3 = alpha3a + alpha3s1 + alpha3s2
    th3_min = law.theta_min[2]
    alpha3 = alpha3a - k3s1 * z3 / th3_min
    if law.eps3 is not None:
        norm_phi3 = math.sqrt(sum(p * p for p in phi3))
        bound3 = law.norm_theta_m * norm_phi3 + abs(a2s.d_x2) * law.delta_d  # h3 of (17)
        alpha3 -= bound3 * bound3 * z3 / (4.0 * law.eps3 * th3_min)

    # (5), (19): invert alpha3 = (h1*g3 + Ac*h2*g4)*u on the branch sign(u) = sign(alpha3)
    if alpha3 >= 0.0:
        dp1, dp2 = law.ps_bar - x3, x4 - law.pr_bar
    else:
        dp1, dp2 = x3 - law.pr_bar, law.ps_bar - x4
    g3 = math.sqrt(max(dp1, law.dp_min_bar))
    g4 = law.kqc * math.sqrt(max(dp2, law.dp_min_bar))
    u = alpha3 / (h1 * g3 + law.ac * h2 * g4)

    # (8): tau = tau3 = w2*phi2*z2 + w3*phi3*z3, projection by clamping (explicit Euler)
    tau = [law.w2 * a * z2 + law.w3 * b * z3 for a, b in zip(phi2, phi3, strict=True)]
    theta_next = [
        _clamp(th + law.ts * gam * ta, lo, hi) if gam != 0.0 else th
        for th, gam, ta, lo, hi in zip(theta_c, law.gamma, tau, law.theta_min, law.theta_max, strict=True)
    ]
    # the unclamped updates of the adapted entries: a non-finite one is a numeric fault
    theta_update = [th + law.ts * gam * ta for th, gam, ta in zip(theta_c, law.gamma, tau, strict=True) if gam != 0.0]

    return {
        "xv_raw": law.sc4 * u,
        "e1": a2s.e1,
        "z2": z2,
        "z3": z3,
        "alpha2": alpha2,
        "alpha3": alpha3,
        "theta_next": theta_next,
        "theta_update": theta_update,
        "dalpha2_dx1": a2s.d_x1,
        "dalpha2_dx2": a2s.d_x2,
        "dalpha2_dt": dalpha2_dt,
        "dalpha2_dtheta": list(a2s.d_theta),
        "dalpha2_dref": [a2s.d_x1d, a2s.d_dx1d, a2s.d_ddx1d],
        "alpha2dot_c": alpha2dot_c,
        "x2dot_hat": x2dot_hat,
        "phi2": phi2,
        "phi3": phi3,
        "tau": tau,
        "k2s1": a2s.k2s1,
        "k3s1": k3s1,
        "alpha3a": alpha3a,
        "u": u,
        "h1": h1,
        "h2": h2,
        "g3": g3,
        "g4": g4,
    }


def reference_step(model: dict, ref: Sequence[float], y: Sequence[float], theta_hat: Sequence[float]) -> dict:
    """Evaluate the ARC law once (ARC_SPEC 2) with the safety rules of ARC_SPEC 3.

    Args:
        model: plant, scaling and controller data in SI units.
        ref: (x1d, dx1d, ddx1d, dddx1d) [m, m/s, m/s^2, m/s^3].
        y: measurement (x1, x2, P1, P2) [m, m/s, Pa, Pa].
        theta_hat: the current estimate th1..th6.

    Returns:
        A dict with the outputs ``xv, xv_raw, e1, z2, z3, alpha2, alpha3,
        theta_next, status`` and the internals ``dalpha2_dx1, dalpha2_dx2,
        dalpha2_dt, dalpha2_dtheta, dalpha2_dref`` (the partials of alpha2 with
        respect to x1d, dx1d, ddx1d), ``alpha2dot_c, x2dot_hat, phi2, phi3, tau,
        k2s1, k3s1, alpha3a, u, h1, h2, g3, g4`` (h1, h2 are the chamber
        functions of (4), g3, g4 the floored flow gains of (5)).

    """
    law = _law(model)
    ref = [float(v) for v in ref]
    y = [float(v) for v in y]
    theta_hat = [float(v) for v in theta_hat]
    if len(ref) != N_REF or len(y) != N_MEAS or len(theta_hat) != N_THETA:
        msg = "ref and y need 4 entries, theta_hat 6"
        raise ValueError(msg)

    if not all(math.isfinite(v) for v in (*ref, *y, *theta_hat)):
        return _nonfinite_result(law, theta_hat)

    status = 0
    theta_c = [_clamp(th, lo, hi) for th, lo, hi in zip(theta_hat, law.theta_min, law.theta_max, strict=True)]
    if theta_c != theta_hat:
        status |= STATUS_THETA_CLAMPED
    if y[0] < law.stroke_min or y[0] > law.stroke_max:
        status |= STATUS_STROKE_CLAMP
    if not all(law.p_low <= p <= law.p_high for p in (y[2], y[3])):
        status |= STATUS_PRESSURE_RANGE

    result = _law_outputs(law, ref, y, theta_c)
    checked = (*(result[name] for name in _SCALAR_OUTPUTS[1:]), *result["theta_next"], *result["theta_update"])
    if not all(math.isfinite(v) for v in checked):
        result.update(dict.fromkeys(_SCALAR_OUTPUTS, 0.0))
        result["theta_next"] = list(theta_c)
        result["status"] = STATUS_NUMERIC_FAULT | status
        return result

    saturated = abs(result["xv_raw"]) > law.xv_max
    if status & STATUS_PRESSURE_RANGE or (law.freeze and saturated):
        # regressors from an implausible reading, or a command the valve cannot follow: hold theta
        result["theta_next"] = list(theta_c)
    if saturated:
        status |= STATUS_XV_SATURATED
    result["xv"] = _clamp(result["xv_raw"], -law.xv_max, law.xv_max)
    result["status"] = status
    return result


def paper_model() -> dict:
    """Return the paper's experiment (Section 4) as an SI model dict (ARC_SPEC 4).

    Only theta1 and theta2 are adapted, Gamma = diag(0.01, 0.08); kp = k2 = k3 = 19,
    w2 = w3 = 1, constant robust gains, no eps terms; b = Fc = 0 and no leakage
    in the controller.  Assumed (not in the paper, ARC_SPEC 4): Ps = 1500 psi,
    Pr = 0 (gauge), Ts = 1 ms, xv_max = 10 V, v_c = 0.01 m/s,
    dp_min = 0.01*(Ps - Pr), th1(0) from m = 2200 kg, th2(0) = 0, theta1 bounds
    from m in [1000, 6000] kg, theta2 in [-5, 5] m/s^2, theta3 bounds from
    beta_e in [1e8, 5e8] Pa, stroke [-0.2, 0.2] m.  Also an assumption:
    theta4..theta6 (leakage, not adapted, initial value 0) in [0, 1].
    """
    ps = 1500.0 * PSI
    pr = 0.0
    kq_unit = INCH**3 / math.sqrt(PSI)  # in^3/(s*V*sqrt(psi)) -> m^3/(s*V*sqrt(Pa))
    model: dict = {
        "name": "paper",
        "plant": {
            "A1": 3.1416 * INCH**2,
            "A2": 1.6567 * INCH**2,
            "Vh1": 30.48 * INCH**3,
            "Vh2": 55.33 * INCH**3,
            "kq1": 0.1820 * kq_unit,
            "kq2": 0.1886 * kq_unit,
            "beta_e": 2.71e8,
            "Ps": ps,
            "Pr": pr,
            "m": 2200.0,
            "b": 0.0,
            "Fc": 0.0,
            "Ctm": 0.0,
            "Cem1": 0.0,
            "Cem2": 0.0,
            "stroke": [-0.2, 0.2],
        },
        "scaling": {"Sc3": 2.8085e6, "Sc4": 0.08588},
        "controller": {
            "Ts": 1e-3,
            "kp": 19.0,
            "k2": 19.0,
            "k3": 19.0,
            "w2": 1.0,
            "w3": 1.0,
            "gain_form": "constant",
            "eps2": None,
            "eps3": None,
            "delta_d": 0.0,
            "c_theta3": [1.0] * N_THETA,
            "v_c": 0.01,
            "dp_min": 0.01 * (ps - pr),
            "xv_max": 10.0,
        },
    }
    plant = model["plant"]

    def theta_at(**changes: float) -> list[float]:
        return nominal_theta({**model, "plant": {**plant, **changes}})

    bounds = [
        (theta_at(m=6000.0)[0], theta_at(m=1000.0)[0]),
        (-5.0, 5.0),
        (theta_at(beta_e=1e8)[2], theta_at(beta_e=5e8)[2]),
        (0.0, 1.0),
        (0.0, 1.0),
        (0.0, 1.0),
    ]
    gammas = [0.01, 0.08, 0.0, 0.0, 0.0, 0.0]
    model["controller"]["theta"] = {
        name: {"init": nominal, "min": lo, "max": hi, "gamma": gam}
        for name, nominal, (lo, hi), gam in zip(
            THETA_NAMES, nominal_theta(model), bounds, gammas, strict=True
        )
    }
    return model
