"""An independent check of arcgen's symbolic derivation: the partial derivatives of alpha2 and
alpha2dot_c in `arc_law(spec).quantities`, evaluated at random operating points, against

(a) CasADi's algorithmic differentiation of the CasADi alpha2 (bench/casadi_arc.py),
(b) central finite differences of arcgen's own alpha2 expression,
(c) the hand-derived partials of the Python reference (tests/reference/arc_reference.py).

dalpha2_dt is compared as sum_j d(alpha2)/d(x1d^(j)) * x1d^(j+1), j = 0..2, and alpha2dot_c as
d(alpha2)/dx1*x2 + d(alpha2)/dx2*x2dot_hat + dalpha2_dt (x2dot_hat from the reference).

Tolerances.  (a), (c): the rule of support.py, |a - b| <= RTOL*max(|a|, |b|) + ATOL_UNIT*scale with
RTOL = 1e-12, where `scale` is the size of the operands the derivative is summed from (see
`derivative_scales`); it only matters under cancellation.  (b): |fd - d| <= FD_RTOL*(max(|fd|, |d|)
+ scale) with FD_RTOL = 1e-6; the differences are fourth-order central ones with steps of 1e-4 of
each variable's range (1e-5 s along the motion), whose truncation and rounding errors were seen
below 1e-8 relative.  The last tests show that each comparison flags a derivative that is off by
100 times its tolerance, and a dalpha2_dt that lacks one chain-rule term.
"""

from __future__ import annotations

import importlib
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sp
from reference.arc_reference import reference_step
from support import ATOL_UNIT, CONFIGS, RTOL, THETA_KEYS, random_points, theta_bounds, to_yaml

from arcgen.hydraulics.model import parse_model
from arcgen.hydraulics.arc import ArcLaw, arc_law

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
casadi_arc = importlib.import_module("casadi_arc")  # bench/ is not a package

QUANTITIES = ("dalpha2_dx1", "dalpha2_dx2", "dalpha2_dt", *(f"dalpha2_dtheta{i}" for i in range(1, 7)),
              "alpha2dot_c")
N_POINTS = 300
FD_RTOL = 1e-6
FD_STEP = 1e-4  # relative to the size of each variable's range (below)
TIME_STEP = 1e-5  # s, for the derivatives along the motion (x2 moves by at most ~2e-4 m/s, v_c >= 0.01 m/s)
EDGE = 1e-3  # points with theta_hat this close (relative) to a bound are skipped: no clamp in a stencil


@dataclass
class Case:
    """One configuration: its law, the points and every value the checks compare."""

    model: dict[str, Any]
    law: ArcLaw
    points: list[tuple[list[float], list[float], list[float]]]
    reference: list[dict[str, Any]]
    arcgen: np.ndarray  # (n, len(QUANTITIES))
    scales: np.ndarray  # (n, len(QUANTITIES))


def _inputs(law: ArcLaw) -> list[sp.Symbol]:
    return [*law.ref, *law.y, *law.theta_hat]


def lambdify_inputs(law: ArcLaw, exprs: list[sp.Expr]) -> Callable[..., list[float]]:
    """Expressions of arcgen's law rewritten in the inputs alone, as a math-module function of
    (x1d, dx1d, ddx1d, dddx1d, x1, x2, P1, P2, theta_hat1..6)."""
    return sp.lambdify(_inputs(law), [law.expand(e) for e in exprs], modules="math", cse=True)


def _away_from_bounds(model: dict[str, Any], theta_hat: list[float]) -> bool:
    lo, hi = theta_bounds(model)
    margin = EDGE * (hi - lo)
    return bool(np.all(theta_hat > lo + margin) and np.all(theta_hat < hi - margin))


def derivative_scales(model: dict[str, Any], ref: list[float], y: list[float], theta_hat: list[float],
                      r: dict[str, Any]) -> list[float]:
    """Size of the operands each quantity of QUANTITIES is summed from, from the reference's values.

    With alpha2 = bbar*x2 + Ffc(x2) + q - K(q)*z2 and G = 1 - z2*K'(q) (so G*theta1 = d/d(ddx1d)),
    G is summed from 1 and |1 - G|, d/dx2 from bbar, |Ffc'|, |G|*kp/theta1 and K, and so on.
    """
    p, sc, c = model["plant"], model["scaling"], model["controller"]
    th1, th2 = theta_hat[0], theta_hat[1]
    kp, v_c = c["kp"], c.get("v_c") or 0.01
    b_bar = p["b"] / (sc["Sc3"] * p["A1"])
    fc_bar = p["Fc"] / (sc["Sc3"] * p["A1"])
    x2 = y[1]
    t = math.tanh(x2 / v_c)
    dffc = abs(fc_bar * (1.0 - t * t) / v_c)
    gain = abs(r["dalpha2_dx1"]) / kp  # K
    sens = r["dalpha2_dref"][2] * th1  # G
    s_sens = 1.0 + abs(1.0 - sens)
    q = r["phi2"][0]
    s_dref = [gain * kp, s_sens * kp / th1 + gain, s_sens / th1]
    s_dx2 = b_bar + dffc + s_sens * kp / th1 + gain
    s_dt = sum(s * abs(v) for s, v in zip(s_dref, ref[1:]))
    x3, x4 = y[2] / sc["Sc3"], y[3] / sc["Sc3"]
    s_load = abs(x3) + p["A2"] / p["A1"] * abs(x4) + b_bar * abs(x2) + abs(fc_bar * t)
    s_adot = abs(r["dalpha2_dx1"] * x2) + s_dx2 * (th1 * s_load + abs(th2)) + s_dt
    s_theta = [s_sens * abs(q) / th1, s_sens / th1, 0.0, 0.0, 0.0, 0.0]
    return [gain * kp, s_dx2, s_dt, *s_theta, s_adot]


