"""Self-checks of the hand reference of the valve step (tests/reference/valve_step_reference.py).

Nothing here uses the generator: the reference is checked against docs/valve_step.md's formula,
against a finite difference of its own ud along trajectories of ARC_SPEC's model (6), against the
hand partials of the existing hand reference of steps 1 and 2, and against the safety rules.
"""

from __future__ import annotations

import copy
import math
import random

import pytest
from reference import arc_reference as arc
from reference import valve_step_reference as vs

# --------------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------------


def model_paper() -> dict:
    """The paper's swing arm with the valve step: k4 = 60, w4 = w3, estimated spool, 10 Hz lag."""
    model = arc.paper_model()
    model["plant"]["valve"] = {"order": 1, "bandwidth": 10.0}
    model["controller"]["valve_step"] = {"k4": 60.0, "w4": model["controller"]["w3"], "spool": "estimated"}
    return model


def model_theorem() -> dict:
    """Theorem-1 gains with eps terms, friction, leakage, all six adapted, a measured spool.

    A second-order valve (15 Hz, zeta = 0.8: stepped as the lag tau_v = 2*zeta/omega_v),
    w2 != w3 != w4 and unequal c_theta3, so that every term of the law is exercised.
    """
    model = arc.paper_model()
    plant, ctrl = model["plant"], model["controller"]
    plant.update({"b": 2000.0, "Fc": 300.0, "Ctm": 2e-13, "Cem1": 1e-13, "Cem2": 1.5e-13})
    plant["valve"] = {"order": 2, "bandwidth": 15.0, "zeta": 0.8}
    ctrl.update(
        {
            "gain_form": "theorem",
            "w2": 1.5,
            "w3": 0.8,
            "eps2": 50.0,
            "eps3": 2.0e4,
            "delta_d": 0.5,
            "c_theta3": [1.0, 2.0, 0.5, 1.0, 1.5, 0.7],
            "valve_step": {"k4": 45.0, "w4": 2.0, "spool": "measured"},
        }
    )
    nominal = arc.nominal_theta(model)
    for name, gam, init in zip(arc.THETA_NAMES, (0.05, 0.5, 1e-3, 1e-3, 1e-3, 1e-3), nominal, strict=True):
        ctrl["theta"][name]["gamma"] = gam
        ctrl["theta"][name]["init"] = init
    return model


MODELS = {"paper": model_paper, "theorem": model_theorem}
SEED_SUFFIX, N_POINTS = "", 30  # random points per kind in the directional check


def frozen(model: dict) -> dict:
    """The same model with Gamma = 0 (theta_hat constant)."""
    model = copy.deepcopy(model)
    for entry in model["controller"]["theta"].values():
        entry["gamma"] = 0.0
    return model


def call(model: dict, ref, y4, theta, xs: float) -> dict:
    """The reference with the spool xs given the way the model's spool option wants it."""
    if model["controller"]["valve_step"]["spool"] == "measured":
        return vs.reference_valve_step(model, ref, [*y4, xs], theta)
    return vs.reference_valve_step(model, ref, y4, theta, xs)


# --------------------------------------------------------------------------------------------
# the test's own calculable dynamics (ARC_SPEC model (6) with theta_hat, d = 0, the spool as input)
# --------------------------------------------------------------------------------------------


