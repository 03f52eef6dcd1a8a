"""Fuzzed steps never return NaN: whatever the inputs (NaN, ±Inf, huge values, pressures outside
[Pr, Ps], positions outside the stroke, extreme theta_hat), every output is finite, |xv| <= xv_max,
theta_next is within its bounds and the status bits say what happened (ARC_SPEC §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ANY_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.floats(-1e8, 1e8),
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 5e-324]),
)
ROW = st.lists(ANY_FLOAT, min_size=14, max_size=14)
STATUS_BITS = 1 | 2 | 4 | 8 | 16 | 32
FUZZ = settings(max_examples=400, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def check_invariants(step, row: list[float], xv: float, outputs: list[float], theta_next: np.ndarray,
                     status: int) -> None:
    assert all(math.isfinite(v) for v in outputs), (row, outputs)
    assert np.all(np.isfinite(theta_next)), (row, theta_next)
    assert abs(xv) <= step.xv_max
    assert np.all(theta_next >= step.theta_min) and np.all(theta_next <= step.theta_max), (row, theta_next)
    assert status & ~STATUS_BITS == 0
    nonfinite = not all(math.isfinite(v) for v in row)
    assert bool(status & 1) == nonfinite
    if status & (1 | 16):
        assert xv == 0.0 and all(v == 0.0 for v in outputs)
    elif status & 32:  # an implausible pressure reading holds theta_hat (projected)
        assert np.array_equal(theta_next, np.clip(row[8:], step.theta_min, step.theta_max)), (row, theta_next)


@pytest.mark.parametrize("backend", ["python", "c"])
@pytest.mark.parametrize("name", ["paper_model", "theorem_model", "friction_leak_model"])
def test_fuzzed_steps_stay_finite_and_bounded(steps, name: str, backend: str) -> None:
    step = steps(name, backend)

    @FUZZ
    @given(ROW)
    def run(row: list[float]) -> None:
        result = step.step(row[:4], row[4:8], row[8:])
        check_invariants(step, row, result.xv, list(result[:7]), result.theta_next, result.status)

    run()


@pytest.mark.parametrize("backend", ["python", "c"])
def test_fuzzed_batches_stay_finite_and_bounded(steps, backend: str) -> None:
    step = steps("theorem_model", backend)

    @FUZZ
    @given(st.lists(ROW, min_size=1, max_size=20))
    def run(rows: list[list[float]]) -> None:
        table = np.array(rows)
        result = step.step_batch(table[:, :4], table[:, 4:8], table[:, 8:])
        for i, row in enumerate(rows):
            check_invariants(step, row, result.xv[i], [v[i] for v in result[:7]], result.theta_next[i],
                             int(result.status[i]))

    run()


def test_a_nonfinite_theta_entry_restarts_from_theta0(steps) -> None:
    step = steps("theorem_model", "c")
    theta = step.theta0.copy()
    theta[0], theta[4] = math.nan, math.inf
    result = step.step([0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1e6, 1e6], theta)
    assert result.status == 1 and result.xv == 0.0
    assert result.theta_next[0] == step.theta0[0] and result.theta_next[4] == step.theta0[4]
    assert np.array_equal(result.theta_next[[1, 2, 3, 5]], step.theta0[[1, 2, 3, 5]])
