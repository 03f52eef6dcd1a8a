"""Snap-limited references (arcgen.sim.snap): the jerk-limited move averaged over a window."""

from __future__ import annotations

import numpy as np
import pytest

from arcgen.sim.snap import SnapProfile, snap_limited
from arcgen.sim.trajectory import point_to_point

MOVE = point_to_point("fast", (0.0, 0.15, -0.15, 0.0), vmax=0.3, amax=3.0, jmax=30.0, dwell=0.5)
RISE = 0.02


def test_it_is_the_jerk_limited_move_averaged_over_the_window():
    smooth = snap_limited(MOVE, RISE)
    t = np.linspace(-0.1, MOVE.duration + 0.1, 701)
    # the window average by Gauss-Legendre quadrature, exact for the piecewise cubic inside each
    # piece; the window is cut at the jerk profile's joins so every piece is a polynomial
    nodes, weights = np.polynomial.legendre.leggauss(4)
    expected = np.empty((t.size, 4))
    for k, tk in enumerate(t):
        cuts = np.unique(np.clip(np.concatenate(([tk - RISE, tk], MOVE.starts)), tk - RISE, tk))
        total = np.zeros(4)
        for a, b in zip(cuts[:-1], cuts[1:]):
            tau = (a + b) / 2 + (b - a) / 2 * nodes
            total += (b - a) / 2 * (weights @ MOVE.evaluate(tau))
        expected[k] = total / RISE
    got = smooth.evaluate(t)
    scale = np.abs(expected).max(axis=0)
    np.testing.assert_allclose(got[:, :4] / scale, expected / scale, rtol=0, atol=1e-12)


def test_the_derivatives_are_the_derivatives():
    smooth = snap_limited(MOVE, RISE)
    t = np.linspace(0.0, smooth.duration, 4001)[1:-1]
    h = 1e-6
    values, ahead, behind = smooth.evaluate(t), smooth.evaluate(t + h), smooth.evaluate(t - h)
    central = (ahead - behind) / (2 * h)
    # the snap (the last column) jumps at joins: compare where both sides are in one segment
    same = np.searchsorted(smooth.starts, t + h) == np.searchsorted(smooth.starts, t - h)
    for i in range(4):
        scale = np.abs(values[:, i + 1]).max()
        np.testing.assert_allclose(central[same, i] / scale, values[same, i + 1] / scale, atol=1e-6)
    assert same.mean() > 0.98


def test_it_rests_where_the_move_rests_and_never_exceeds_its_limits():
    smooth = snap_limited(MOVE, RISE)
    end = smooth.evaluate(np.array([smooth.duration, smooth.duration + 1.0]))
    np.testing.assert_allclose(end[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(end[:, 1:], 0.0, atol=1e-9)
    t = np.linspace(0.0, smooth.duration, 20001)
    v = smooth.evaluate(t)
    assert np.abs(v[:, 1]).max() <= 0.3 * (1 + 1e-12)
    assert np.abs(v[:, 2]).max() <= 3.0 * (1 + 1e-12)
    assert np.abs(v[:, 3]).max() <= 30.0 * (1 + 1e-12)
    assert np.abs(v[:, 4]).max() <= 2 * 30.0 / RISE * (1 + 1e-12)
    assert smooth.duration == pytest.approx(MOVE.duration + RISE)


def test_bad_input():
    with pytest.raises(ValueError, match="rise"):
        snap_limited(MOVE, 0.0)
    with pytest.raises(ValueError, match="same length"):
        SnapProfile("x", 0.0, (1.0,), ())
    with pytest.raises(ValueError, match="negative"):
        SnapProfile("x", 0.0, (-1.0,), (0.0,))


def test_each_average_is_one_order_smoother_and_still_the_move():
    """Twice averaged (crackle-limited, x1d⁽⁵⁾ for a second-order valve's step): the derivatives are
    the derivatives, and it rests where the move rests."""
    from arcgen.sim.snap import smoothed

    twice = smoothed(snap_limited(MOVE, RISE), RISE)
    assert twice.order == 5 and twice.duration == pytest.approx(MOVE.duration + 2 * RISE)
    t = np.linspace(0.0, twice.duration, 3001)[1:-1]
    h = 1e-6
    values, central = twice.evaluate(t), (twice.evaluate(t + h) - twice.evaluate(t - h)) / (2 * h)
    same = np.searchsorted(twice.starts, t + h) == np.searchsorted(twice.starts, t - h)
    for i in range(5):
        scale = np.abs(values[:, i + 1]).max()
        np.testing.assert_allclose(central[same, i] / scale, values[same, i + 1] / scale, atol=1e-6)
    end = twice.evaluate(np.array([twice.duration]))
    np.testing.assert_allclose(end[0, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(end[0, 1:], 0.0, atol=1e-7)
    assert np.abs(values[:, 5]).max() <= 2 * (2 * 30.0 / RISE) / RISE * (1 + 1e-12)
