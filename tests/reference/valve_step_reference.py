"""Hand-written reference of the valve step (docs/valve_step.md): ARC with the servovalve as step 3,
and with a second-order valve also step 4.

Written from the specification alone: ARC_SPEC.md sections 1-3 (steps 1 and 2, the safety rules)
and docs/valve_step.md (steps 3 and 4).  Plain Python floats and ``math`` for every value.  The
hard parts, the calculable rates ``udot_c`` of ``ud = alpha3/G(alpha3)`` and ``alpha4dot_c`` of
``alpha4 = udot_c - k4*z4 - (w3/w4)*th3*G*z3``, are obtained with the small forward-mode
dual-number class :class:`Dual` below: steps 1-3 are written once, for any number type, and
evaluated on dual numbers seeded with the rates of docs/valve_step.md 3.3 (and 4.2).  The
derivatives of alpha2 that step 2 itself needs (alpha2dot_c, d(alpha2)/dx2, d(alpha2)/d(theta))
are taken with a nested perturbation, udot_c with a second one on top of the point, and
alpha4dot_c with a third one on top of that (alpha4 contains udot_c, a first derivative of ud,
which contains alpha2dot_c, a first derivative of alpha2): so alpha4dot_c contains the third
derivatives of alpha2 exactly (nested duals with perturbation tags, no numerical
differentiation, no algebra system).  The spool estimate's transition matrix expm(A*Ts) of a
second-order valve is written in closed form (:func:`spool_transition`).  The model dictionary,
its defaults and the status bits are those of :mod:`arc_reference` (its ``_law`` is reused to
read the constants of steps 1 and 2).

Model dictionary, beyond arc_reference's:

* ``plant["valve"]``: ``{"order": 1 or 2, "bandwidth": fv [Hz], "zeta": zeta}`` (zeta, the page's
  ``plant.valve.damping``, only for order 2).  omega_v = 2*pi*fv; tau_v = 1/omega_v (order 1).
* ``controller["valve_step"]``: ``{"k4": k4 [1/s] (required, > 0), "w4": w4 (default w3),
  "k5": k5 [1/s] (required with order 2, refused with order 1), "w5": w5 (default w4), "spool":
  "estimated" (default) or "measured" (refused with order 2)}``.  A key given as None is absent.

Calling convention (:func:`reference_valve_step`): ``ref`` has 5 entries (x1d..x1d(4)) with a
first-order valve and 6 (..x1d(5)) with a second-order one; an estimated spool's ``xv_hat`` is a
number with order 1 and the pair (xs_hat [V], dxs_hat [V/s]) with order 2, and ``xv_hat_next``
likewise.  The outputs add ``alpha4`` (both orders) and ``z5`` (order 2; None with order 1).

Readings of the specification that are choices (the most literal one is taken each time):

1. ``controller.valve_step: true`` is named as the switch, but k4 has no default; a bare ``true``
   is therefore rejected here (k4 must be given in the table form).
2. A second-order valve needs zeta; the page's key is ``plant.valve.damping``; this dictionary
   keeps its own name ``zeta``, required for order 2 (no default).
3. theta_hat strictly outside its bounds: the law uses the clamped estimate theta_c (status bit 8,
   as arc_reference).  The derivatives in udot_c and alpha4dot_c are taken with respect to
   theta_c, and the projection rule of 3.3 is evaluated at theta_c (so at a bound only the
   outward rate is zeroed), which matches the Euler update, whose base is theta_c.  The
   alternative reading, "a clamped quantity has derivative 0 there", would zero the theta rate of
   any entry given strictly outside its bounds; the two differ only for such inputs.
4. The theta rate in udot_c (and alpha4dot_c) is the projected gamma*tau of 3.3 even in a step
   where the adaptation is held (PRESSURE_RANGE, or freeze_adaptation_on_saturation): the page
   does not make the hold part of the rate, and for the freeze it could not without a circle
   (saturation is judged on xv_raw, which contains the rates).
5. Saturation (status bit 4) and freeze_adaptation_on_saturation are judged on the valve step's
   xv_raw = Sc4*uc ("outputs as ARC's"), not on xv_d; so with either valve order.
6. In the fallbacks (non-finite input, numeric fault) xv = 0 and xv_hat_next is the spool
   estimate's response to that 0 over one sample (3.6 with xv = 0: xs*exp(-Ts/tau_v), or
   phi*(xs, dxs)), from the given xv_hat clamped entry by entry: each entry clamped to its own
   bound, 0 only where that entry is not finite (a non-finite dxs_hat does not zero a finite
   xs_hat); each entry of the result clamped again.  xv_hat given outside its
   bounds raises no status bit (none is defined for it); a measured spool xv_meas is used as it
   is, unclamped (the page writes xs = xv_meas).
7. |d(alpha2)/dx2| in h3 (eps3 term) is differentiated as the smooth piece picked by the sign of
   d(alpha2)/dx2 (the page lists the branches; abs is treated like them).
8. The cancellation term of 3.4 always uses G on alpha3's branch, also when the spool and the
   paper's command have opposite signs (the page derives it for equal signs only).
9. Numeric fault (status 16) covers, besides arc_reference's list, z4, xv_d, alpha4, z5 and
   every entry of xv_hat_next ("diagnostics, checked like the others").  Its outputs: xv, xv_raw,
   e1, z2, z3, alpha2, alpha3, z4, xv_d, alpha4 (and z5) all 0, theta_next the clamped estimate,
   xv_hat_next as in 6.
10. alpha4dot_c (4.2) differentiates alpha4 as the function of the point it is: udot_c inside it
    is seeded with the rates of 3.3, which are themselves functions of the point (x2dot_hat of
    x2..x4 and theta, x3dot_hat and x4dot_hat of x1..x4, theta and us, the projected gamma*tau of
    every state, the reference and theta), and those dependences are differentiated too.  On the
    piece where the projection zeroes a rate that rate is a constant 0.  The sign branch of (5)
    in x3dot_hat, x4dot_hat (by us >= 0) and their dp_min floors are pieces like the others.
11. w5 given with a first-order valve is accepted (> 0 checked) and unused: the page refuses only
    k5 there (so that a parser that fills w5 with its default w4 for either order is accepted).
12. The order-1 update is also clamped to [-xv_max, xv_max] ("each entry then clamped"); it is a
    convex combination of two values inside the bounds, so this changes nothing but rounding at
    the bound.  The order-2 update starts from the clamped state (xs, dxs), like order 1's.
13. The dxs_hat bound 2*omega_v*xv_max uses omega_v = 2*pi*fv [rad/s], so it is in V/s.
14. The previous version of this reference stepped a second-order valve as the first-order lag
    tau_v = 2*zeta/omega_v; the revised page gives it step 4 instead, so tau_v is None there and a
    measured spool is refused.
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

N_REF_VALVE = 5  # x1d, dx1d, ddx1d, dddx1d, ddddx1d (a second-order valve adds dddddx1d)

#: the outputs docs/valve_step.md names (scalars), zero in a fallback: first-order valve ...
SCALAR_OUTPUTS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3", "z4", "xv_d", "alpha4")
#: ... and second-order valve (step 4 adds z5)
SCALAR_OUTPUTS_ORDER2 = (*SCALAR_OUTPUTS, "z5")
#: internals of step 4 (None with a first-order valve)
_ORDER2_INTERNALS = ("dxs", "vs", "alpha4dot_c")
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
    """Constants of steps 3 and 4 read from the model dictionary."""

    k4: float
    w4: float
    spool: str  # "estimated" or "measured"
    order: int  # 1 or 2
    omega_v: float  # 2*pi*fv [rad/s]
    tau_v: float | None  # first-order time constant 1/omega_v [s] (order 1; None for order 2)
    zeta: float | None = None  # damping (order 2)
    k5: float | None = None  # step 4 gain [1/s] (order 2)
    w5: float | None = None  # step 4 weight (order 2)


def _positive(table: dict, key: str, default: float | None = None) -> float | None:
    raw = table.get(key)
    if raw is None:
        return default
    number = float(raw)
    if not number > 0.0:
        msg = f"controller.valve_step.{key} must be > 0"
        raise ValueError(msg)
    return number


def valve_settings(model: dict) -> ValveSettings:
    """Read ``controller.valve_step`` and ``plant.valve`` (see the module docstring)."""
    ctrl, plant = model["controller"], model["plant"]
    table = ctrl.get("valve_step")
    if not isinstance(table, dict):
        msg = "controller.valve_step must be a table {k4, w4, k5, w5, spool} (k4 has no default)"
        raise ValueError(msg)
    if table.get("k4") is None or not float(table["k4"]) > 0.0:
        msg = "controller.valve_step.k4 > 0 is required"
        raise ValueError(msg)
    k4 = float(table["k4"])
    w4 = _positive(table, "w4", float(ctrl["w3"]))
    assert w4 is not None
    spool = table.get("spool") or "estimated"
    if spool not in ("estimated", "measured"):
        msg = f"unknown valve_step.spool {spool!r}"
        raise ValueError(msg)
    valve = plant["valve"]
    order = int(valve.get("order", 1))
    omega_v = 2.0 * math.pi * float(valve["bandwidth"])
    if order == 1:
        if table.get("k5") is not None:
            msg = "controller.valve_step.k5 is for a second-order valve (refused with order 1)"
            raise ValueError(msg)
        _positive(table, "w5")  # accepted and unused (reading 11)
        return ValveSettings(k4=k4, w4=w4, spool=spool, order=1, omega_v=omega_v, tau_v=1.0 / omega_v)
    if order != 2:
        msg = f"valve order {order} (1 or 2)"
        raise ValueError(msg)
    if spool == "measured":
        msg = "a measured spool with a second-order valve: the spool's rate is not measured (use spool: estimated)"
        raise ValueError(msg)
    if valve.get("zeta") is None or not float(valve["zeta"]) > 0.0:
        msg = "a second-order valve needs plant.valve.zeta > 0"
        raise ValueError(msg)
    k5 = _positive(table, "k5")
    if k5 is None:
        msg = "controller.valve_step.k5 > 0 is required with a second-order valve"
        raise ValueError(msg)
    w5 = _positive(table, "w5", w4)
    return ValveSettings(
        k4=k4,
        w4=w4,
        spool=spool,
        order=2,
        omega_v=omega_v,
        tau_v=None,
        zeta=float(valve["zeta"]),
        k5=k5,
        w5=w5,
    )


def n_ref(model: dict) -> int:
    """Reference entries the step takes: 5 (x1d..x1d(4)), 6 with a second-order valve (..x1d(5))."""
    return N_REF_VALVE + (1 if valve_settings(model).order == 2 else 0)


def scalar_outputs(model: dict) -> tuple[str, ...]:
    """The scalar outputs of the model's step (all 0 in a fallback): z5 only with order 2."""
    return SCALAR_OUTPUTS_ORDER2 if valve_settings(model).order == 2 else SCALAR_OUTPUTS


