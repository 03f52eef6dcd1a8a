"""The valve step's derivative (docs/valve_step.md step 3): arcgen's u̇dc, from the chain rule over the
law's named quantities, against

(a) CasADi's algorithmic differentiation of the CasADi ud (bench/casadi_arc.py's step: its xv_raw is
    Sc4·ud, the paper's command), assembled with the rates of the page (ẋ1 = x2, ẋ̂2, ẋ̂3, ẋ̂4 of (6)
    with θ̂ and the spool, x1d⁽ʲ⁺¹⁾, the projected γ·τ) at random operating points;
(b) the time derivative of ud by central differences along a simulated trajectory: model (6) with a
    first-order valve, the plant's θ equal to the estimate θ̂ (which adapts by the projected rate of
    (8), inside the projection's interior), the loop closed by the valve step's own command, and a
    smooth reference (a sum of sines, every derivative exact);

on the swing arm (examples/swing_arm.yaml) and on two held-out models (bench/models/theorem_eps.yaml,
heldout_boom.yaml: Theorem 1's gains with both ε terms, friction, leakage, all six θ adapted), each
with a spool both measured and estimated. The law is evaluated directly: each named quantity in
definition order, printed by sympy's own Python printer (none of arcgen's IR, CSE or printers). The
last tests check that the generated Python step of a valve-step build (arcgen.codegen.ir.lower and the
Python backend, scalar and batch) equals that direct evaluation, that a build's Python and C steps
loaded by arcgen.load give it too, and the spool estimate's bounds and fallback (docs/valve_step.md,
Safety).

Tolerances. (a): |a − c| ≤ AD_RTOL·(|a| + scale), AD_RTOL = 1e-9, scale the sum of the magnitudes of
the chain rule's terms (what the derivative is summed from). (b): the same rule with FD_RTOL = 1e-7
against fourth-order central differences with step FD_STEP; stencils that straddle a switch of the
branch of (19) (the sign of α3) are skipped, the derivative being one-sided there.
"""

from __future__ import annotations

import importlib
import math
import re
import sys
import types
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from sympy.printing.pycode import PythonCodePrinter

from arcgen.codegen.backends.python.backend import render_python
from arcgen.hydraulics.interface import REF_VALVE2_NAMES, REF_VALVE_NAMES, THETA_NAMES
from arcgen.codegen.ir import lower
from arcgen.hydraulics.model import ModelSpec, parse_model
from arcgen.hydraulics.arc import arc_law
from arcgen.hydraulics.valve_step import ValveStepLaw, spool_rate_bound, spool_transition, valve_step_law

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
casadi_arc = importlib.import_module("casadi_arc")  # bench/ is not a package

AD_RTOL = 1e-9
FD_RTOL = 1e-7
FD_STEP = 2e-4  # s
N_POINTS = 200
VALVES = {  # a first-order valve for each model, as the trajectory test integrates one
    "swing_arm": None,  # its own plant.valve: first order, 10 Hz
    "theorem_eps": '{order: 1, bandwidth: "25 Hz"}',
    "heldout_boom": '{order: 1, bandwidth: "15 Hz"}',
}
VALVES2 = {  # a second-order valve for each model (step 4): under-, near-critically and over-damped
    "swing_arm": '{order: 2, bandwidth: "20 Hz", damping: 0.7}',
    "theorem_eps": '{order: 2, bandwidth: "25 Hz", damping: 0.95}',
    "heldout_boom": '{order: 2, bandwidth: "15 Hz", damping: 1.3}',
}
GAINS = {"swing_arm": '"60 1/s"', "theorem_eps": '"120 1/s"', "heldout_boom": '"90 1/s"'}
GAINS5 = {"swing_arm": '"150 1/s"', "theorem_eps": '"200 1/s"', "heldout_boom": '"120 1/s"'}
SOURCES = {"swing_arm": ROOT / "examples" / "swing_arm.yaml", "theorem_eps": ROOT / "bench" / "models" / "theorem_eps.yaml",
           "heldout_boom": ROOT / "bench" / "models" / "heldout_boom.yaml"}
SPOOLS = ("measured", "estimated")


def valve_step_text(name: str, spool: str, order: int = 1) -> str:
    """The model file `name` with a valve (of `order`; the swing arm's own first-order one for order
    1) and controller.valve_step on (with k5 for a second-order valve; heldout_boom's w4, w5 not the
    defaults)."""
    text = SOURCES[name].read_text()
    valve = VALVES[name] if order == 1 else VALVES2[name]
    if valve is not None:
        text = re.sub(r"^  valve: .*\n", "", text, flags=re.M)
        text = re.sub(r"^(  stroke:.*)$", rf"\1\n  valve: {valve}", text, count=1, flags=re.M)
    w4 = ", w4: 0.7" if name == "heldout_boom" else ""
    step4 = "" if order == 1 else f", k5: {GAINS5[name]}" + (", w5: 0.4" if name == "heldout_boom" else "")
    return text.replace("controller:\n", f"controller:\n  valve_step: {{k4: {GAINS[name]}{w4}{step4}, spool: {spool}}}\n", 1)


@cache
def law_of(name: str, spool: str, order: int = 1) -> tuple[ModelSpec, ValveStepLaw]:
    spec = parse_model(valve_step_text(name, spool, order), f"{name}.yaml")
    assert spec.controller.valve_step.order == order
    return spec, valve_step_law(spec)


# --- the law evaluated directly: each quantity in definition order ---------------------------------


class _Printer(PythonCodePrinter):
    """sympy's Python printer with the math module's names bare (the evaluator's namespace is math)."""

    def _print_known_func(self, expr):
        return super()._print_known_func(expr).replace("math.", "")

    def _print_known_const(self, expr):
        return super()._print_known_const(expr).replace("math.", "")


def evaluator(law: ValveStepLaw, names: list[str]):
    """A function of the law's inputs (ref, y, theta_hat[, xv_hat]) returning {name: value} for the
    outputs and quantities `names`, every guard and named quantity evaluated in definition order."""
    printer = _Printer({"fully_qualified_modules": False})
    inputs = [*law.ref, *law.y, *law.theta_hat, *law.xv_hat]
    lines = [f"def f({', '.join(map(str, inputs))}):"]
    for symbol, expr in [*law.guards.items(), *law.derivation.definitions.items()]:
        lines.append(f"    {symbol} = {printer.doprint(expr)}")
    exprs = {n: law.outputs[n] if n in law.outputs else law.quantities[n] for n in names}
    lines.append("    return {" + ", ".join(f"{n!r}: {printer.doprint(e)}" for n, e in exprs.items()) + "}")
    namespace = {k: getattr(math, k) for k in dir(math) if not k.startswith("_")}
    namespace.update(min=min, max=max)
    exec("\n".join(lines), namespace)  # noqa: S102 - code printed from the law's own expressions
    fn = namespace["f"]
    return lambda ref, y, theta, xv_hat=(): {k: float(v) for k, v in fn(*ref, *y, *theta, *xv_hat).items()}


