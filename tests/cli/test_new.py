"""`arcgen new`: a model file from datasheet numbers that builds, and one line for what is missing or wrong."""

from __future__ import annotations

import math

import pytest

from arcgen.cli import main
from arcgen.hydraulics.model import load_model

CYLINDER = ["--bore", "63 mm", "--rod", "36 mm", "--stroke", "500 mm", "--supply", "200 bar", "--mass", "800 kg",
            "--rated-flow", "40 l/min", "--valve-bandwidth", "20 Hz"]


def test_new_writes_a_model_file_with_the_datasheets_values(tmp_path, capsys) -> None:
    out = tmp_path / "my_arm.yaml"
    assert main(["new", "--out", str(out), *CYLINDER]) == 0
    spec = load_model(out)
    p = spec.plant
    assert p.A1 == pytest.approx(math.pi * 0.063**2 / 4, rel=1e-5)
    assert p.A2 == pytest.approx(math.pi * (0.063**2 - 0.036**2) / 4, rel=1e-5)
    assert p.stroke == pytest.approx((-0.25, 0.25)) and p.Ps == pytest.approx(2.0e7)
    assert p.kq1 == pytest.approx(40e-3 / 60 / (10 * math.sqrt(35e5)), rel=1e-5) and p.kq2 == p.kq1
    assert p.valve.order == 1 and p.valve.bandwidth == pytest.approx(20.0)
    theta1 = spec.controller.theta[0]
    assert theta1.min == pytest.approx(spec.scaling.Sc3 * p.A1 / 1600, rel=1e-5)  # 2 × the mass
    assert theta1.max == pytest.approx(spec.scaling.Sc3 * p.A1 / 400, rel=1e-5)  # half the mass
    assert spec.controller.theta[2].init == pytest.approx(1.0, rel=1e-5)  # Sc4's rule: θ3 = 1
    assert "next: arcgen design" in capsys.readouterr().out


@pytest.mark.parametrize("change, says", [
    (("--rod", "70 mm"), "--rod: must be positive and below the bore"),
    (("--supply", "200 l/min"), "--supply:"),
    (("--valve-order", "3"), "--valve-order: must be 1 or 2"),
])
def test_a_wrong_value_is_one_line_and_writes_nothing(tmp_path, capsys, change, says) -> None:
    out = tmp_path / "arm.yaml"
    args = list(CYLINDER)
    if change[0] in args:
        args[args.index(change[0]) + 1] = change[1]
    else:
        args += list(change)
    assert main(["new", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and says in err
    assert not out.exists()


def test_a_missing_value_without_a_terminal_is_one_line(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setattr("sys.stdin.isatty", lambda: False, raising=False)
    out = tmp_path / "arm.yaml"
    args = CYLINDER[:-2]  # no valve bandwidth
    assert main(["new", "--out", str(out), *args]) == 2
    assert "--valve-bandwidth: missing" in capsys.readouterr().err and not out.exists()


def test_the_paper_moves_stay_for_the_swing_arm_and_another_cylinder_gets_moves_of_its_own(tmp_path) -> None:
    """The swing arm: the paper's ±0.15 m, 0.1 and 0.3 m/s, 4000 kg. A 500 mm cylinder of 800 kg whose
    θ1 bound allows 1600 kg: ±75 % of its half-stroke, 77 % of its no-load speed, 1450 kg."""
    from pathlib import Path

    from arcgen.sim.experiments import PAPER_MOVES, moves, paper_experiments, speed_limit

    example = load_model(Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml")
    assert moves(example) == PAPER_MOVES and speed_limit(example) == pytest.approx(0.388, abs=1e-3)
    out = tmp_path / "my_arm.yaml"
    assert main(["new", "--out", str(out), *CYLINDER]) == 0
    spec = load_model(out)
    sized = moves(spec)
    assert sized.sized and sized.positions == pytest.approx((-0.1875, 0.1875, -0.1875))
    assert sized.fast[0] == pytest.approx(0.77 * speed_limit(spec), rel=0.02) and sized.loaded_mass == 1450.0
    assert [e.mass for e in paper_experiments(spec, 1)] == [800.0, 1450.0, 800.0]