def spec_rates(model: dict, ref, y4, theta, xs: float) -> tuple[float, float, float, list[float]]:
    """Return (dx2, dx3, dx4, dtheta) of model (6) with theta_hat and u = xs/Sc4.

    dx2 and tau come from the existing hand reference of steps 1-2; the pressure rates are
    written here from ARC_SPEC (5), (6); dtheta is the projected gamma*tau.
    """
    law = arc._law(model)
    step = arc.reference_step(model, ref[:4], y4, theta)
    x1, x2, p1, p2 = y4
    x3, x4 = p1 / law.sc3, p2 / law.sc3
    u = xs / law.sc4
    x1h = min(max(x1, law.stroke_min), law.stroke_max)
    h1 = law.vh / (law.vh1 + law.a1 * x1h)
    h2 = law.vh / (law.vh2 - law.a2 * x1h)
    if u >= 0.0:
        dp1, dp2 = law.ps_bar - x3, x4 - law.pr_bar
    else:
        dp1, dp2 = x3 - law.pr_bar, law.ps_bar - x4
    g3 = math.sqrt(max(dp1, law.dp_min_bar))
    g4 = law.kqc * math.sqrt(max(dp2, law.dp_min_bar))
    t1, t2, t3, t4, t5, t6 = theta
    dx3 = h1 * (t3 * (-law.a1_bar * x2 + g3 * u) - t4 * (x3 - x4) - t5 * (x3 - law.pr_bar))
    dx4 = h2 * (t3 * (law.a2_bar * x2 - g4 * u) + t4 * (x3 - x4) - t6 * (x4 - law.pr_bar))
    dtheta = []
    for th, gam, ta, lo, hi in zip(theta, law.gamma, step["tau"], law.theta_min, law.theta_max, strict=True):
        rate = gam * ta
        dtheta.append(0.0 if (th >= hi and rate > 0.0) or (th <= lo and rate < 0.0) else rate)
    return step["x2dot_hat"], dx3, dx4, dtheta


# a smooth reference: a sum of sines with analytic derivatives up to the fourth
_WAVES = (
    (0.03, 2.0 * math.pi * 0.5, 0.0),
    (0.008, 2.0 * math.pi * 1.3, 0.4),
    (0.002, 2.0 * math.pi * 3.1, 1.1),
)


def reference(t: float) -> list[float]:
    out = [0.0] * 5
    for amp, om, ph in _WAVES:
        s, c = math.sin(om * t + ph), math.cos(om * t + ph)
        out[0] += amp * s
        out[1] += amp * om * c
        out[2] -= amp * om**2 * s
        out[3] -= amp * om**3 * c
        out[4] += amp * om**4 * s
    return out


def closed_loop(model: dict):
    """The right-hand side of plant (6) with theta_hat, the valve lag and the reference's command.

    State s = (x1, x2, x3, x4, xs, th1..th6).  The plant valve is the first-order lag with the
    controller's tau_v (fed the clamped command xv).
    """
    law = arc._law(model)
    tau_v = vs.valve_settings(model).tau_v

    def rhs(t: float, s: list[float]) -> list[float]:
        ref = reference(t)
        y4 = [s[0], s[1], s[2] * law.sc3, s[3] * law.sc3]
        theta = s[5:]
        out = call(model, ref, y4, theta, s[4])
        dx2, dx3, dx4, dtheta = spec_rates(model, ref, y4, theta, s[4])
        return [s[1], dx2, dx3, dx4, (out["xv"] - s[4]) / tau_v, *dtheta]

    return rhs


def rk4(rhs, t: float, s: list[float], h: float) -> list[float]:
    k1 = rhs(t, s)
    k2 = rhs(t + h / 2, [a + h / 2 * b for a, b in zip(s, k1, strict=True)])
    k3 = rhs(t + h / 2, [a + h / 2 * b for a, b in zip(s, k2, strict=True)])
    k4 = rhs(t + h, [a + h * b for a, b in zip(s, k3, strict=True)])
    return [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)]


def initial_state(model: dict) -> list[float]:
    """Near the reference at t = 0, with small errors z2, z3, z4 != 0."""
    law = arc._law(model)
    ref = reference(0.0)
    theta = list(law.theta_init)
    x1, x2 = ref[0] + 1e-3, ref[1] + 0.01
    y4 = [x1, x2, 0.5 * law.ps_bar * law.sc3, 0.5 * law.ps_bar * law.sc3]
    load = call(model, ref, y4, theta, 0.0)["alpha2"] + 0.02  # x3 - Ac*x4, so z3 = 0.02
    x4 = (law.ps_bar - load) / (1.0 + law.ac)  # and x3 + x4 = Ps/Sc3
    x3 = law.ps_bar - x4
    y4[2], y4[3] = x3 * law.sc3, x4 * law.sc3
    xs = call(model, ref, y4, theta, 0.0)["xv_d"] + 0.1
    return [x1, x2, x3, x4, xs, *theta]