def spool_bounds(law_or_model: Any, valve: ValveSettings | None = None) -> list[float]:
    """Upper bounds of the spool state's entries: xv_max, and 2*omega_v*xv_max with order 2."""
    if isinstance(law_or_model, dict):
        valve = valve_settings(law_or_model)
        xv_max = float(law_or_model["controller"]["xv_max"])
    else:
        xv_max = law_or_model.xv_max
    assert valve is not None
    return [xv_max] if valve.order == 1 else [xv_max, 2.0 * valve.omega_v * xv_max]


def spool_transition(omega_v: float, zeta: float, t: float) -> list[list[float]]:
    """Phi = expm(A*t), A = [[0, 1], [-omega_v^2, -2*zeta*omega_v]], in closed form.

    With s = -zeta*omega_v (half the trace) and M = A - s*I, M^2 = q^2*I where
    q^2 = omega_v^2*(zeta^2 - 1) (Cayley-Hamilton), so expm(A*t) = e^(s*t)*(C*I + t*S*M) with
    C = cosh(q*t) and S = sinh(q*t)/(q*t), both entire functions of y = q^2*t^2 (cos and sin/x
    for y < 0); for |y| <= 1 their Taylor series in y are summed (no cancellation near zeta = 1).
    """
    y = (zeta * zeta - 1.0) * (omega_v * t) ** 2
    if abs(y) <= 1.0:
        c_sum, s_sum, term_c, term_s = 0.0, 0.0, 1.0, 1.0
        for k in range(1, 14):  # y^k/(2k)! and y^k/(2k+1)!: the remainder is below 1/27!
            c_sum += term_c
            s_sum += term_s
            term_c *= y / ((2 * k - 1) * (2 * k))
            term_s *= y / ((2 * k) * (2 * k + 1))
        c, s = c_sum, s_sum
    elif y > 0.0:
        r = math.sqrt(y)
        c, s = math.cosh(r), math.sinh(r) / r
    else:
        r = math.sqrt(-y)
        c, s = math.cos(r), math.sin(r) / r
    e = math.exp(-zeta * omega_v * t)
    zw = zeta * omega_v
    return [
        [e * (c + t * s * zw), e * (t * s)],
        [e * (-t * s * omega_v * omega_v), e * (c - t * s * zw)],
    ]


