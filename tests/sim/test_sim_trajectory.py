"""References: jerk-limited moves, sinusoids, CSV files (arcgen.sim.trajectory)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from arcgen.sim.trajectory import Sinusoid, from_csv, gaussian_derivatives, move_segments, point_to_point

# (distance, vmax, amax, jmax): full 7-segment profile, amax not reached, vmax not reached, neither,
# and a move in the negative direction.
CASES = {
    "full": (0.3, 0.1, 0.2, 2.0),
    "no_constant_acceleration": (0.3, 0.3, 3.0, 30.0),
    "no_cruise": (0.02, 0.3, 3.0, 30.0),
    "neither": (0.002, 0.3, 3.0, 30.0),
    "negative": (-0.25, 0.1, 0.2, 2.0),
}


def _profile(case: str):
    d, vmax, amax, jmax = CASES[case]
    return point_to_point(case, (0.01, 0.01 + d), vmax, amax, jmax, dwell=0.3), (d, vmax, amax, jmax)


def _finite_difference(f, t: np.ndarray, h: float) -> np.ndarray:
    return (f(t + h) - f(t - h)) / (2.0 * h)


@pytest.mark.parametrize("case", CASES)
def test_move_reaches_the_target_at_rest_within_the_limits(case: str) -> None:
    profile, (d, vmax, amax, jmax) = _profile(case)
    t = np.linspace(0.0, profile.duration, 20001)
    x = profile.evaluate(t)
    assert x[-1, 0] == pytest.approx(0.01 + d, abs=1e-12)
    assert np.abs(x[-1, 1:3]).max() < 1e-12
    assert np.abs(x[:, 1]).max() <= vmax * (1 + 1e-12)
    assert np.abs(x[:, 2]).max() <= amax * (1 + 1e-12)
    assert np.abs(x[:, 3]).max() == pytest.approx(jmax, rel=1e-12)
    assert np.all(np.sign(x[:, 1]) * np.sign(d) >= 0)  # never moves backwards


def test_peak_velocity_when_vmax_is_not_reached() -> None:
    """Neither vmax nor amax reached: D = 2·v^1.5/√jmax, so v = (D·√jmax/2)^(2/3)."""
    d, _, _, jmax = CASES["neither"]
    durations, jerks = move_segments(d, *CASES["neither"][1:])
    assert durations[1] == 0.0 and durations[3] == pytest.approx(0.0, abs=1e-15)
    profile, _ = _profile("neither")
    peak = np.abs(profile.evaluate(np.linspace(0, profile.duration, 40001))[:, 1]).max()
    assert peak == pytest.approx((d * math.sqrt(jmax) / 2.0) ** (2.0 / 3.0), rel=1e-6)


@pytest.mark.parametrize("case", CASES)
def test_derivatives_match_finite_differences(case: str) -> None:
    profile, _ = _profile(case)
    joins = profile.joins
    t = np.linspace(0.0, profile.duration, 3001)
    h = 1e-6
    t = t[np.min(np.abs(t[:, None] - joins[None, :]), axis=1) > 10 * h]  # jerk jumps at joins
    for order in range(3):
        numeric = _finite_difference(lambda s: profile.evaluate(s)[:, order], t, h)
        exact = profile.evaluate(t)[:, order + 1]
        scale = np.abs(exact).max()
        assert np.abs(numeric - exact).max() <= 1e-6 * scale + 1e-9


@pytest.mark.parametrize("case", CASES)
def test_position_velocity_acceleration_are_continuous_at_the_joins(case: str) -> None:
    profile, _ = _profile(case)
    eps = 1e-12
    left = profile.evaluate(profile.joins - eps)
    right = profile.evaluate(profile.joins + eps)
    at = profile.evaluate(profile.joins)
    np.testing.assert_allclose(left[:, :3], right[:, :3], rtol=0, atol=1e-10)
    np.testing.assert_allclose(at[:, :3], right[:, :3], rtol=0, atol=1e-10)
    _, _, _, jmax = CASES[case]
    assert set(np.round(np.abs(at[:, 3]) / jmax, 12)) <= {0.0, 1.0}  # jerk is 0 or ±jmax exactly


def test_profile_holds_still_before_and_after() -> None:
    profile, (d, *_) = _profile("full")
    before, after = profile.evaluate(np.array([-1.0, profile.duration + 5.0]))
    np.testing.assert_allclose(before, [0.01, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(after, [0.01 + d, 0, 0, 0], atol=1e-12)


def test_sinusoid_starts_at_rest_and_its_derivatives_are_consistent() -> None:
    s = Sinusoid("s", offset=0.02, amplitude=0.1, frequency=0.4, duration=5.0)
    np.testing.assert_allclose(s.evaluate(np.array([0.0]))[0, :2], [0.02 - 0.1, 0.0], atol=1e-15)
    t = np.linspace(0.1, 4.9, 200)
    assert s.evaluate(t).shape == (len(t), 6)  # x1d to x1d⁽⁵⁾: the valve step's law takes them all
    for order in range(5):
        numeric = _finite_difference(lambda u: s.evaluate(u)[:, order], t, 1e-5)
        scale = 0.1 * (2 * np.pi * 0.4) ** (order + 1)
        np.testing.assert_allclose(numeric, s.evaluate(t)[:, order + 1], rtol=0, atol=1e-5 * scale)


def test_csv_with_all_columns_is_used_as_given(tmp_path) -> None:
    rows = ["t,x,dx,ddx,dddx", "0,0,0,0,0", "1,0.1,0.2,0.3,0.4", "2,0.2,0,0,0"]
    (tmp_path / "given.csv").write_text("\n".join(rows) + "\n")
    traj = from_csv(tmp_path / "given.csv", 1e-3)
    assert traj.method == "given"
    np.testing.assert_allclose(traj.evaluate(np.array([1.0]))[0], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(traj.evaluate(np.array([0.5]))[0], [0.05, 0.1, 0.15, 0.2])


def test_csv_positions_get_smooth_consistent_derivatives(tmp_path) -> None:
    """t,x sampled at 10 ms from a smooth move: the derived x, ẋ, ẍ follow the true ones, and
    each derivative is the derivative of the column before (they describe one curve)."""
    profile = point_to_point("p", (0.0, 0.1), 0.1, 0.5, 5.0, dwell=0.5)
    t = np.arange(0.0, profile.duration, 0.01)
    lines = ["t,x"] + [f"{ti:.6f},{xi:.12f}" for ti, xi in zip(t, profile.evaluate(t)[:, 0])]
    (tmp_path / "move.csv").write_text("\n".join(lines) + "\n")
    traj = from_csv(tmp_path / "move.csv", 1e-3)
    assert traj.method.startswith("Gaussian")
    grid = np.arange(0.05, traj.duration - 0.05, 1e-3)
    got, true = traj.evaluate(grid), profile.evaluate(grid)
    assert np.abs(got[:, 0] - true[:, 0]).max() < 2e-4  # m
    assert np.abs(got[:, 1] - true[:, 1]).max() < 5e-3  # m/s
    assert np.abs(got[:, 2] - true[:, 2]).max() < 0.1  # m/s²
    dt = 1e-3
    for order in range(3):
        numeric = np.gradient(traj.values[:, order], dt)
        scale = np.abs(traj.values[:, order + 1]).max()
        assert np.abs(numeric - traj.values[:, order + 1])[5:-5].max() < 0.01 * scale


def test_gaussian_derivatives_of_a_parabola_are_exact_inside() -> None:
    dt = 1e-3
    t = np.arange(0.0, 1.0, dt)
    out = gaussian_derivatives(3.0 * t**2, dt, sigma=0.01)
    inside = slice(100, -100)
    np.testing.assert_allclose(out[inside, 1], 6.0 * t[inside], atol=1e-6)
    np.testing.assert_allclose(out[inside, 2], 6.0, atol=1e-6)
    np.testing.assert_allclose(out[inside, 3], 0.0, atol=1e-3)


def test_gaussian_derivatives_of_a_cubic_are_exact_where_scipys_filter_is_not() -> None:
    """Why the kernels are the project's own: scipy.ndimage.gaussian_filter1d(order=k) samples the
    same derivatives of a Gaussian but leaves out the moment corrections, so its truncated g'' sees a
    constant and its g\'\'\' a ramp; on t³/6 its third derivative is off by far more than 1."""
    from scipy.ndimage import gaussian_filter1d

    dt, sigma = 1e-3, 0.01
    t = np.arange(0.0, 2.0, dt)
    inside = slice(100, -100)
    out = gaussian_derivatives(t**3 / 6.0, dt, sigma)
    np.testing.assert_allclose(out[inside, 2], t[inside], atol=1e-8)
    np.testing.assert_allclose(out[inside, 3], 1.0, atol=1e-8)
    scipys = gaussian_filter1d(t**3 / 6.0, sigma / dt, order=3, mode="nearest", truncate=4.0) / dt**3
    assert np.abs(scipys[inside] - 1.0).max() > 1.0


