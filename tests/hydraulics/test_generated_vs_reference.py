"""The generated step functions (Python scalar, Python vectorised, C double) give the results of the
hand-written reference implementation, on every configuration, to the tolerance of support.py
(1e-12 relative, with a floor of a few ulp of the operands under cancellation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from reference.arc_reference import reference_step
from support import CONFIGS, OUT_KEYS, edge_points, mismatches, random_points

import arcgen
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[2]
N_POINTS = 1500


def as_dict(result: arcgen.StepResult) -> dict:
    return {**{k: float(getattr(result, k)) for k in OUT_KEYS},
            "theta_next": [float(v) for v in result.theta_next], "status": int(result.status)}


def batch_rows(result: arcgen.StepResult) -> list[dict]:
    return [{**{k: float(getattr(result, k)[i]) for k in OUT_KEYS},
             "theta_next": [float(v) for v in result.theta_next[i]], "status": int(result.status[i])}
            for i in range(len(result.xv))]


def compare(model: dict, step_functions: dict[str, arcgen.StepFunction], points: list) -> None:
    ref, y, theta = (np.array([p[i] for p in points]) for i in range(3))
    candidates = {name: [as_dict(f.step(ref=r, y=m, theta_hat=t)) for r, m, t in points]
                  for name, f in step_functions.items()}
    candidates.update({f"{name} batch": batch_rows(f.step_batch(ref=ref, y=y, theta_hat=theta))
                       for name, f in step_functions.items()})
    failures = []
    for i, (r, m, t) in enumerate(points):
        expected = reference_step(model, r, m, t)
        for name, results in candidates.items():
            bad = mismatches(model, results[i], expected, r, m, t)
            if bad:
                failures.append(f"{name}: ref={r} y={m} theta_hat={t}: " + "; ".join(bad))
    assert not failures, f"{len(failures)} mismatches, e.g.\n" + "\n".join(failures[:6])


@pytest.mark.parametrize("name", CONFIGS)
def test_python_and_c_match_the_reference_on_random_points(name: str, steps) -> None:
    model = CONFIGS[name]()
    compare(model, {b: steps(name, b) for b in ("python", "c")}, random_points(model, N_POINTS, seed=7))


@pytest.mark.parametrize("name", CONFIGS)
def test_python_and_c_match_the_reference_off_the_nominal_range(name: str, steps) -> None:
    model = CONFIGS[name]()
    compare(model, {b: steps(name, b) for b in ("python", "c")}, edge_points(model))


def spec_as_dict(path: Path) -> dict:
    """The reference's SI dict of a model file, as arcgen read it (the units are checked elsewhere)."""
    spec = load_model(path)
    controller = {k: v for k, v in vars(spec.controller).items() if k != "theta"}
    controller["theta"] = {f"theta{i + 1}": dict(vars(t)) for i, t in enumerate(spec.controller.theta)}
    plant = dict(vars(spec.plant))
    plant["stroke"] = list(plant["stroke"])
    return {"name": spec.name, "plant": plant, "scaling": dict(vars(spec.scaling)), "controller": controller}


def test_committed_example_build_matches_the_reference() -> None:
    model = spec_as_dict(ROOT / "examples" / "swing_arm.yaml")
    build_dir = ROOT / "generated" / "swing_arm"
    compare(model, {b: arcgen.load(build_dir, backend=b) for b in ("python", "c")},
            random_points(model, 500, seed=3))