def _flow_rates(law: _Law, x2: Any, x3: Any, x4: Any, h1: Any, h2: Any, us: Any, th: Sequence[Any]) -> tuple:
    """valve_step.md 3.3: dx3_hat, dx4_hat from model (6) with theta_hat and the spool us.

    Any number type: the branch of (5) is picked by the sign of us's value, a floored dp is a
    constant.
    """
    if value(us) >= 0.0:
        dp1, dp2 = law.ps_bar - x3, x4 - law.pr_bar
    else:
        dp1, dp2 = x3 - law.pr_bar, law.ps_bar - x4
    g3s = _sqrt(_floor(dp1, law.dp_min_bar))
    g4s = law.kqc * _sqrt(_floor(dp2, law.dp_min_bar))
    _, _, th3, th4, th5, th6 = th
    x3dot = h1 * (th3 * (-law.a1_bar * x2 + g3s * us) - th4 * (x3 - x4) - th5 * (x3 - law.pr_bar))
    x4dot = h2 * (th3 * (law.a2_bar * x2 - g4s * us) + th4 * (x3 - x4) - th6 * (x4 - law.pr_bar))
    return x3dot, x4dot


def _theta_rates(law: _Law, th: Sequence[Any], tau: Sequence[Any]) -> list:
    """The projected rate of (8), gamma*tau, 0 where the (value of) theta is at a bound and the
    (value of the) rate points outward: a constant 0 on that piece."""
    rates = []
    for t, gam, ta, lo, hi in zip(th, law.gamma, tau, law.theta_min, law.theta_max, strict=True):
        rate = 0.0 if gam == 0.0 else gam * ta
        v, r = value(t), value(rate)
        if (v >= hi and r > 0.0) or (v <= lo and r < 0.0):
            rate = 0.0
        rates.append(rate)
    return rates


