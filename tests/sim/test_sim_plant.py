"""The true cylinder (arcgen.hydraulics.plant): energy, pressures, flows, valve, batching."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.plant import P_ATM, P_VAPOUR, Plant, PlantConfig

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
DT = 1e-3


def _run(plant: Plant, state: np.ndarray, command, seconds: float) -> np.ndarray:
    """States (N + 1, 7, R) under command(t) -> (R,) held over each step of DT."""
    out = [state]
    for k in range(round(seconds / DT)):
        state = plant.advance(k * DT, state, command(k * DT), DT)
        out.append(state)
    return np.array(out)


def _energy(states: np.ndarray, mass: float, beta: float) -> np.ndarray:
    """½·m·v² − Σ Vi·(Pi + β): constant for closed chambers of a constant-β fluid (no friction).

    With V·exp(P/β) fixed per chamber, d/dt[−V·(P + β)] = −(force of that chamber)·v."""
    g = SPEC.plant
    x, v, p1, p2 = states[:, 0], states[:, 1], states[:, 2], states[:, 3]
    v1, v2 = g.Vh1 + g.A1 * x, g.Vh2 - g.A2 * x
    return 0.5 * mass * v**2 - v1 * (p1 + beta) - v2 * (p2 + beta)


def test_closed_valve_conserves_energy_and_fluid_without_friction() -> None:
    config = PlantConfig.ideal(SPEC)
    plant = Plant(SPEC.plant, [config])
    state = plant.initial_state(np.zeros(1))
    state[1] = 0.05  # m/s: the load swings on the oil springs
    states = _run(plant, state, lambda t: np.zeros(1), 1.0)
    energy = _energy(states, config.mass, config.beta_e)
    kinetic = 0.5 * config.mass * 0.05**2
    assert np.abs(energy - energy[0]).max() < 1e-6 * kinetic
    assert np.abs(states[:, 1]).max() == pytest.approx(0.05, rel=1e-3)  # it does oscillate
    g = SPEC.plant
    fluid1 = (g.Vh1 + g.A1 * states[:, 0]) * np.exp(states[:, 2] / config.beta_e)
    np.testing.assert_allclose(fluid1[:, 0], fluid1[0, 0], rtol=1e-10)


def test_friction_only_ever_removes_energy() -> None:
    config = dataclasses.replace(PlantConfig.ideal(SPEC), b=800.0, Fc=150.0, Fs=150.0)
    plant = Plant(SPEC.plant, [config])
    state = plant.initial_state(np.zeros(1))
    state[1] = 0.1
    states = _run(plant, state, lambda t: np.zeros(1), 1.0)
    energy = _energy(states, config.mass, config.beta_e)[:, 0]
    assert np.all(np.diff(energy) <= 1e-9 * abs(energy[0]))
    assert energy[0] - energy[-1] > 0.5 * 0.5 * config.mass * 0.1**2  # most of it is gone


def test_pressures_stay_physical_under_full_valve_reversals() -> None:
    """Bang-bang ±10 V into the end stops, both loads: pressures never below vapour pressure,
    never far above supply, and the piston stays at the stops."""
    configs = [PlantConfig.realistic(SPEC, m) for m in (2200.0, 4000.0)]
    plant = Plant(SPEC.plant, configs)
    states = _run(plant, plant.initial_state(np.zeros(2)),
                  lambda t: np.full(2, 10.0 if (t % 1.6) < 0.8 else -10.0), 3.2)
    p = states[:, 2:4]
    assert np.all(np.isfinite(states))
    assert p.min() >= P_VAPOUR - P_ATM - 1e-6
    assert p.max() <= 1.5 * SPEC.plant.Ps
    lo, hi = SPEC.plant.stroke
    assert states[:, 0].min() > lo - 2e-3 and states[:, 0].max() < hi + 2e-3
    assert states[:, 0].max() > hi - 1e-3  # it did reach the stop


@pytest.mark.parametrize("fc", [1.0, 30.0, 300.0, 3000.0])
def test_a_rig_of_any_coulomb_friction_moves_with_the_friction_of_its_seal(fc: float) -> None:
    """`with_coulomb` (and so `--rig Fc=`, a sweep's drawn Fc): Fs, σ0, σ1 keep their ratios to Fc, so
    the LuGre bristles keep their rate σ0·|v|/g(v) and RK4 over one sample stays stable at any Fc (σ0
    of the 300 N rig at Fc = 1 N made that rate 10⁵ 1/s at 0.1 m/s, and the plant overflowed within
    a sample). Driven out at a constant 1 V, the piston moves and, sliding steadily, the friction is
    b·v + g(v) with the bristles deflected by their steady g(v)/σ0."""
    base = PlantConfig.realistic(SPEC, SPEC.plant.m)
    config = base.with_coulomb(fc)
    ratio = fc / base.Fc
    assert (config.Fs, config.sigma0, config.sigma1, config.b) == pytest.approx(
        (base.Fs * ratio, base.sigma0 * ratio, base.sigma1 * ratio, base.b), rel=1e-15)
    plant = Plant(SPEC.plant, [config])
    states = _run(plant, plant.initial_state(np.array([-0.15])), lambda t: np.full(1, 1.0), 1.0)
    assert np.all(np.isfinite(states))
    v, z = states[-1, 1, 0], states[-1, 6, 0]
    assert 0.01 < v < 0.5 and -0.15 < states[-1, 0, 0] < SPEC.plant.stroke[1]
    g = config.Fc + (config.Fs - config.Fc) * math.exp(-(v / config.v_stribeck) ** 2)
    assert z == pytest.approx(g / config.sigma0, rel=1e-3)
    force, _ = plant.friction(states[-1])
    assert force[0] == pytest.approx(config.b * v + g, rel=1e-3)


def test_a_rig_without_coulomb_friction_gets_it_with_breakaway_equal() -> None:
    config = PlantConfig.ideal(SPEC).with_coulomb(150.0)
    assert (config.Fc, config.Fs, config.sigma0, config.sigma1) == (150.0, 150.0, 0.0, 0.0)


def test_steady_motion_obeys_the_orifice_law() -> None:
    """Ideal plant, no friction or leakage, a constant 2 V: at the (slowly drifting) steady speed
    the flows of (3) equal A·ẋ and the piston forces balance."""
    plant = Plant(SPEC.plant, [PlantConfig.ideal(SPEC)])
    states = _run(plant, plant.initial_state(np.array([-0.15])), lambda t: np.full(1, 2.0), 2.5)
    _, v, p1, p2 = states[-1, :4, 0]
    g = SPEC.plant
    assert abs(states[-1, 1, 0] - states[-100, 1, 0]) < 1e-3 * v  # steady (h1, h2 drift with x)
    assert g.A1 * v == pytest.approx(g.kq1 * 2.0 * math.sqrt(g.Ps - p1), rel=1e-3)
    assert g.A2 * v == pytest.approx(g.kq2 * 2.0 * math.sqrt(p2 - g.Pr), rel=1e-3)
    assert g.A1 * p1 == pytest.approx(g.A2 * p2, rel=1e-3)


@pytest.mark.parametrize("order, damping", [(1, 0.7), (2, 0.7)])
def test_servovalve_has_its_10_hz_bandwidth(order: int, damping: float) -> None:
    config = dataclasses.replace(PlantConfig.realistic(SPEC, 2200.0), valve_order=order, valve_damping=damping)
    plant = Plant(SPEC.plant, [config])
    states = _run(plant, plant.initial_state(np.zeros(1)), lambda t: np.full(1, math.sin(2 * math.pi * 10 * t)), 1.0)
    amplitude = np.abs(states[500:, 4, 0]).max()
    expected = 1 / math.sqrt(2) if order == 1 else 1 / (2 * damping)
    assert amplitude == pytest.approx(expected, rel=0.02)


def test_bulk_modulus_is_the_oil_value_at_pressure_and_soft_near_vacuum() -> None:
    plant = Plant(SPEC.plant, [PlantConfig.realistic(SPEC, 2200.0)])
    beta = PlantConfig.realistic(SPEC, 2200.0).beta_e
    high, low = plant.bulk_modulus(np.array([[20e6], [0.1e6 - P_ATM]]))[:, 0]
    assert high == pytest.approx(beta, rel=0.01)
    assert low < 0.2 * beta


def test_runs_of_one_batch_must_share_the_structure() -> None:
    realistic = PlantConfig.realistic(SPEC, 2200.0)
    with pytest.raises(ValueError, match="valve_order"):
        Plant(SPEC.plant, [realistic, dataclasses.replace(realistic, valve_order=2)])
    with pytest.raises(ValueError, match="valve_hz"):
        Plant(SPEC.plant, [realistic, dataclasses.replace(realistic, valve_hz=None)])
    with pytest.raises(ValueError, match="friction"):
        PlantConfig(mass=1.0, friction="magic")


def test_batched_runs_equal_single_runs() -> None:
    configs = [PlantConfig.realistic(SPEC, m) for m in (2200.0, 4000.0)]
    batch = Plant(SPEC.plant, configs)
    command = lambda t: np.array([3.0, -2.0]) * math.sin(5 * t)  # noqa: E731
    together = _run(batch, batch.initial_state(np.zeros(2)), command, 0.3)
    for i, config in enumerate(configs):
        single = Plant(SPEC.plant, [config])
        alone = _run(single, single.initial_state(np.zeros(1)), lambda t, i=i: command(t)[i:i + 1], 0.3)
        np.testing.assert_allclose(together[:, :, i], alone[:, :, 0], rtol=1e-12, atol=1e-12)


PSI = 6894.757293168
# Every numeric field a robustness sweep varies, different in each run of one batch.
VARIED = [
    dict(mass=1500.0, beta_e=1.5e8, valve_hz=8.0, valve_damping=0.7, b=500.0, Fc=150.0, Fs=200.0,
         Ps=1200 * PSI, Pr=0.0, kq1=0.95 * SPEC.plant.kq1, kq2=0.95 * SPEC.plant.kq2, load_force=-150.0),
    dict(mass=5000.0, beta_e=3.0e8, valve_hz=25.0, valve_damping=1.0, b=3000.0, Fc=400.0, Fs=600.0,
         Ps=2000 * PSI, Pr=0.3e6, kq1=1.05 * SPEC.plant.kq1, kq2=1.05 * SPEC.plant.kq2, load_force=200.0),
]


def test_every_swept_parameter_varies_per_run_within_one_batch() -> None:
    base = dataclasses.replace(PlantConfig.realistic(SPEC, 2200.0), valve_order=2)
    configs = [dataclasses.replace(base, **v) for v in VARIED]
    batch = Plant(SPEC.plant, configs)
    command = lambda t: np.array([4.0, -3.0]) * math.sin(6 * t)  # noqa: E731
    together = _run(batch, batch.initial_state(np.zeros(2)), command, 0.3)
    for i, config in enumerate(configs):
        single = Plant(SPEC.plant, [config])
        alone = _run(single, single.initial_state(np.zeros(1)), lambda t, i=i: command(t)[i:i + 1], 0.3)
        np.testing.assert_allclose(together[:, :, i], alone[:, :, 0], rtol=1e-12, atol=1e-12)
    assert np.abs(together[-1, 0, 0] - together[-1, 0, 1]) > 1e-3  # the runs did differ


def test_rest_state_balances_the_load_force_between_the_runs_own_supply_and_return() -> None:
    configs = [dataclasses.replace(PlantConfig.ideal(SPEC), Ps=p * PSI, Pr=r, load_force=f)
               for p, r, f in ((1200, 0.0, 0.0), (2000, 0.2e6, 300.0), (1500, 0.0, -500.0))]
    plant = Plant(SPEC.plant, configs)
    state = plant.initial_state(np.zeros(3))
    g = SPEC.plant
    for i, c in enumerate(configs):
        p1, p2 = state[2, i], state[3, i]
        assert p1 + p2 == pytest.approx(c.Ps + c.Pr, rel=1e-12)
        assert g.A1 * p1 - g.A2 * p2 + c.load_force == pytest.approx(0.0, abs=1e-9)
    after = _run(plant, state, lambda t: np.zeros(3), 0.2)
    assert np.abs(after[:, 0]).max() < 1e-9  # balanced: nothing moves with the valve at null


def test_steady_speed_follows_each_runs_own_supply_pressure() -> None:
    """At a constant 2 V the ideal plant's steady speed obeys (3) with the run's Ps (no friction)."""
    configs = [dataclasses.replace(PlantConfig.ideal(SPEC), Ps=p * PSI) for p in (1200.0, 2000.0)]
    plant = Plant(SPEC.plant, configs)
    states = _run(plant, plant.initial_state(np.full(2, -0.15)), lambda t: np.full(2, 2.0), 1.5)
    g = SPEC.plant
    for i, c in enumerate(configs):
        _, v, p1, p2 = states[-1, :4, i]
        assert g.A1 * v == pytest.approx(g.kq1 * 2.0 * math.sqrt(c.Ps - p1), rel=3e-3)
        assert g.A1 * p1 == pytest.approx(g.A2 * p2, rel=5e-3)
    assert states[-1, 1, 1] > 1.2 * states[-1, 1, 0]


def test_supply_must_exceed_return() -> None:
    with pytest.raises(ValueError, match="Ps"):
        Plant(SPEC.plant, [dataclasses.replace(PlantConfig.ideal(SPEC), Ps=1e6, Pr=2e6)])