@pytest.fixture(scope="module", params=list(CONFIGS))
def case(request: pytest.FixtureRequest) -> Case:
    model = CONFIGS[request.param]()
    law = arc_law(parse_model(to_yaml(model)))
    candidates = random_points(model, 2 * N_POINTS, seed=sum(map(ord, request.param)) + 1)
    points = [pt for pt in candidates if _away_from_bounds(model, pt[2])][:N_POINTS]
    reference = [reference_step(model, *pt) for pt in points]
    f = lambdify_inputs(law, [law.quantities[k] for k in QUANTITIES])
    values = np.array([f(*ref, *y, *th) for ref, y, th in points], dtype=float)
    scales = np.array([derivative_scales(model, *pt, r) for pt, r in zip(points, reference)])
    return Case(model=model, law=law, points=points, reference=reference, arcgen=values, scales=scales)


def casadi_values(case: Case) -> np.ndarray:
    """QUANTITIES from CasADi's AD partials of the CasADi alpha2."""
    f = casadi_arc.alpha2_function(parse_model(to_yaml(case.model)))
    cols = np.array([[*y[:2], *ref[:3]] for ref, y, _ in case.points]).T
    th = np.array([pt[2] for pt in case.points]).T
    _, d_x1, d_x2, d_x1d, d_dx1d, d_ddx1d, d_theta = (np.array(v) for v in f.map(len(case.points))(*cols, th))
    ref = np.array([pt[0] for pt in case.points])
    x2 = np.array([pt[1][1] for pt in case.points])
    x2dot_hat = np.array([r["x2dot_hat"] for r in case.reference])
    d_x1, d_x2 = d_x1.ravel(), d_x2.ravel()
    dt = d_x1d.ravel() * ref[:, 1] + d_dx1d.ravel() * ref[:, 2] + d_ddx1d.ravel() * ref[:, 3]
    return np.column_stack([d_x1, d_x2, dt, d_theta.T, d_x1 * x2 + d_x2 * x2dot_hat + dt])


def reference_values(case: Case) -> np.ndarray:
    """QUANTITIES from the reference's hand-derived partials."""
    rows = []
    for (ref, _, _), r in zip(case.points, case.reference):
        dt = sum(d * v for d, v in zip(r["dalpha2_dref"], ref[1:]))
        rows.append([r["dalpha2_dx1"], r["dalpha2_dx2"], dt, *r["dalpha2_dtheta"], r["alpha2dot_c"]])
    return np.array(rows)


def finite_difference_values(case: Case) -> np.ndarray:
    """QUANTITIES by fourth-order central differences of arcgen's alpha2 (`outputs["alpha2"]`, expanded)."""
    alpha2 = lambdify_inputs(case.law, [case.law.outputs["alpha2"]])
    lo, hi = theta_bounds(case.model)
    stroke = case.model["plant"]["stroke"]
    # index into the 14 inputs and the size of that variable's range
    variables = [(4, stroke[1] - stroke[0]), (5, 1.0)] + [(8 + i, hi[i] - lo[i]) for i in range(6)]

    def central(base: np.ndarray, direction: np.ndarray, step: float) -> float:
        f = [alpha2(*(base + k * step * direction))[0] for k in (-2, -1, 1, 2)]
        return (8.0 * (f[2] - f[1]) - (f[3] - f[0])) / (12.0 * step)

    rows = []
    for (ref, y, th), r in zip(case.points, case.reference):
        base = np.array([*ref, *y, *th], dtype=float)

        partial = {}
        for index, size in variables:
            e = np.zeros(14)
            e[index] = 1.0
            partial[index] = central(base, e, FD_STEP * size)
        # d/dt along the reference: (x1d, dx1d, ddx1d) move with (dx1d, ddx1d, dddx1d)
        along_ref = np.zeros(14)
        along_ref[:3] = ref[1:]
        dt = central(base, along_ref, TIME_STEP)
        # alpha2dot_c: also (x1, x2) move with (x2, x2dot_hat); theta_hat is held
        along_all = along_ref.copy()
        along_all[4:6] = (y[1], r["x2dot_hat"])
        adot = central(base, along_all, TIME_STEP)
        rows.append([partial[4], partial[5], dt, *(partial[8 + i] for i in range(6)), adot])
    return np.array(rows)


