"""Self-checks of the hand-written ARC reference (tests/reference/arc_reference.py).

These tests check the reference against itself and against the numbers of
ARC_SPEC.md section 4, so that it can be trusted as an oracle for generated
code: (a) its hand-derived partial derivatives of alpha2 against finite
differences of its own alpha2, (b) the paper's configuration, (c) the safety
rules of ARC_SPEC section 3 as pinned by the project, (d) theta_next bounds.
"""

from __future__ import annotations

import copy
import math
import random

import pytest
from reference.arc_reference import (
    INCH,
    PSI,
    STATUS_NONFINITE_INPUT,
    STATUS_NUMERIC_FAULT,
    STATUS_PRESSURE_RANGE,
    STATUS_STROKE_CLAMP,
    STATUS_THETA_CLAMPED,
    STATUS_XV_SATURATED,
    THETA_NAMES,
    nominal_theta,
    paper_model,
    reference_step,
)

ALL_STATUS_BITS = (
    STATUS_NONFINITE_INPUT
    | STATUS_STROKE_CLAMP
    | STATUS_XV_SATURATED
    | STATUS_THETA_CLAMPED
    | STATUS_NUMERIC_FAULT
    | STATUS_PRESSURE_RANGE
)
OUTPUTS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")


def _bounds(model: dict) -> tuple[list[float], list[float]]:
    spec = model["controller"]["theta"]
    return [spec[n]["min"] for n in THETA_NAMES], [spec[n]["max"] for n in THETA_NAMES]


def _paper_config_from_spec() -> dict:
    """Build the ARC_SPEC section 4 model in SI directly from the printed data."""
    kq_unit = INCH**3 / math.sqrt(PSI)
    sc3, sc4 = 2.8085e6, 0.08588
    a1 = 3.1416 * INCH**2
    vh = 46.750 * INCH**3  # only for the theta3 bounds below
    plant = {
        "A1": a1,
        "A2": 1.6567 * INCH**2,
        "Vh1": 30.48 * INCH**3,
        "Vh2": 55.33 * INCH**3,
        "kq1": 0.1820 * kq_unit,
        "kq2": 0.1886 * kq_unit,
        "beta_e": 2.71e8,
        "Ps": 1500.0 * PSI,  # ARC_SPEC §4 (revised from 1000 psi)
        "Pr": 0.0,
        "m": 2200.0,
        "b": 0.0,
        "Fc": 0.0,
        "Ctm": 0.0,
        "Cem1": 0.0,
        "Cem2": 0.0,
        "stroke": [-0.2, 0.2],
    }

    def th3(beta: float) -> float:
        return beta * sc4 * plant["kq1"] / (vh * math.sqrt(sc3))

    bounds = {
        "theta1": (sc3 * a1 / 6000.0, sc3 * a1 / 1000.0, 0.01),
        "theta2": (-5.0, 5.0, 0.08),
        "theta3": (th3(1e8), th3(5e8), 0.0),
        "theta4": (0.0, 1.0, 0.0),
        "theta5": (0.0, 1.0, 0.0),
        "theta6": (0.0, 1.0, 0.0),
    }
    return {
        "name": "paper-from-spec",
        "plant": plant,
        "scaling": {"Sc3": sc3, "Sc4": sc4},
        "controller": {
            "Ts": 1e-3,
            "kp": 19.0,
            "k2": 19.0,
            "k3": 19.0,
            "w2": 1.0,
            "w3": 1.0,
            "gain_form": "constant",
            "theta": {name: {"min": lo, "max": hi, "gamma": g} for name, (lo, hi, g) in bounds.items()},
        },
    }


def _rich_model(gain_form: str, *, eps: bool) -> dict:
    """Paper plant with every model term switched on and all six parameters adapted."""
    model = paper_model()
    plant = model["plant"]
    plant.update({"b": 2.0e3, "Fc": 300.0, "Ctm": 2e-13, "Cem1": 1e-13, "Cem2": 1.5e-13})
    ctrl = model["controller"]
    ctrl.update(
        {
            "gain_form": gain_form,
            "kp": 15.0,
            "k2": 7.0,
            "k3": 11.0,
            "w2": 0.7,
            "w3": 1.3,
            "c_theta3": [0.5, 2.0, 1.0, 3.0, 0.8, 1.7],
            "v_c": 0.02,
            "delta_d": 0.3 if eps else 0.0,
            "eps2": 5.0 if eps else None,
            "eps3": 40.0 if eps else None,
        }
    )
    nominal = nominal_theta(model)
    gammas = [0.5, 0.9, 0.3, 2.0, 1.5, 0.7]
    for name, nom, gam in zip(THETA_NAMES, nominal, gammas, strict=True):
        entry = ctrl["theta"][name]
        entry["gamma"] = gam
        entry["init"] = min(max(nom, entry["min"]), entry["max"])
    return model


