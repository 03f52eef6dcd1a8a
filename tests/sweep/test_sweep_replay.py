"""A sweep's replay command (`arcgen sim ... --seed S --rig NAME=VALUE`) reruns its draw: the same
noise, the same true rig, the same PID gains, and so the same errors as the sweep's runs.csv."""

from __future__ import annotations

import csv
import json
import shlex
from pathlib import Path

import pytest
from short_move import write_move_csv

from arcgen.cli import main

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"


def test_the_replay_command_of_a_worst_run_reproduces_its_draw(tmp_path: Path) -> None:
    move = write_move_csv(tmp_path / "move.csv")
    out = tmp_path / "sweep"
    assert main(["sweep", str(MODEL), "--trajectory", str(move), "--draws", "2", "--vary", "m=uniform(1500,5000)",
                 "--vary", "kq_scale=uniform(0.95,1.05)", "--vary", "load_force=uniform(-300,300)",
                 "--controllers", "ARC,DRC,PID", "--scheduler", "synchronous", "--out", str(out), "--quiet"]) == 0
    commands = [line.strip().strip("`") for line in (out / "report.md").read_text().splitlines()
                if line.strip().startswith("`arcgen sim ")]
    assert commands, "the report lists no replay command"
    words = shlex.split(commands[0])
    rig = {w.split("=")[0]: w.split("=")[1] for w in words[words.index("--rig"):][1::2]}
    assert set(rig) == {"m", "kq_scale", "load_force"}
    replay = tmp_path / "replay"
    assert main([*words[1:], "--out", str(replay), "--quiet"]) == 0
    metrics = json.loads((replay / "metrics.json").read_text())
    with (out / "runs.csv").open(newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if all(r[k] == v for k, v in rig.items())]
    assert {r["controller"] for r in rows} == {"ARC", "DRC", "PID"}
    for row in rows:
        replayed = metrics[row["experiment"]][row["controller"]]
        for key in ("rms_error_mm", "max_abs_error_mm", "final_error_mm"):
            assert replayed[key] == pytest.approx(float(row[key]), rel=1e-9, abs=1e-12), (row["controller"], key)


@pytest.mark.parametrize(("setting", "problem"), [
    ("zeta=1", "expected NAME=VALUE with NAME one of"),
    ("m=heavy", "m: 'heavy': cannot read 'heavy' as a quantity with units"),
    ("m=1.5 m", "has dimension [length], expected a mass"),
    ("m=nan", "m: 'nan' is not a finite number"),
    ("m=-5", "outside its range"),
    ("Ps=1e5", "not above the return pressure"),
])
def test_a_bad_rig_value_is_one_line_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         setting: str, problem: str) -> None:
    out = tmp_path / "sim"
    args = ["sim", str(MODEL), "--trajectory", str(write_move_csv(tmp_path / "move.csv")), "--rig", setting,
            "--rig", "Pr=2e5", "--out", str(out), "--quiet"] if setting.startswith("Ps") else \
        ["sim", str(MODEL), "--rig", setting, "--out", str(out), "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("arcgen: --rig: ") and problem in err
    assert not out.exists()
