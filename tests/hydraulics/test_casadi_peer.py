"""The CasADi peer of the benchmark (bench/casadi_arc.py) is the law of ARC_SPEC.md: it agrees with the
Python reference on random points of every configuration and of the benchmark's models, on the pinned
safety cases, and so does the C code CasADi generates from it (what `make bench` times).

Tolerance: the rule of support.py (`mismatches`), RTOL = 1e-12 with the operand-scale floor.
"""

from __future__ import annotations

import ctypes
import importlib
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from reference.arc_reference import reference_step
from support import CONFIGS, OUT_KEYS, edge_points, mismatches, random_points, theta_bounds, to_yaml

from arcgen.hydraulics.model import ModelSpec, load_model, parse_model

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
casadi_arc = importlib.import_module("casadi_arc")  # bench/ is not a package

BENCH_MODELS = sorted((ROOT / "bench" / "models").glob("*.yaml"))
N_POINTS = 2000

Point = tuple[list[float], list[float], list[float]]


def model_dict(spec: ModelSpec) -> dict[str, Any]:
    """The nested SI dict of the reference for a model file."""
    p, s, c = spec.plant, spec.scaling, spec.controller
    plant = {k: getattr(p, k) for k in ("A1", "A2", "Vh1", "Vh2", "kq1", "kq2", "beta_e", "Ps", "Pr", "m", "b",
                                         "Fc", "Ctm", "Cem1", "Cem2")}
    plant["stroke"] = list(p.stroke)
    controller = {k: getattr(c, k) for k in ("Ts", "kp", "k2", "k3", "w2", "w3", "gain_form", "eps2", "eps3",
                                              "delta_d", "v_c", "dp_min", "xv_max", "pressure_margin",
                                              "freeze_adaptation_on_saturation")}
    controller["c_theta3"] = list(c.c_theta3)
    controller["theta"] = {f"theta{i + 1}": {"init": t.init, "min": t.min, "max": t.max, "gamma": t.gamma}
                           for i, t in enumerate(c.theta)}
    return {"name": spec.name, "plant": plant, "scaling": {"Sc3": s.Sc3, "Sc4": s.Sc4}, "controller": controller}


MODELS: dict[str, tuple[dict[str, Any], ModelSpec]] = {
    **{name: (f(), parse_model(to_yaml(f()))) for name, f in CONFIGS.items()},
    **{path.stem: (model_dict(load_model(path)), load_model(path)) for path in BENCH_MODELS},
}


def evaluate(f: Any, pts: list[Point]) -> list[dict[str, Any]]:
    """The CasADi step (a `ca.Function`) at many points at once, as result dicts like the reference's."""
    ref, y, th = (np.array([pt[k] for pt in pts], dtype=float).T for k in range(3))
    out = [np.array(v) for v in f.map(len(pts))(ref, y, th)]
    results = []
    for j in range(len(pts)):
        res: dict[str, Any] = {k: float(out[i][0, j]) for i, k in enumerate(OUT_KEYS)}
        res["theta_next"] = [float(v) for v in out[7][:, j]]
        res["status"] = int(out[8][0, j])
        results.append(res)
    return results


def check(model: dict[str, Any], results: list[dict[str, Any]], pts: list[Point]) -> None:
    failures = []
    for c, (ref, y, th) in zip(results, pts):
        bad = mismatches(model, c, reference_step(model, ref, y, th), ref, y, th)
        if bad:
            failures.append(f"ref={ref} y={y} theta_hat={th}: " + "; ".join(bad))
    assert not failures, f"{len(failures)} of {len(pts)} points differ, e.g.\n" + "\n".join(failures[:5])


