"""Both backends take `(ref, y, theta_hat)` like the generated module and agree on malformed calls.

One validation in the runtime serves both: ref and y are exactly 4 real numbers each, theta_hat
exactly 6 (finite or not: a NaN is the step's business and gives its status bit); strings, None,
complex numbers, bools and wrong shapes are refused with one ValueError line naming the argument and
the shape expected, identical for the Python and the C backend. The C scalar call uses preallocated
buffers: interleaved calls of two controllers and calls from two threads do not disturb each other.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import arcgen

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "generated" / "swing_arm"
REF, Y = (0.05, 0.01, 0.0, 0.0), (0.01, 0.0, 3.0e6, 4.0e6)
THETA = (2.0, 0.1, 0.6, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def backends() -> dict[str, arcgen.StepFunction]:
    return {b: arcgen.load(BUILD, backend=b) for b in ("python", "c")}


def refusal(step: arcgen.StepFunction, method: str, *args: object) -> str:
    with pytest.raises(ValueError) as info:
        getattr(step, method)(*args)
    message = str(info.value)
    assert "\n" not in message
    return message


BAD_STEP = {
    "old argument order": ((THETA, REF, Y), "ref must be 4 real numbers, got a tuple of 6 values"),
    "ref of 5": (((*REF, 0.0), Y, THETA), "ref must be 4 real numbers, got a tuple of 5 values"),
    "y of 3": ((REF, Y[:3], THETA), "y must be 4 real numbers, got a tuple of 3 values"),
    "theta of 7": ((REF, Y, (*THETA, 1.0)), "theta_hat must be 6 real numbers"),
    "string nan": ((("nan", 0.0, 0.0, 0.0), Y, THETA), "ref must be 4 real numbers"),
    "numeric string": (((REF[0], "0.1", 0.0, 0.0), Y, THETA), "ref must be 4 real numbers"),
    "a string": ((REF, "1234", THETA), "y must be 4 real numbers, got str"),
    "None": ((REF, Y, None), "theta_hat must be 6 real numbers, got NoneType"),
    "None entry": ((REF, (0.0, None, 3e6, 4e6), THETA), "y must be 4 real numbers"),
    "complex": ((REF, (0.0, 1j, 3e6, 4e6), THETA), "y must be 4 real numbers"),
    "bool": (((True, 0.0, 0.0, 0.0), Y, THETA), "ref must be 4 real numbers"),
    "a row of a 2-D array": ((np.array([REF]), Y, THETA), "ref must be 4 real numbers, got an array of shape (1, 4)"),
    "a scalar": ((1.0, Y, THETA), "ref must be 4 real numbers, got a float"),
}


@pytest.mark.parametrize("case", BAD_STEP)
def test_both_backends_refuse_a_malformed_step_call_with_the_same_line(backends, case: str) -> None:
    args, expected = BAD_STEP[case]
    messages = {b: refusal(step, "step", *args) for b, step in backends.items()}
    assert messages["python"] == messages["c"]
    assert messages["c"].startswith("step: ") and expected in messages["c"]


N = 3
BAD_BATCH = {
    "old argument order": ((np.tile(THETA, (N, 1)), np.tile(REF, (N, 1)), np.tile(Y, (N, 1))),
                           "ref must be real numbers of shape (N, 4), got an array of shape (3, 6)"),
    "ref (N, 5)": ((np.zeros((N, 5)), np.tile(Y, (N, 1)), np.tile(THETA, (N, 1))), "ref must be real numbers of shape (N, 4)"),
    "y (N, 3)": ((np.tile(REF, (N, 1)), np.zeros((N, 3)), np.tile(THETA, (N, 1))), "y must be real numbers of shape (N, 4)"),
    "rows differ": ((np.tile(REF, (N, 1)), np.tile(Y, (N + 1, 1)), np.tile(THETA, (N, 1))),
                    "the same number of rows, got 3, 4 and 3"),
    "strings": (([["nan", "0", "0", "0"]], [Y], [THETA]), "ref must be real numbers of shape (N, 4), got a value of type str"),
    "string array": ((np.array([["1", "0", "0", "0"]]), [Y], [THETA]), "ref must be real numbers"),
    "None": (([REF], [Y], None), "theta_hat must be real numbers of shape (N, 6), got NoneType"),
    "None entry": (([REF], [(0.0, None, 3e6, 4e6)], [THETA]), "got a value of type NoneType"),
    "complex": (([REF], np.array([Y], dtype=complex), [THETA]), "y must be real numbers"),
    "bool entry": (([(True, 0.0, 0.0, 0.0)], [Y], [THETA]), "got a value of type bool"),
    "bool array": ((np.ones((1, 4), dtype=bool), [Y], [THETA]), "ref must be real numbers"),
    "ragged": (([REF, REF[:3]], [Y, Y], [THETA, THETA]), "got rows of different lengths"),
    "3-D": ((np.zeros((1, 1, 4)), [Y], [THETA]), "ref must be real numbers of shape (N, 4), got an array of shape (1, 1, 4)"),
}


@pytest.mark.parametrize("case", BAD_BATCH)
def test_both_backends_refuse_a_malformed_batch_call_with_the_same_line(backends, case: str) -> None:
    args, expected = BAD_BATCH[case]
    messages = {b: refusal(step, "step_batch", *args) for b, step in backends.items()}
    assert messages["python"] == messages["c"]
    assert messages["c"].startswith("step_batch: ") and expected in messages["c"]


@pytest.mark.parametrize("backend", ["python", "c"])
def test_keyword_and_positional_calls_agree_and_accept_non_finite_values(backends, backend: str) -> None:
    step = backends[backend]
    a = step.step(REF, Y, THETA)
    b = step.step(theta_hat=np.array(THETA), y=list(Y), ref=np.array(REF))
    assert a.xv == b.xv and a.status == b.status and np.array_equal(a.theta_next, b.theta_next)
    batch = step.step_batch(y=[Y], theta_hat=[THETA], ref=[REF])
    assert batch.xv[0] == a.xv and np.array_equal(batch.theta_next[0], a.theta_next)
    nan = step.step((math.nan, 0.0, 0.0, 0.0), (0, 0, 3e6, 4e6), (np.float32(2.0), 0, 0.6, 0, 0, 0))
    assert nan.status & step.status_bits["NONFINITE_INPUT"] and nan.xv == 0.0


def test_the_c_scalar_call_matches_its_batch_row_and_the_python_backend(backends) -> None:
    rng = np.random.default_rng(12)
    ref = rng.normal(0, [0.1, 0.1, 1, 10], (200, 4))
    y = np.column_stack([rng.uniform(-0.25, 0.25, 200), rng.normal(0, 0.1, 200), rng.uniform(0, 7e6, (200, 2))])
    theta = rng.uniform(backends["c"].theta_min - 0.1, backends["c"].theta_max + 0.1, (200, 6))
    batch = backends["c"].step_batch(ref, y, theta)
    python = backends["python"].step_batch(ref, y, theta)
    for i in range(200):
        one = backends["c"].step(ref[i], y[i], theta[i])
        assert tuple(one[:7]) == tuple(float(v[i]) for v in batch[:7])
        assert np.array_equal(one.theta_next, batch.theta_next[i]) and one.status == batch.status[i]
    for field in range(7):
        np.testing.assert_allclose(batch[field], python[field], rtol=1e-12, atol=1e-12)
    assert np.array_equal(batch.status, python.status)


def test_c_calls_from_two_threads_and_two_controllers_do_not_share_buffers(backends, tmp_path: Path) -> None:
    other = arcgen.load(BUILD, backend="c")
    c = backends["c"]
    points = [((0.01 * i, 0.0, 0.0, 0.0), Y, THETA) for i in range(100)]
    expected = [c.step(*p).xv for p in points]
    assert [(c.step(*p).xv, other.step(*p).xv) for p in points] == [(x, x) for x in expected]
    results: dict[int, list[float]] = {}

    def run(k: int) -> None:
        results[k] = [c.step(*p).xv for _ in range(20) for p in points]

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results[0] == results[1] == expected * 20


@pytest.mark.parametrize("module", ["arcgen", "arcgen.cli"])
def test_the_command_reports_its_version(module: str) -> None:
    from importlib.metadata import version

    run = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout == f"arcgen {version('arcgen')}\n"
