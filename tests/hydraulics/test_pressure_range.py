"""Status bit 32 PRESSURE_RANGE: a measured P1 or P2 outside [Pr − margin, Ps + margin] (margin
`controller.pressure_margin`, default 5 % of Ps − Pr) raises it in every backend and the reference,
holds θ̂ (θ̂next = θ̂, projected) and leaves the command computed; pressures outside [Pr, Ps] by less
than the margin stay legal (ARC_SPEC §3: no bit, θ̂ adapts). Before the bit existed, 10·Ps or
−1e6 Pa gauge gave a normal-looking status and moved θ̂ by regressors built from the reading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from reference.arc_reference import STATUS_PRESSURE_RANGE, reference_step
from support import CONFIGS, close

import arcgen

ROOT = Path(__file__).resolve().parents[2]
REF = [0.01, 0.0, 0.0, 0.0]  # 1 cm ahead of x1 = 0: the adaptation moves θ̂ in one step


def margin_of(model: dict) -> tuple[float, float, float]:
    p, c = model["plant"], model["controller"]
    margin = c.get("pressure_margin") or 0.05 * (p["Ps"] - p["Pr"])
    return p["Pr"] - margin, p["Ps"] + margin, margin


def pressure_rows(model: dict) -> tuple[list[list[float]], list[list[float]]]:
    """y rows with P1 or P2 beyond each end of the plausible range (the probe's −1e6 Pa gauge and
    10·Ps among them), and rows inside it, some outside [Pr, Ps] by half the margin."""
    p = model["plant"]
    lo, hi, margin = margin_of(model)
    mid = 0.5 * (p["Ps"] + p["Pr"])
    beyond = [lo - 0.01 * margin, hi + 0.01 * margin, -1.0e6, 10.0 * p["Ps"]]
    inside = [mid, p["Pr"] - 0.5 * margin, p["Ps"] + 0.5 * margin, lo + 0.01 * margin, hi - 0.01 * margin]
    out = [[0.0, 0.0, v, mid] for v in beyond] + [[0.0, 0.0, mid, v] for v in beyond]
    ok = [[0.0, 0.0, v, mid] for v in inside] + [[0.0, 0.0, mid, v] for v in inside]
    return out, ok


def check(model: dict, results: list[tuple[float, list[float], int]], rows: list[list[float]], theta: list[float],
          held: bool) -> None:
    """Each result (xv, θ̂next, status) against the reference: the bit, θ̂ held or moved, xv computed."""
    for (xv, theta_next, status), y in zip(results, rows):
        r = reference_step(model, REF, y, theta)
        assert bool(r["status"] & STATUS_PRESSURE_RANGE) == held, (y, r["status"])
        assert status == r["status"], (y, status, r["status"])
        assert close(xv, r["xv"], abs(r["xv"])) and xv != 0.0, (y, xv, r["xv"])
        if held:
            assert list(theta_next) == list(theta) == list(r["theta_next"]), y
        else:
            assert list(theta_next) != list(theta), y  # θ1, θ2 adapt
            assert all(close(a, b, abs(b)) for a, b in zip(theta_next, r["theta_next"])), y


@pytest.mark.parametrize("name", ["paper_model", "friction_leak_model"])  # default margin, and the key
@pytest.mark.parametrize("backend", ["python", "c"])
def test_an_implausible_pressure_raises_bit_32_and_holds_theta_in_scalar_and_batch_steps(
        steps, name: str, backend: str) -> None:
    model = CONFIGS[name]()
    step = steps(name, backend)
    theta = [float(v) for v in step.theta0]
    for rows, held in zip(pressure_rows(model), (True, False)):
        scalar = [step.step(REF, y, theta) for y in rows]
        check(model, [(r.xv, list(r.theta_next), r.status) for r in scalar], rows, theta, held)
        batch = step.step_batch(np.tile(REF, (len(rows), 1)), np.array(rows), np.tile(theta, (len(rows), 1)))
        check(model, [(batch.xv[i], list(batch.theta_next[i]), int(batch.status[i])) for i in range(len(rows))],
              rows, theta, held)


def test_the_float_build_raises_bit_32_and_holds_theta_exactly() -> None:
    step = arcgen.load(ROOT / "generated" / "float" / "swing_arm", backend="c")
    model = CONFIGS["paper_model"]()
    theta = np.float32(step.theta0).astype(float)  # exactly representable: held means equal
    beyond, inside = pressure_rows(model)
    for rows, held in ((beyond, True), (inside[:3], False)):  # not the rows a float ulp from the ends
        for y in rows:
            r = step.step(REF, y, theta)
            assert bool(r.status & STATUS_PRESSURE_RANGE) == held, (y, r.status)
            assert r.xv != 0.0
            assert np.array_equal(r.theta_next, theta) == held, (y, r.theta_next)


def test_the_bit_survives_a_numeric_fault_and_an_overflowing_update_stays_a_fault(steps) -> None:
    """P1 = 1e200 overflows τ: the fault (16) wins over holding θ̂ (xv = 0), and bit 32, an input
    condition, is kept beside it."""
    model = CONFIGS["paper_model"]()
    theta = [float(v) for v in steps("paper_model", "c").theta0]
    y = [0.0, 0.0, 1e200, 1e6]
    r = reference_step(model, REF, y, theta)
    assert r["status"] == 16 | STATUS_PRESSURE_RANGE
    for backend in ("python", "c"):
        out = steps("paper_model", backend).step(REF, y, theta)
        assert out.status == r["status"] and out.xv == 0.0
        assert list(out.theta_next) == theta
