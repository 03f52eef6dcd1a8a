"""`arcgen eval` of a law with more arrays and states than the paper's (the valve step: x1d⁽⁴⁾ and
the spool estimate xv_hat): its columns come from the build, and --carry-theta carries every state."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.cli import main
from arcgen.hydraulics.model import parse_model

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = (ROOT / "examples" / "swing_arm.yaml").read_text(encoding="utf-8")
SPEC = parse_model(EXAMPLE.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1), "vs.yaml")


def test_eval_carries_the_spool_estimate_with_theta(tmp_path):
    path = build(SPEC, tmp_path / "out").path
    step = arcgen.load(path, backend="c")
    rng = np.random.default_rng(5)
    n = 30
    ref = np.column_stack([np.linspace(0, 0.01, n), np.full(n, 0.1), rng.normal(size=n), rng.normal(size=n),
                           rng.normal(size=n) * 10])
    y = np.column_stack([ref[:, 0] + rng.normal(0, 1e-4, n), ref[:, 1], np.full(n, 5e6), np.full(n, 6e6)])
    columns = [*step.entries["ref"], *step.entries["y"]]
    with open(tmp_path / "in.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        writer.writerows(np.column_stack([ref, y]).tolist())
    assert main(["eval", str(path), "--backend", "c", "--input", str(tmp_path / "in.csv"),
                 "--output", str(tmp_path / "out.csv"), "--carry-theta"]) == 0
    with open(tmp_path / "out.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    states = step.initial_states()
    for i, row in enumerate(rows):
        result = step.step(ref=ref[i], y=y[i], **states)
        states = step.next_states(result)
        assert float(row["xv"]) == float(result.xv)
        assert float(row["xv_hat_next"]) == float(np.ravel(states["xv_hat"])[0])
    assert abs(float(rows[-1]["xv_hat_next"])) > 0.0  # the estimate moved with the commands