def ud_at(model: dict, t: float, s: list[float]) -> dict:
    law = arc._law(model)
    return call(model, reference(t), [s[0], s[1], s[2] * law.sc3, s[3] * law.sc3], s[5:], s[4])


# --------------------------------------------------------------------------------------------
# (1) the command reduces as the formula says
# --------------------------------------------------------------------------------------------


def _balanced_point(model: dict) -> tuple[list[float], list[float], list[float], float]:
    """A point with z3 = 0 and z4 = 0 (to rounding): P1 from alpha2, the spool at xv_d."""
    law = arc._law(model)
    ref = [0.03, 0.12, -0.4, 2.0, 5.0]
    theta = [law.theta_init[0] * 1.1, 0.3, *law.theta_init[2:]]
    p2 = 0.35 * law.ps_bar * law.sc3
    y4 = [0.025, 0.1, 0.5 * law.ps_bar * law.sc3, p2]
    alpha2 = call(model, ref, y4, theta, 0.0)["alpha2"]
    y4[2] = (alpha2 + law.ac * p2 / law.sc3) * law.sc3
    xs = call(model, ref, y4, theta, 0.0)["xv_d"]
    assert abs(xs) < law.xv_max
    return ref, y4, theta, xs


@pytest.mark.parametrize("name", MODELS)
def test_command_with_zero_errors_is_xvd_plus_tau_v_times_udot(name: str) -> None:
    """z3 = z4 = 0: xv_raw = Sc4*(us + tau_v*udot_c) = xv_d + Sc4*tau_v*udot_c, for any k4, w4."""
    model = MODELS[name]()
    law = arc._law(model)
    ref, y4, theta, xs = _balanced_point(model)
    out = call(model, ref, y4, theta, xs)
    assert abs(out["z3"]) < 1e-13
    assert abs(out["z4"]) < 1e-13 * max(1.0, abs(out["ud"]))
    expected = out["xv_d"] + law.sc4 * out["tau_v"] * out["udot_c"]
    assert abs(out["udot_c"]) > 1.0  # the rate term is not trivially small here
    assert out["xv_raw"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    for k4 in (1.0, 60.0, 1000.0):
        for w4 in (0.1, 1.0, 10.0):
            changed = copy.deepcopy(model)
            changed["controller"]["valve_step"].update({"k4": k4, "w4": w4})
            other = call(changed, ref, y4, theta, xs)
            assert other["xv_raw"] == pytest.approx(out["xv_raw"], rel=1e-11, abs=1e-11)
            assert other["udot_c"] == out["udot_c"]


@pytest.mark.parametrize("name", MODELS)
def test_command_terms_in_k4_and_w4(name: str) -> None:
    """Away from z3 = z4 = 0 the k4 and w4 terms enter as -tau_v*(k4*z4 + (w3/w4)*th3*G*z3)."""
    model = MODELS[name]()
    law = arc._law(model)
    ref, y4, theta, xs = _balanced_point(model)
    y4 = [y4[0], y4[1], y4[2] + 2.0e5, y4[3]]
    xs += 0.3
    base = call(model, ref, y4, theta, xs)
    tau_v, z3, z4 = base["tau_v"], base["z3"], base["z4"]
    gain = base["alpha3"] * law.sc4 / base["xv_d"]  # G = alpha3/ud from outputs only
    assert abs(z3) > 1e-3
    assert abs(z4) > 1e-3
    settings = model["controller"]["valve_step"]
    w4 = settings["w4"]
    for k4 in (1.0, 300.0):
        changed = copy.deepcopy(model)
        changed["controller"]["valve_step"]["k4"] = k4
        delta = call(changed, ref, y4, theta, xs)["xv_raw"] - base["xv_raw"]
        assert delta == pytest.approx(-law.sc4 * tau_v * (k4 - settings["k4"]) * z4, rel=1e-9)
    changed = copy.deepcopy(model)
    changed["controller"]["valve_step"]["w4"] = 2.0 * w4
    delta = call(changed, ref, y4, theta, xs)["xv_raw"] - base["xv_raw"]
    cross = (law.w3 / w4 - law.w3 / (2.0 * w4)) * theta[2] * gain * z3
    assert delta == pytest.approx(law.sc4 * tau_v * cross, rel=1e-9)
    # the whole formula of step 4, from outputs and the reference's udot_c
    whole = base["xs"] + law.sc4 * tau_v * (
        base["udot_c"] - settings["k4"] * z4 - (law.w3 / w4) * theta[2] * gain * z3
    )
    assert base["xv_raw"] == pytest.approx(whole, rel=1e-12)


def test_fast_valve_limit_and_tau_v() -> None:
    """tau_v -> 0: the command tends to the spool; tau_v of both orders; the exact spool update."""
    model = model_paper()
    ref, y4, theta, xs = _balanced_point(model)
    xs += 0.5
    fast = copy.deepcopy(model)
    fast["plant"]["valve"]["bandwidth"] = 1e9
    out = call(fast, ref, y4, theta, xs)
    assert abs(out["xv_raw"] - xs) < 1e-3
    assert out["tau_v"] == pytest.approx(1.0 / (2.0 * math.pi * 1e9), rel=1e-15)
    assert vs.valve_settings(model).tau_v == pytest.approx(1.0 / (2.0 * math.pi * 10.0), rel=1e-15)
    assert vs.valve_settings(model_theorem()).tau_v == pytest.approx(
        2 * 0.8 / (2 * math.pi * 15.0), rel=1e-15
    )
    # xv_hat_next: the lag tau_v*dxs/dt = -xs + xv over one sample, by a fine RK4
    out = call(model, ref, y4, theta, xs)
    tau_v, ts, xv = out["tau_v"], model["controller"]["Ts"], out["xv"]
    spool, n = xs, 200
    for _ in range(n):
        spool = rk4(lambda _t, s: [(xv - s[0]) / tau_v], 0.0, [spool], ts / n)[0]
    assert out["xv_hat_next"] == pytest.approx(spool, rel=1e-12, abs=1e-13)
    default_w4 = copy.deepcopy(model)
    del default_w4["controller"]["valve_step"]["w4"]
    assert vs.valve_settings(default_w4).w4 == model["controller"]["w3"]
    with pytest.raises(ValueError, match="k4"):
        vs.valve_settings({**model, "controller": {**model["controller"], "valve_step": True}})


# --------------------------------------------------------------------------------------------
# (2) udot_c against a central finite difference of ud
# --------------------------------------------------------------------------------------------


def central_difference(f: list[float], h: float) -> float:
    """The fourth-order central difference from f(-2h), f(-h), f(h), f(2h)."""
    return (f[0] - 8.0 * f[1] + 8.0 * f[2] - f[3]) / (12.0 * h)


def _relative(fd: float, exact: float) -> float:
    return abs(fd - exact) / max(abs(exact), 1.0)


@pytest.mark.parametrize("adapt", [False, True], ids=["theta_const", "theta_adapted"])
@pytest.mark.parametrize("name", MODELS)
def test_udot_c_matches_finite_difference_along_trajectory(name: str, adapt: bool) -> None:
    """Integrate (6) (theta_hat for theta, d = 0) with the valve lag in closed loop; at samples,
    the fourth-order central difference of ud (one RK4 step to each of t +- h, t +- 2h) equals udot_c to 1e-6 relative."""
    model = MODELS[name]()
    if not adapt:
        model = frozen(model)
    law = arc._law(model)
    rhs = closed_loop(model)
    s, t, step = initial_state(model), 0.0, 2e-4
    h = 2e-5
    worst, checked = 0.0, 0
    for k in range(400):
        if k % 40 == 20:
            mid = ud_at(model, t, s)
            near = [ud_at(model, t + m * h, rk4(rhs, t, s, m * h)) for m in (-2, -1, 1, 2)]
            assert mid["status"] == 0
            assert all(o["status"] == 0 for o in near)
            if len({math.copysign(1, o["alpha3"]) for o in (mid, *near)}) == 1:
                fd = central_difference([o["xv_d"] / law.sc4 for o in near], h)
                worst = max(worst, _relative(fd, mid["udot_c"]))
                checked += 1
        s = rk4(rhs, t, s, step)
        t += step
        for th, lo, hi, gam in zip(s[5:], law.theta_min, law.theta_max, law.gamma, strict=True):
            assert gam == 0.0 or lo < th < hi  # the projection stays inactive along this trajectory
    assert checked >= 9  # of 10
    print(f"{name} adapt={adapt}: worst relative error of udot_c {worst:.2e} over {checked} points")
    assert worst <= 1e-6


def _points(model: dict, rng: random.Random, kind: str):
    """Random points of one kind: interior, stroke-clamped, floored, retracting (alpha3 < 0)."""
    law = arc._law(model)
    ps = law.ps_bar * law.sc3
    ref = [
        rng.uniform(-0.1, 0.1),
        rng.uniform(-0.3, 0.3),
        rng.uniform(-3, 3),
        rng.uniform(-30, 30),
        rng.uniform(-300, 300),
    ]
    x1 = rng.uniform(-0.15, 0.15)
    if kind == "stroke":
        x1 = rng.choice((-1, 1)) * rng.uniform(0.21, 0.3)
    y4 = [x1, rng.uniform(-0.3, 0.3), rng.uniform(0.2, 0.8) * ps, rng.uniform(0.2, 0.8) * ps]
    if kind == "floor":  # P1 near Ps, P2 near Pr: both floored on the extending branch
        dp_min = law.dp_min_bar * law.sc3
        y4[2] = ps - rng.uniform(-0.5, 0.5) * dp_min
        y4[3] = rng.uniform(-0.5, 0.5) * dp_min
    theta = [
        rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
        for lo, hi in zip(law.theta_min, law.theta_max)
    ]
    xs = rng.uniform(-law.xv_max, law.xv_max)
    return ref, y4, theta, xs


@pytest.mark.parametrize("kind", ["interior", "stroke", "floor"])
@pytest.mark.parametrize("name", MODELS)
def test_udot_c_matches_directional_difference_at_points(name: str, kind: str) -> None:
    """At random points, also where the stroke clamp or the dp_min floors are active: udot_c is
    the central difference of ud along the rates of valve_step.md 3.3 (written in this test)."""
    model = MODELS[name]()
    law = arc._law(model)
    rng = random.Random(f"{name}-{kind}{SEED_SUFFIX}")
    worst, checked, h = 0.0, 0, 5e-7
    while checked < N_POINTS:
        ref, y4, theta, xs = _points(model, rng, kind)
        mid = call(model, ref, y4, theta, xs)
        if abs(mid["alpha3"]) < 1.0:
            continue
        if kind == "floor" and mid["alpha3"] < 0.0:
            continue
        dx2, dx3, dx4, dtheta = spec_rates(model, ref, y4, theta, xs)
        dy = [y4[1], dx2, dx3 * law.sc3, dx4 * law.sc3]
        dref = [*ref[1:], 0.0]

        def moved(sign: float, ref=ref, y4=y4, theta=theta, dy=dy, dref=dref, dtheta=dtheta) -> dict:
            return call(
                model,
                [a + sign * h * b for a, b in zip(ref, dref, strict=True)],
                [a + sign * h * b for a, b in zip(y4, dy, strict=True)],
                [a + sign * h * b for a, b in zip(theta, dtheta, strict=True)],
                xs,
            )

        fd = central_difference([moved(m)["xv_d"] / law.sc4 for m in (-2.0, -1.0, 1.0, 2.0)], h)
        assert mid["x2dot_hat"] == dx2
        assert mid["x3dot_hat"] == pytest.approx(dx3, rel=1e-13, abs=1e-13)
        assert mid["x4dot_hat"] == pytest.approx(dx4, rel=1e-13, abs=1e-13)
        assert mid["theta_rate"] == pytest.approx(dtheta, rel=1e-12, abs=1e-15)
        if kind == "stroke":
            assert mid["status"] & arc.STATUS_STROKE_CLAMP
        # relative to |udot_c|, floored at |ud|*(1/s): the rounding of ud itself, ~1e-16*|ud|/h,
        # is the limit where udot_c is small next to ud
        worst = max(worst, abs(fd - mid["udot_c"]) / max(abs(mid["udot_c"]), abs(mid["ud"]), 1.0))
        checked += 1
    print(f"{name} {kind}: worst relative error of udot_c {worst:.2e} over {checked} points")
    assert worst <= 1e-6


# --------------------------------------------------------------------------------------------
# (3) the duals against the hand chain rule of the existing reference
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODELS)
def test_dual_partials_of_alpha2_equal_hand_partials(name: str) -> None:
    model = MODELS[name]()
    law = arc._law(model)
    rng = random.Random(7)
    worst = 0.0
    pairs = (
        ("d_x1", "d_x1"),
        ("d_x2", "d_x2"),
        ("d_x1d", "d_x1d"),
        ("d_dx1d", "d_dx1d"),
        ("d_ddx1d", "d_ddx1d"),
    )
    for _ in range(200):
        ref, y4, theta, _xs = _points(model, rng, "interior")
        x1, x2 = y4[0], rng.choice((y4[1], rng.uniform(-0.03, 0.03)))  # also inside the tanh knee
        hand = arc._alpha2(law, (x1, x2), ref, (theta[0], theta[1]))
        dual = vs.alpha2_gradient(model, x1, x2, ref, theta[:2])
        assert dual["alpha2"] == pytest.approx(hand.alpha2, rel=1e-13, abs=1e-14)
        got = [(dual[a], getattr(hand, b)) for a, b in pairs]
        got += [(dual["d_theta1"], hand.d_theta[0]), (dual["d_theta2"], hand.d_theta[1])]
        for d, e in got:
            err = abs(d - e) / abs(e)
            worst = max(worst, err)
            assert err <= 1e-12, (d, e)
    print(f"{name}: worst relative difference dual vs hand partials {worst:.2e}")