def _random_point(rng: random.Random, model: dict) -> tuple[list[float], list[float], list[float]]:
    """Draw an operating point with x1 inside the stroke and theta_hat strictly inside its bounds."""
    plant = model["plant"]
    x1 = rng.uniform(0.9 * plant["stroke"][0], 0.9 * plant["stroke"][1])
    y = [
        x1,
        rng.uniform(-0.3, 0.3),
        rng.uniform(0.02, 0.98) * plant["Ps"],
        rng.uniform(0.02, 0.98) * plant["Ps"],
    ]
    ref = [
        x1 + rng.uniform(-0.02, 0.02),
        rng.uniform(-0.3, 0.3),
        rng.uniform(-3.0, 3.0),
        rng.uniform(-30.0, 30.0),
    ]
    lo, hi = _bounds(model)
    theta = [a + (b - a) * rng.uniform(0.05, 0.95) for a, b in zip(lo, hi, strict=True)]
    return ref, y, theta


def _alpha2(model: dict, ref: list[float], y: list[float], theta: list[float]) -> float:
    """Evaluate alpha2 alone."""
    return reference_step(model, ref, y, theta)["alpha2"]


def _fd(func, x0: float, step: float) -> float:
    """Fourth-order central difference of ``func`` at ``x0``."""
    return (-func(x0 + 2 * step) + 8 * func(x0 + step) - 8 * func(x0 - step) + func(x0 - 2 * step)) / (
        12 * step
    )


def _close(numeric: float, analytic: float, rel: float = 1e-6) -> bool:
    return abs(numeric - analytic) <= rel * max(abs(analytic), abs(numeric), 1e-3)


# ---------------------------------------------------------------------------
# (a) hand-written partial derivatives of alpha2 against finite differences
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("eps", [False, True], ids=["eps-off", "eps-on"])
@pytest.mark.parametrize("gain_form", ["constant", "theorem"])
def test_alpha2_partials_match_finite_differences(gain_form: str, *, eps: bool) -> None:
    model = _rich_model(gain_form, eps=eps)
    lo, hi = _bounds(model)
    rng = random.Random(f"{gain_form}-{eps}")
    failures = []
    for _ in range(100):
        ref, y, theta = _random_point(rng, model)
        out = reference_step(model, ref, y, theta)
        assert out["status"] in (0, STATUS_XV_SATURATED)
        analytic = {
            "x1": out["dalpha2_dx1"],
            "x2": out["dalpha2_dx2"],
            "x1d": out["dalpha2_dref"][0],
            "dx1d": out["dalpha2_dref"][1],
            "ddx1d": out["dalpha2_dref"][2],
            **{f"th{i + 1}": out["dalpha2_dtheta"][i] for i in range(6)},
        }
        flat = [*ref, *y, *theta]
        # (name, index into ref + y + theta, finite-difference step)
        cases = [("x1", 4, 1e-4), ("x2", 5, 1e-5), ("x1d", 0, 1e-4), ("dx1d", 1, 1e-4), ("ddx1d", 2, 1e-3)]
        cases += [(f"th{i + 1}", 8 + i, 1e-4 * (hi[i] - lo[i])) for i in range(6)]
        for name, index, step in cases:

            def f(v: float, flat: list[float] = flat, index: int = index) -> float:
                moved = list(flat)
                moved[index] = v
                return _alpha2(model, moved[:4], moved[4:8], moved[8:])

            numeric = _fd(f, flat[index], step)
            if not _close(numeric, analytic[name]):
                failures.append((name, numeric, analytic[name], ref, y, theta))
    assert not failures, failures[:5]


