"""controller.uncertainty: physical ranges of m, βe, dn and leakage give the θ bounds and θ0 of (6);
controller.theta entries override them."""

from __future__ import annotations

from pathlib import Path

import pytest

from arcgen.hydraulics.model import ModelError, load_model, nominal_theta, parse_model

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = (ROOT / "examples" / "swing_arm.yaml").read_text()
THETA_BLOCK = EXAMPLE[EXAMPLE.index("  theta:\n"):]


def with_uncertainty(block: str, keep_theta: str = "") -> str:
    return EXAMPLE.replace(THETA_BLOCK, block + keep_theta)


RANGES = '  uncertainty:\n    m: ["1000 kg", "6000 kg"]\n    beta_e: ["2e8 Pa", "5e8 Pa"]\n'


def test_the_ranges_give_the_examples_theta_bounds() -> None:
    """m ∈ [1000, 6000] kg, βe ∈ [2e8, 5e8] Pa, the default dn ∈ [−5, 5] m/s² and the paper's γ1, γ2:
    the example's θ section to its printed digits (θ1 = Sc3·A1/m, θ3 = βe·Sc4·kq1/(Vh·√Sc3))."""
    given, derived = load_model(ROOT / "examples" / "swing_arm.yaml"), parse_model(with_uncertainty(RANGES))
    for a, b in zip(given.controller.theta, derived.controller.theta):
        assert b.min == pytest.approx(a.min, rel=1e-5, abs=1e-12) and b.max == pytest.approx(a.max, rel=1e-5)
        assert b.init == pytest.approx(a.init, rel=1e-12, abs=1e-15) and b.gamma == a.gamma
    nominal = nominal_theta(derived.plant, derived.scaling)
    assert derived.controller.theta[0].init == pytest.approx(nominal[0], rel=1e-15)


def test_a_theta_entry_overrides_its_range_and_adapt_sets_the_rates() -> None:
    text = with_uncertainty(RANGES + "    adapt: {m: 0.02, beta_e: 0.001}\n",
                            '  theta:\n    theta2: {min: "-1 m/s^2", max: "1 m/s^2", gamma: 0.5}\n')
    theta = parse_model(text).controller.theta
    assert (theta[1].min, theta[1].max, theta[1].gamma) == (-1.0, 1.0, 0.5)
    assert theta[0].gamma == 0.02 and theta[2].gamma == 0.001


@pytest.mark.parametrize("block, key, says", [
    ('  uncertainty:\n    m: ["6000 kg", "1000 kg"]\n    beta_e: ["2e8 Pa", "5e8 Pa"]\n', "controller.uncertainty.m",
     "min must be less than max"),
    ('  uncertainty:\n    m: ["1000 kg", "6000 kg"]\n', "controller.uncertainty.beta_e", "missing key"),
    ('  uncertainty:\n    m: ["1000 m", "6000 kg"]\n    beta_e: ["2e8 Pa", "5e8 Pa"]\n', "controller.uncertainty.m",
     "expected a mass"),
    ('  uncertainty:\n    m: ["1000 kg", "6000 kg"]\n    beta_e: ["2e8 Pa", "5e8 Pa"]\n    mass: 1\n',
     "controller.uncertainty.mass", "unknown key"),
    ('  uncertainty:\n    m: ["1000 kg", "1500 kg"]\n    beta_e: ["2e8 Pa", "5e8 Pa"]\n', "controller.uncertainty",
     "nominal value"),  # the model's m = 2200 kg lies outside the range
])
def test_a_bad_range_is_one_line_naming_the_key(block: str, key: str, says: str) -> None:
    with pytest.raises(ModelError, match=rf"{key.replace('.', '[.]')}.*{says}"):
        parse_model(with_uncertainty(block))