@pytest.mark.parametrize("name", MODELS)
def test_steps_one_two_equal_existing_reference(name: str) -> None:
    """alpha2, alpha3, alpha2dot_c, phi3, tau, k3s1 and theta_next equal arc_reference's; xv_d is
    its (unsaturated) xv_raw."""
    model = MODELS[name]()
    rng = random.Random(11)
    for kind in ("interior", "stroke", "floor") * 40:
        ref, y4, theta, xs = _points(model, rng, kind)
        got = call(model, ref, y4, theta, xs)
        want = arc.reference_step(model, ref[:4], y4, theta)
        for key in (
            "e1",
            "z2",
            "z3",
            "alpha2",
            "alpha3",
            "alpha2dot_c",
            "x2dot_hat",
            "k2s1",
            "k3s1",
            "alpha3a",
        ):
            assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key
        assert got["xv_d"] == pytest.approx(want["xv_raw"], rel=1e-12, abs=1e-12)
        assert got["G"] == pytest.approx(want["alpha3"] / want["u"], rel=1e-12)
        for key in ("phi3", "tau", "dalpha2_dtheta", "theta_next"):
            assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key
        assert got["status"] & ~arc.STATUS_XV_SATURATED == want["status"] & ~arc.STATUS_XV_SATURATED