@pytest.mark.parametrize("eps", [False, True], ids=["eps-off", "eps-on"])
@pytest.mark.parametrize("gain_form", ["constant", "theorem"])
def test_alpha2dot_c_is_the_derivative_along_the_calculable_flow(gain_form: str, *, eps: bool) -> None:
    """alpha2dot_c = d(alpha2)/dt along x1' = x2, x2' = x2dot_hat, x1d^(j)' = x1d^(j+1), fixed theta_hat."""
    model = _rich_model(gain_form, eps=eps)
    rng = random.Random(f"flow-{gain_form}-{eps}")
    for _ in range(50):
        ref, y, theta = _random_point(rng, model)
        out = reference_step(model, ref, y, theta)
        start = [*ref, *y, *theta]
        # d/dt of (ref, y, theta): reference shifts up one derivative, x1' = x2, x2' = x2dot_hat
        rates = [ref[1], ref[2], ref[3], 0.0, y[1], out["x2dot_hat"], 0.0, 0.0, *[0.0] * 6]

        def along(t: float, start: list[float] = start, rates: list[float] = rates) -> float:
            moved = [v + t * d for v, d in zip(start, rates, strict=True)]
            return _alpha2(model, moved[:4], moved[4:8], moved[8:])

        assert _close(_fd(along, 0.0, 1e-5), out["alpha2dot_c"])
        # the reference-only part
        dt_expected = (
            out["dalpha2_dref"][0] * ref[1]
            + out["dalpha2_dref"][1] * ref[2]
            + out["dalpha2_dref"][2] * ref[3]
        )
        assert out["dalpha2_dt"] == pytest.approx(dt_expected, rel=1e-12, abs=1e-12)


def test_theorem_gains_follow_theorem_1() -> None:
    model = _rich_model("theorem", eps=False)
    ctrl = model["controller"]
    gam = [ctrl["theta"][n]["gamma"] for n in THETA_NAMES]
    c3 = ctrl["c_theta3"]
    w2, w3 = ctrl["w2"], ctrl["w3"]
    rng = random.Random(7)
    for _ in range(20):
        out = reference_step(model, *_random_point(rng, model))
        k2s1 = ctrl["k2"] + sum((w2 * w3 / (2 * c3[i])) * (gam[i] * out["phi2"][i]) ** 2 for i in range(6))
        k3s1 = (
            ctrl["k3"]
            + sum((out["dalpha2_dtheta"][i] * c3[i]) ** 2 for i in range(6))
            + sum((w3 * w3 / (2 * c3[i])) * (gam[i] * out["phi3"][i]) ** 2 for i in range(6))
        )
        assert out["k2s1"] == pytest.approx(k2s1, rel=1e-12)
        assert out["k3s1"] == pytest.approx(k3s1, rel=1e-12)


def test_step_identities() -> None:
    """z3, phi3[1], the inverse of (19) and the sign rule hold at every point."""
    model = _rich_model("theorem", eps=True)
    sc3 = model["scaling"]["Sc3"]
    ac = model["plant"]["A2"] / model["plant"]["A1"]
    rng = random.Random(11)
    for _ in range(50):
        ref, y, theta = _random_point(rng, model)
        out = reference_step(model, ref, y, theta)
        assert out["z3"] == pytest.approx(y[2] / sc3 - ac * y[3] / sc3 - out["alpha2"], rel=1e-12, abs=1e-12)
        assert out["phi3"][1] == -out["dalpha2_dx2"]
        q_l = (out["h1"] * out["g3"] + ac * out["h2"] * out["g4"]) * out["u"]
        assert q_l == pytest.approx(out["alpha3"], rel=1e-12)
        assert out["xv_raw"] == pytest.approx(model["scaling"]["Sc4"] * out["u"], rel=1e-15)
        assert (out["xv_raw"] >= 0) == (out["alpha3"] >= 0)


