"""Values a hydraulic axis seldom has: the model file builds, and `arcgen build` warns in one line."""

from __future__ import annotations

from pathlib import Path

from arcgen.cli import main
from arcgen.hydraulics.model import parse_model

ROOT = Path(__file__).resolve().parents[2]
SWING_ARM = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")


def with_supply(value: str) -> str:
    lines = SWING_ARM.splitlines(keepends=True)
    (i,) = (k for k, line in enumerate(lines) if line.lstrip().startswith("Ps:"))
    indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
    lines[i] = f'{indent}Ps: "{value}"\n'
    return "".join(lines)


def test_the_example_has_nothing_unusual():
    assert parse_model(SWING_ARM, "swing_arm.yaml").warnings == ()


def test_a_low_supply_pressure_is_a_warning_that_names_the_key_and_the_usual_range():
    spec = parse_model(with_supply("12 bar"), "low.yaml")
    (warning,) = spec.warnings
    assert warning.startswith("low.yaml:") and ": warning: plant.Ps: 1.2e+06 Pa (12 bar)" in warning
    assert "usually 20 bar to 420 bar" in warning


def test_build_prints_the_warning_and_builds(tmp_path, capsys):
    model = tmp_path / "low.yaml"
    model.write_text(with_supply("12 bar"), encoding="utf-8")
    assert main(["build", str(model), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.splitlines()
    assert sum("warning: plant.Ps" in line for line in err) == 1, err
    assert (tmp_path / "out" / "swing_arm" / "manifest.json").is_file()