@pytest.mark.parametrize("n", [4, 5])
def test_the_fourth_and_fifth_gaussian_derivatives_are_exact_on_their_polynomials_and_blind_below(n: int) -> None:
    """For the valve step's x1d⁽⁴⁾, x1d⁽⁵⁾ from a file of positions: the n-th derivative of tⁿ/n! is 1
    inside, of every lower power 0; asking for more derivatives leaves the first four as they were."""
    dt, sigma = 1e-3, 0.01
    t = np.arange(-1.0, 1.0, dt)
    inside = slice(100, -100)
    out = gaussian_derivatives(t**n / math.factorial(n), dt, sigma, order=n)
    assert out.shape == (len(t), n + 1)
    np.testing.assert_allclose(out[inside, n], 1.0, atol=1e-6)
    np.testing.assert_allclose(out[inside, n - 1], t[inside], atol=1e-6)
    for power in range(n):
        lower = gaussian_derivatives(t**power, dt, sigma, order=n)[inside, n]
        assert np.abs(lower).max() < 1e-4, power
    x = np.sin(2.0 * np.pi * t)
    np.testing.assert_array_equal(gaussian_derivatives(x, dt, sigma, order=n)[:, :4], gaussian_derivatives(x, dt, sigma))


def test_gaussian_derivatives_of_a_sinusoid_are_its_derivatives_attenuated_as_the_kernel_says() -> None:
    """Smoothing by g multiplies a sinusoid of ω by exp(−(ωσ)²/2), every derivative alike (to 1e-4 of its
    amplitude: the kernels are sampled, cut at 4σ and corrected for their moments)."""
    dt, sigma, w = 1e-3, 0.01, 2.0 * np.pi * 0.5
    t = np.arange(0.0, 2.0, dt)
    inside = slice(100, -100)
    out = gaussian_derivatives(np.sin(w * t), dt, sigma, order=5)
    attenuation = math.exp(-0.5 * (w * sigma) ** 2)
    for k in range(6):
        exact = w**k * np.sin(w * t + k * np.pi / 2) * attenuation
        np.testing.assert_allclose(out[inside, k], exact[inside], rtol=0, atol=1e-4 * w**k)