# ---------------------------------------------------------------------------
# (b) the paper's configuration (ARC_SPEC section 4)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("builder", [_paper_config_from_spec, paper_model], ids=["spec-data", "paper_model"])
def test_paper_numbers(builder) -> None:
    model = builder()
    theta = nominal_theta(model)
    assert round(theta[0], 4) == 2.5874
    assert round(theta[2], 5) == 0.65111
    assert theta[1] == theta[3] == theta[4] == theta[5] == 0.0
    heavy = copy.deepcopy(model)
    heavy["plant"]["m"] = 4000.0
    assert round(nominal_theta(heavy)[0], 4) == 1.4231
    # Vh from h1(0) = Vh/Vh1 and h2(0) = Vh/Vh2
    out = reference_step(model, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 2e6, 1e6), theta)
    assert out["status"] == 0
    vh_in3_a = out["h1"] * model["plant"]["Vh1"] / INCH**3
    vh_in3_b = out["h2"] * model["plant"]["Vh2"] / INCH**3
    assert round(vh_in3_a, 3) == 46.750
    assert vh_in3_b == pytest.approx(vh_in3_a, rel=1e-12)


def test_paper_model_contents() -> None:
    model = paper_model()
    ctrl = model["controller"]
    spec = ctrl["theta"]
    assert [spec[n]["gamma"] for n in THETA_NAMES] == [0.01, 0.08, 0.0, 0.0, 0.0, 0.0]
    assert (ctrl["kp"], ctrl["k2"], ctrl["k3"]) == (19.0,) * 3
    assert (ctrl["w2"], ctrl["w3"]) == (1.0, 1.0)
    assert ctrl["gain_form"] == "constant"
    assert ctrl["Ts"] == 1e-3
    assert model["plant"]["stroke"] == [-0.2, 0.2]
    assert round(spec["theta1"]["min"], 3) == 0.949
    assert round(spec["theta1"]["max"], 2) == 5.69
    assert (spec["theta2"]["min"], spec["theta2"]["max"]) == (-5.0, 5.0)
    th3_nom = nominal_theta(model)[2]
    assert spec["theta3"]["min"] == pytest.approx(th3_nom * 1e8 / 2.71e8, rel=1e-12)
    assert spec["theta3"]["max"] == pytest.approx(th3_nom * 5e8 / 2.71e8, rel=1e-12)
    for name, nom in zip(THETA_NAMES, nominal_theta(model), strict=True):
        assert spec[name]["min"] <= spec[name]["init"] == nom <= spec[name]["max"]
    reference = _paper_config_from_spec()
    for key, value in reference["plant"].items():
        assert model["plant"][key] == pytest.approx(value, rel=1e-12), key


def test_drc_output_does_not_depend_on_gamma_in_constant_form() -> None:
    arc = paper_model()
    drc = copy.deepcopy(arc)
    for name in THETA_NAMES:
        drc["controller"]["theta"][name]["gamma"] = 0.0
    rng = random.Random(3)
    for _ in range(20):
        ref, y, theta = _random_point(rng, arc)
        a, d = reference_step(arc, ref, y, theta), reference_step(drc, ref, y, theta)
        assert a["xv"] == d["xv"]
        assert d["theta_next"] == theta


# ---------------------------------------------------------------------------
# (c) safety behaviour
# ---------------------------------------------------------------------------

NOMINAL_REF = (0.01, 0.05, 0.1, 0.0)
NOMINAL_Y = (0.0, 0.04, 3.0e6, 2.0e6)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("position", range(14))
def test_nonfinite_input(position: int, bad: float) -> None:
    model = paper_model()
    lo, hi = _bounds(model)
    theta = nominal_theta(model)
    theta[1] = 9.0  # out of bounds: clamped to 5 on this path too
    inputs = [*NOMINAL_REF, *NOMINAL_Y, *theta]
    inputs[position] = bad
    out = reference_step(model, inputs[:4], inputs[4:8], inputs[8:])
    assert out["status"] == STATUS_NONFINITE_INPUT
    for key in OUTPUTS:
        assert out[key] == 0.0, key
    init = [model["controller"]["theta"][n]["init"] for n in THETA_NAMES]
    expected = [min(max(t, a), b) for t, a, b in zip(inputs[8:], lo, hi, strict=True)]
    if position >= 8:
        expected[position - 8] = init[position - 8]
    assert out["theta_next"] == expected


def test_nonfinite_theta_falls_back_to_configured_init() -> None:
    model = paper_model()
    model["controller"]["theta"]["theta2"]["init"] = 1.25
    theta = nominal_theta(model)
    theta[1] = math.nan
    out = reference_step(model, NOMINAL_REF, NOMINAL_Y, theta)
    assert out["status"] == STATUS_NONFINITE_INPUT
    assert out["theta_next"][1] == 1.25