# --------------------------------------------------------------------------------------------
# (4) safety
# --------------------------------------------------------------------------------------------


def _inputs(model: dict) -> tuple[list[float], list[float], list[float], float]:
    law = arc._law(model)
    ref, y4, theta, xs = [0.01, 0.05, 0.2, 0.5, 1.0], [0.012, 0.06, 3e6, 2.5e6], list(law.theta_init), 2.0
    return ref, y4, theta, xs


def _assert_fallback(model: dict, out: dict, theta_next: list[float], xv_hat_next) -> None:
    for key in vs.SCALAR_OUTPUTS:
        assert out[key] == 0.0, key
    assert out["theta_next"] == theta_next
    assert out["xv_hat_next"] == xv_hat_next


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name", MODELS)
def test_nonfinite_inputs_give_zero_and_pinned_state(name: str, bad: float) -> None:
    model = MODELS[name]()
    law = arc._law(model)
    measured = model["controller"]["valve_step"]["spool"] == "measured"
    ref, y4, theta, xs = _inputs(model)
    theta = [min(max(t * 1.2, lo), hi) for t, lo, hi in zip(theta, law.theta_min, law.theta_max)]
    theta[0] = law.theta_max[0] * 2.0  # outside: clamped in the pinned state
    clamped = [min(max(t, lo), hi) for t, lo, hi in zip(theta, law.theta_min, law.theta_max)]
    xs = 12.0  # outside [-xv_max, xv_max]: clamped in the pinned state
    flat = [*ref, *y4, *([xs] if measured else []), *theta, *([] if measured else [xs])]
    n_ref, n_y = 5, 4 + measured
    for i in range(len(flat)):
        args = list(flat)
        args[i] = bad
        r, y, th = args[:n_ref], args[n_ref : n_ref + n_y], args[n_ref + n_y : n_ref + n_y + 6]
        if measured:
            out = vs.reference_valve_step(model, r, y, th)
            hat_next = None
        else:
            out = vs.reference_valve_step(model, r, y, th, args[-1])
            hat_next = 0.0 if i == len(flat) - 1 else law.xv_max
        want_theta = [law.theta_init[j] if not math.isfinite(th[j]) else clamped[j] for j in range(6)]
        assert out["status"] == arc.STATUS_NONFINITE_INPUT
        _assert_fallback(model, out, want_theta, hat_next)