CHAIN = ("dud_dx1", "dud_dx2", "dud_dx3", "dud_dx4", "dud_dt", *(f"dud_dtheta{i}" for i in range(1, 7)),
         "x2dot_hat", "x3dot_hat", "x4dot_hat", *(f"theta{i}_rate" for i in range(1, 7)),
         *(f"tau_{i}" for i in range(1, 7)), "udot_c", "ud", "us", "alpha3", "xv")


# --- (a) CasADi's AD ------------------------------------------------------------------------------


@dataclass
class Rig:
    """The law's constants the check needs, read from the model (not from the law)."""

    ac: float
    kqc: float
    a1_bar: float
    a2_bar: float
    b_bar: float
    fc_bar: float
    v_c: float
    ps_bar: float
    pr_bar: float
    dp_floor: float
    sc3: float
    sc4: float
    vh: float
    vh1: float
    vh2: float
    a1: float
    a2: float
    stroke: tuple[float, float]
    lo: np.ndarray
    hi: np.ndarray
    gamma: np.ndarray
    tau_v: float


def rig(spec: ModelSpec) -> Rig:
    k = casadi_arc.constants(spec)
    return Rig(ac=k.ac, kqc=k.kqc, a1_bar=k.a1_bar, a2_bar=k.a2_bar, b_bar=k.b_bar, fc_bar=k.fc_bar, v_c=k.v_c,
               ps_bar=k.ps_bar, pr_bar=k.pr_bar, dp_floor=k.dp_min_bar, sc3=k.sc3, sc4=k.sc4, vh=k.vh, vh1=k.vh1,
               vh2=k.vh2, a1=k.a1, a2=k.a2, stroke=k.stroke, lo=np.array(k.theta_min), hi=np.array(k.theta_max),
               gamma=np.array(k.gamma), tau_v=spec.controller.valve_step.tau_v)


def model_rates(r: Rig, y, theta, us: float) -> tuple[float, float, float]:
    """ẋ̂2, ẋ̂3, ẋ̂4 of the page: (9) and model (6) with θ̂ for θ and the spool us for the input, the
    flow gains on the branch of us ≥ 0, floored; h1, h2 at x1 clamped to the stroke."""
    x1, x2, p1, p2 = y[:4]
    x3, x4 = p1 / r.sc3, p2 / r.sc3
    th1, th2, th3, th4, th5, th6 = theta
    x2dot = th1 * (x3 - r.ac * x4 - r.b_bar * x2 - r.fc_bar * math.tanh(x2 / r.v_c)) + th2
    xc = min(max(x1, r.stroke[0]), r.stroke[1])
    h1 = r.vh / (r.vh1 + r.a1 * xc)
    h2 = r.vh / (r.vh2 - r.a2 * xc)
    dp1, dp2 = (r.ps_bar - x3, x4 - r.pr_bar) if us >= 0 else (x3 - r.pr_bar, r.ps_bar - x4)
    g3s = math.sqrt(max(dp1, r.dp_floor))
    g4s = r.kqc * math.sqrt(max(dp2, r.dp_floor))
    x3dot = h1 * (th3 * (-r.a1_bar * x2 + g3s * us) - th4 * (x3 - x4) - th5 * (x3 - r.pr_bar))
    x4dot = h2 * (th3 * (r.a2_bar * x2 - g4s * us) + th4 * (x3 - x4) - th6 * (x4 - r.pr_bar))
    return x2dot, x3dot, x4dot


def theta_rates(r: Rig, theta, tau) -> np.ndarray:
    """The projected rate of (8): γ·τ, 0 at a bound where it points outwards."""
    rate = r.gamma * np.asarray(tau)
    th = np.asarray(theta)
    stopped = ((th >= r.hi) & (rate > 0)) | ((th <= r.lo) & (rate < 0))
    return np.where(stopped, 0.0, rate)


@cache
def casadi_ud_jacobian(name: str, spool: str) -> ca.Function:
    """ud = xv_raw/Sc4 of the CasADi step (the paper's command) and its Jacobian in ref[4], y[4],
    theta_hat[6], by CasADi's AD."""
    spec, _ = law_of(name, spool)
    step = casadi_arc.step_function(spec)
    ref, y, th = ca.SX.sym("ref", 4), ca.SX.sym("y", 4), ca.SX.sym("th", 6)
    ud = step(ref, y, th)[1] / casadi_arc.constants(spec).sc4
    x = ca.vertcat(ref, y, th)
    return ca.Function("ud_ad", [ref, y, th], [ud, ca.jacobian(ud, x)])


def random_points(spec: ModelSpec, n: int, seed: int, spool: str):
    """Operating points: reference and its derivatives, states near it, θ̂ inside its bounds (10 %
    away), the spool in ±0.8·xv_max; a few positions beyond the stroke's upper end. A second-order
    valve: x1d⁽⁵⁾ too, and the spool's rate in ±0.8 of its bound 2·ωv·xv_max."""
    second = spec.controller.valve_step.order == 2
    rng = np.random.default_rng(seed)
    p, c = spec.plant, spec.controller
    lo, hi = p.stroke
    span = hi - lo
    tlo = np.array([t.min for t in c.theta])
    thi = np.array([t.max for t in c.theta])
    points = []
    for i in range(n):
        x1d = rng.uniform(lo + 0.1 * span, hi - 0.1 * span)
        ref = [x1d, *rng.uniform(-1, 1, 4) * np.array([0.3, 3.0, 30.0, 300.0])]
        x1 = x1d + rng.uniform(-0.02, 0.02) * span
        if i % 20 == 0:  # beyond the upper end (theorem_eps's chamber 1 is empty at its lower end)
            x1 = hi + 0.01 * span
        dp = p.Ps - p.Pr
        y = [x1, ref[1] + rng.uniform(-0.05, 0.05), *rng.uniform(p.Pr + 0.05 * dp, p.Ps - 0.05 * dp, 2)]
        theta = tlo + (thi - tlo) * rng.uniform(0.1, 0.9, 6)
        xs = rng.uniform(-0.8, 0.8) * c.xv_max
        if second:
            ref.append(rng.uniform(-3000.0, 3000.0))
            points.append((ref, y, list(theta), (xs, rng.uniform(-0.8, 0.8) * spool_rate_bound(spec))))
        elif spool == "measured":
            points.append((ref, [*y, xs], list(theta), ()))
        else:
            points.append((ref, y, list(theta), (xs,)))
    return points


def chain_terms(r: Rig, ref, y, theta, us: float, tau, partials) -> np.ndarray:
    """The terms of u̇dc = Σ ∂ud/∂v·v̇c, given the partials (d_x1, d_x2, d_x3, d_x4, d_ref[4], d_theta[6])."""
    d_x1, d_x2, d_x3, d_x4, d_ref, d_theta = partials
    x2dot, x3dot, x4dot = model_rates(r, y, theta, us)
    rates = theta_rates(r, theta, tau)
    return np.array([d_x1 * y[1], d_x2 * x2dot, d_x3 * x3dot, d_x4 * x4dot,
                     *(d_ref[j] * ref[j + 1] for j in range(4)), *(d_theta * rates)])