@pytest.mark.parametrize("x1", [0.25, -0.3, 0.2000001, -0.2000001])
def test_stroke_clamp(x1: float) -> None:
    model = paper_model()
    theta = nominal_theta(model)
    end = 0.2 if x1 > 0 else -0.2
    ref = (x1 - 0.001, 0.0, 0.0, 0.0)
    out = reference_step(model, ref, (x1, 0.0, 3e6, 2e6), theta)
    at_end = reference_step(model, ref, (end, 0.0, 3e6, 2e6), theta)
    assert out["status"] & STATUS_STROKE_CLAMP
    assert out["status"] & ~STATUS_XV_SATURATED == STATUS_STROKE_CLAMP
    assert out["h1"] == at_end["h1"]
    assert out["h2"] == at_end["h2"]
    assert out["e1"] == pytest.approx(0.001, rel=1e-9)  # uses the measured x1
    assert at_end["status"] & STATUS_STROKE_CLAMP == 0  # the ends themselves are inside


def test_xv_saturation() -> None:
    model = paper_model()
    theta = nominal_theta(model)
    xv_max = model["controller"]["xv_max"]
    big = reference_step(model, (0.05, 0.0, 0.0, 0.0), (0.0, 0.0, 3e6, 2e6), theta)
    assert big["status"] == STATUS_XV_SATURATED
    assert abs(big["xv_raw"]) > xv_max
    assert big["xv"] == math.copysign(xv_max, big["xv_raw"])
    small = reference_step(model, (1e-6, 0.0, 0.0, 0.0), (0.0, 0.0, 2.6e6, 5e6), theta)
    assert small["status"] == 0
    assert abs(small["xv_raw"]) <= xv_max
    assert small["xv"] == small["xv_raw"]


def test_theta_clamp() -> None:
    model = _rich_model("theorem", eps=True)
    lo, hi = _bounds(model)
    inside = [a + 0.3 * (b - a) for a, b in zip(lo, hi, strict=True)]
    outside = list(inside)
    outside[0] = hi[0] * 2.0
    outside[3] = lo[3] - 1.0
    clamped = list(inside)
    clamped[0], clamped[3] = hi[0], lo[3]
    out = reference_step(model, NOMINAL_REF, NOMINAL_Y, outside)
    ok = reference_step(model, NOMINAL_REF, NOMINAL_Y, clamped)
    assert out["status"] == ok["status"] | STATUS_THETA_CLAMPED
    assert ok["status"] & STATUS_THETA_CLAMPED == 0  # on the bound is not outside
    for key, value in ok.items():
        if key != "status":
            assert out[key] == value, key


def test_numeric_fault() -> None:
    model = paper_model()
    theta = nominal_theta(model)
    theta[1] = -7.0
    out = reference_step(model, (1e308, 0.0, 0.0, 0.0), (-1e308, 0.0, 3e6, 2e6), theta)
    assert out["status"] == STATUS_NUMERIC_FAULT | STATUS_STROKE_CLAMP | STATUS_THETA_CLAMPED
    for key in OUTPUTS:
        assert out[key] == 0.0, key
    theta[1] = -5.0
    assert out["theta_next"] == theta


