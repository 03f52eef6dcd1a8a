"""Hand-written reference of the valve step (docs/valve_step.md), ARC with the servovalve as step 3.

Written from the specification alone: ARC_SPEC.md sections 1-3 (steps 1 and 2, the safety rules)
and docs/valve_step.md (step 3).  Plain Python floats and ``math`` for every value.  The one hard
part, the calculable rate ``udot_c`` of ``ud = alpha3/G(alpha3)``, is obtained with the small
forward-mode dual-number class :class:`Dual` below: steps 1 and 2 are written once, for any number
type, and evaluated on dual numbers seeded with the rates of docs/valve_step.md section 3.  The
derivatives of alpha2 that step 2 itself needs (alpha2dot_c, d(alpha2)/dx2, d(alpha2)/d(theta))
are taken with a second, nested perturbation, so that udot_c contains the second derivatives of
alpha2 exactly (nested duals with perturbation tags, no numerical differentiation, no algebra
system).  The model dictionary, its defaults and the status bits are those of
:mod:`arc_reference` (its ``_law`` is reused to read the constants of steps 1 and 2).

Model dictionary, beyond arc_reference's:

* ``plant["valve"]``: ``{"order": 1 or 2, "bandwidth": fv [Hz], "zeta": zeta}`` (zeta only for
  order 2).  tau_v = 1/(2*pi*fv) (order 1) or 2*zeta/(2*pi*fv) (order 2).
* ``controller["valve_step"]``: ``{"k4": k4 [1/s] (required, > 0), "w4": w4 (default w3),
  "spool": "estimated" (default) or "measured"}``.

Readings of the specification that are choices (the most literal one is taken each time):

1. ``controller.valve_step: true`` is named as the switch, but k4 has no default; a bare ``true``
   is therefore rejected here (k4 must be given in the table form).
2. A second-order valve needs zeta; its key is not named.  ``plant.valve.zeta`` is used and is
   required for order 2 (no default).
3. theta_hat strictly outside its bounds: the law uses the clamped estimate theta_c (status bit 8,
   as arc_reference).  The derivative in udot_c is taken with respect to theta_c, and the
   projection rule of section 3 is evaluated at theta_c (so at a bound only the outward rate is
   zeroed), which matches the Euler update, whose base is theta_c.  The alternative reading, "a
   clamped quantity has derivative 0 there", would zero the theta rate of any entry given strictly
   outside its bounds; the two differ only for such inputs.
4. The theta rate in udot_c is the projected gamma*tau of section 3 even in a step where the
   adaptation is held (PRESSURE_RANGE, or freeze_adaptation_on_saturation): the page does not
   make the hold part of the rate, and for the freeze it could not without a circle (saturation
   is judged on xv_raw, which contains udot_c).
5. Saturation (status bit 4) and freeze_adaptation_on_saturation are judged on the valve step's
   xv_raw = Sc4*uc ("outputs as ARC's"), not on xv_d.
6. In the fallbacks (non-finite input, numeric fault) xv = 0 but xv_hat_next is the given xv_hat
   clamped (not the spool estimate's decay toward the 0 actually sent), exactly as the page says.
   xv_hat given outside [-xv_max, xv_max] raises no status bit (none is defined for it); a
   measured spool xv_meas is used as it is, unclamped (the page writes xs = xv_meas).
7. |d(alpha2)/dx2| in h3 (eps3 term) is differentiated as the smooth piece picked by the sign of
   d(alpha2)/dx2 (the page lists the branches; abs is treated like them).
8. The cancellation term of step 4 always uses G on alpha3's branch, also when the spool and the
   paper's command have opposite signs (the page derives it for equal signs only).
9. Numeric fault (status 16) covers, besides arc_reference's list, z4, xv_d and xv_hat_next
   ("diagnostics, checked like the others").  Its outputs: xv, xv_raw, e1, z2, z3, alpha2,
   alpha3, z4, xv_d all 0, theta_next the clamped estimate, xv_hat_next the clamped xv_hat.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

try:
    from .arc_reference import (
        N_MEAS,
        N_THETA,
        STATUS_NONFINITE_INPUT,
        STATUS_NUMERIC_FAULT,
        STATUS_PRESSURE_RANGE,
        STATUS_STROKE_CLAMP,
        STATUS_THETA_CLAMPED,
        STATUS_XV_SATURATED,
        _clamp,
        _law,
        _Law,
    )
except ImportError:  # imported as a top-level module
    from arc_reference import (  # type: ignore[no-redef]
        N_MEAS,
        N_THETA,
        STATUS_NONFINITE_INPUT,
        STATUS_NUMERIC_FAULT,
        STATUS_PRESSURE_RANGE,
        STATUS_STROKE_CLAMP,
        STATUS_THETA_CLAMPED,
        STATUS_XV_SATURATED,
        _clamp,
        _law,
        _Law,
    )

if TYPE_CHECKING:
    from collections.abc import Sequence

N_REF_VALVE = 5  # x1d, dx1d, ddx1d, dddx1d, ddddx1d

#: the outputs docs/valve_step.md names (scalars), zero in a fallback
SCALAR_OUTPUTS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3", "z4", "xv_d")
_SCALAR_INTERNALS = (
    "ud",
    "udot_c",
    "G",
    "us",
    "uc",
    "xs",
    "x2dot_hat",
    "x3dot_hat",
    "x4dot_hat",
    "alpha2dot_c",
    "dalpha2_dx2",
    "k2s1",
    "k3s1",
    "alpha3a",
    "h1",
    "h2",
)
_VECTOR_INTERNALS = ("dalpha2_dtheta", "phi2", "phi3", "tau", "theta_rate")


# --------------------------------------------------------------------------------------------
# forward-mode dual numbers with perturbation tags (nesting allowed)
# --------------------------------------------------------------------------------------------

_TAGS = itertools.count(1)


class Dual:
    """A value with one directional derivative: ``v + d*eps`` with ``eps**2 = 0``.

    ``v`` and ``d`` may themselves be Duals of an earlier (smaller) tag: that is a nested
    perturbation.  A Dual of a smaller tag met in an operation is a constant for this one; one
    of a larger tag is handled by that operand (its components may hold this perturbation).
    """

    __slots__ = ("d", "tag", "v")

    def __init__(self, v: Any, d: Any, tag: int) -> None:
        self.v = v
        self.d = d
        self.tag = tag

    def _outer(self, other: Any) -> bool:
        return isinstance(other, Dual) and other.tag > self.tag

    def _split(self, other: Any) -> tuple[Any, Any]:
        if isinstance(other, Dual) and other.tag == self.tag:
            return other.v, other.d
        return other, 0.0

    def __add__(self, other: Any) -> Any:
        if self._outer(other):  # Python does not try the reflected method of the same type
            return other.__radd__(self)
        ov, od = self._split(other)
        return Dual(self.v + ov, self.d + od, self.tag)

    __radd__ = __add__

    def __sub__(self, other: Any) -> Any:
        if self._outer(other):  # Python does not try the reflected method of the same type
            return other.__rsub__(self)
        ov, od = self._split(other)
        return Dual(self.v - ov, self.d - od, self.tag)

    def __rsub__(self, other: Any) -> Any:
        ov, od = self._split(other)
        return Dual(ov - self.v, od - self.d, self.tag)

    def __mul__(self, other: Any) -> Any:
        if self._outer(other):  # Python does not try the reflected method of the same type
            return other.__rmul__(self)
        ov, od = self._split(other)
        return Dual(self.v * ov, self.d * ov + self.v * od, self.tag)

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Any:
        if self._outer(other):  # Python does not try the reflected method of the same type
            return other.__rtruediv__(self)
        ov, od = self._split(other)
        q = self.v / ov
        return Dual(q, (self.d - q * od) / ov, self.tag)

    def __rtruediv__(self, other: Any) -> Any:
        ov, od = self._split(other)
        q = ov / self.v
        return Dual(q, (od - q * self.d) / self.v, self.tag)

    def __neg__(self) -> Dual:
        return Dual(-self.v, -self.d, self.tag)

    def __pos__(self) -> Dual:
        return self

    def __repr__(self) -> str:
        return f"Dual({self.v!r}, {self.d!r}, tag={self.tag})"


def value(x: Any) -> float:
    """The plain float inside a (possibly nested) Dual."""
    while isinstance(x, Dual):
        x = x.v
    return x


def derivative(x: Any, tag: int) -> Any:
    """The eps part of ``x`` for perturbation ``tag`` (0 where ``x`` does not depend on it)."""
    if isinstance(x, Dual) and x.tag == tag:
        return x.d
    return 0.0


def _sqrt(x: Any) -> Any:
    if isinstance(x, Dual):
        s = _sqrt(x.v)
        return Dual(s, x.d / (2.0 * s), x.tag)
    return math.sqrt(x)


def _tanh(x: Any) -> Any:
    if isinstance(x, Dual):
        t = _tanh(x.v)
        return Dual(t, x.d * (1.0 - t * t), x.tag)
    return math.tanh(x)


def _abs(x: Any) -> Any:
    """|x| as the smooth piece picked by the sign of x."""
    return x if value(x) >= 0.0 else -x


def _floor(x: Any, lo: float) -> Any:
    """max(x, lo) with derivative 0 where floored; a NaN passes (as ``max(x, lo)``)."""
    return lo if value(x) < lo else x


def _clamp_piece(x: Any, lo: float, hi: float) -> Any:
    """clamp(x, lo, hi) with derivative 0 where clamped."""
    v = value(x)
    if v < lo:
        return lo
    if v > hi:
        return hi
    return x


# --------------------------------------------------------------------------------------------
# steps 1 and 2 (ARC_SPEC 2), for any number type
# --------------------------------------------------------------------------------------------


def _alpha2(law: _Law, x1: Any, x2: Any, x1d: Any, dx1d: Any, ddx1d: Any, th1: Any, th2: Any) -> tuple:
    """Step 1: return (alpha2, e1, z2, q, ffc) exactly as ARC_SPEC 2 writes them."""
    kp = law.kp
    e1 = x1 - x1d
    z2 = x2 - dx1d + kp * e1
    dx2eq = ddx1d - kp * (x2 - dx1d)
    q = (dx2eq - th2) / th1
    ffc = law.fc_bar * _tanh(x2 / law.v_c)
    alpha2a = law.b_bar * x2 + ffc + q
    phi2 = (q, 1.0, 0.0, 0.0, 0.0, 0.0)
    k2s1: Any = law.k2
    if law.theorem:
        for l in range(N_THETA):  # noqa: E741  (the spec's index)
            c_phi2 = math.sqrt(law.w2 * law.w3 / (2.0 * law.c_theta3[l]))
            term = c_phi2 * law.gamma[l] * phi2[l]
            k2s1 = k2s1 + term * term
    th1_min = law.theta_min[0]
    alpha2 = alpha2a - k2s1 * z2 / th1_min
    if law.eps2 is not None:
        norm_phi2 = _sqrt(q * q + 1.0)
        h2b = law.norm_theta_m * norm_phi2 + law.delta_d
        alpha2 = alpha2 - h2b * h2b * z2 / (4.0 * law.eps2 * th1_min)
    return alpha2, e1, z2, q, ffc, k2s1


def _alpha2_directional(law: _Law, point: Sequence[Any], direction: Sequence[Any]) -> Any:
    """d(alpha2) along ``direction`` at ``point`` = (x1, x2, x1d, dx1d, ddx1d, th1, th2).

    A fresh perturbation is seeded on top of whatever ``point`` and ``direction`` carry.
    """
    tag = next(_TAGS)
    args = [Dual(p, d, tag) for p, d in zip(point, direction, strict=True)]
    return derivative(_alpha2(law, *args)[0], tag)


def alpha2_gradient(model: dict, x1: float, x2: float, ref: Sequence[float], th12: Sequence[float]) -> dict:
    """alpha2 and its first partials by dual numbers (for the self-checks).

    Keys: alpha2, d_x1, d_x2, d_x1d, d_dx1d, d_ddx1d, d_theta1, d_theta2.
    """
    law = _law(model)
    point = (x1, x2, ref[0], ref[1], ref[2], th12[0], th12[1])
    names = ("d_x1", "d_x2", "d_x1d", "d_dx1d", "d_ddx1d", "d_theta1", "d_theta2")
    out = {"alpha2": _alpha2(law, *point)[0]}
    for i, name in enumerate(names):
        seed = [0.0] * len(point)
        seed[i] = 1.0
        out[name] = _alpha2_directional(law, point, seed)
    return out


@dataclass
class _Core:
    """Steps 1, 2 and the virtual control ud of step 3 (values of any number type)."""

    e1: Any
    z2: Any
    z3: Any
    alpha2: Any
    alpha3: Any
    alpha3a: Any
    ud: Any
    G: Any
    h1: Any
    h2: Any
    x2dot_hat: Any
    alpha2dot_c: Any
    dalpha2_dx2: Any
    dalpha2_dtheta: list
    k2s1: Any
    k3s1: Any
    phi2: list
    phi3: list


def _core(law: _Law, x1: Any, x2: Any, x3: Any, x4: Any, r: Sequence[Any], th: Sequence[Any]) -> _Core:
    """ARC_SPEC 2 steps 1-2 and ud = alpha3/G(alpha3) (valve_step.md 3.1).

    ``r`` = (x1d, dx1d, ddx1d, dddx1d); ``th`` the (clamped) estimate.  Every branch is taken
    on the plain value; a floored or clamped quantity is a constant (derivative 0).
    """
    th1, th2, th3, th4, th5, th6 = th
    ac = law.ac

    # h1, h2 at the position clamped to the stroke (ARC_SPEC 3)
    x1h = _clamp_piece(x1, law.stroke_min, law.stroke_max)
    h1 = law.vh / (law.vh1 + law.a1 * x1h)
    h2 = law.vh / (law.vh2 - law.a2 * x1h)

    # step 1
    alpha2, e1, z2, q, ffc, k2s1 = _alpha2(law, x1, x2, r[0], r[1], r[2], th1, th2)
    phi2 = [q, 1.0, 0.0, 0.0, 0.0, 0.0]

    # step 2: the calculable part of dx2/dt and of d(alpha2)/dt (theta held)
    load = x3 - ac * x4 - law.b_bar * x2 - ffc
    x2dot_hat = th1 * load + th2
    point = (x1, x2, r[0], r[1], r[2], th1, th2)
    alpha2dot_c = _alpha2_directional(law, point, (x2, x2dot_hat, r[1], r[2], r[3], 0.0, 0.0))
    d_x2 = _alpha2_directional(law, point, (0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    d_th = [
        _alpha2_directional(law, point, (0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)),
        _alpha2_directional(law, point, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
        0.0,  # alpha2 does not depend on th3..th6
        0.0,
        0.0,
        0.0,
    ]

    z3 = x3 - ac * x4 - alpha2
    w_ratio = law.w2 / law.w3
    flow = (law.a1_bar * h1 + law.a2_bar * ac * h2) * x2
    leak_tm = (h1 + ac * h2) * (x3 - x4)
    leak_1 = h1 * (x3 - law.pr_bar)
    leak_2 = ac * h2 * (x4 - law.pr_bar)
    alpha3a = -(1.0 / th3) * (
        w_ratio * z2 * th1 - th3 * flow - th4 * leak_tm - th5 * leak_1 + th6 * leak_2 - alpha2dot_c
    )
    phi3 = [
        w_ratio * z2 - d_x2 * load,
        -d_x2,
        -flow + alpha3a,
        -leak_tm,
        -leak_1,
        leak_2,
    ]
    k3s1: Any = law.k3
    if law.theorem:
        for l in range(N_THETA):  # noqa: E741
            grad = d_th[l] * law.c_theta3[l]
            c_phi3 = math.sqrt(law.w3 * law.w3 / (2.0 * law.c_theta3[l]))
            term = c_phi3 * law.gamma[l] * phi3[l]
            k3s1 = k3s1 + grad * grad + term * term
    th3_min = law.theta_min[2]
    alpha3 = alpha3a - k3s1 * z3 / th3_min
    if law.eps3 is not None:
        norm_phi3 = _sqrt(sum((p * p for p in phi3), 0.0))
        h3b = law.norm_theta_m * norm_phi3 + _abs(d_x2) * law.delta_d
        alpha3 = alpha3 - h3b * h3b * z3 / (4.0 * law.eps3 * th3_min)

    # step 3.1: G on alpha3's branch of (5), floored; ud = alpha3/G
    if value(alpha3) >= 0.0:
        dp1, dp2 = law.ps_bar - x3, x4 - law.pr_bar
    else:
        dp1, dp2 = x3 - law.pr_bar, law.ps_bar - x4
    g3 = _sqrt(_floor(dp1, law.dp_min_bar))
    g4 = law.kqc * _sqrt(_floor(dp2, law.dp_min_bar))
    gain = h1 * g3 + ac * h2 * g4
    ud = alpha3 / gain
    return _Core(
        e1=e1,
        z2=z2,
        z3=z3,
        alpha2=alpha2,
        alpha3=alpha3,
        alpha3a=alpha3a,
        ud=ud,
        G=gain,
        h1=h1,
        h2=h2,
        x2dot_hat=x2dot_hat,
        alpha2dot_c=alpha2dot_c,
        dalpha2_dx2=d_x2,
        dalpha2_dtheta=d_th,
        k2s1=k2s1,
        k3s1=k3s1,
        phi2=phi2,
        phi3=phi3,
    )


# --------------------------------------------------------------------------------------------
# the valve step
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ValveSettings:
    """Constants of step 3 read from the model dictionary."""

    k4: float
    w4: float
    spool: str  # "estimated" or "measured"
    tau_v: float  # first-order time constant of the valve [s]


def valve_settings(model: dict) -> ValveSettings:
    """Read ``controller.valve_step`` and ``plant.valve`` (see the module docstring)."""
    ctrl, plant = model["controller"], model["plant"]
    table = ctrl.get("valve_step")
    if not isinstance(table, dict):
        msg = "controller.valve_step must be a table {k4, w4, spool} (k4 has no default)"
        raise ValueError(msg)
    if table.get("k4") is None or not float(table["k4"]) > 0.0:
        msg = "controller.valve_step.k4 > 0 is required"
        raise ValueError(msg)
    w4 = table.get("w4")
    w4 = float(ctrl["w3"]) if w4 is None else float(w4)
    if not w4 > 0.0:
        msg = "controller.valve_step.w4 must be > 0"
        raise ValueError(msg)
    spool = table.get("spool") or "estimated"
    if spool not in ("estimated", "measured"):
        msg = f"unknown valve_step.spool {spool!r}"
        raise ValueError(msg)
    valve = plant["valve"]
    order = int(valve.get("order", 1))
    omega_v = 2.0 * math.pi * float(valve["bandwidth"])
    if order == 1:
        tau_v = 1.0 / omega_v
    elif order == 2:
        tau_v = 2.0 * float(valve["zeta"]) / omega_v
    else:
        msg = f"valve order {order} (1 or 2)"
        raise ValueError(msg)
    return ValveSettings(k4=float(table["k4"]), w4=w4, spool=spool, tau_v=tau_v)


def _flow_rates(law: _Law, x2: float, x3: float, x4: float, h1: float, h2: float, us: float, th) -> tuple:
    """valve_step.md 3.3: dx3_hat, dx4_hat from model (6) with theta_hat and the spool us."""
    if us >= 0.0:
        dp1, dp2 = law.ps_bar - x3, x4 - law.pr_bar
    else:
        dp1, dp2 = x3 - law.pr_bar, law.ps_bar - x4
    g3s = math.sqrt(max(dp1, law.dp_min_bar))
    g4s = law.kqc * math.sqrt(max(dp2, law.dp_min_bar))
    _, _, th3, th4, th5, th6 = th
    x3dot = h1 * (th3 * (-law.a1_bar * x2 + g3s * us) - th4 * (x3 - x4) - th5 * (x3 - law.pr_bar))
    x4dot = h2 * (th3 * (law.a2_bar * x2 - g4s * us) + th4 * (x3 - x4) - th6 * (x4 - law.pr_bar))
    return x3dot, x4dot


def _fallback(law: _Law, valve: ValveSettings, theta_next: list, xv_hat: float | None, status: int) -> dict:
    """Outputs replaced (ARC_SPEC 3, valve_step.md Safety): zeros, pinned states, NaN internals."""
    result: dict = dict.fromkeys(SCALAR_OUTPUTS, 0.0)
    result.update(dict.fromkeys(_SCALAR_INTERNALS, math.nan))
    result.update({name: [math.nan] * N_THETA for name in _VECTOR_INTERNALS})
    result["tau_v"] = valve.tau_v
    result["theta_next"] = theta_next
    if valve.spool == "estimated":
        assert xv_hat is not None
        result["xv_hat_next"] = _clamp(xv_hat, -law.xv_max, law.xv_max) if math.isfinite(xv_hat) else 0.0
    else:
        result["xv_hat_next"] = None
    result["status"] = status
    return result


def reference_valve_step(
    model: dict,
    ref: Sequence[float],
    y: Sequence[float],
    theta_hat: Sequence[float],
    xv_hat: float | None = None,
) -> dict:
    """Evaluate ARC with the valve step once (docs/valve_step.md, ARC_SPEC 2-3).

    Args:
        model: arc_reference's SI model dict plus ``plant.valve`` and ``controller.valve_step``.
        ref: (x1d, dx1d, ddx1d, dddx1d, ddddx1d) [m, m/s, ..., m/s^4].
        y: (x1, x2, P1, P2) [m, m/s, Pa, Pa], plus xv_meas [V] last for a measured spool.
        theta_hat: the estimate th1..th6.
        xv_hat: the spool estimate [V] (estimated spool only; its initial value is 0).

    Returns:
        A dict with the outputs ``xv, xv_raw, e1, z2, z3, alpha2, alpha3, z4, xv_d, theta_next,
        xv_hat_next, status`` (xv_hat_next None for a measured spool) and the internals ``ud,
        udot_c, G, us, uc, xs, tau_v, x2dot_hat, x3dot_hat, x4dot_hat, alpha2dot_c, dalpha2_dx2,
        dalpha2_dtheta, k2s1, k3s1, alpha3a, h1, h2, phi2, phi3, tau, theta_rate`` (NaN in a
        fallback).  ``udot_c`` is the calculable rate of ud (valve_step.md 3.3), ``theta_rate``
        the projected rate used in it.
    """
    law = _law(model)
    valve = valve_settings(model)
    ref = [float(v) for v in ref]
    y = [float(v) for v in y]
    theta_hat = [float(v) for v in theta_hat]
    n_meas = N_MEAS + (1 if valve.spool == "measured" else 0)
    if len(ref) != N_REF_VALVE or len(y) != n_meas or len(theta_hat) != N_THETA:
        msg = f"ref needs 5 entries, y {n_meas}, theta_hat 6"
        raise ValueError(msg)
    if valve.spool == "estimated":
        if xv_hat is None:
            msg = "an estimated spool needs xv_hat"
            raise ValueError(msg)
        xv_hat = float(xv_hat)
        state_inputs = [xv_hat]
    else:
        if xv_hat is not None:
            msg = "a measured spool has no xv_hat"
            raise ValueError(msg)
        state_inputs = []

    # ARC_SPEC 3: any non-finite input
    if not all(math.isfinite(v) for v in (*ref, *y, *theta_hat, *state_inputs)):
        theta_next = [
            _clamp(th, lo, hi) if math.isfinite(th) else init
            for th, lo, hi, init in zip(theta_hat, law.theta_min, law.theta_max, law.theta_init, strict=True)
        ]
        return _fallback(law, valve, theta_next, xv_hat, STATUS_NONFINITE_INPUT)

    status = 0
    theta_c = [_clamp(th, lo, hi) for th, lo, hi in zip(theta_hat, law.theta_min, law.theta_max, strict=True)]
    if theta_c != theta_hat:
        status |= STATUS_THETA_CLAMPED
    if y[0] < law.stroke_min or y[0] > law.stroke_max:
        status |= STATUS_STROKE_CLAMP
    if not all(law.p_low <= p <= law.p_high for p in (y[2], y[3])):
        status |= STATUS_PRESSURE_RANGE

    try:
        result = _evaluate(law, valve, ref, y, theta_c, xv_hat)
    except (ZeroDivisionError, OverflowError, ValueError):
        result = None
    checked_names = (*SCALAR_OUTPUTS[1:], "xv_hat_next")
    if result is None or not all(
        v is None or math.isfinite(v)
        for v in (
            *(result[name] for name in checked_names),
            *result["theta_next"],
            *result["theta_update"],
        )
    ):
        return _fallback(law, valve, list(theta_c), xv_hat, STATUS_NUMERIC_FAULT | status)

    saturated = abs(result["xv_raw"]) > law.xv_max
    if status & STATUS_PRESSURE_RANGE or (law.freeze and saturated):
        result["theta_next"] = list(theta_c)
    if saturated:
        status |= STATUS_XV_SATURATED
    del result["theta_update"]
    result["status"] = status
    return result


def _evaluate(
    law: _Law,
    valve: ValveSettings,
    ref: list[float],
    y: list[float],
    theta_c: list[float],
    xv_hat: float | None,
) -> dict:
    """The law at a finite point (theta_c clamped); the caller applies the safety rules."""
    x1, x2, p1, p2 = y[:4]
    x3, x4 = p1 / law.sc3, p2 / law.sc3
    xs = _clamp(xv_hat, -law.xv_max, law.xv_max) if valve.spool == "estimated" else y[4]
    us = xs / law.sc4

    # steps 1-2 and ud at the plain values
    base = _core(law, x1, x2, x3, x4, ref[:4], theta_c)
    z2, z3 = base.z2, base.z3
    h1, h2 = base.h1, base.h2

    # adaptation (8), unchanged: tau and the projected rate used in udot_c
    tau = [law.w2 * a * z2 + law.w3 * b * z3 for a, b in zip(base.phi2, base.phi3, strict=True)]
    theta_rate = []
    for th, gam, ta, lo, hi in zip(theta_c, law.gamma, tau, law.theta_min, law.theta_max, strict=True):
        rate = 0.0 if gam == 0.0 else gam * ta
        if (th >= hi and rate > 0.0) or (th <= lo and rate < 0.0):
            rate = 0.0
        theta_rate.append(rate)
    theta_next = [
        _clamp(th + law.ts * gam * ta, lo, hi) if gam != 0.0 else th
        for th, gam, ta, lo, hi in zip(theta_c, law.gamma, tau, law.theta_min, law.theta_max, strict=True)
    ]
    theta_update = [
        th + law.ts * gam * ta for th, gam, ta in zip(theta_c, law.gamma, tau, strict=True) if gam != 0.0
    ]

    # step 3.3: the calculable rates, then ud on duals seeded with them
    x2dot = base.x2dot_hat
    x3dot, x4dot = _flow_rates(law, x2, x3, x4, h1, h2, us, theta_c)
    tag = next(_TAGS)
    seeded = _core(
        law,
        Dual(x1, x2, tag),
        Dual(x2, x2dot, tag),
        Dual(x3, x3dot, tag),
        Dual(x4, x4dot, tag),
        [Dual(ref[j], ref[j + 1], tag) for j in range(4)],
        [Dual(th, rate, tag) for th, rate in zip(theta_c, theta_rate, strict=True)],
    )
    udot_c = derivative(seeded.ud, tag)
    ud = base.ud
    for plain, dual in ((ud, seeded.ud), (base.alpha3, seeded.alpha3)):
        # the same arithmetic on the values, so the same piece: anything else is a bug here
        if math.isfinite(plain) and value(dual) != plain:
            msg = "dual evaluation differs from the plain one"
            raise RuntimeError(msg)

    # steps 3.2, 3.4-3.6
    z4 = us - ud
    gain = base.G
    uc = us + valve.tau_v * (udot_c - valve.k4 * z4 - (law.w3 / valve.w4) * theta_c[2] * gain * z3)
    xv_raw = law.sc4 * uc
    xv = _clamp(xv_raw, -law.xv_max, law.xv_max)
    xv_hat_next = xv + (xs - xv) * math.exp(-law.ts / valve.tau_v) if valve.spool == "estimated" else None

    return {
        "xv": xv,
        "xv_raw": xv_raw,
        "e1": base.e1,
        "z2": z2,
        "z3": z3,
        "alpha2": base.alpha2,
        "alpha3": base.alpha3,
        "z4": z4,
        "xv_d": law.sc4 * ud,
        "theta_next": theta_next,
        "theta_update": theta_update,
        "xv_hat_next": xv_hat_next,
        "ud": ud,
        "udot_c": udot_c,
        "G": gain,
        "us": us,
        "uc": uc,
        "xs": xs,
        "tau_v": valve.tau_v,
        "x2dot_hat": x2dot,
        "x3dot_hat": x3dot,
        "x4dot_hat": x4dot,
        "alpha2dot_c": base.alpha2dot_c,
        "dalpha2_dx2": base.dalpha2_dx2,
        "dalpha2_dtheta": list(base.dalpha2_dtheta),
        "k2s1": base.k2s1,
        "k3s1": base.k3s1,
        "alpha3a": base.alpha3a,
        "h1": h1,
        "h2": h2,
        "phi2": list(base.phi2),
        "phi3": list(base.phi3),
        "tau": tau,
        "theta_rate": theta_rate,
    }