def within(a: float, b: float, scale: float, rtol: float) -> bool:
    return abs(a - b) <= rtol * (abs(a) + scale)


@pytest.mark.parametrize("spool", SPOOLS)
@pytest.mark.parametrize("name", list(SOURCES))
def test_udot_c_equals_casadi_ad_of_the_paper_command_with_the_pinned_rates(name: str, spool: str) -> None:
    spec, law = law_of(name, spool)
    r = rig(spec)
    f = evaluator(law, list(CHAIN))
    jac = casadi_ud_jacobian(name, spool)
    bad, worst = [], 0.0
    points = random_points(spec, N_POINTS, seed=sum(map(ord, name + spool)), spool=spool)
    for ref, y, theta, xv_hat in points:
        v = f(ref, y, theta, xv_hat)
        ud, J = (np.array(a, dtype=float).ravel() for a in jac(ref[:4], y[:4], theta))
        assert within(v["ud"], ud[0], 0.0, 1e-12), (v["ud"], ud[0])
        d_ref, (d_x1, d_x2, d_p1, d_p2), d_theta = J[:4], J[4:8], J[8:]
        partials = (d_x1, d_x2, d_p1 * r.sc3, d_p2 * r.sc3, d_ref, d_theta)
        tau = [v[f"tau_{i}"] for i in range(1, 7)]
        terms = chain_terms(r, ref, y, theta, v["us"], tau, partials)
        expected, scale = float(terms.sum()), float(np.abs(terms).sum())
        err = abs(v["udot_c"] - expected) / (abs(v["udot_c"]) + scale)
        worst = max(worst, err)
        # the pieces too: each partial and each rate of the page
        mine = (v["dud_dx1"], v["dud_dx2"], v["dud_dx3"], v["dud_dx4"], *(v[f"dud_dtheta{i}"] for i in range(1, 7)))
        theirs = (*partials[:4], *d_theta)
        rates = (*model_rates(r, y, theta, v["us"]), *theta_rates(r, theta, tau))
        my_rates = (v["x2dot_hat"], v["x3dot_hat"], v["x4dot_hat"], *(v[f"theta{i}_rate"] for i in range(1, 7)))
        pieces_ok = all(within(a, b, abs(b) * 1e-3 + 1e-12 * scale, AD_RTOL) for a, b in zip(mine, theirs)) and all(
            within(a, b, 0.0, 1e-12) or abs(a - b) <= 1e-15 for a, b in zip(my_rates, rates))
        if err > AD_RTOL or not pieces_ok:
            bad.append(f"ref={ref} y={y} theta={theta} xv_hat={xv_hat}: udot_c {v['udot_c']!r} vs {expected!r}")
    print(f"{name} {spool}: udot_c vs CasADi AD, worst relative {worst:.2e}")
    assert not bad, f"{len(bad)} of {len(points)} differ (worst {worst:.2e}), e.g.\n" + "\n".join(bad[:3])


CHAIN4 = ("alpha4", "alpha4dot_c", "udot_c", "vs", "z5", *(f"dalpha4_d{n}" for n in ("x1", "x2", "x3", "x4", "t", "us")),
          *(f"dalpha4_dtheta{i}" for i in range(1, 7)), "x2dot_hat", "x3dot_hat", "x4dot_hat",
          *(f"theta{i}_rate" for i in range(1, 7)), *(f"tau_{i}" for i in range(1, 7)), "us", "ud", "z4", "z3", "G")


@cache
def casadi_alpha4(name: str) -> ca.Function:
    """α4 of docs/valve_step.md (step 3, item 4) built on the CasADi step (bench/casadi_arc.py: its
    xv_raw is Sc4·ud, its z2, z3, α2, α3 the paper's), with u̇dc assembled from CasADi's AD Jacobian
    of ud and the page's rates (τ of (8) rebuilt in CasADi from the step's z2, z3, α3 and the AD
    partials of its α2), and the terms of α̇4c = Σ ∂α4/∂v·v̇c from CasADi's AD Jacobian of that α4:
    the reference to x1d⁽⁴⁾ (rate x1d⁽⁵⁾), x1, x2, P1, P2, θ̂ (the projected γ·τ) and the spool xs
    (rate ẋs). Inputs ref[6], y[4], theta[6], xs, dxs; outputs α4, the terms of u̇dc, of α̇4c, τ."""
    spec, _ = law_of(name, "estimated", 2)
    k = casadi_arc.constants(spec)
    v = spec.controller.valve_step
    step = casadi_arc.step_function(spec)
    ref, y, th = ca.SX.sym("ref", 6), ca.SX.sym("y", 4), ca.SX.sym("th", 6)
    xs, dxs = ca.SX.sym("xs"), ca.SX.sym("dxs")
    out = step(ref[:4], y, th)
    xv_raw, z2, z3, alpha2, alpha3 = out[1], out[3], out[4], out[5], out[6]
    ud = xv_raw / k.sc4
    x1, x2, p1, p2 = ca.vertsplit(y)
    x3, x4 = p1 / k.sc3, p2 / k.sc3
    xc = ca.fmin(ca.fmax(x1, k.stroke[0]), k.stroke[1])
    h1, h2 = k.vh / (k.vh1 + k.a1 * xc), k.vh / (k.vh2 - k.a2 * xc)
    us = xs / k.sc4
    # the page's rates: (9), and model (6) with θ̂ and the spool on the branch of us ≥ 0, floored
    load = x3 - k.ac * x4 - k.b_bar * x2 - k.fc_bar * ca.tanh(x2 / k.v_c)
    x2dot = th[0] * load + th[1]
    opening = us >= 0
    g3s = ca.sqrt(ca.fmax(ca.if_else(opening, k.ps_bar - x3, x3 - k.pr_bar), k.dp_min_bar))
    g4s = k.kqc * ca.sqrt(ca.fmax(ca.if_else(opening, x4 - k.pr_bar, k.ps_bar - x4), k.dp_min_bar))
    x3dot = h1 * (th[2] * (-k.a1_bar * x2 + g3s * us) - th[3] * (x3 - x4) - th[4] * (x3 - k.pr_bar))
    x4dot = h2 * (th[2] * (k.a2_bar * x2 - g4s * us) + th[3] * (x3 - x4) - th[5] * (x4 - k.pr_bar))
    # τ = w2·φ2·z2 + w3·φ3·z3 of (8): φ2 of step 1, φ3 of (17) from the AD partials of the step's α2
    phi2 = casadi_arc._step1(k, x1, x2, ref[0], ref[1], ref[2], th).phi2
    d_a2 = ca.jacobian(alpha2, ca.vertcat(x1, x2, ref[0], ref[1], ref[2]))
    alpha2dot_c = ca.mtimes(d_a2, ca.vertcat(x2, x2dot, ref[1], ref[2], ref[3]))
    d_x2 = d_a2[0, 1]
    w23 = k.w2 / k.w3
    flow = (k.a1_bar * h1 + k.a2_bar * k.ac * h2) * x2
    leak_tm, leak_1, leak_2 = (h1 + k.ac * h2) * (x3 - x4), h1 * (x3 - k.pr_bar), k.ac * h2 * (x4 - k.pr_bar)
    alpha3a = -(w23 * z2 * th[0] - th[2] * flow - th[3] * leak_tm - th[4] * leak_1 + th[5] * leak_2
                - alpha2dot_c) / th[2]
    phi3 = ca.vertcat(w23 * z2 - d_x2 * load, -d_x2, -flow + alpha3a, -leak_tm, -leak_1, leak_2)
    tau = k.w2 * phi2 * z2 + k.w3 * phi3 * z3
    rates = []
    for i in range(6):
        rate = k.gamma[i] * tau[i]
        stopped = ca.logic_or(ca.logic_and(th[i] >= k.theta_max[i], rate > 0),
                              ca.logic_and(th[i] <= k.theta_min[i], rate < 0))
        rates.append(ca.if_else(stopped, 0.0, rate))
    theta_rate = ca.vertcat(*rates)
    # u̇dc and α4 = u̇dc − k4·z4 − (w3/w4)·θ̂3·G·z3, G on α3's branch
    ud_terms = ca.jacobian(ud, ca.vertcat(ref[:4], y, th)).T * ca.vertcat(
        ref[1:5], x2, x2dot, k.sc3 * x3dot, k.sc3 * x4dot, theta_rate)
    udot_c = ca.sum1(ud_terms)
    extend = alpha3 >= 0
    g3 = ca.sqrt(ca.fmax(ca.if_else(extend, k.ps_bar - x3, x3 - k.pr_bar), k.dp_min_bar))
    g4 = k.kqc * ca.sqrt(ca.fmax(ca.if_else(extend, x4 - k.pr_bar, k.ps_bar - x4), k.dp_min_bar))
    G = h1 * g3 + k.ac * h2 * g4
    alpha4 = udot_c - v.k4 * (us - ud) - k.w3 / v.w4 * th[2] * G * z3
    a4_jacobian = ca.jacobian(alpha4, ca.vertcat(ref[:5], y, th, xs)).T
    a4_terms = a4_jacobian * ca.vertcat(ref[1:6], x2, x2dot, k.sc3 * x3dot, k.sc3 * x4dot, theta_rate, dxs)
    return ca.Function("alpha4_ad", [ref, y, th, xs, dxs], [alpha4, ud_terms, a4_terms, tau, a4_jacobian])


