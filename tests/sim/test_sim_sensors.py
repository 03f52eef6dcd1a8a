"""Measurements (arcgen.sim.sensors): seeded noise, quantisation, the velocity estimate."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.sim.experiments import fast_move
from arcgen.hydraulics.plant import STATE_SIZE
from arcgen.sim.sensors import CUTOFFS, SensorConfig, Sensors, butterworth2, velocity_errors

DT = 1e-3
MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
GEOMETRY = load_model(MODEL).plant
DIFFERENCE = dataclasses.replace(SensorConfig.rig(), velocity="difference")


def _measure(sensors: Sensors, positions: np.ndarray, pressure: float = 3e6) -> np.ndarray:
    """Measurements (N, R, 4) of states at the given positions (N, R), at rest in the state."""
    state = np.zeros((STATE_SIZE, positions.shape[1]))
    state[2:4] = pressure
    out = []
    for k, x in enumerate(positions):
        state[0] = x
        out.append(sensors.measure(k, state))
    return np.array(out)


def test_same_seed_same_noise_other_seed_other_noise() -> None:
    positions = np.zeros((200, 3))
    y = _measure(Sensors(SensorConfig.rig(), DT, 200, [7, 7, 8], GEOMETRY), positions)
    again = _measure(Sensors(SensorConfig.rig(), DT, 200, [7], GEOMETRY), positions[:, :1])
    np.testing.assert_array_equal(y[:, 0], y[:, 1])
    np.testing.assert_array_equal(y[:, 0], again[:, 0])
    assert np.abs(y[:, 0] - y[:, 2]).max() > 0


def test_noise_level_and_quantisation() -> None:
    config = DIFFERENCE
    y = _measure(Sensors(config, DT, 20000, [1]), np.zeros((20000, 1)))[:, 0]
    assert np.std(y[:, 0]) == pytest.approx(np.hypot(config.position_noise, config.position_resolution / 12**0.5),
                                            rel=0.05)
    np.testing.assert_allclose(y[:, 0] / config.position_resolution, np.round(y[:, 0] / config.position_resolution),
                               atol=1e-9)
    assert np.std(y[:, 2]) == pytest.approx(config.pressure_noise, rel=0.05)
    assert np.mean(y[:, 2]) == pytest.approx(3e6 + config.pressure_offset[0], abs=1e3)
    assert np.mean(y[:, 3]) == pytest.approx(3e6 + config.pressure_offset[1], abs=1e3)
    assert config.pressure_offset[0] == pytest.approx(0.0025 * 3000 * 6894.757, rel=1e-6)  # 0.25 % FS high


def test_exact_sensors_return_the_true_state() -> None:
    state = np.arange(STATE_SIZE * 2, dtype=float).reshape(STATE_SIZE, 2)
    y = Sensors(SensorConfig.ideal(), DT, 1, [0, 1]).measure(0, state)
    np.testing.assert_array_equal(y, state[:4].T)


def test_velocity_estimate_settles_on_a_ramp_with_the_filter_delay() -> None:
    """Backward difference + Butterworth on a 0.2 m/s ramp: the estimate converges to 0.2 m/s."""
    config = SensorConfig(position_noise=0.0, position_resolution=0.0, velocity="difference")
    t = np.arange(2000) * DT
    y = _measure(Sensors(config, DT, len(t), [0]), 0.2 * t[:, None])[:, 0]
    assert y[-1, 1] == pytest.approx(0.2, rel=1e-6)
    assert abs(y[5, 1] - 0.2) > 0.05  # the filter does lag


def test_butterworth_has_unit_dc_gain_and_minus_3_db_at_the_cutoff() -> None:
    b, a = butterworth2(20.0, DT)
    assert b.sum() / a.sum() == pytest.approx(1.0)
    z = np.exp(1j * 2 * np.pi * 20.0 * DT)
    gain = abs(np.polyval(b, z) / np.polyval(a, z))
    assert gain == pytest.approx(2**-0.5, rel=1e-9)


def test_default_cutoff_has_the_least_open_loop_velocity_error_on_the_fast_move() -> None:
    errors = velocity_errors(fast_move(), SensorConfig(), DT, 1, CUTOFFS)
    assert min(errors, key=errors.get) == SensorConfig().velocity_cutoff_hz
    other = velocity_errors(fast_move(), dataclasses.replace(SensorConfig(), position_noise=1e-3), DT, 1, (20.0,))
    assert other[20.0] > errors[20.0]  # the table does depend on the noise


def test_observer_follows_a_move_without_the_filters_lag() -> None:
    """Noise-free move whose pressures carry exactly m·ẍ: the pressure-aided observer's velocity
    error stays far below the 20 Hz filtered difference's, whose error is its lag."""
    move = fast_move()
    t = np.arange(round(2.5 / DT)) * DT
    ref = move.evaluate(t)
    g = GEOMETRY
    exact = dict(position_noise=0.0, position_resolution=0.0, pressure_noise=0.0, pressure_resolution=0.0,
                 pressure_offset=(0.0, 0.0))
    errors = {}
    for kind in ("observer", "difference"):
        sensors = Sensors(SensorConfig(velocity=kind, **exact), DT, len(t), [0], g)
        state = np.zeros((STATE_SIZE, 1))
        v = np.empty(len(t))
        for k in range(len(t)):
            state[0, 0], state[1, 0] = ref[k, 0], ref[k, 1]
            force = g.m * ref[k, 2]
            state[2, 0] = (g.A2 * g.Ps + force) / (g.A1 + g.A2)  # A1·P1 − A2·P2 = m·ẍ
            state[3, 0] = (g.A1 * g.Ps - force) / (g.A1 + g.A2)
            v[k] = sensors.measure(k, state)[0, 1]
        errors[kind] = np.abs(v[1:] - ref[1:, 1]).max()
    assert errors["observer"] < 0.2 * errors["difference"]
    assert errors["difference"] > 0.01  # m/s: the filter's lag at 3 m/s²


def test_observer_needs_the_model() -> None:
    with pytest.raises(ValueError, match="observer"):
        Sensors(SensorConfig(velocity="observer"), DT, 10, [0])


def test_the_rigs_transducers_are_sized_to_the_cylinder_and_the_swing_arms_rig_is_unchanged():
    """12-bit position over the stroke, pressures over twice the supply, the offset 0.25 % of that:
    the swing arm's (0.4 m, 3000 psi) exactly, a 500 mm, 200 bar cylinder's its own."""
    from pathlib import Path

    from arcgen.hydraulics.model import load_model, parse_model

    root = Path(__file__).resolve().parents[2]
    text = (root / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")
    assert SensorConfig.rig(parse_model(text, "arm.yaml")) == SensorConfig.rig()
    other = parse_model(text.replace('stroke: ["-0.2 m", "0.2 m"]', 'stroke: ["-0.1 m", "0.4 m"]', 1)
                        .replace('Ps: "1500 psi"', 'Ps: "200 bar"', 1), "other.yaml")
    sensors = SensorConfig.rig(other)
    assert sensors.full_scales == pytest.approx((0.5, 4.0e7))
    assert sensors.pressure_offset == pytest.approx((1.0e5, 0.0))
    assert load_model(root / "examples" / "swing_arm.yaml").plant.Ps == pytest.approx(1500 * 6894.757293168361)