@pytest.mark.parametrize("name", MODELS)
def test_numeric_fault_and_bounds(name: str) -> None:
    model = MODELS[name]()
    law = arc._law(model)
    measured = model["controller"]["valve_step"]["spool"] == "measured"
    ref, y4, theta, _ = _inputs(model)
    # finite but overflowing: a numeric fault, outputs zero, the clamped states
    out = call(model, ref, [y4[0], 1e200, y4[2], y4[3]], theta, -30.0)
    assert out["status"] & arc.STATUS_NUMERIC_FAULT
    _assert_fallback(model, out, theta, None if measured else -law.xv_max)
    # random finite inputs far outside the usual ranges: bounds always hold, nothing NaN
    rng = random.Random(3)
    ps = law.ps_bar * law.sc3
    for _ in range(300):
        ref = [rng.uniform(-1, 1) * 10 ** rng.uniform(-3, 3) for _ in range(5)]
        y4 = [
            rng.uniform(-0.5, 0.5),
            rng.uniform(-3, 3),
            rng.uniform(-0.2, 1.3) * ps,
            rng.uniform(-0.2, 1.3) * ps,
        ]
        theta = [rng.uniform(lo - (hi - lo), hi + (hi - lo)) for lo, hi in zip(law.theta_min, law.theta_max)]
        theta[0] = max(theta[0], 1e-3)
        out = call(model, ref, y4, theta, rng.uniform(-20, 20))
        assert abs(out["xv"]) <= law.xv_max
        for key in vs.SCALAR_OUTPUTS:
            assert math.isfinite(out[key])
        for th, lo, hi in zip(out["theta_next"], law.theta_min, law.theta_max):
            assert lo <= th <= hi
        if not measured:
            assert abs(out["xv_hat_next"]) <= law.xv_max
        assert bool(out["status"] & arc.STATUS_XV_SATURATED) == (abs(out["xv_raw"]) > law.xv_max)