@dataclass
class _Step3:
    """Step 3 up to alpha4 at one point (values of any number type)."""

    base: _Core
    tau: list
    theta_rate: list
    x3dot: Any
    x4dot: Any
    udot_c: Any
    z4: Any
    alpha4: Any


def _step3(law: _Law, valve: ValveSettings, x: Sequence[Any], r: Sequence[Any], th: Sequence[Any], us: Any) -> _Step3:
    """Steps 1-3 to alpha4 = udot_c - k4*z4 - (w3/w4)*th3*G*z3 (valve_step.md 3.1-3.4).

    ``x`` = (x1, x2, x3, x4), ``r`` = (x1d, ..., x1d(4)), ``th`` the clamped estimate, ``us`` the
    scaled spool; any number type.  udot_c is the derivative of ud on a fresh perturbation
    seeded with the rates of 3.3 -- themselves functions of the point (x2dot_hat, x3dot_hat,
    x4dot_hat, the projected gamma*tau), so that a perturbation the caller put on the point is
    carried through them too.
    """
    x1, x2, x3, x4 = x
    base = _core(law, x1, x2, x3, x4, r[:4], th)
    tau = [law.w2 * a * base.z2 + law.w3 * b * base.z3 for a, b in zip(base.phi2, base.phi3, strict=True)]
    theta_rate = _theta_rates(law, th, tau)
    x3dot, x4dot = _flow_rates(law, x2, x3, x4, base.h1, base.h2, us, th)
    tag = next(_TAGS)
    seeded = _core(
        law,
        Dual(x1, x2, tag),
        Dual(x2, base.x2dot_hat, tag),
        Dual(x3, x3dot, tag),
        Dual(x4, x4dot, tag),
        [Dual(r[j], r[j + 1], tag) for j in range(4)],
        [Dual(t, rate, tag) for t, rate in zip(th, theta_rate, strict=True)],
    )
    udot_c = derivative(seeded.ud, tag)
    for plain, dual in ((base.ud, seeded.ud), (base.alpha3, seeded.alpha3)):
        # the same arithmetic on the values, so the same piece: anything else is a bug here
        if math.isfinite(value(plain)) and value(dual) != value(plain):
            msg = "dual evaluation differs from the plain one"
            raise RuntimeError(msg)
    z4 = us - base.ud
    alpha4 = udot_c - valve.k4 * z4 - (law.w3 / valve.w4) * th[2] * base.G * base.z3
    return _Step3(
        base=base,
        tau=tau,
        theta_rate=theta_rate,
        x3dot=x3dot,
        x4dot=x4dot,
        udot_c=udot_c,
        z4=z4,
        alpha4=alpha4,
    )