def test_flow_gain_branch_and_floor() -> None:
    model = paper_model()
    theta = nominal_theta(model)
    sc3, ps = model["scaling"]["Sc3"], model["plant"]["Ps"]
    floor = 0.01 * ps / sc3
    kqc = model["plant"]["kq2"] / model["plant"]["kq1"]
    p2 = 3e6
    p1 = model["plant"]["A2"] / model["plant"]["A1"] * p2  # balanced load: sign set by e1
    up = reference_step(model, (0.001, 0.0, 0.0, 0.0), (0.0, 0.0, p1, p2), theta)
    down = reference_step(model, (-0.001, 0.0, 0.0, 0.0), (0.0, 0.0, p1, p2), theta)
    assert up["alpha3"] > 0 > down["alpha3"]
    assert up["g3"] == pytest.approx(math.sqrt((ps - p1) / sc3), rel=1e-15)  # P̄s − x4 rounds differently
    assert up["g4"] == pytest.approx(kqc * math.sqrt(p2 / sc3), rel=1e-15)  # P̄s − x4 rounds differently
    assert down["g3"] == pytest.approx(math.sqrt(p1 / sc3), rel=1e-15)  # P̄s − x4 rounds differently
    assert down["g4"] == pytest.approx(kqc * math.sqrt((ps - p2) / sc3), rel=1e-15)  # P̄s − x4 rounds differently
    # pressures outside [Pr, Ps] are legal: the dp_min floor applies
    # (a large tracking error sets the branch against the out-of-range load)
    over = reference_step(model, (0.1, 0.0, 0.0, 0.0), (0.0, 0.0, 1.2 * ps, -1e5), theta)
    assert over["alpha3"] > 0
    assert over["g3"] == math.sqrt(floor)
    assert over["g4"] == kqc * math.sqrt(floor)
    under = reference_step(model, (-0.1, 0.0, 0.0, 0.0), (0.0, 0.0, -1e5, 1.2 * ps), theta)
    assert under["alpha3"] < 0
    assert under["g3"] == math.sqrt(floor)
    assert under["g4"] == kqc * math.sqrt(floor)
    assert math.isfinite(over["xv"])
    assert math.isfinite(under["xv"])


# ---------------------------------------------------------------------------
# (d) theta_next bounds and a fuzz over extreme inputs
# ---------------------------------------------------------------------------


def test_adaptation_step_and_projection() -> None:
    model = paper_model()
    lo, hi = _bounds(model)
    theta = nominal_theta(model)
    out = reference_step(model, NOMINAL_REF, NOMINAL_Y, theta)
    ts = model["controller"]["Ts"]
    gam = [model["controller"]["theta"][n]["gamma"] for n in THETA_NAMES]
    for i in range(6):
        expected = min(max(theta[i] + ts * gam[i] * out["tau"][i], lo[i]), hi[i])
        assert out["theta_next"][i] == pytest.approx(expected, rel=1e-15, abs=1e-15)
    fast = copy.deepcopy(model)
    fast["controller"]["theta"]["theta1"]["gamma"] = 1e9
    fast["controller"]["theta"]["theta2"]["gamma"] = 1e9
    pushed = reference_step(fast, NOMINAL_REF, NOMINAL_Y, theta)
    assert pushed["theta_next"][0] in (lo[0], hi[0])
    assert pushed["theta_next"][1] in (lo[1], hi[1])
    assert pushed["theta_next"][2:] == theta[2:]


def _wild(rng: random.Random, typical: float) -> float:
    pick = rng.random()
    if pick < 0.02:
        return rng.choice([math.nan, math.inf, -math.inf])
    if pick < 0.1:
        return rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-300, 300)
    return typical * rng.uniform(-3.0, 3.0)


@pytest.mark.parametrize(
    "builder",
    [paper_model, lambda: _rich_model("theorem", eps=True), lambda: _rich_model("constant", eps=False)],
    ids=["paper", "theorem-eps", "constant"],
)
def test_fuzz_outputs_bounded(builder) -> None:
    model = builder()
    lo, hi = _bounds(model)
    xv_max = model["controller"]["xv_max"]
    typical = [
        0.2,
        0.3,
        3.0,
        30.0,
        0.2,
        0.3,
        7e6,
        7e6,
        *(max(abs(a), abs(b)) for a, b in zip(lo, hi, strict=True)),
    ]
    rng = random.Random(2024)
    for _ in range(400):
        values = [_wild(rng, t) for t in typical]
        out = reference_step(model, values[:4], values[4:8], values[8:])
        status = out["status"]
        assert status & ~ALL_STATUS_BITS == 0
        if status & STATUS_NONFINITE_INPUT:
            assert status == STATUS_NONFINITE_INPUT
        if status & STATUS_NUMERIC_FAULT:
            assert status & STATUS_XV_SATURATED == 0
        if status & (STATUS_NONFINITE_INPUT | STATUS_NUMERIC_FAULT):
            assert all(out[k] == 0.0 for k in OUTPUTS)
        assert all(math.isfinite(out[k]) for k in OUTPUTS)
        assert abs(out["xv"]) <= xv_max
        assert all(a <= t <= b for t, a, b in zip(out["theta_next"], lo, hi, strict=True))