@pytest.mark.parametrize("name", MODELS)
def test_out_of_bounds_estimates_and_flags(name: str) -> None:
    """theta_hat outside its bounds acts as the clamped one (bit 8); an out-of-range pressure holds
    the adaptation (bit 32); x1 outside the stroke raises bit 2."""
    model = MODELS[name]()
    law = arc._law(model)
    ref, y4, theta, xs = _inputs(model)
    outside = [law.theta_max[0] * 1.5, law.theta_min[1] - 1.0, *theta[2:]]
    clamped = [law.theta_max[0], law.theta_min[1], *theta[2:]]
    a, b = call(model, ref, y4, outside, xs), call(model, ref, y4, clamped, xs)
    assert a["status"] == b["status"] | arc.STATUS_THETA_CLAMPED
    for key in (*vs.SCALAR_OUTPUTS, "udot_c", "theta_next", "xv_hat_next", "theta_rate"):
        assert a[key] == b[key], key
    # the projected rate at the bounds: zero only where it points outward
    for i in (0, 1):
        rate = law.gamma[i] * b["tau"][i]
        outward = rate > 0.0 if i == 0 else rate < 0.0
        assert b["theta_rate"][i] == (0.0 if outward else rate)
    high = call(model, ref, [y4[0], y4[1], 1.2 * law.ps_bar * law.sc3, y4[3]], theta, xs)
    assert high["status"] & arc.STATUS_PRESSURE_RANGE
    assert high["theta_next"] == theta
    stroke = call(model, ref, [0.3, y4[1], y4[2], y4[3]], theta, xs)
    assert stroke["status"] & arc.STATUS_STROKE_CLAMP
    assert stroke["h1"] == pytest.approx(law.vh / (law.vh1 + law.a1 * law.stroke_max), rel=1e-15)