def _fallback(
    law: _Law,
    valve: ValveSettings,
    theta_next: list,
    xv_hat: list[float] | None,
    status: int,
) -> dict:
    """Outputs replaced (ARC_SPEC 3, valve_step.md Safety): zeros, pinned states, NaN internals."""
    order2 = valve.order == 2
    result: dict = dict.fromkeys(SCALAR_OUTPUTS_ORDER2 if order2 else SCALAR_OUTPUTS, 0.0)
    result.update(dict.fromkeys(_SCALAR_INTERNALS, math.nan))
    result.update(dict.fromkeys(_ORDER2_INTERNALS, math.nan if order2 else None))
    result.update({name: [math.nan] * N_THETA for name in _VECTOR_INTERNALS})
    if not order2:
        result["z5"] = None
    result["tau_v"] = valve.tau_v
    result["theta_next"] = theta_next
    if valve.spool == "estimated":
        assert xv_hat is not None
        bounds = spool_bounds(law, valve)
        pinned = [
            _clamp(v, -bound, bound) if math.isfinite(v) else 0.0
            for v, bound in zip(xv_hat, bounds, strict=True)
        ]
        # the response over one sample to the xv = 0 sent (3.6 with xv = 0)
        if order2:
            assert valve.zeta is not None
            phi = spool_transition(valve.omega_v, valve.zeta, law.ts)
            result["xv_hat_next"] = [
                _clamp(phi[i][0] * pinned[0] + phi[i][1] * pinned[1], -bounds[i], bounds[i]) for i in range(2)
            ]
        else:
            assert valve.tau_v is not None
            result["xv_hat_next"] = _clamp(pinned[0] * math.exp(-law.ts / valve.tau_v), -bounds[0], bounds[0])
    else:
        result["xv_hat_next"] = None
    result["status"] = status
    return result