@pytest.mark.parametrize("name", list(SOURCES))
def test_alpha4dot_c_equals_casadi_ad_of_alpha4_with_the_pinned_rates(name: str) -> None:
    """Step 4 (second-order valve): arcgen's α̇4c, from the reverse sweep over the law's quantities
    (itself over u̇dc's own adjoints), against CasADi's AD of the CasADi α4 at random points; each
    partial, and α4 itself, too."""
    spec, law = law_of(name, "estimated", 2)
    f = evaluator(law, list(CHAIN4))
    fn = casadi_alpha4(name)
    bad, worst, worst_value = [], 0.0, 0.0
    points = random_points(spec, N_POINTS, seed=sum(map(ord, name + "step 4")), spool="estimated")
    c = spec.controller
    xv_max, rate_max = c.xv_max, spool_rate_bound(spec)
    for ref, y, theta, xv_hat in points:
        assert abs(xv_hat[0]) < xv_max and abs(xv_hat[1]) < rate_max  # inside the clamps: xs, ẋs as given
        v = f(ref, y, theta, xv_hat)
        a4, ud_terms, a4_terms, tau, jac = (np.array(a, dtype=float).ravel() for a in fn(ref, y, theta, *xv_hat))
        mine_tau = np.array([v[f"tau_{i}"] for i in range(1, 7)])
        assert np.all(np.abs(mine_tau - tau) <= 1e-9 * (np.abs(tau) + np.abs(tau).max())), (mine_tau, tau)
        # α4 as the page writes it: u̇dc (its terms' size) − k4·z4 − (w3/w4)·θ̂3·G·z3
        value_scale = (float(np.abs(ud_terms).sum()) + c.valve_step.k4 * abs(v["z4"])
                       + c.w3 / c.valve_step.w4 * abs(theta[2] * v["G"] * v["z3"]))
        value_err = abs(v["alpha4"] - a4[0]) / (abs(a4[0]) + value_scale)
        worst_value = max(worst_value, value_err)
        expected, scale = float(a4_terms.sum()), float(np.abs(a4_terms).sum())
        err = abs(v["alpha4dot_c"] - expected) / (abs(v["alpha4dot_c"]) + scale)
        worst = max(worst, err)
        # the pieces: ∂α4/∂x1, ∂x2, ∂x3 = Sc3·∂P1, ∂x4, each θ̂, ∂us = Sc4·∂xs (the Jacobian's order:
        # ref[5], y[4], θ̂[6], xs); the rate vs and z5 = vs − α4
        sc3, sc4 = spec.scaling.Sc3, spec.scaling.Sc4
        mine = [v[f"dalpha4_d{n}"] for n in ("x1", "x2", "x3", "x4")] + [
            v[f"dalpha4_dtheta{i}"] for i in range(1, 7)] + [v["dalpha4_dus"]]
        theirs = [jac[5], jac[6], sc3 * jac[7], sc3 * jac[8], *jac[9:15], sc4 * jac[15]]
        pieces_ok = all(within(a, b, abs(b) * 1e-3 + 1e-12 * scale, AD_RTOL) for a, b in zip(mine, theirs))
        pieces_ok &= within(v["vs"], xv_hat[1] / sc4, 0.0, 1e-13)
        pieces_ok &= within(v["z5"], v["vs"] - v["alpha4"], abs(v["alpha4"]), 1e-15)
        if err > AD_RTOL or value_err > 1e-10 or not pieces_ok:
            bad.append(f"ref={ref} y={y} theta={theta} xv_hat={xv_hat}: alpha4dot_c {v['alpha4dot_c']!r} vs "
                       f"{expected!r} (rel {err:.2e}); alpha4 {v['alpha4']!r} vs {a4[0]!r}; pieces {pieces_ok}")
    print(f"{name} order 2: alpha4dot_c vs CasADi AD, worst relative {worst:.2e}; alpha4 vs CasADi's "
          f"{worst_value:.2e}")
    assert not bad, f"{len(bad)} of {len(points)} differ (worst {worst:.2e}), e.g.\n" + "\n".join(bad[:3])


# --- (b) finite differences along a trajectory ---------------------------------------------------


