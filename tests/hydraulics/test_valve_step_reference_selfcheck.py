"""Self-checks of the hand reference of the valve step (tests/reference/valve_step_reference.py).

Nothing here uses the generator: the reference is checked against docs/valve_step.md's formulas,
against finite differences of its own ud and alpha4 along closed-loop trajectories of ARC_SPEC's
model (6) (with a first-order and with a second-order valve), against the hand partials of the
existing hand reference of steps 1 and 2, against a fine RK4 of the valve's lags, against values
it gave before step 4 was added, and against the safety rules.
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


def _theorem_gains(model: dict) -> dict:
    plant, ctrl = model["plant"], model["controller"]
    plant.update({"b": 2000.0, "Fc": 300.0, "Ctm": 2e-13, "Cem1": 1e-13, "Cem2": 1.5e-13})
    ctrl.update(
        {
            "gain_form": "theorem",
            "w2": 1.5,
            "w3": 0.8,
            "eps2": 50.0,
            "eps3": 2.0e4,
            "delta_d": 0.5,
            "c_theta3": [1.0, 2.0, 0.5, 1.0, 1.5, 0.7],
        }
    )
    nominal = arc.nominal_theta(model)
    for name, gam, init in zip(arc.THETA_NAMES, (0.05, 0.5, 1e-3, 1e-3, 1e-3, 1e-3), nominal, strict=True):
        ctrl["theta"][name]["gamma"] = gam
        ctrl["theta"][name]["init"] = init
    return model


def model_theorem() -> dict:
    """Theorem-1 gains with eps terms, friction, leakage, all six adapted, a measured spool.

    A first-order 15 Hz valve (a measured spool is refused with a second-order one), w2 != w3 !=
    w4 and unequal c_theta3, so that every term of steps 1-3 is exercised.
    """
    model = _theorem_gains(arc.paper_model())
    model["plant"]["valve"] = {"order": 1, "bandwidth": 15.0}
    model["controller"]["valve_step"] = {"k4": 45.0, "w4": 2.0, "spool": "measured"}
    return model


def model_paper2() -> dict:
    """The swing arm with a second-order 15 Hz valve, zeta = 1 (ARC_SPEC 4), k4 = 60, k5 = 150."""
    model = arc.paper_model()
    model["plant"]["valve"] = {"order": 2, "bandwidth": 15.0, "zeta": 1.0}
    model["controller"]["valve_step"] = {"k4": 60.0, "k5": 150.0}  # w4 = w3, w5 = w4, estimated
    return model


def model_theorem2() -> dict:
    """Theorem-1 gains (as model_theorem) with a second-order 25 Hz valve, zeta = 0.7, estimated
    spool, w5 != w4 != w3."""
    model = _theorem_gains(arc.paper_model())
    model["plant"]["valve"] = {"order": 2, "bandwidth": 25.0, "zeta": 0.7}
    model["controller"]["valve_step"] = {"k4": 45.0, "w4": 2.0, "k5": 120.0, "w5": 0.7, "spool": "estimated"}
    return model


MODELS1 = {"paper": model_paper, "theorem": model_theorem}  # first-order valve
MODELS2 = {"paper2": model_paper2, "theorem2": model_theorem2}  # second-order valve
MODELS = {**MODELS1, **MODELS2}
SEED_SUFFIX, N_POINTS = "", 30  # random points per kind in the directional check


def frozen(model: dict) -> dict:
    """The same model with Gamma = 0 (theta_hat constant)."""
    model = copy.deepcopy(model)
    for entry in model["controller"]["theta"].values():
        entry["gamma"] = 0.0
    return model


def order(model: dict) -> int:
    return model["plant"]["valve"]["order"]


def call(model: dict, ref, y4, theta, xs: float, dxs: float = 0.0) -> dict:
    """The reference with the spool (xs, and dxs with a second-order valve) given the way the
    model's spool option wants it; ``ref`` may be longer than the model takes (cut)."""
    ref = list(ref)[: vs.n_ref(model)]
    if model["controller"]["valve_step"].get("spool") == "measured":
        return vs.reference_valve_step(model, ref, [*y4, xs], theta)
    return vs.reference_valve_step(model, ref, y4, theta, xs if order(model) == 1 else [xs, dxs])


def spool_of(model: dict, s: list[float]) -> tuple[float, float]:
    """(xs, dxs) of a closed-loop state (dxs = 0 with a first-order valve)."""
    return (s[4], 0.0) if order(model) == 1 else (s[4], s[5])


def theta_of(model: dict, s: list[float]) -> list[float]:
    return s[4 + order(model) :]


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


# a smooth reference: a sum of sines with analytic derivatives up to the fifth
_WAVES = (
    (0.03, 2.0 * math.pi * 0.5, 0.0),
    (0.008, 2.0 * math.pi * 1.3, 0.4),
    (0.002, 2.0 * math.pi * 3.1, 1.1),
)


def reference(t: float) -> list[float]:
    out = [0.0] * 6
    for amp, om, ph in _WAVES:
        s, c = math.sin(om * t + ph), math.cos(om * t + ph)
        out[0] += amp * s
        out[1] += amp * om * c
        out[2] -= amp * om**2 * s
        out[3] -= amp * om**3 * c
        out[4] += amp * om**4 * s
        out[5] += amp * om**5 * c
    return out


def closed_loop(model: dict):
    """The right-hand side of plant (6) with theta_hat, the valve and the reference's command.

    State s = (x1, x2, x3, x4, xs, th1..th6) with a first-order valve, (x1, x2, x3, x4, xs, dxs,
    th1..th6) with a second-order one.  The plant valve is the controller's model of it (the lag
    tau_v*dxs/dt = xv - xs, or d2xs/dt2 = omega_v^2*(xv - xs) - 2*zeta*omega_v*dxs), fed the
    clamped command xv.
    """
    law = arc._law(model)
    valve = model["plant"]["valve"]
    omega_v = 2.0 * math.pi * valve["bandwidth"]

    def rhs(t: float, s: list[float]) -> list[float]:
        ref = reference(t)
        y4 = [s[0], s[1], s[2] * law.sc3, s[3] * law.sc3]
        theta = theta_of(model, s)
        xs, dxs = spool_of(model, s)
        out = call(model, ref, y4, theta, xs, dxs)
        dx2, dx3, dx4, dtheta = spec_rates(model, ref, y4, theta, xs)
        if order(model) == 1:
            spool = [(out["xv"] - xs) * omega_v]
        else:
            spool = [dxs, omega_v**2 * (out["xv"] - xs) - 2.0 * valve["zeta"] * omega_v * dxs]
        return [s[1], dx2, dx3, dx4, *spool, *dtheta]

    return rhs