def reference_valve_step(
    model: dict,
    ref: Sequence[float],
    y: Sequence[float],
    theta_hat: Sequence[float],
    xv_hat: float | Sequence[float] | None = None,
) -> dict:
    """Evaluate ARC with the valve step once (docs/valve_step.md, ARC_SPEC 2-3).

    Args:
        model: arc_reference's SI model dict plus ``plant.valve`` and ``controller.valve_step``.
        ref: (x1d, dx1d, ddx1d, dddx1d, ddddx1d) [m, m/s, ..., m/s^4], and dddddx1d [m/s^5]
            last with a second-order valve (6 entries).
        y: (x1, x2, P1, P2) [m, m/s, Pa, Pa], plus xv_meas [V] last for a measured spool.
        theta_hat: the estimate th1..th6.
        xv_hat: the spool estimate (estimated spool only; initial value 0): the position xv_hat
            [V] (a float) with a first-order valve, the pair (xs_hat [V], dxs_hat [V/s]) with a
            second-order one.

    Returns:
        A dict with the outputs ``xv, xv_raw, e1, z2, z3, alpha2, alpha3, z4, xv_d, alpha4, z5,
        theta_next, xv_hat_next, status`` (z5 None with a first-order valve; xv_hat_next None
        for a measured spool, a float with order 1, the list [xs_hat, dxs_hat] with order 2) and
        the internals ``ud, udot_c, G, us, uc, xs, tau_v, x2dot_hat, x3dot_hat, x4dot_hat,
        alpha2dot_c, dalpha2_dx2, dalpha2_dtheta, k2s1, k3s1, alpha3a, h1, h2, phi2, phi3, tau,
        theta_rate`` and, with order 2, ``dxs, vs, alpha4dot_c`` (None with order 1; tau_v is
        None with order 2).  NaN internals in a fallback.  ``udot_c`` is the calculable rate of
        ud (valve_step.md 3.3), ``alpha4dot_c`` that of alpha4 (step 4.2), ``theta_rate`` the
        projected rate used in both.
    """
    law = _law(model)
    valve = valve_settings(model)
    ref = [float(v) for v in ref]
    y = [float(v) for v in y]
    theta_hat = [float(v) for v in theta_hat]
    n_meas = N_MEAS + (1 if valve.spool == "measured" else 0)
    n_r = N_REF_VALVE + (1 if valve.order == 2 else 0)
    if len(ref) != n_r or len(y) != n_meas or len(theta_hat) != N_THETA:
        msg = f"ref needs {n_r} entries, y {n_meas}, theta_hat 6"
        raise ValueError(msg)
    state: list[float] | None
    if valve.spool == "estimated":
        if xv_hat is None:
            msg = "an estimated spool needs xv_hat"
            raise ValueError(msg)
        if valve.order == 1:
            if not isinstance(xv_hat, (int, float)):
                msg = "xv_hat of a first-order valve is one number"
                raise ValueError(msg)
            state = [float(xv_hat)]
        else:
            state = [float(v) for v in xv_hat]  # type: ignore[union-attr]
            if len(state) != 2:
                msg = "xv_hat of a second-order valve is (xs_hat, dxs_hat)"
                raise ValueError(msg)
    else:
        if xv_hat is not None:
            msg = "a measured spool has no xv_hat"
            raise ValueError(msg)
        state = None

    # ARC_SPEC 3: any non-finite input
    if not all(math.isfinite(v) for v in (*ref, *y, *theta_hat, *(state or []))):
        theta_next = [
            _clamp(th, lo, hi) if math.isfinite(th) else init
            for th, lo, hi, init in zip(theta_hat, law.theta_min, law.theta_max, law.theta_init, strict=True)
        ]
        return _fallback(law, valve, theta_next, state, STATUS_NONFINITE_INPUT)

    status = 0
    theta_c = [_clamp(th, lo, hi) for th, lo, hi in zip(theta_hat, law.theta_min, law.theta_max, strict=True)]
    if theta_c != theta_hat:
        status |= STATUS_THETA_CLAMPED
    if y[0] < law.stroke_min or y[0] > law.stroke_max:
        status |= STATUS_STROKE_CLAMP
    if not all(law.p_low <= p <= law.p_high for p in (y[2], y[3])):
        status |= STATUS_PRESSURE_RANGE

    try:
        result = _evaluate(law, valve, ref, y, theta_c, state)
    except (ZeroDivisionError, OverflowError, ValueError):
        result = None
    order2 = valve.order == 2
    checked_names = (SCALAR_OUTPUTS_ORDER2 if order2 else SCALAR_OUTPUTS)[1:]
    if result is None or not all(
        math.isfinite(v)
        for v in (
            *(result[name] for name in checked_names),
            *_as_list(result["xv_hat_next"]),
            *result["theta_next"],
            *result["theta_update"],
        )
    ):
        return _fallback(law, valve, list(theta_c), state, STATUS_NUMERIC_FAULT | status)

    saturated = abs(result["xv_raw"]) > law.xv_max
    if status & STATUS_PRESSURE_RANGE or (law.freeze and saturated):
        result["theta_next"] = list(theta_c)
    if saturated:
        status |= STATUS_XV_SATURATED
    del result["theta_update"]
    result["status"] = status
    return result


def _as_list(v: Any) -> list:
    if v is None:
        return []
    if isinstance(v, list):
        return v
    return [v]