def reference(spec: ModelSpec, t: float, n: int = 5) -> list[float]:
    """A smooth reference inside the stroke: a sum of two sines, x1d and n − 1 exact derivatives."""
    lo, hi = spec.plant.stroke
    a = 0.04 * (hi - lo)
    out = [0.0] * n
    for amp, w in ((a, 2.0 * math.pi * 0.5), (0.3 * a, 2.0 * math.pi * 1.3)):
        s, c = math.sin(w * t), math.cos(w * t)
        for k, v in enumerate((s, c, -s, -c, s, c)[:n]):
            out[k] += amp * w**k * v
    out[0] += 0.5 * (lo + hi)
    return out


def simulate(name: str, spool: str, duration: float = 1.2, order: int = 1):
    """Model (6) with the valve of `order` (first: τv·ẋs = −xv + xs; second: ẍs = ωv²·(xv − xs) −
    2ζ·ωv·ẋs), the plant's θ = θ̂ adapting by the projected rate of (8), the loop closed by the valve
    step's command xv. Returns the dense solution s(t) = (x1, x2, P1, P2, xs[, ẋs], θ̂), the law's
    inputs at (t, s) (with a second-order valve the spool entries are the plant's xs, ẋs), the model
    and the law."""
    spec, law = law_of(name, spool, order)
    r = rig(spec)
    v = spec.controller.valve_step
    n_spool = order
    f = evaluator(law, ["xv", *(f"theta{i}_rate" for i in range(1, 7))])

    def inputs(t, s):
        x1, x2, p1, p2 = s[:4]
        spool_state = tuple(s[4:4 + n_spool])
        theta = list(s[4 + n_spool:])
        y = [x1, x2, p1, p2]
        if spool == "measured":
            return reference(spec, t), y + [spool_state[0]], theta, ()
        return reference(spec, t, 5 + order - 1), y, theta, spool_state

    def rhs(t, s):
        ref, y, theta, xv_hat = inputs(t, s)
        out = f(ref, y, theta, xv_hat)
        xs = s[4]
        x2dot, x3dot, x4dot = model_rates(r, y, theta, xs / r.sc4)
        if order == 1:
            valve = [(out["xv"] - xs) / r.tau_v]
        else:
            valve = [s[5], v.omega_v**2 * (out["xv"] - xs) - 2.0 * v.zeta * v.omega_v * s[5]]
        return [s[1], x2dot, x3dot * r.sc3, x4dot * r.sc3, *valve, *(out[f"theta{i}_rate"] for i in range(1, 7))]

    p = spec.plant
    ref0 = reference(spec, 0.0)
    s0 = [ref0[0], ref0[1], p.A2 * (p.Ps + p.Pr) / (p.A1 + p.A2), p.A1 * (p.Ps + p.Pr) / (p.A1 + p.A2),
          *[0.0] * n_spool, *spec.theta0]
    spool_scale = [1.0] if order == 1 else [1.0, v.omega_v]
    scale = np.array([1e-3, 1e-2, p.Ps, p.Ps, *spool_scale,
                      *(max(abs(t.max), abs(t.min)) for t in spec.controller.theta)])
    sol = solve_ivp(rhs, (0.0, duration), s0, method="DOP853", rtol=1e-13, atol=1e-14 * scale, dense_output=True)
    assert sol.success, sol.message
    return sol.sol, inputs, spec, law


@pytest.mark.parametrize("name", list(SOURCES))
def test_udot_c_is_the_time_derivative_of_ud_along_a_simulated_trajectory(name: str) -> None:
    solution, inputs, spec, law = simulate(name, "measured")
    f = evaluator(law, ["ud", "udot_c", "alpha3", *(f"dud_d{n}" for n in ("x1", "x2", "x3", "x4", "t")),
                        *(f"dud_dtheta{i}" for i in range(1, 7))])
    lo = np.array([t.min for t in spec.controller.theta])
    hi = np.array([t.max for t in spec.controller.theta])
    adapted = np.array([t.gamma > 0 for t in spec.controller.theta])
    r = rig(spec)
    h = FD_STEP
    checked, bad, worst = 0, [], 0.0
    for t in np.linspace(0.2, 1.1, 61):
        values = [f(*inputs(tk, solution(tk))) for tk in t + h * np.arange(-2, 3)]
        if len({v["alpha3"] >= 0 for v in values}) > 1:
            continue  # the branch of (19) switches inside the stencil: ud has a kink there
        s = solution(t)
        assert np.all((s[5:] > lo) & (s[5:] < hi) | ~adapted), "theta_hat reached a bound"
        u = [v["ud"] for v in values]
        fd = (u[0] - 8 * u[1] + 8 * u[3] - u[4]) / (12 * h)
        mid = values[2]
        # the scale the derivative is summed from: the chain rule's terms at the middle point
        ref, y, theta, _ = inputs(t, s)
        x2dot, x3dot, x4dot = model_rates(r, y, theta, s[4] / r.sc4)
        scale = (abs(mid["dud_dx1"] * y[1]) + abs(mid["dud_dx2"] * x2dot) + abs(mid["dud_dx3"] * x3dot)
                 + abs(mid["dud_dx4"] * x4dot) + abs(mid["dud_dt"]))
        err = abs(fd - mid["udot_c"]) / (abs(mid["udot_c"]) + scale)
        worst = max(worst, err)
        checked += 1
        if err > FD_RTOL:
            bad.append(f"t={t:.4f}: fd {fd!r} udot_c {mid['udot_c']!r} (rel {err:.2e})")
    print(f"{name}: udot_c vs central differences of ud, {checked} points, worst relative {worst:.2e}")
    assert checked >= 40, checked
    assert not bad, f"{len(bad)} of {checked} differ (worst {worst:.2e}):\n" + "\n".join(bad[:5])