def rk4(rhs, t: float, s: list[float], h: float) -> list[float]:
    k1 = rhs(t, s)
    k2 = rhs(t + h / 2, [a + h / 2 * b for a, b in zip(s, k1, strict=True)])
    k3 = rhs(t + h / 2, [a + h / 2 * b for a, b in zip(s, k2, strict=True)])
    k4 = rhs(t + h, [a + h * b for a, b in zip(s, k3, strict=True)])
    return [a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)]


def initial_state(model: dict) -> list[float]:
    """Near the reference at t = 0, with small errors z2, z3, z4 (and z5) != 0."""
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
    if order(model) == 1:
        return [x1, x2, x3, x4, xs, *theta]
    dxs = law.sc4 * call(model, ref, y4, theta, xs)["alpha4"] + 2.0  # z5 = 2 V/s / Sc4
    return [x1, x2, x3, x4, xs, dxs, *theta]


def ud_at(model: dict, t: float, s: list[float]) -> dict:
    law = arc._law(model)
    xs, dxs = spool_of(model, s)
    return call(model, reference(t), [s[0], s[1], s[2] * law.sc3, s[3] * law.sc3], theta_of(model, s), xs, dxs)


# --------------------------------------------------------------------------------------------
# (1) the command reduces as the formula says
# --------------------------------------------------------------------------------------------


def _balanced_point(model: dict) -> tuple[list[float], list[float], list[float], float, float]:
    """A point with z3 = 0, z4 = 0 and (second-order valve) z5 = 0, to rounding: P1 from alpha2,
    the spool at xv_d, its rate at Sc4*alpha4."""
    law = arc._law(model)
    ref = [0.03, 0.12, -0.4, 2.0, 5.0, -40.0]
    theta = [law.theta_init[0] * 1.1, 0.3, *law.theta_init[2:]]
    p2 = 0.35 * law.ps_bar * law.sc3
    y4 = [0.025, 0.1, 0.5 * law.ps_bar * law.sc3, p2]
    alpha2 = call(model, ref, y4, theta, 0.0)["alpha2"]
    y4[2] = (alpha2 + law.ac * p2 / law.sc3) * law.sc3
    xs = call(model, ref, y4, theta, 0.0)["xv_d"]
    assert abs(xs) < law.xv_max
    dxs = law.sc4 * call(model, ref, y4, theta, xs)["alpha4"] if order(model) == 2 else 0.0
    return ref, y4, theta, xs, dxs