def test_a_file_of_positions_gives_the_valve_steps_derivatives_and_one_of_five_columns_cannot(tmp_path) -> None:
    rows = ["t,x"] + [f"{k * 0.01:.2f},{0.1 * math.sin(k * 0.01):.9f}" for k in range(200)]
    (tmp_path / "x.csv").write_text("\n".join(rows) + "\n")
    for order in (3, 4, 5):
        assert from_csv(tmp_path / "x.csv", 1e-3, order=order).evaluate(np.array([0.5])).shape == (1, order + 1)
    (tmp_path / "given.csv").write_text("t,x,dx,ddx,dddx\n0,0,0,0,0\n1,0.1,0,0,0\n")
    with pytest.raises(ValueError, match=r"given\.csv: this law takes x1d's derivatives up to order 4"):
        from_csv(tmp_path / "given.csv", 1e-3, order=4)


@pytest.mark.parametrize("text, problem", [
    ("time,x\n0,0\n1,1\n", "header"),
    ("t,x\n0,0\n0,1\n", "increase"),
    ("t,x\n0,0\n1,abc\n", "not a number"),
    ("t,x\n0,0\n", "at least two rows"),
])
def test_csv_errors_name_the_problem(tmp_path, text: str, problem: str) -> None:
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(ValueError, match=problem):
        from_csv(tmp_path / "bad.csv", 1e-3)


@pytest.mark.parametrize("data, problem", [
    (b"t,x\n0,0\n0.1,\xff\n", "bad.csv: the trajectory is not UTF-8 text"),
    (b"\xef\xbb\xbft,x\n0,0\n1,1\n", None),  # a BOM, as logs and eval take it
])
def test_a_trajectory_is_read_as_logs_are(tmp_path, data: bytes, problem: str | None) -> None:
    """The one CSV reading of arcgen.hydraulics.numbers.csv_rows: a file that is not UTF-8 is one line
    naming it; a BOM is not part of the header."""
    (tmp_path / "bad.csv").write_bytes(data)
    if problem is None:
        assert from_csv(tmp_path / "bad.csv", 1e-3).duration == pytest.approx(1.0)
        return
    with pytest.raises(ValueError) as error:
        from_csv(tmp_path / "bad.csv", 1e-3)
    assert str(error.value).endswith(problem) and "\n" not in str(error.value)


def test_a_test_plan_of_arcgen_identify_is_a_trajectory_arcgen_sim_reads(tmp_path) -> None:
    from arcgen.cli import main

    model = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
    assert main(["identify", "--plan", str(model), "--out", str(tmp_path / "plan")]) == 0
    plans = sorted((tmp_path / "plan").glob("*.csv"))
    assert plans
    for plan in plans:
        data = np.loadtxt(plan, delimiter=",", skiprows=1)
        trajectory = from_csv(plan, 1e-3)
        np.testing.assert_array_equal(trajectory.evaluate(data[:, 0]), data[:, 1:])