@pytest.mark.parametrize("name", list(SOURCES))
def test_alpha4dot_c_is_the_time_derivative_of_alpha4_along_a_simulated_trajectory(name: str) -> None:
    """Step 4: the plant with its second-order valve, the law's spool inputs the plant's (xs, ẋs):
    α̇4c equals the central differences of α4 along the closed loop (stencils where the branch of
    (19) or of the spool's sign switches, or a spool entry is clamped, skipped)."""
    solution, inputs, spec, law = simulate(name, "estimated", duration=0.65, order=2)  # the stiff order-2 loop: 0.65 s
    f = evaluator(law, ["alpha4", "alpha4dot_c", "alpha3", "us", "vs",
                        *(f"dalpha4_d{n}" for n in ("x1", "x2", "x3", "x4", "t", "us")),
                        *(f"dalpha4_dtheta{i}" for i in range(1, 7)), *(f"theta{i}_rate" for i in range(1, 7))])
    lo = np.array([t.min for t in spec.controller.theta])
    hi = np.array([t.max for t in spec.controller.theta])
    adapted = np.array([t.gamma > 0 for t in spec.controller.theta])
    xv_max, rate_max = spec.controller.xv_max, spool_rate_bound(spec)
    r = rig(spec)
    h = FD_STEP
    checked, bad, worst, clamped = 0, [], 0.0, 0
    for t in np.linspace(0.2, 0.6, 61):
        stencil = [inputs(tk, solution(tk)) for tk in t + h * np.arange(-2, 3)]
        values = [f(*point) for point in stencil]
        if len({v["alpha3"] >= 0 for v in values}) > 1 or len({v["us"] >= 0 for v in values}) > 1:
            continue  # a branch of (19) or of (5) for the spool switches inside the stencil: a kink
        if any(abs(p[3][0]) > xv_max or abs(p[3][1]) > rate_max for p in stencil):
            clamped += 1
            continue
        s = solution(t)
        assert np.all((s[6:] > lo) & (s[6:] < hi) | ~adapted), "theta_hat reached a bound"
        a = [v["alpha4"] for v in values]
        fd = (a[0] - 8 * a[1] + 8 * a[3] - a[4]) / (12 * h)
        mid = values[2]
        ref, y, theta, _ = stencil[2]
        x2dot, x3dot, x4dot = model_rates(r, y, theta, s[4] / r.sc4)
        scale = (abs(mid["dalpha4_dx1"] * y[1]) + abs(mid["dalpha4_dx2"] * x2dot) + abs(mid["dalpha4_dx3"] * x3dot)
                 + abs(mid["dalpha4_dx4"] * x4dot) + abs(mid["dalpha4_dt"]) + abs(mid["dalpha4_dus"] * mid["vs"])
                 + sum(abs(mid[f"dalpha4_dtheta{i}"] * mid[f"theta{i}_rate"]) for i in range(1, 7)))
        err = abs(fd - mid["alpha4dot_c"]) / (abs(mid["alpha4dot_c"]) + scale)
        worst = max(worst, err)
        checked += 1
        if err > FD_RTOL:
            bad.append(f"t={t:.4f}: fd {fd!r} alpha4dot_c {mid['alpha4dot_c']!r} (rel {err:.2e})")
    print(f"{name} order 2: alpha4dot_c vs central differences of alpha4, {checked} points ({clamped} with a "
          f"clamped spool skipped), worst relative {worst:.2e}")
    assert checked >= 40, checked
    assert not bad, f"{len(bad)} of {checked} differ (worst {worst:.2e}):\n" + "\n".join(bad[:5])


# --- the generated Python step ------------------------------------------------------------------


PY_RTOL = 1e-12


def operand_scale(spec: ModelSpec, v: dict[str, float], terms: float, terms4: float = 0.0) -> dict[str, float]:
    """The size of what xv_raw = Sc4·uc is summed from: first order uc = us + τv·(u̇dc − k4·z4 −
    (w3/w4)·θ̂3·G·z3) (`terms`: Σ|terms of u̇dc|), second order uc = us + (2ζ/ωv)·vs + (α̇4c − k5·z5 −
    (w4/w5)·z4)/ωv² (`terms4`: Σ|terms of α̇4c|); and of α4, z5: two orders of evaluation differ by a
    few ulp of it."""
    vs = spec.controller.valve_step
    sc4 = spec.scaling.Sc4
    alpha4 = terms + vs.k4 * abs(v["z4"]) + spec.controller.w3 / vs.w4 * abs(v["theta3_c"] * v["G"] * v["z3"])
    if vs.order == 1:
        uc = abs(v["us"]) + vs.tau_v * (terms + vs.k4 * abs(v["z4"]) + abs(v["uc"] - v["us"]) / vs.tau_v)
        return {"xv": sc4 * uc, "xv_raw": sc4 * uc, "alpha4": uc / vs.tau_v}
    uc = (abs(v["us"]) + 2.0 * vs.zeta / vs.omega_v * abs(v["vs"])
          + (terms4 + vs.k5 * (abs(v["vs"]) + alpha4) + vs.w4 / vs.w5 * abs(v["z4"])) / vs.omega_v**2)
    return {"xv": sc4 * uc, "xv_raw": sc4 * uc, "alpha4": alpha4, "z5": abs(v["vs"]) + alpha4}


def alpha4_terms(r: Rig, ref, y, theta, v: dict[str, float]) -> float:
    """Σ|terms of α̇4c| at a point, from the law's own partials and rates (the size it is summed from)."""
    x2dot, x3dot, x4dot = model_rates(r, y, theta, v["us"])
    return (abs(v["dalpha4_dx1"] * y[1]) + abs(v["dalpha4_dx2"] * x2dot) + abs(v["dalpha4_dx3"] * x3dot)
            + abs(v["dalpha4_dx4"] * x4dot) + abs(v["dalpha4_dt"]) + abs(v["dalpha4_dus"] * v["vs"])
            + sum(abs(v[f"dalpha4_dtheta{i}"] * v[f"theta{i}_rate"]) for i in range(1, 7)))


def python_step(law: ValveStepLaw) -> tuple[types.ModuleType, object]:
    """The valve-step law lowered (arcgen.codegen.ir.lower) and rendered by the Python backend, as a module."""
    ir = lower(law.step)
    (source,) = render_python(ir).values()
    module = types.ModuleType("valve_step")
    exec(compile(source, "valve_step.py", "exec"), module.__dict__)  # noqa: S102 - the backend's own output
    return module, ir


BUILDS = [(name, spool, 1) for name in SOURCES for spool in SPOOLS] + [(name, "estimated", 2) for name in SOURCES]