def _evaluate(
    law: _Law,
    valve: ValveSettings,
    ref: list[float],
    y: list[float],
    theta_c: list[float],
    state: list[float] | None,
) -> dict:
    """The law at a finite point (theta_c clamped); the caller applies the safety rules."""
    x1, x2, p1, p2 = y[:4]
    x3, x4 = p1 / law.sc3, p2 / law.sc3
    order2 = valve.order == 2
    bounds = spool_bounds(law, valve)
    if valve.spool == "estimated":
        assert state is not None
        clamped = [_clamp(v, -b, b) for v, b in zip(state, bounds, strict=True)]
        xs = clamped[0]
    else:
        clamped, xs = None, y[4]
    us = xs / law.sc4

    # steps 1-3 to alpha4 at the plain values
    s3 = _step3(law, valve, (x1, x2, x3, x4), ref[:5], theta_c, us)
    base = s3.base
    z2, z3, z4, gain = base.z2, base.z3, s3.z4, base.G
    tau, theta_rate = s3.tau, s3.theta_rate

    # adaptation (8), unchanged
    theta_next = [
        _clamp(th + law.ts * gam * ta, lo, hi) if gam != 0.0 else th
        for th, gam, ta, lo, hi in zip(theta_c, law.gamma, tau, law.theta_min, law.theta_max, strict=True)
    ]
    theta_update = [
        th + law.ts * gam * ta for th, gam, ta in zip(theta_c, law.gamma, tau, strict=True) if gam != 0.0
    ]

    order2_out: dict = dict.fromkeys(("z5", *_ORDER2_INTERNALS))
    if not order2:
        # 3.4 first order: us_dot = (uc - us)/tau_v
        assert valve.tau_v is not None
        uc = us + valve.tau_v * s3.alpha4
    else:
        # step 4: alpha4's calculable rate on a perturbation seeded with every rate of step 4.2
        assert clamped is not None and valve.zeta is not None and valve.k5 is not None and valve.w5 is not None
        dxs = clamped[1]
        vs = dxs / law.sc4
        tag = next(_TAGS)
        seeded = _step3(
            law,
            valve,
            (Dual(x1, x2, tag), Dual(x2, base.x2dot_hat, tag), Dual(x3, s3.x3dot, tag), Dual(x4, s3.x4dot, tag)),
            [Dual(ref[j], ref[j + 1], tag) for j in range(5)],
            [Dual(th, rate, tag) for th, rate in zip(theta_c, theta_rate, strict=True)],
            Dual(us, vs, tag),
        )
        if math.isfinite(s3.alpha4) and value(seeded.alpha4) != s3.alpha4:
            msg = "dual evaluation of alpha4 differs from the plain one"
            raise RuntimeError(msg)
        alpha4dot_c = derivative(seeded.alpha4, tag)
        z5 = vs - s3.alpha4
        omega_v, zeta = valve.omega_v, valve.zeta
        uc = (
            us
            + (2.0 * zeta / omega_v) * vs
            + (1.0 / omega_v**2) * (alpha4dot_c - valve.k5 * z5 - (valve.w4 / valve.w5) * z4)
        )
        order2_out = {"z5": z5, "dxs": dxs, "vs": vs, "alpha4dot_c": alpha4dot_c}

    # 3.5: the command
    xv_raw = law.sc4 * uc
    xv = _clamp(xv_raw, -law.xv_max, law.xv_max)

    # 3.6: the spool estimate, exact for xv held over one sample, each entry clamped
    xv_hat_next: Any = None
    if valve.spool == "estimated":
        assert clamped is not None
        if not order2:
            assert valve.tau_v is not None
            xv_hat_next = _clamp(xv + (xs - xv) * math.exp(-law.ts / valve.tau_v), -bounds[0], bounds[0])
        else:
            assert valve.zeta is not None
            phi = spool_transition(valve.omega_v, valve.zeta, law.ts)
            xs_next = phi[0][0] * clamped[0] + phi[0][1] * clamped[1] + (1.0 - phi[0][0]) * xv
            dxs_next = phi[1][0] * clamped[0] + phi[1][1] * clamped[1] - phi[1][0] * xv
            xv_hat_next = [_clamp(xs_next, -bounds[0], bounds[0]), _clamp(dxs_next, -bounds[1], bounds[1])]

    return {
        "xv": xv,
        "xv_raw": xv_raw,
        "e1": base.e1,
        "z2": z2,
        "z3": z3,
        "alpha2": base.alpha2,
        "alpha3": base.alpha3,
        "z4": z4,
        "xv_d": law.sc4 * base.ud,
        "alpha4": s3.alpha4,
        "theta_next": theta_next,
        "theta_update": theta_update,
        "xv_hat_next": xv_hat_next,
        "ud": base.ud,
        "udot_c": s3.udot_c,
        "G": gain,
        "us": us,
        "uc": uc,
        "xs": xs,
        "tau_v": valve.tau_v,
        "x2dot_hat": base.x2dot_hat,
        "x3dot_hat": s3.x3dot,
        "x4dot_hat": s3.x4dot,
        "alpha2dot_c": base.alpha2dot_c,
        "dalpha2_dx2": base.dalpha2_dx2,
        "dalpha2_dtheta": list(base.dalpha2_dtheta),
        "k2s1": base.k2s1,
        "k3s1": base.k3s1,
        "alpha3a": base.alpha3a,
        "h1": base.h1,
        "h2": base.h2,
        "phi2": list(base.phi2),
        "phi3": list(base.phi3),
        "tau": tau,
        "theta_rate": theta_rate,
        **order2_out,
    }
