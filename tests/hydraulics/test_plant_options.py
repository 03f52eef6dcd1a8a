"""The plant's options for a logged supply and a piecewise bulk modulus (arcgen.hydraulics.plant):
a step's own supply and return pressures (`supply`), a laminar region that follows them
(`laminar_share`), two moduli split at a pressure (`beta_split`); none changes a default run."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.plant import Plant, PlantConfig

SPEC = load_model(Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml")
G = SPEC.plant
DT = 1e-3


def _configs() -> list[PlantConfig]:
    """Three runs of a laminar, first-order-valve plant without air."""
    base = dataclasses.replace(PlantConfig.ideal(SPEC), p_laminar=2.0e4, valve_hz=15.0, Ctm=1e-13)
    return [base, base.replace(mass=1.3 * base.mass), base.replace(beta_e=0.7 * base.beta_e)]


def _state(plant: Plant) -> np.ndarray:
    s = plant.initial_state(np.array([0.02, -0.05, 0.1]))
    s[1] = (0.05, -0.02, 0.0)
    s[2] += (3e5, -2e5, 1e6)
    s[4] = (1.5, -2.0, 0.3)
    return s


def _steps(plant: Plant, s: np.ndarray, n: int, supply=None) -> np.ndarray:
    u = np.array([2.0, -1.0, 4.0])
    for k in range(n):
        s = plant.advance(k * DT, s, u, DT, supply=None if supply is None else supply(k))
    return s


def test_the_runs_own_supply_given_is_the_default_bit_for_bit() -> None:
    plant = Plant(G, _configs())
    s = _state(plant)
    np.testing.assert_array_equal(_steps(plant, s, 50), _steps(plant, s, 50, lambda k: (G.Ps, G.Pr)))
    np.testing.assert_array_equal(plant.derivative(0.0, s, np.ones(3)),
                                  plant.derivative(0.0, s, np.ones(3), supply=(plant.Ps, plant.Pr)))


def test_a_steps_supply_is_that_of_a_plant_built_with_it() -> None:
    """Per run and per step: the derivative under `supply` is the one of configs with those Ps, Pr."""
    configs = _configs()
    Ps, Pr = np.array([G.Ps, 0.8 * G.Ps, 1.1 * G.Ps]), np.array([G.Pr, 2e5, 5e4])
    moved = Plant(G, [c.replace(Ps=float(a), Pr=float(b)) for c, a, b in zip(configs, Ps, Pr)])
    plant = Plant(G, configs)
    s = _state(plant)
    np.testing.assert_array_equal(plant.derivative(0.0, s, np.ones(3), supply=(Ps, Pr)),
                                  moved.derivative(0.0, s, np.ones(3)))
    # a supply that changes from step to step is held over each step like the command
    ramp = lambda k: (G.Ps * (1.0 - 0.002 * k), G.Pr)  # noqa: E731
    s1 = _steps(plant, s, 3, ramp)
    s2 = s
    for k in range(3):
        step = Plant(G, [c.replace(Ps=ramp(k)[0]) for c in configs])
        s2 = step.advance(k * DT, s2, np.array([2.0, -1.0, 4.0]), DT)
    np.testing.assert_array_equal(s1, s2)
    assert not np.array_equal(s1, _steps(plant, s, 3))


def test_a_laminar_share_of_the_span_is_that_laminar_region() -> None:
    share = 2.0e-3
    configs = _configs()
    span = G.Ps - G.Pr
    by_value = Plant(G, [c.replace(p_laminar=share * span) for c in configs])
    by_share = Plant(G, [c.replace(p_laminar=0.0) for c in configs], laminar_share=share)
    s = _state(by_value)
    np.testing.assert_array_equal(_steps(by_share, s, 20), _steps(by_value, s, 20))
    # with a step's own supply the region follows its span
    Ps = 0.6 * G.Ps
    moved = Plant(G, [c.replace(p_laminar=share * (Ps - G.Pr), Ps=Ps) for c in configs])
    np.testing.assert_allclose(by_share.derivative(0.0, s, np.ones(3), supply=(Ps, G.Pr)),
                               moved.derivative(0.0, s, np.ones(3)), rtol=1e-15, atol=0.0)
    # no share at all: the square-root law of (3)
    sqrt = Plant(G, [c.replace(p_laminar=0.0) for c in configs])
    np.testing.assert_array_equal(Plant(G, configs, laminar_share=0.0).derivative(0.0, s, np.ones(3)),
                                  sqrt.derivative(0.0, s, np.ones(3)))
    with pytest.raises(ValueError, match="laminar_share"):
        Plant(G, configs, laminar_share=-1.0)


def test_a_split_bulk_modulus_is_each_chambers_own_constant_one() -> None:
    configs = _configs()
    plant = Plant(G, configs)
    s = _state(plant)
    u = np.ones(3)
    beta = np.array([c.beta_e for c in configs])
    # no split pressure reached: the modulus below throughout; the same modulus both sides: the one βe
    np.testing.assert_array_equal(Plant(G, configs, beta_split=(math.inf, beta, 2 * beta)).derivative(0.0, s, u),
                                  plant.derivative(0.0, s, u))
    np.testing.assert_array_equal(Plant(G, configs, beta_split=(0.5 * G.Ps, beta, beta)).derivative(0.0, s, u),
                                  plant.derivative(0.0, s, u))
    # split between the chambers' pressures: chamber 2 (the higher here) sees the modulus above
    assert np.all(s[3] > s[2])
    split = 0.5 * (s[2] + s[3])
    d = Plant(G, configs, beta_split=(split, 0.5 * beta, 3.0 * beta)).derivative(0.0, s, u)
    low = Plant(G, [c.replace(beta_e=0.5 * c.beta_e) for c in configs]).derivative(0.0, s, u)
    high = Plant(G, [c.replace(beta_e=3.0 * c.beta_e) for c in configs]).derivative(0.0, s, u)
    np.testing.assert_allclose(d[2], low[2], rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(d[3], high[3], rtol=1e-15, atol=0.0)
    np.testing.assert_array_equal(d[:2], low[:2])
    with pytest.raises(ValueError, match="entrained air"):
        Plant(G, [c.replace(air_fraction=0.01) for c in configs], beta_split=(1e6, beta, beta))
    with pytest.raises(ValueError, match="positive"):
        Plant(G, configs, beta_split=(1e6, 0.0, beta))