@pytest.mark.parametrize(("name", "spool", "order"), BUILDS)
def test_the_generated_python_step_of_a_valve_step_build_is_the_law_evaluated_directly(name: str, spool: str,
                                                                                      order: int) -> None:
    spec, law = law_of(name, spool, order)
    r = rig(spec)
    module, ir = python_step(law)
    estimated, second = spool == "estimated", order == 2
    assert module.OUTPUTS == ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3", "z4", "xv_d", "alpha4",
                              *(["z5"] if second else []))
    assert [g.name for g in ir.inputs] == ["ref", "y", "theta_hat", *(["xv_hat"] if estimated else [])]
    assert ir.input("ref").entries == (REF_VALVE2_NAMES if second else REF_VALVE_NAMES)
    assert (ir.input("y").entries[-1] == "xv_meas") != estimated
    assert [s.name for s in ir.states] == ["theta_hat", *(["xv_hat"] if estimated else [])]
    spool_next = {(True, False): ["xv_hat_next"], (True, True): ["xv_hat_next", "dxv_hat_next"]}
    next_names = [*(f"{n}_next" for n in THETA_NAMES), *spool_next.get((estimated, second), [])]
    names = [*module.OUTPUTS, *next_names]
    extra = list(CHAIN4) + ["dxs", *(f"dalpha4_d{n}" for n in ("x1", "x2", "x3", "x4", "t", "us"))] if second else []
    f = evaluator(law, list(dict.fromkeys([*names, *CHAIN, "z4", "uc", "xs", "xv_raw", "G", "z3", *extra])))
    points = random_points(spec, 100, seed=7, spool=spool)
    tables = [np.array([p[k] for p in points]) for k in range(4 if estimated else 3)]
    batch = module.step_batch(*tables)
    n_out = len(module.OUTPUTS)
    phi = spool_transition(spec) if second else None
    worst = 0.0
    for j, (ref, y, theta, xv_hat) in enumerate(points):
        result = module.step(ref, y, theta, *([xv_hat] if estimated else []))
        outputs, nexts, status = result[:n_out], result[n_out:-1], result[-1]
        direct = f(ref, y, theta, xv_hat)
        direct["theta3_c"] = min(max(theta[2], r.lo[2]), r.hi[2])
        partials = (direct["dud_dx1"], direct["dud_dx2"], direct["dud_dx3"], direct["dud_dx4"], [0.0] * 4,
                    np.array([direct[f"dud_dtheta{i}"] for i in range(1, 7)]))
        terms = chain_terms(r, ref, y, theta, direct["us"], [direct[f"tau_{i}"] for i in range(1, 7)], partials)
        terms4 = alpha4_terms(r, ref, y, theta, direct) if second else 0.0
        scales = operand_scale(spec, direct, float(np.abs(terms).sum()) + abs(direct["dud_dt"]), terms4)
        if second:
            (p11, p12), (p21, p22) = phi
            xs, dxs, xv = direct["xs"], direct["dxs"], direct["xv"]
            scales["xv_hat_next"] = abs(p11 * xs) + abs(p12 * dxs) + abs(1.0 - p11) * (abs(xv) + scales["xv"])
            scales["dxv_hat_next"] = abs(p21) * (abs(xs) + abs(xv) + scales["xv"]) + abs(p22 * dxs)
        else:
            scales["xv_hat_next"] = scales["xv"] + abs(direct["xs"])
        assert status & 17 == 0, status  # neither a non-finite input nor a numeric fault
        # bit 4 is the saturation of this step's command Sc4·uc, not of the paper's xv_d; bit 2 the stroke's
        assert bool(status & 4) == (abs(direct["xv_raw"]) > spec.controller.xv_max)
        assert bool(status & 2) == (not spec.plant.stroke[0] <= y[0] <= spec.plant.stroke[1])
        scalar = [*outputs, *(v for group in nexts for v in group)]
        vector = [*(b[j] for b in batch[:n_out]), *(v for group in batch[n_out:-1] for v in group[j])]
        for k, a, b in zip(names, scalar, vector, strict=True):
            for value in (a, float(b)):
                # the other outputs: relative to |value| + 1, as everywhere (α3, z3 are differences)
                worst = max(worst, abs(value - direct[k]) / (abs(direct[k]) + scales.get(k, 1.0)))
                assert within(value, direct[k], scales.get(k, 1.0), PY_RTOL), (k, value, direct[k])
        assert batch[-1][j] == status
    print(f"{name} {spool} order {order}: generated Python step vs the law evaluated directly, worst relative "
          f"{worst:.2e}; ops after CSE {ir.ops_after_cse}")


@pytest.mark.parametrize(("spool", "order"), [("measured", 1), ("estimated", 1), ("estimated", 2)])
def test_both_backends_of_a_valve_step_build_load_and_give_the_law(spool: str, order: int, tmp_path: Path) -> None:
    """The build's files (arcgen.hydraulics.pipeline.generate: every backend from one IR), loaded by arcgen.load with
    the Python and the C backend, give the direct evaluation's command, z4, α4 (z5) and next states."""
    import arcgen
    from arcgen.hydraulics.pipeline import generate

    spec, law = law_of("heldout_boom", spool, order)
    _, files, _ = generate(spec)
    for file, data in files.items():
        (tmp_path / file).write_bytes(data)
    spool_next = ([] if spool == "measured" else ["xv_hat_next"]) + (["dxv_hat_next"] if order == 2 else [])
    f = evaluator(law, ["xv", "z4", "xv_d", "alpha4", *(["z5"] if order == 2 else []),
                        *(f"{n}_next" for n in THETA_NAMES), *spool_next])
    points = random_points(spec, 20, seed=11, spool=spool)
    for backend in ("python", "c"):
        ctrl = arcgen.load(tmp_path, backend=backend)
        for ref, y, theta, xv_hat in points:
            r = ctrl.step(ref, y, theta, *([xv_hat] if xv_hat else []))
            direct = f(ref, y, theta, xv_hat)
            assert r.status & 17 == 0
            assert r.xv == pytest.approx(direct["xv"], rel=1e-9, abs=1e-9)
            assert r.z4 == pytest.approx(direct["z4"], rel=1e-9, abs=1e-9)
            assert r.alpha4 == pytest.approx(direct["alpha4"], rel=1e-9, abs=1e-9)
            if order == 2:
                assert r.z5 == pytest.approx(direct["z5"], rel=1e-9, abs=1e-9)
            assert list(r.theta_next) == pytest.approx([direct[f"{n}_next"] for n in THETA_NAMES], rel=1e-12)
            if xv_hat:
                assert list(r.xv_next) == pytest.approx([direct[n] for n in spool_next], rel=1e-9, abs=1e-9)


def test_the_spool_estimate_is_kept_in_its_bounds_and_follows_the_zero_command_after_a_fault() -> None:
    spec, law = law_of("swing_arm", "estimated")
    module, _ = python_step(law)
    n_out = len(module.OUTPUTS)
    ref, y, theta, _ = random_points(spec, 1, seed=3, spool="estimated")[0]
    xv_max, decay = spec.controller.xv_max, math.exp(-spec.controller.Ts / spec.controller.valve_step.tau_v)
    # the law: xs = clamp(xv_hat), xv_hat_next = xv + (xs - xv)*exp(-Ts/tau_v)
    for xv_hat in (3.0, 25.0, -40.0):
        result = module.step(ref, y, theta, [xv_hat])
        xv, (xv_next,) = result[0], result[-2]
        xs = min(max(xv_hat, -xv_max), xv_max)
        assert xv_next == pytest.approx(xv + (xs - xv) * decay, rel=1e-12, abs=1e-12)
        assert -xv_max <= xv_next <= xv_max
    # a non-finite input: xv = 0, theta_hat kept, xv_hat_next the lag's response over one sample to the
    # 0 sent, from the given xv_hat clamped (0 where not finite)
    for bad_y, xv_hat, pinned in (([math.nan, *y[1:]], 4.0, 4.0), (y, math.inf, 0.0), (y, math.nan, 0.0),
                                  ([math.nan, *y[1:]], 30.0, xv_max)):
        result = module.step(ref, bad_y, theta, [xv_hat])
        assert result[-1] == module.STATUS_NONFINITE_INPUT
        assert result[:n_out] == (0.0,) * n_out
        assert result[-2] == (pytest.approx(pinned * decay, rel=1e-15, abs=0.0),) and result[-3] == tuple(theta)