@pytest.mark.parametrize("name", MODELS1)
def test_command_with_zero_errors_is_xvd_plus_tau_v_times_udot(name: str) -> None:
    """z3 = z4 = 0: xv_raw = Sc4*(us + tau_v*udot_c) = xv_d + Sc4*tau_v*udot_c, for any k4, w4."""
    model = MODELS[name]()
    law = arc._law(model)
    ref, y4, theta, xs, _ = _balanced_point(model)
    out = call(model, ref, y4, theta, xs)
    assert abs(out["z3"]) < 1e-13
    assert abs(out["z4"]) < 1e-13 * max(1.0, abs(out["ud"]))
    expected = out["xv_d"] + law.sc4 * out["tau_v"] * out["udot_c"]
    assert abs(out["udot_c"]) > 1.0  # the rate term is not trivially small here
    assert out["xv_raw"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert out["alpha4"] == pytest.approx(out["udot_c"], rel=1e-12, abs=1e-9)
    for k4 in (1.0, 60.0, 1000.0):
        for w4 in (0.1, 1.0, 10.0):
            changed = copy.deepcopy(model)
            changed["controller"]["valve_step"].update({"k4": k4, "w4": w4})
            other = call(changed, ref, y4, theta, xs)
            assert other["xv_raw"] == pytest.approx(out["xv_raw"], rel=1e-11, abs=1e-11)
            assert other["udot_c"] == out["udot_c"]


@pytest.mark.parametrize("name", MODELS)
def test_command_terms_in_k4_and_w4(name: str) -> None:
    """Away from z3 = z4 = 0 the k4 and w4 terms enter alpha4 as -(k4*z4 + (w3/w4)*th3*G*z3), and
    (first order) uc = us + tau_v*alpha4."""
    model = MODELS[name]()
    law = arc._law(model)
    ref, y4, theta, xs, dxs = _balanced_point(model)
    y4 = [y4[0], y4[1], y4[2] + 2.0e5, y4[3]]
    xs += 0.3
    base = call(model, ref, y4, theta, xs, dxs)
    z3, z4 = base["z3"], base["z4"]
    gain = base["alpha3"] * law.sc4 / base["xv_d"]  # G = alpha3/ud from outputs only
    assert abs(z3) > 1e-3
    assert abs(z4) > 1e-3
    settings = model["controller"]["valve_step"]
    w4 = settings.get("w4", model["controller"]["w3"])
    for k4 in (1.0, 300.0):
        changed = copy.deepcopy(model)
        changed["controller"]["valve_step"]["k4"] = k4
        delta = call(changed, ref, y4, theta, xs, dxs)["alpha4"] - base["alpha4"]
        assert delta == pytest.approx(-(k4 - settings["k4"]) * z4, rel=1e-9)
    changed = copy.deepcopy(model)
    changed["controller"]["valve_step"]["w4"] = 2.0 * w4
    if order(model) == 2:
        changed["controller"]["valve_step"]["w5"] = vs.valve_settings(model).w5  # w5 held
    delta = call(changed, ref, y4, theta, xs, dxs)["alpha4"] - base["alpha4"]
    cross = (law.w3 / w4 - law.w3 / (2.0 * w4)) * theta[2] * gain * z3
    assert delta == pytest.approx(cross, rel=1e-9)
    whole = base["udot_c"] - settings["k4"] * z4 - (law.w3 / w4) * theta[2] * gain * z3
    assert base["alpha4"] == pytest.approx(whole, rel=1e-12)
    if order(model) == 1:
        assert base["xv_raw"] == pytest.approx(base["xs"] + law.sc4 * base["tau_v"] * whole, rel=1e-12)


@pytest.mark.parametrize("name", MODELS2)
def test_step4_command_with_zero_errors(name: str) -> None:
    """z3 = z4 = z5 = 0: xv_raw = Sc4*(us + (2*zeta/omega_v)*vs + alpha4dot_c/omega_v^2) =
    xv_d + Sc4*(2*zeta/omega_v*alpha4 + alpha4dot_c/omega_v^2), for any k5, w5."""
    model = MODELS[name]()
    law = arc._law(model)
    valve = vs.valve_settings(model)
    omega_v, zeta = valve.omega_v, valve.zeta
    ref, y4, theta, xs, dxs = _balanced_point(model)
    out = call(model, ref, y4, theta, xs, dxs)
    assert abs(out["z3"]) < 1e-13
    assert abs(out["z4"]) < 1e-13 * max(1.0, abs(out["ud"]))
    assert abs(out["z5"]) < 1e-12 * max(1.0, abs(out["alpha4"]))
    assert abs(out["alpha4dot_c"]) > 1e3 and abs(out["alpha4"]) > 1.0  # not trivially small
    assert out["vs"] == dxs / law.sc4
    expected = law.sc4 * (out["us"] + (2.0 * zeta / omega_v) * out["vs"] + out["alpha4dot_c"] / omega_v**2)
    assert out["xv_raw"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    other_form = out["xv_d"] + law.sc4 * (2.0 * zeta / omega_v * out["alpha4"] + out["alpha4dot_c"] / omega_v**2)
    assert out["xv_raw"] == pytest.approx(other_form, rel=1e-10, abs=1e-10)
    for k5 in (1.0, 150.0, 3000.0):
        for w5 in (0.1, 1.0, 10.0):
            changed = copy.deepcopy(model)
            changed["controller"]["valve_step"].update({"k5": k5, "w5": w5})
            other = call(changed, ref, y4, theta, xs, dxs)
            assert other["xv_raw"] == pytest.approx(out["xv_raw"], rel=1e-11, abs=1e-11)
            assert other["alpha4dot_c"] == out["alpha4dot_c"]


@pytest.mark.parametrize("name", MODELS2)
def test_step4_command_terms_in_k5_and_w5(name: str) -> None:
    """Away from zero errors: uc = us + (2*zeta/omega_v)*vs + (alpha4dot_c - k5*z5 - (w4/w5)*z4)/omega_v^2,
    k5 and w5 entering only there (alpha4, alpha4dot_c unchanged)."""
    model = MODELS[name]()
    law = arc._law(model)
    valve = vs.valve_settings(model)
    omega_v, zeta = valve.omega_v, valve.zeta
    ref, y4, theta, xs, dxs = _balanced_point(model)
    y4 = [y4[0], y4[1], y4[2] + 2.0e5, y4[3]]
    xs, dxs = xs + 0.3, dxs - 40.0
    base = call(model, ref, y4, theta, xs, dxs)
    z4, z5 = base["z4"], base["z5"]
    assert abs(z4) > 1e-3 and abs(z5) > 1.0
    assert z5 == base["vs"] - base["alpha4"]
    whole = law.sc4 * (
        base["us"]
        + (2.0 * zeta / omega_v) * base["vs"]
        + (base["alpha4dot_c"] - valve.k5 * z5 - (valve.w4 / valve.w5) * z4) / omega_v**2
    )
    assert base["xv_raw"] == pytest.approx(whole, rel=1e-12)
    for k5 in (1.0, 900.0):
        changed = copy.deepcopy(model)
        changed["controller"]["valve_step"]["k5"] = k5
        other = call(changed, ref, y4, theta, xs, dxs)
        assert other["alpha4dot_c"] == base["alpha4dot_c"]
        delta = other["xv_raw"] - base["xv_raw"]
        assert delta == pytest.approx(-law.sc4 * (k5 - valve.k5) * z5 / omega_v**2, rel=1e-9)
    changed = copy.deepcopy(model)
    changed["controller"]["valve_step"]["w5"] = 3.0 * valve.w5
    delta = call(changed, ref, y4, theta, xs, dxs)["xv_raw"] - base["xv_raw"]
    want = law.sc4 * (valve.w4 / valve.w5 - valve.w4 / (3.0 * valve.w5)) * z4 / omega_v**2
    assert delta == pytest.approx(want, rel=1e-9)


def test_fast_valve_limit_and_tau_v() -> None:
    """tau_v -> 0: the command tends to the spool; tau_v; the exact first-order spool update."""
    model = model_paper()
    ref, y4, theta, xs, _ = _balanced_point(model)
    xs += 0.5
    fast = copy.deepcopy(model)
    fast["plant"]["valve"]["bandwidth"] = 1e9
    out = call(fast, ref, y4, theta, xs)
    assert abs(out["xv_raw"] - xs) < 1e-3
    assert out["tau_v"] == pytest.approx(1.0 / (2.0 * math.pi * 1e9), rel=1e-15)
    assert vs.valve_settings(model).tau_v == pytest.approx(1.0 / (2.0 * math.pi * 10.0), rel=1e-15)
    assert vs.valve_settings(model_theorem()).tau_v == pytest.approx(1.0 / (2 * math.pi * 15.0), rel=1e-15)
    assert vs.valve_settings(model_theorem2()).tau_v is None  # no lag time constant with order 2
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


def _lag2_rk4(omega_v: float, zeta: float, x0: list[float], xv: float, t: float, n: int) -> list[float]:
    def rhs(_t, s):
        return [s[1], omega_v**2 * (xv - s[0]) - 2.0 * zeta * omega_v * s[1]]

    s = list(x0)
    for _ in range(n):
        s = rk4(rhs, 0.0, s, t / n)
    return s


@pytest.mark.parametrize("zeta", [0.2, 0.7, 1.0, 1.0 + 1e-9, 1.6, 4.0])
def test_second_order_transition_is_expm(zeta: float) -> None:
    """Phi = expm(A*t): its columns are the lag's free responses (fine RK4), for t = Ts and for
    t long enough that the closed form leaves the series branch (|q*t| > 1)."""
    omega_v = 2.0 * math.pi * 15.0
    worst = 0.0
    for t in (1e-3, 0.02, 0.08):
        phi = vs.spool_transition(omega_v, zeta, t)
        for j, x0 in enumerate(([1.0, 0.0], [0.0, 1.0])):
            col = _lag2_rk4(omega_v, zeta, x0, 0.0, t, 4000)
            scale = (1.0, omega_v)[j]  # the position column is O(1), the rate column O(1/omega_v)
            for i in range(2):
                unit = (1.0, omega_v)[i] / scale
                err = abs(phi[i][j] - col[i]) / unit
                worst = max(worst, err)
                assert err <= 1e-11, (t, i, j, phi[i][j], col[i])
    print(f"zeta {zeta}: worst scaled difference Phi vs RK4 {worst:.1e}")


@pytest.mark.parametrize("name", MODELS2)
def test_second_order_spool_update_is_exact_for_a_held_command(name: str) -> None:
    """xv_hat_next = the second-order lag fed the held xv for one sample (fine RK4), from the
    clamped state; entries clamped to [-xv_max, xv_max] and +-2*omega_v*xv_max."""
    model = MODELS[name]()
    law = arc._law(model)
    valve = vs.valve_settings(model)
    omega_v, zeta, ts = valve.omega_v, valve.zeta, law.ts
    ref, y4, theta, xs, _ = _balanced_point(model)
    bound = 2.0 * omega_v * law.xv_max
    assert vs.spool_bounds(model) == [law.xv_max, bound]
    rng = random.Random(5)
    for _ in range(12):
        state = [rng.uniform(-0.9, 0.9) * law.xv_max, rng.uniform(-0.5, 0.5) * bound]
        out = call(model, [r * rng.uniform(0.5, 2.0) for r in ref], y4, theta, *state)
        assert out["status"] & ~arc.STATUS_XV_SATURATED == 0
        want = _lag2_rk4(omega_v, zeta, state, out["xv"], ts, 400)
        want = [min(max(want[0], -law.xv_max), law.xv_max), min(max(want[1], -bound), bound)]
        assert out["xv_hat_next"][0] == pytest.approx(want[0], rel=1e-12, abs=1e-12)
        assert out["xv_hat_next"][1] == pytest.approx(want[1], rel=1e-11, abs=1e-10)
    # outside its bounds: the state is used clamped, and the result is clamped
    a = call(model, ref, y4, theta, 3.0 * law.xv_max, -5.0 * bound)
    b = call(model, ref, y4, theta, law.xv_max, -bound)
    for key in (*vs.SCALAR_OUTPUTS_ORDER2, "xv_hat_next", "alpha4dot_c"):
        assert a[key] == b[key], key
    assert abs(a["xv_hat_next"][0]) <= law.xv_max and abs(a["xv_hat_next"][1]) <= bound


# --------------------------------------------------------------------------------------------
# (2) udot_c and alpha4dot_c against central finite differences of ud and alpha4
# --------------------------------------------------------------------------------------------


def central_difference(f: list[float], h: float) -> float:
    """The fourth-order central difference from f(-2h), f(-h), f(h), f(2h)."""
    return (f[0] - 8.0 * f[1] + 8.0 * f[2] - f[3]) / (12.0 * h)


def _relative(fd: float, exact: float) -> float:
    return abs(fd - exact) / max(abs(exact), 1.0)


def _one_piece(outs: list[dict]) -> bool:
    """The same smooth piece at every point of a difference stencil: the sign of alpha3 (G's
    branch) and of the spool (the flow rates' branch)."""
    return (
        len({math.copysign(1, o["alpha3"]) for o in outs}) == 1
        and len({math.copysign(1, o["us"]) for o in outs}) == 1
    )


@pytest.mark.parametrize("adapt", [False, True], ids=["theta_const", "theta_adapted"])
@pytest.mark.parametrize("name", MODELS1)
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
        for th, lo, hi, gam in zip(theta_of(model, s), law.theta_min, law.theta_max, law.gamma, strict=True):
            assert gam == 0.0 or lo < th < hi  # the projection stays inactive along this trajectory
    assert checked >= 9  # of 10
    print(f"{name} adapt={adapt}: worst relative error of udot_c {worst:.2e} over {checked} points")
    assert worst <= 1e-6


@pytest.mark.parametrize("adapt", [False, True], ids=["theta_const", "theta_adapted"])
@pytest.mark.parametrize("name", MODELS2)
def test_alpha4dot_c_matches_finite_difference_along_trajectory(name: str, adapt: bool) -> None:
    """Model (6) (theta_hat for theta, d = 0) with the second-order valve in closed loop under
    the reference's own command, theta_hat constant or on its projected rate: at samples the
    fourth-order central difference of alpha4 (and of ud) along the trajectory (one RK4 step to
    each of t +- h, t +- 2h) equals alpha4dot_c (udot_c) to 1e-6 relative.  The plant's spool and
    its rate stay inside the estimate's bounds, so the controller sees them unclamped."""
    model = MODELS[name]()
    if not adapt:
        model = frozen(model)
    law = arc._law(model)
    bounds = vs.spool_bounds(model)
    rhs = closed_loop(model)
    s, t, step = initial_state(model), 0.0, 2.5e-4
    h = 2e-5
    worst4, worst_u, checked, largest = 0.0, 0.0, 0, 0.0
    for k in range(200):
        if k % 20 == 10:
            mid = ud_at(model, t, s)
            near = [ud_at(model, t + m * h, rk4(rhs, t, s, m * h)) for m in (-2, -1, 1, 2)]
            assert all(o["status"] == 0 for o in (mid, *near))  # neither saturated nor clamped
            if _one_piece([mid, *near]):
                fd = central_difference([o["alpha4"] for o in near], h)
                worst4 = max(worst4, _relative(fd, mid["alpha4dot_c"]))
                fd = central_difference([o["xv_d"] / law.sc4 for o in near], h)
                worst_u = max(worst_u, _relative(fd, mid["udot_c"]))
                largest = max(largest, abs(mid["alpha4dot_c"]))
                checked += 1
        s = rk4(rhs, t, s, step)
        t += step
        xs, dxs = spool_of(model, s)
        assert abs(xs) < bounds[0] and abs(dxs) < bounds[1]
        for th, lo, hi, gam in zip(theta_of(model, s), law.theta_min, law.theta_max, law.gamma, strict=True):
            assert gam == 0.0 or lo < th < hi  # the projection stays inactive along this trajectory
    assert checked >= 9  # of 10
    assert largest > 1e3  # the rate is not trivially small
    print(
        f"{name} adapt={adapt}: worst relative error of alpha4dot_c {worst4:.2e}, of udot_c "
        f"{worst_u:.2e} over {checked} points (|alpha4dot_c| up to {largest:.2e})"
    )
    assert worst4 <= 1e-6
    assert worst_u <= 1e-6


def _points(model: dict, rng: random.Random, kind: str):
    """Random points of one kind: interior, stroke-clamped, floored, retracting (alpha3 < 0).

    ref has six entries (the sixth is used with a second-order valve only)."""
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


def _points2(model: dict, rng: random.Random, kind: str):
    """_points with x1d(5) and, for a second-order valve, a spool rate within its bound."""
    ref, y4, theta, xs = _points(model, rng, kind)
    ref.append(rng.uniform(-3000, 3000))
    dxs = rng.uniform(-0.5, 0.5) * vs.spool_bounds(model)[-1] if order(model) == 2 else 0.0
    return ref, y4, theta, xs, dxs


@pytest.mark.parametrize("kind", ["interior", "stroke", "floor"])
@pytest.mark.parametrize("name", MODELS)
def test_rates_match_directional_difference_at_points(name: str, kind: str) -> None:
    """At random points, also where the stroke clamp or the dp_min floors are active: udot_c is
    the central difference of ud along the rates of valve_step.md 3.3 (written in this test), and
    (second-order valve) alpha4dot_c that of alpha4 along those rates, x1d(5) and the spool's."""
    model = MODELS[name]()
    law = arc._law(model)
    rng = random.Random(f"{name}-{kind}{SEED_SUFFIX}")
    worst, worst4, checked, h = 0.0, 0.0, 0, 5e-7
    while checked < N_POINTS:
        ref, y4, theta, xs, dxs = _points2(model, rng, kind)
        mid = call(model, ref, y4, theta, xs, dxs)
        if abs(mid["alpha3"]) < 1.0:
            continue
        if kind == "floor" and mid["alpha3"] < 0.0:
            continue
        dx2, dx3, dx4, dtheta = spec_rates(model, ref, y4, theta, xs)
        dy = [y4[1], dx2, dx3 * law.sc3, dx4 * law.sc3]
        dref = [*ref[1:], 0.0]

        def moved(sign: float, ref=ref, y4=y4, theta=theta, dy=dy, dref=dref, dtheta=dtheta, xs=xs, dxs=dxs):
            return call(
                model,
                [a + sign * h * b for a, b in zip(ref, dref, strict=True)],
                [a + sign * h * b for a, b in zip(y4, dy, strict=True)],
                [a + sign * h * b for a, b in zip(theta, dtheta, strict=True)],
                xs + sign * h * dxs,
                dxs,
            )

        outs = [moved(m) for m in (-2.0, -1.0, 1.0, 2.0)]
        fd = central_difference([o["xv_d"] / law.sc4 for o in outs], h)
        assert mid["x2dot_hat"] == dx2
        assert mid["x3dot_hat"] == pytest.approx(dx3, rel=1e-13, abs=1e-13)
        assert mid["x4dot_hat"] == pytest.approx(dx4, rel=1e-13, abs=1e-13)
        assert mid["theta_rate"] == pytest.approx(dtheta, rel=1e-12, abs=1e-15)
        if kind == "stroke":
            assert mid["status"] & arc.STATUS_STROKE_CLAMP
        # relative to |udot_c|, floored at |ud|*(1/s): the rounding of ud itself, ~1e-16*|ud|/h,
        # is the limit where udot_c is small next to ud
        worst = max(worst, abs(fd - mid["udot_c"]) / max(abs(mid["udot_c"]), abs(mid["ud"]), 1.0))
        if order(model) == 2:
            fd4 = central_difference([o["alpha4"] for o in outs], h)
            scale = max(abs(mid["alpha4dot_c"]), abs(mid["alpha4"]), 1.0)  # the same floor
            worst4 = max(worst4, abs(fd4 - mid["alpha4dot_c"]) / scale)
        else:
            assert mid["alpha4dot_c"] is None and mid["z5"] is None
        checked += 1
    print(
        f"{name} {kind}: worst relative error of udot_c {worst:.2e}"
        + (f", of alpha4dot_c {worst4:.2e}" if order(model) == 2 else "")
        + f" over {checked} points"
    )
    assert worst <= 1e-6
    assert worst4 <= 1e-6


# --------------------------------------------------------------------------------------------
# (3) the duals against the hand chain rule of the existing reference
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODELS1)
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
        ref, y4, theta, xs, dxs = _points2(model, rng, kind)
        got = call(model, ref, y4, theta, xs, dxs)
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
# (4) a first-order valve gives what it gave before step 4 was added
# --------------------------------------------------------------------------------------------

# (ref, y4, theta, xs, outputs) evaluated by this reference before step 4 was added (order 1)
STORED_ORDER1 = {
    'paper': [
        (
            [0.07482634023279217, 0.20205163541219756, 2.0863077505305103, -15.643731407828804,
             208.40643175456466],
            [-0.13920881389656933, -0.16454143332286078, 6624358.418127242, 5869457.948972089],
            [2.6484026997471526, 0.38405463112754035, 1.0373599481138434, 0.55676491061911,
             0.47969074903965614, 0.24120001462784907],
            0.6516242297166723,
            {
                'xv_raw': 301.44704111443383,
                'z4': -1513.5693220956364,
                'xv_d': 130.63695761128994,
                'udot_c': 128818.89197834888,
                'xv_hat_next': 1.220927530930803,
                'status': 4,
                'theta_next': [2.6212469926367965, 0.18611157494138655, 1.0373599481138434,
                               0.55676491061911, 0.47969074903965614, 0.24120001462784907],
            },
        ),
        (
            [0.0375812537451406, 0.1598539929590369, -0.3458729829496616, -8.646813461722395,
             287.97544234288],
            [-0.22881026122065146, -0.17954470948908952, 7287299.537096233, 2083834.8596946816],
            [2.9852933013399623, 1.8107850609783362, 0.7004255810330606, 0.3074796502014191,
             0.3761300699533895, 0.8192116419705692],
            -1.0583698014774292,
            {
                'xv_raw': 218.57931253037796,
                'z4': -897.3478714389526,
                'xv_d': 76.00586539769981,
                'udot_c': 106188.44471751974,
                'xv_hat_next': -0.38493020205095796,
                'status': 6,
                'theta_next': [2.9285628967558486, 1.583607183913121, 0.7004255810330606,
                               0.3074796502014191, 0.3761300699533895, 0.8192116419705692],
            },
        ),
        (
            [-0.025169411439486686, -0.09864021817155694, -2.1575458550113567, -1.3727381347600982,
             234.16279624442302],
            [0.040396047886219005, -0.20482037662826913, 10392304.787334068, 29540.089880540003],
            [3.0970255434637055, 2.545942488322405, 1.0226791578146797, 0.8274701746211077,
             0.754475943704087, 0.12712159266531745],
            -3.042299287371546,
            {
                'xv_raw': -75.11049409907727,
                'z4': 732.3956117592778,
                'xv_d': -65.94043442525833,
                'udot_c': -8686.063953525463,
                'xv_hat_next': -3.466013746641644,
                'status': 4,
                'theta_next': [3.123797354423821, 2.6033465048216886, 1.0226791578146797,
                               0.8274701746211077, 0.754475943704087, 0.12712159266531745],
            },
        ),
        (
            [-0.015735228777836535, -0.042579304517148586, 2.887668067943144, 16.553898298499448,
             232.92141799236379],
            [-0.1496098723566152, 0.06181070199567279, 4964239.699646728, 2952964.8507146663],
            [4.6131152890326135, -0.532911372962495, 0.5407333851887872, 0.21492988882612574,
             0.21142377299749962, 0.6401831217004147],
            8.69341986363553,
            {
                'xv_raw': 91.45869336370171,
                'z4': -545.0830037262938,
                'xv_d': 55.50514822364964,
                'udot_c': 27697.56933832576,
                'xv_hat_next': 8.772988807290707,
                'status': 4,
                'theta_next': [4.600232624910359, -0.6257256768236215, 0.5407333851887872,
                               0.21492988882612574, 0.21142377299749962, 0.6401831217004147],
            },
        ),
    ],
    'theorem': [
        (
            [-0.08382627829579377, -0.24647305994939317, 1.185673275143193, -2.533456876724152,
             -180.16021375064133],
            [-0.03957438495061362, -0.21210472994516402, 5168837.702995956, 6061635.611915634],
            [3.3533889600261952, -3.9494583097217637, 1.0496330313092992, 0.7603529297073649,
             0.8116726201743217, 0.21684262621765235],
            -7.957149762902327,
            {
                'xv_raw': -65.28943713363377,
                'z4': 857.8171556366548,
                'xv_d': -81.62648708897824,
                'udot_c': -24292.858366050725,
                'xv_hat_next': None,
                'status': 4,
                'theta_next': [3.3661231173939252, -3.81121876067548, 1.050005637945922,
                               0.7603637032846109, 0.8116220326519936, 0.21685644787574385],
            },
        ),
        (
            [-0.018713529777613425, 0.09598329629435287, 0.5562066595448973, -29.204204925424165,
             242.32832642279345],
            [0.22031729971036942, 0.03625939682681495, 6450593.679762106, 5855831.0818644585],
            [4.679898591022665, 3.375586667699518, 0.9686122582960293, 0.550272163720044,
             0.7790108209157162, 0.15326400646190558],
            7.064524010532324,
            {
                'xv_raw': -34289.98878294453,
                'z4': 45711.43711304916,
                'xv_d': -3918.63369525813,
                'udot_c': -35581721.16382573,
                'xv_hat_next': None,
                'status': 6,
                'theta_next': [4.857292611899011, 4.66431422773854, 0.9443845604096744,
                               0.5502490889319339, 0.778862616081124, 0.15335665307129326],
            },
        ),
        (
            [0.006905730905178875, 0.1331398634952029, 2.6235043426993485, -28.846675781404556,
             -211.71776171084844],
            [0.1398392969525242, 0.06530724279267713, 10388394.764380975, 8500.599449712581],
            [2.4547437741072455, -1.6187613421815703, 0.7066834122209014, 0.5670956755454467,
             0.7558458604738533, 0.10881296244427521],
            9.598906553433284,
            {
                'xv_raw': -15850.605202234749,
                'z4': 25701.038901767653,
                'xv_d': -2197.6063143303727,
                'udot_c': -16248956.922593286,
                'xv_hat_next': None,
                'status': 4,
                'theta_next': [2.230989200789676, -2.2669971833919247, 0.7224024836796651,
                               0.5668224236723517, 0.7556688793669348, 0.10881304140368118],
            },
        ),
        (
            [0.09767036746641602, 0.03256386335802858, 0.08734023905008392, -23.184546190779024,
             -218.06015552333383],
            [0.03420031936307266, 0.11962985348430344, 3579825.437463568, 4417982.589749134],
            [2.7996609662772802, 0.7436575168983257, 1.1047673718654352, 0.1855752187693372,
             0.5298866504787929, 0.6185190441228203],
            2.248209183869035,
            {
                'xv_raw': 65.98801604069007,
                'z4': -1338.8831752414821,
                'xv_d': 117.23149627360752,
                'udot_c': 9673.624939350026,
                'xv_hat_next': None,
                'status': 4,
                'theta_next': [2.795571228884304, 0.5698321627199007, 1.1057182370972125,
                               0.18556541943694457, 0.5299177750071755, 0.6185058030082063],
            },
        ),
    ],
}


@pytest.mark.parametrize("name", MODELS1)
def test_first_order_outputs_unchanged(name: str) -> None:
    """The stored points (interior, stroke-clamped, floored, interior; saturated or not) give
    the values of the reference before step 4 (to 1e-14, libm's last bit), and alpha4 is the
    rate (uc - us)/tau_v of the first-order lag."""
    model = MODELS[name]()
    law = arc._law(model)
    worst = 0.0
    for ref, y4, theta, xs, want in STORED_ORDER1[name]:
        got = call(model, ref, y4, theta, xs)
        for key, value in want.items():
            if value is None or isinstance(value, int):
                assert got[key] == value, key
                continue
            gots = got[key] if isinstance(value, list) else [got[key]]
            wants = value if isinstance(value, list) else [value]
            for g, w in zip(gots, wants, strict=True):
                err = abs(g - w) / max(abs(w), 1e-300)
                worst = max(worst, err)
                assert err <= 1e-14, (key, g, w)
        assert got["alpha4"] == pytest.approx((got["uc"] - got["us"]) / got["tau_v"], rel=1e-10)
        assert got["xv_raw"] == law.sc4 * got["uc"]
        assert got["z5"] is None and got["alpha4dot_c"] is None
    print(f"{name}: worst relative change against the stored first-order values {worst:.1e}")


# --------------------------------------------------------------------------------------------
# (5) the dictionary conventions and what is refused
# --------------------------------------------------------------------------------------------


def test_second_order_settings_and_refusals() -> None:
    model = model_paper2()
    law = arc._law(model)
    settings = vs.valve_settings(model)
    assert (settings.order, settings.k5, settings.w4, settings.w5) == (2, 150.0, law.w3, law.w3)
    assert settings.omega_v == 2.0 * math.pi * 15.0 and settings.zeta == 1.0
    assert vs.n_ref(model) == 6 and vs.n_ref(model_paper()) == 5
    assert vs.scalar_outputs(model) == (*vs.SCALAR_OUTPUTS, "z5")
    assert "alpha4" in vs.scalar_outputs(model_paper()) and "z5" not in vs.scalar_outputs(model_paper())
    ref, y4, theta, xs, dxs = _balanced_point(model)
    measured = copy.deepcopy(model)
    measured["controller"]["valve_step"]["spool"] = "measured"
    with pytest.raises(ValueError, match="measured"):
        vs.valve_settings(measured)
    with pytest.raises(ValueError, match="measured"):
        vs.reference_valve_step(measured, ref, [*y4, xs], theta)
    no_k5 = copy.deepcopy(model)
    del no_k5["controller"]["valve_step"]["k5"]
    with pytest.raises(ValueError, match="k5"):
        vs.valve_settings(no_k5)
    for bad in (0.0, -3.0):
        for key in ("k5", "w5"):
            wrong = copy.deepcopy(model)
            wrong["controller"]["valve_step"][key] = bad
            with pytest.raises(ValueError, match=key):
                vs.valve_settings(wrong)
    k5_first = model_paper()
    k5_first["controller"]["valve_step"]["k5"] = 100.0
    with pytest.raises(ValueError, match="k5"):
        vs.valve_settings(k5_first)
    none_first = model_paper()
    none_first["controller"]["valve_step"].update({"k5": None, "w5": None})  # absent, as None
    assert vs.valve_settings(none_first).k5 is None
    no_zeta = copy.deepcopy(model)
    del no_zeta["plant"]["valve"]["zeta"]
    with pytest.raises(ValueError, match="zeta"):
        vs.valve_settings(no_zeta)
    with pytest.raises(ValueError, match="6 entries"):
        vs.reference_valve_step(model, ref[:5], y4, theta, [xs, dxs])
    with pytest.raises(ValueError, match="5 entries"):
        vs.reference_valve_step(model_paper(), ref, y4, theta, xs)
    with pytest.raises(ValueError, match="dxs_hat"):
        vs.reference_valve_step(model, ref, y4, theta, [xs])
    with pytest.raises(ValueError, match="xv_hat"):
        vs.reference_valve_step(model, ref, y4, theta)
    with pytest.raises(ValueError, match="one number"):
        vs.reference_valve_step(model_paper(), ref[:5], y4, theta, [xs, dxs])


# --------------------------------------------------------------------------------------------
# (6) safety
# --------------------------------------------------------------------------------------------


def _inputs(model: dict) -> tuple[list[float], list[float], list[float], float]:
    law = arc._law(model)
    ref, y4, theta, xs = [0.01, 0.05, 0.2, 0.5, 1.0, 3.0], [0.012, 0.06, 3e6, 2.5e6], list(law.theta_init), 2.0
    return ref[: vs.n_ref(model)], y4, theta, xs


def _after_zero(model: dict, pinned: list[float]) -> float | list[float]:
    """The spool estimate's response over one sample to the xv = 0 sent after a fault, from the pinned
    state, by a fine RK4 of the lag (not the reference's closed forms), each entry clamped."""
    law, valve = arc._law(model), vs.valve_settings(model)
    bounds = vs.spool_bounds(model)
    if order(model) == 1:
        spool, n = pinned[0], 200
        for _ in range(n):
            spool = rk4(lambda _t, s: [(0.0 - s[0]) / valve.tau_v], 0.0, [spool], law.ts / n)[0]
        return min(max(spool, -bounds[0]), bounds[0])
    s = _lag2_rk4(valve.omega_v, valve.zeta, pinned, 0.0, law.ts, 400)
    return [min(max(v, -b), b) for v, b in zip(s, bounds, strict=True)]


def _assert_fallback(model: dict, out: dict, theta_next: list[float], xv_hat_next) -> None:
    for key in vs.scalar_outputs(model):
        assert out[key] == 0.0, key
    assert out["theta_next"] == theta_next
    if xv_hat_next is None or order(model) == 1:
        assert out["xv_hat_next"] == pytest.approx(xv_hat_next, rel=1e-12, abs=1e-13)
    else:
        assert out["xv_hat_next"][0] == pytest.approx(xv_hat_next[0], rel=1e-12, abs=1e-12)
        assert out["xv_hat_next"][1] == pytest.approx(xv_hat_next[1], rel=1e-11, abs=1e-10)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name", MODELS)
def test_nonfinite_inputs_give_zero_and_pinned_state(name: str, bad: float) -> None:
    """Any non-finite input: every output 0, theta_next pinned, and the spool state pinned (each entry
    clamped to its bounds, 0 where that entry is not finite) then moved by the lag over one sample
    toward the 0 sent."""
    model = MODELS[name]()
    law = arc._law(model)
    measured = model["controller"]["valve_step"].get("spool") == "measured"
    ref, y4, theta, xs = _inputs(model)
    theta = [min(max(t * 1.2, lo), hi) for t, lo, hi in zip(theta, law.theta_min, law.theta_max)]
    theta[0] = law.theta_max[0] * 2.0  # outside: clamped in the pinned state
    clamped = [min(max(t, lo), hi) for t, lo, hi in zip(theta, law.theta_min, law.theta_max)]
    xs = 12.0  # outside [-xv_max, xv_max]: clamped in the pinned state
    bounds = vs.spool_bounds(model)
    state = [xs] if order(model) == 1 else [xs, -1.5 * bounds[1]]  # both entries outside
    flat = [*ref, *y4, *([xs] if measured else []), *theta, *([] if measured else state)]
    n_ref, n_y, n_state = len(ref), 4 + measured, 0 if measured else len(state)
    for i in range(len(flat)):
        args = list(flat)
        args[i] = bad
        r, y, th = args[:n_ref], args[n_ref : n_ref + n_y], args[n_ref + n_y : n_ref + n_y + 6]
        if measured:
            out = vs.reference_valve_step(model, r, y, th)
            hat_next = None
        else:
            given = args[len(flat) - n_state :]
            out = vs.reference_valve_step(model, r, y, th, given[0] if order(model) == 1 else given)
            pinned = [
                0.0 if not math.isfinite(v) else math.copysign(b, v) for v, b in zip(given, bounds, strict=True)
            ]
            hat_next = _after_zero(model, pinned)
        want_theta = [law.theta_init[j] if not math.isfinite(th[j]) else clamped[j] for j in range(6)]
        assert out["status"] == arc.STATUS_NONFINITE_INPUT
        _assert_fallback(model, out, want_theta, hat_next)
        if order(model) == 2:
            assert out["z5"] == 0.0 and out["alpha4"] == 0.0 and math.isnan(out["alpha4dot_c"])


@pytest.mark.parametrize("name", MODELS)
def test_numeric_fault_and_bounds(name: str) -> None:
    model = MODELS[name]()
    law = arc._law(model)
    measured = model["controller"]["valve_step"].get("spool") == "measured"
    bounds = vs.spool_bounds(model)
    ref, y4, theta, _ = _inputs(model)
    # finite but overflowing: a numeric fault, outputs zero, the clamped states
    out = call(model, ref, [y4[0], 1e200, y4[2], y4[3]], theta, -30.0, 1e5)
    assert out["status"] & arc.STATUS_NUMERIC_FAULT
    pinned = None if measured else _after_zero(model, [-law.xv_max] if order(model) == 1 else [-law.xv_max, bounds[1]])
    _assert_fallback(model, out, theta, pinned)
    # random finite inputs far outside the usual ranges: bounds always hold, nothing NaN
    rng = random.Random(3)
    ps = law.ps_bar * law.sc3
    for _ in range(300 if order(model) == 1 else 150):
        ref = [rng.uniform(-1, 1) * 10 ** rng.uniform(-3, 3) for _ in range(6)]
        y4 = [
            rng.uniform(-0.5, 0.5),
            rng.uniform(-3, 3),
            rng.uniform(-0.2, 1.3) * ps,
            rng.uniform(-0.2, 1.3) * ps,
        ]
        theta = [rng.uniform(lo - (hi - lo), hi + (hi - lo)) for lo, hi in zip(law.theta_min, law.theta_max)]
        theta[0] = max(theta[0], 1e-3)
        out = call(model, ref, y4, theta, rng.uniform(-20, 20), rng.uniform(-2, 2) * bounds[-1])
        assert abs(out["xv"]) <= law.xv_max
        for key in vs.scalar_outputs(model):
            assert math.isfinite(out[key])
        for th, lo, hi in zip(out["theta_next"], law.theta_min, law.theta_max):
            assert lo <= th <= hi
        if not measured:
            for v, b in zip(out["xv_hat_next"] if order(model) == 2 else [out["xv_hat_next"]], bounds, strict=True):
                assert abs(v) <= b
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
    for key in (*vs.scalar_outputs(model), "udot_c", "alpha4dot_c", "theta_next", "xv_hat_next", "theta_rate"):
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
    """d/dx [x * d/dy (x + y)] = 1 at any x (the classic perturbation-confusion check), a second
    derivative by nesting, d2/dx2 tanh(x)*sqrt(x), and a third, d3/dx3 of the same, by three
    levels (as alpha4dot_c nests them: alpha4 contains udot_c, which contains alpha2dot_c)."""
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
    dddt = -2 * dt * dt + 4 * t * t * dt  # d/dx of -2*t*dt
    dr, ddr, dddr = 0.5 / r, -0.25 / (r * x0), 0.375 / (r * x0 * x0)
    assert vs.value(first) == pytest.approx(dt * r + t * dr, rel=1e-15)
    assert second == pytest.approx(ddt * r + 2 * dt * dr + t * ddr, rel=1e-14)

    def d(fun, tag_seed):
        def g(v):
            tag = next(vs._TAGS)
            return vs.derivative(fun(vs.Dual(v, tag_seed, tag)), tag)

        return g

    third = d(d(d(f, 1.0), 1.0), 1.0)(x0)
    assert third == pytest.approx(dddt * r + 3 * ddt * dr + 3 * dt * ddr + t * dddr, rel=1e-13)
    # a perturbation of the outer level carried through an inner derivative's seed (as the rates
    # of udot_c carry that of alpha4dot_c): d/dx [d/dy (x*y)|seed x] = d/dx [x] = 1 ... times x
    outer = next(vs._TAGS)
    xo = vs.Dual(x0, 1.0, outer)
    inner = next(vs._TAGS)
    yi = vs.Dual(3.0, xo, inner)  # y perturbed at rate x
    assert vs.derivative(vs.derivative(xo * yi, inner), outer) == pytest.approx(2 * x0, rel=1e-15)