def test_measured_spool_equals_estimated_spool_within_bounds() -> None:
    """xv_meas = xs gives the same step as xv_hat = xs (|xs| <= xv_max), less the valve state."""
    estimated = model_paper()
    measured = copy.deepcopy(estimated)
    measured["controller"]["valve_step"]["spool"] = "measured"
    ref, y4, theta, _ = _inputs(estimated)
    for xs in (-9.0, -0.5, 0.0, 3.0):
        a = vs.reference_valve_step(estimated, ref, y4, theta, xs)
        b = vs.reference_valve_step(measured, ref, [*y4, xs], theta)
        for key in (*vs.SCALAR_OUTPUTS, "udot_c", "theta_next", "status"):
            assert a[key] == b[key], key
        assert b["xv_hat_next"] is None
    with pytest.raises(ValueError, match="xv_hat"):
        vs.reference_valve_step(estimated, ref, y4, theta)
    with pytest.raises(ValueError, match="xv_hat"):
        vs.reference_valve_step(measured, ref, [*y4, 0.0], theta, 0.0)


def test_nested_duals_keep_perturbations_apart() -> None:
    """d/dx [x * d/dy (x + y)] = 1 at any x (the classic perturbation-confusion check), and a
    second derivative by nesting: d2/dx2 tanh(x)*sqrt(x)."""
    x0 = 0.7
    outer = next(vs._TAGS)
    x = vs.Dual(x0, 1.0, outer)
    inner = next(vs._TAGS)
    y = vs.Dual(2.0, 1.0, inner)
    assert vs.derivative(x * vs.derivative(x + y, inner), outer) == 1.0

    def f(v):
        return vs._tanh(v) * vs._sqrt(v)

    outer = next(vs._TAGS)
    xo = vs.Dual(x0, 1.0, outer)
    inner = next(vs._TAGS)
    first = vs.derivative(f(vs.Dual(xo, 1.0, inner)), inner)
    second = vs.derivative(first, outer)
    t, r = math.tanh(x0), math.sqrt(x0)
    dt, ddt = 1 - t * t, -2 * t * (1 - t * t)
    dr, ddr = 0.5 / r, -0.25 / (r * x0)
    assert vs.value(first) == pytest.approx(dt * r + t * dr, rel=1e-15)
    assert second == pytest.approx(ddt * r + 2 * dt * dr + t * ddr, rel=1e-14)