def fault_points(model: dict[str, Any]) -> list[Point]:
    """Every input in turn NaN, +Inf or -Inf, and finite inputs that overflow inside the law."""
    hi = theta_bounds(model)[1]
    ref, y, th = random_points(model, 1, seed=3)[0]
    th[0] = hi[0] + 1.0  # an out-of-bounds finite entry is clamped, not reset
    pts = []
    for bad in (math.nan, math.inf, -math.inf):
        for i in range(14):
            args = [list(ref), list(y), list(th)]
            args[i // 4 if i < 8 else 2][i % 4 if i < 8 else i - 8] = bad
            pts.append((args[0], args[1], args[2]))
    for yy in ([0.0, 1e308, 1e6, 1e6], [1e308, 0.0, 1e6, 1e6], [-0.5, -1e308, 1e6, 1e6]):
        pts.append((list(ref), yy, list(th)))
    return pts


@pytest.fixture(scope="module")
def steps() -> dict[str, Any]:
    return {name: casadi_arc.step_function(spec) for name, (_, spec) in MODELS.items()}


# --- tests ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(MODELS))
def test_casadi_step_matches_reference_on_random_points(steps: dict[str, Any], name: str) -> None:
    model = MODELS[name][0]
    pts = random_points(model, N_POINTS, seed=sum(map(ord, name)))
    check(model, evaluate(steps[name], pts), pts)


@pytest.mark.parametrize("name", list(MODELS))
def test_casadi_step_matches_reference_outside_stroke_pressures_and_bounds(steps: dict[str, Any], name: str) -> None:
    model = MODELS[name][0]
    pts = edge_points(model)
    results = evaluate(steps[name], pts)
    check(model, results, pts)
    assert {r["status"] & 10 for r in results} >= {2, 8, 10}


@pytest.mark.parametrize("name", list(MODELS))
def test_casadi_step_follows_the_pinned_fault_rules(steps: dict[str, Any], name: str) -> None:
    """Non-finite inputs: status 1, zero outputs, theta_next = clamped theta_hat or theta_init.
    Overflow: status 16 with bits 2 and 8 kept, zero outputs, theta_next = clamped theta_hat."""
    model = MODELS[name][0]
    pts = fault_points(model)
    results = evaluate(steps[name], pts)
    check(model, results, pts)
    assert [r["status"] for r in results[:42]] == [1] * 42
    assert all(r["status"] & 16 for r in results[42:])
    assert all(r[k] == 0.0 for r in results for k in OUT_KEYS)


def test_casadi_alpha2_function_is_the_alpha2_of_the_step(steps: dict[str, Any]) -> None:
    model, spec = MODELS["theorem_model"]
    f = casadi_arc.alpha2_function(spec)
    for ref, y, th in random_points(model, 50, seed=9):
        alpha2 = float(f(y[0], y[1], ref[0], ref[1], ref[2], th)[0])
        assert alpha2 == float(steps["theorem_model"](ref, y, th)[5])
        assert math.isclose(alpha2, reference_step(model, ref, y, th)["alpha2"], rel_tol=1e-12)


@pytest.mark.parametrize("name", ["theorem_model", "friction_leak_model", *(p.stem for p in BENCH_MODELS)])
def test_casadi_generated_c_matches_reference(tmp_path: Path, name: str) -> None:
    """The C that CasADi generates (timed by `make bench`), compiled and called through ctypes."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) on PATH")
    model, spec = MODELS[name]
    source, f = casadi_arc.generate_c(spec, tmp_path)
    library = tmp_path / "libpeer.so"
    res = subprocess.run([cc, "-std=c99", "-O2", "-fPIC", "-shared", str(source), "-o", str(library), "-lm"],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    fn = getattr(ctypes.CDLL(str(library)), f.name())
    fn.restype = ctypes.c_int
    d = ctypes.c_double
    pts = random_points(model, 500, seed=11) + edge_points(model) + fault_points(model)
    results = []
    for ref, y, th in pts:
        out = [(d * 6)() if i == 7 else (d * 1)() for i in range(9)]
        args = (ctypes.POINTER(d) * 3)(*((d * len(v))(*v) for v in (ref, y, th)))
        res_ptrs = (ctypes.POINTER(d) * 9)(*out)
        work = (d * (f.sz_w() + 1))()
        iwork = (ctypes.c_longlong * (f.sz_iw() + 1))()
        assert fn(args, res_ptrs, iwork, work, 0) == 0
        c: dict[str, Any] = {k: out[i][0] for i, k in enumerate(OUT_KEYS)}
        c["theta_next"] = list(out[7])
        c["status"] = int(out[8][0])
        results.append(c)
    check(model, results, pts)