def disagreements(case: Case, got: np.ndarray, expect: np.ndarray, rel: float, floor: float) -> list[str]:
    """Entries where |got - expect| > rel*max(|got|, |expect|) + floor*scale."""
    bound = rel * np.maximum(np.abs(got), np.abs(expect)) + floor * case.scales
    bad = np.argwhere(~(np.abs(got - expect) <= bound))
    return [f"{QUANTITIES[j]} at ref={case.points[i][0]} y={case.points[i][1]} theta_hat={case.points[i][2]}: "
            f"arcgen={expect[i, j]!r} other={got[i, j]!r}" for i, j in bad]


def check_ad(case: Case, values: np.ndarray) -> list[str]:
    return disagreements(case, casadi_values(case), values, RTOL, ATOL_UNIT)


def check_reference(case: Case, values: np.ndarray) -> list[str]:
    return disagreements(case, reference_values(case), values, RTOL, ATOL_UNIT)


def check_fd(case: Case, values: np.ndarray) -> list[str]:
    return disagreements(case, finite_difference_values(case), values, FD_RTOL, FD_RTOL)


def _report(bad: list[str], case: Case) -> str:
    return f"{len(bad)} of {case.arcgen.size} values differ, e.g.\n" + "\n".join(bad[:5])


# --- tests ----------------------------------------------------------------------------------------


def test_points_cover_the_configuration(case: Case) -> None:
    """Enough points, both branches of the flow map, and (where the form has them) a k2s1 that
    depends on q, so that the theorem-form chain rule is exercised."""
    assert len(case.points) >= N_POINTS * 9 // 10
    signs = {r["alpha3"] >= 0.0 for r in case.reference}
    assert signs == {True, False}
    c = case.model["controller"]
    if c["gain_form"] == "theorem" and c["theta"]["theta1"].get("gamma"):
        assert len({r["k2s1"] for r in case.reference}) > 1


def test_arcgen_matches_casadi_ad(case: Case) -> None:
    bad = check_ad(case, case.arcgen)
    assert not bad, _report(bad, case)


def test_arcgen_matches_finite_differences_of_its_alpha2(case: Case) -> None:
    bad = check_fd(case, case.arcgen)
    assert not bad, _report(bad, case)


def test_arcgen_matches_reference_hand_derivatives(case: Case) -> None:
    bad = check_reference(case, case.arcgen)
    assert not bad, _report(bad, case)


@pytest.mark.parametrize("check, rel", [(check_ad, 1e-10), (check_reference, 1e-10), (check_fd, 1e-4)])
def test_a_slightly_wrong_derivative_is_detected(case: Case, check: Callable[[Case, np.ndarray], list[str]],
                                                 rel: float) -> None:
    """Each nonzero quantity scaled by (1 + rel), rel 100x the tolerance of the check: flagged at
    (nearly) every point, so the tolerances are tight enough to matter."""
    perturbed = case.arcgen * (1.0 + rel)
    bad = check(case, perturbed)
    nonzero = int(np.count_nonzero(case.arcgen))
    assert len(bad) >= 0.95 * nonzero


@pytest.mark.parametrize("check", [check_ad, check_reference, check_fd])
def test_a_missing_chain_rule_term_is_detected(case: Case, check: Callable[[Case, np.ndarray], list[str]]) -> None:
    """dalpha2_dt (and with it alpha2dot_c) built without the d/d(ddx1d) * x1d''' term, from arcgen's
    own derivation, is flagged by every comparison."""
    law = case.law
    d, alpha2 = law.derivation, law.outputs["alpha2"]
    partials = d.gradient(alpha2, list(law.ref[:2]), f"alpha2_{check.__name__}")
    short_dt = sum(partials[law.ref[j]] * law.ref[j + 1] for j in range(2))
    missing = law.quantities["dalpha2_dt"] - short_dt
    f = lambdify_inputs(law, [missing])
    wrong = case.arcgen.copy()
    for i, (ref, y, th) in enumerate(case.points):
        m = f(*ref, *y, *th)[0]
        wrong[i, QUANTITIES.index("dalpha2_dt")] -= m
        wrong[i, QUANTITIES.index("alpha2dot_c")] -= m
    bad = check(case, wrong)
    assert len(bad) >= 1.9 * len(case.points)


def test_theta3_to_6_do_not_enter_alpha2(case: Case) -> None:
    for k in THETA_KEYS[2:]:
        assert case.law.expand(case.law.quantities[f"dalpha2_d{k}"]) == 0