@pytest.mark.parametrize("name", list(SOURCES))
def test_the_second_order_spool_estimate_is_the_held_commands_exact_response_kept_in_its_bounds(name: str) -> None:
    """(xs, ẋs)_next of a second-order valve: the lag ẍs = ωv²·(xv − xs) − 2ζ·ωv·ẋs integrated over one
    sample with xv held (a fine DOP853, not the law's Φ), each entry clamped to ±xv_max, ±2·ωv·xv_max;
    the inputs clamped to those bounds first; after a non-finite input the response to the 0 sent
    from the given estimate clamped (0 where not finite), θ̂ kept, every output 0."""
    spec, law = law_of(name, "estimated", 2)
    module, _ = python_step(law)
    n_out = len(module.OUTPUTS)
    v, c = spec.controller.valve_step, spec.controller
    xv_max, rate_max = c.xv_max, spool_rate_bound(spec)
    assert rate_max == pytest.approx(2.0 * 2.0 * math.pi * spec.plant.valve.bandwidth * xv_max, rel=1e-15)
    ref, y, theta, _ = random_points(spec, 1, seed=3, spool="estimated")[0]

    def held(xs: float, dxs: float, xv: float) -> tuple[float, float]:
        sol = solve_ivp(lambda _t, s: [s[1], v.omega_v**2 * (xv - s[0]) - 2.0 * v.zeta * v.omega_v * s[1]],
                        (0.0, c.Ts), [xs, dxs], method="DOP853", rtol=1e-13, atol=1e-13 * xv_max)
        return float(sol.y[0, -1]), float(sol.y[1, -1])

    worst = 0.0
    for xv_hat in ((3.0, 0.0), (-2.0, 0.3 * rate_max), (0.5 * xv_max, -0.7 * rate_max), (25.0, 0.0),
                   (-40.0, 5.0 * rate_max), (0.0, -9.0 * rate_max)):
        result = module.step(ref, y, theta, list(xv_hat))
        xv, nxt = result[0], result[-2]
        xs, dxs = min(max(xv_hat[0], -xv_max), xv_max), min(max(xv_hat[1], -rate_max), rate_max)
        position, rate = held(xs, dxs, xv)
        expected = (min(max(position, -xv_max), xv_max), min(max(rate, -rate_max), rate_max))
        worst = max(worst, abs(nxt[0] - expected[0]) / xv_max, abs(nxt[1] - expected[1]) / rate_max)
        assert nxt[0] == pytest.approx(expected[0], rel=1e-10, abs=1e-10 * xv_max)
        assert nxt[1] == pytest.approx(expected[1], rel=1e-10, abs=1e-10 * rate_max)
        assert -xv_max <= nxt[0] <= xv_max and -rate_max <= nxt[1] <= rate_max
    # after a non-finite input: the response over one sample to the 0 sent, from the given estimate
    # clamped (0 where not finite), each entry clamped
    for bad_y, xv_hat, pinned in (([math.nan, *y[1:]], (4.0, 1.0), (4.0, 1.0)),
                                  (y, (math.inf, 2.0), (0.0, 2.0)), (y, (1.0, math.nan), (1.0, 0.0)),
                                  ([math.nan, *y[1:]], (30.0, -9.0 * rate_max), (xv_max, -rate_max))):
        result = module.step(ref, bad_y, theta, list(xv_hat))
        assert result[-1] == module.STATUS_NONFINITE_INPUT
        assert result[:n_out] == (0.0,) * n_out and result[-3] == tuple(theta)
        position, rate = held(*pinned, 0.0)
        nxt = result[-2]
        assert nxt[0] == pytest.approx(min(max(position, -xv_max), xv_max), rel=1e-10, abs=1e-10 * xv_max)
        assert nxt[1] == pytest.approx(min(max(rate, -rate_max), rate_max), rel=1e-10, abs=1e-10 * rate_max)
    print(f"{name}: the second-order spool estimate vs the held command's response, worst {worst:.2e} of its bound")


def test_a_second_order_valve_reads_k5_and_w5_and_its_lag_and_a_first_order_one_as_before() -> None:
    spec, _ = law_of("swing_arm", "estimated", 2)
    v = spec.controller.valve_step
    assert (v.order, v.k5, v.w5, v.w4, v.tau_v) == (2, 150.0, spec.controller.w3, spec.controller.w3, None)
    assert v.omega_v == pytest.approx(2.0 * math.pi * 20.0, rel=1e-15) and v.zeta == 0.7
    boom, _ = law_of("heldout_boom", "estimated", 2)
    assert (boom.controller.valve_step.w4, boom.controller.valve_step.w5) == (0.7, 0.4)
    first, _ = law_of("swing_arm", "estimated")
    assert (first.controller.valve_step.order, first.controller.valve_step.k5) == (1, None)
    assert first.controller.valve_step.tau_v == pytest.approx(1.0 / (2.0 * math.pi * 10.0), rel=1e-15)
    assert first.controller.valve_step.describe() == (f"k4 60.0, w4 {first.controller.w3!r}, spool estimated, "
                                                      f"tau_v {first.controller.valve_step.tau_v!r}")


def test_a_design_passes_k5_as_a_symbol_like_k4() -> None:
    """valve_step_law(spec, gains) takes k4 and k5 as sympy symbols (a design's independent
    variables): the law at the model's own values equals the built one."""
    import sympy as sp

    spec, law = law_of("swing_arm", "estimated", 2)
    k4, k5 = sp.symbols("k4 k5", real=True, positive=True)
    symbolic = valve_step_law(spec, {"k4": k4, "k5": k5})
    assert k4 in symbolic.derivation.variables and k5 in symbolic.derivation.variables
    ref, y, theta, xv_hat = random_points(spec, 1, seed=5, spool="estimated")[0]
    at = {k4: spec.controller.valve_step.k4, k5: spec.controller.valve_step.k5}
    names = ["xv_raw", "alpha4", "z5"]
    got = evaluator_at(symbolic, names, at)(ref, y, theta, xv_hat)
    want = evaluator(law, names)(ref, y, theta, xv_hat)
    for n in names:
        assert got[n] == pytest.approx(want[n], rel=1e-12, abs=1e-12), n
    with pytest.raises(ValueError, match="k5 is the gain of step 4"):
        valve_step_law(law_of("swing_arm", "estimated")[0], {"k5": k5})


def evaluator_at(law: ValveStepLaw, names: list[str], values: dict):
    """`evaluator` of a law whose definitions hold symbols (a design's gains), at `values` for them."""
    import dataclasses

    from arcgen.hydraulics.derivation import Derivation

    d = Derivation(list(law.derivation.variables))
    d.definitions = {k: e.xreplace(values) for k, e in law.derivation.definitions.items()}
    fixed = dataclasses.replace(law, derivation=d, outputs={k: sp_subs(e, values) for k, e in law.outputs.items()},
                                quantities={k: sp_subs(e, values) for k, e in law.quantities.items()})
    return evaluator(fixed, names)


def sp_subs(expr, values):
    return expr.xreplace(values) if hasattr(expr, "xreplace") else expr


def test_a_model_without_valve_step_builds_the_papers_law_and_one_with_it_the_valve_steps() -> None:
    spec, _ = law_of("swing_arm", "measured")
    assert isinstance(arc_law(spec), ValveStepLaw)
    plain = parse_model(SOURCES["swing_arm"].read_text(), "swing_arm.yaml")
    assert not isinstance(arc_law(plain), ValveStepLaw)
