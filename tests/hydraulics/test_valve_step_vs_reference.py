"""The valve step's generated code (Python scalar and batch, C double) against the hand reference
written from docs/valve_step.md alone (tests/reference/valve_step_reference.py): every output, on
random operating points and beyond the nominal range, for an estimated and a measured spool, on the
swing arm and on a held-out Theorem-1 model with both ε terms, with a first-order valve (spool
measured) and with a second-order one (spool estimated: the two-entry state, step 4's z5 and x1d(5)).
A measured spool with a second-order valve is refused by docs/valve_step.md."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from reference.valve_step_reference import reference_valve_step
from support import edge_points, random_points
from test_generated_vs_reference import spec_as_dict

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import parse_model

ROOT = Path(__file__).resolve().parents[2]
VALUES = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3", "z4", "xv_d", "alpha4")
VALUES_ORDER2 = (*VALUES, "z5")  # step 4's error, a second-order valve only
RTOL = 1e-12  # relative to max(1, |reference|), as the paper's law is checked
N_POINTS = 400

CASES = {
    # the swing arm, the paper's gains, the first-order 10 Hz valve, spool estimated
    "swing_arm_estimated": (ROOT / "examples" / "swing_arm.yaml", ('controller:\n', 'controller:\n'
                            '  valve_step: {k4: "60 1/s"}\n')),
    # a press under Theorem 1's gains with both ε terms, a second-order valve, spool estimated (step 4)
    "theorem_eps_second_order": (ROOT / "bench" / "models" / "theorem_eps.yaml", ('  stroke:', '  valve: {order: 2, '
                                 'bandwidth: "25 Hz", damping: 0.8}\n  stroke:'), ('controller:\n', 'controller:\n'
                                 '  valve_step: {k4: "80 1/s", w4: 0.6, k5: "150 1/s"}\n')),
    # the same press with a first-order valve, spool measured
    "theorem_eps_measured": (ROOT / "bench" / "models" / "theorem_eps.yaml", ('  stroke:', '  valve: {order: 1, '
                             'bandwidth: "25 Hz"}\n  stroke:'), ('controller:\n', 'controller:\n'
                             '  valve_step: {k4: "80 1/s", w4: 0.6, spool: measured}\n')),
}


def model_text(case: str) -> str:
    path, *edits = CASES[case]
    text = path.read_text(encoding="utf-8")
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


@pytest.fixture(scope="module", params=sorted(CASES))
def built(request, tmp_path_factory):
    text = model_text(request.param)
    folder = tmp_path_factory.mktemp(request.param)
    (folder / "model.yaml").write_text(text, encoding="utf-8")
    spec = parse_model(text, "model.yaml")
    model = spec_as_dict(folder / "model.yaml")
    v, valve = spec.controller.valve_step, spec.plant.valve
    model["controller"]["valve_step"] = {"k4": v.k4, "w4": v.w4, "spool": v.spool,
                                         "k5": getattr(v, "k5", None), "w5": getattr(v, "w5", None)}
    model["plant"]["valve"] = {"order": valve.order, "bandwidth": valve.bandwidth, "zeta": valve.damping}
    path = build(spec, folder / "out").path
    return model, v.spool, {b: arcgen.load(path, backend=b) for b in ("python", "c")}


def second_order(model: dict) -> bool:
    return model["plant"]["valve"]["order"] == 2


def points(model: dict, spool: str, base: list, seed: int) -> list[dict]:
    """The paper's points with a fourth reference derivative (and a fifth with a second-order
    valve) and the spool (±xv_max and beyond; with a second-order valve also its rate, ±2·ωv·xv_max
    and beyond)."""
    rng = np.random.default_rng(seed)
    xv_max = model["controller"]["xv_max"]
    rate_max = 2.0 * 2.0 * math.pi * model["plant"]["valve"]["bandwidth"] * xv_max
    out = []
    for ref, y, theta in base:
        spool_value = float(rng.uniform(-1.2, 1.2) * xv_max)
        extra = [float(rng.uniform(-300.0, 300.0))]
        state = [spool_value]
        if second_order(model):
            extra.append(float(rng.uniform(-3000.0, 3000.0)))
            state.append(float(rng.uniform(-1.2, 1.2) * rate_max))
        arrays = {"ref": [*ref, *extra], "theta_hat": list(theta)}
        if spool == "measured":
            arrays["y"] = [*y, spool_value]
        else:
            arrays["y"], arrays["xv_hat"] = list(y), state
        out.append(arrays)
    return out


def expected(model: dict, arrays: dict) -> dict:
    xv_hat = arrays.get("xv_hat")
    if xv_hat is not None:
        xv_hat = list(xv_hat) if second_order(model) else xv_hat[0]
    return reference_valve_step(model, arrays["ref"], arrays["y"], arrays["theta_hat"], xv_hat)


def differences(result, want: dict, row: int | None) -> list[str]:
    def get(name: str):
        value = np.asarray(getattr(result, name), dtype=float)
        return value if row is None else value[row]

    bad = []
    pairs = [(n, float(get(n)), float(want[n])) for n in (VALUES if want["z5"] is None else VALUES_ORDER2)]
    pairs += [(f"theta_next[{i}]", float(g), float(w)) for i, (g, w) in
              enumerate(zip(np.ravel(get("theta_next")), want["theta_next"]))]
    if want["xv_hat_next"] is not None:
        hat = want["xv_hat_next"] if isinstance(want["xv_hat_next"], list) else [want["xv_hat_next"]]
        got_hat = np.ravel(get("xv_hat_next"))
        if got_hat.size != len(hat):
            bad.append(f"xv_hat_next has {got_hat.size} entries, not {len(hat)}")
        pairs += [(f"xv_hat_next[{i}]", float(g), float(w)) for i, (g, w) in enumerate(zip(got_hat, hat))]
    for name, got, ref in pairs:
        if not (got == ref or abs(got - ref) <= RTOL * max(1.0, abs(ref))):
            bad.append(f"{name} {got!r} vs {ref!r}")
    status = int(np.asarray(result.status).ravel()[0] if row is None else np.asarray(result.status)[row])
    if status != want["status"]:
        bad.append(f"status {status} vs {want['status']}")
    return bad


def compare(built, base: list, seed: int) -> None:
    model, spool, steps = built
    cases = points(model, spool, base, seed)
    wants = [expected(model, a) for a in cases]
    failures = []
    for name, step in steps.items():
        for a, want in zip(cases, wants):
            bad = differences(step.step(**a), want, None)
            if bad:
                failures.append(f"{name}: {a}: " + "; ".join(bad))
        batch = step.step_batch(**{k: np.array([a[k] for a in cases]) for k in cases[0]})
        for i, (a, want) in enumerate(zip(cases, wants)):
            bad = differences(batch, want, i)
            if bad:
                failures.append(f"{name} batch: {a}: " + "; ".join(bad))
    assert not failures, f"{len(failures)} mismatches, e.g.\n" + "\n".join(failures[:5])


def test_generated_valve_step_matches_the_hand_reference_on_random_points(built) -> None:
    compare(built, random_points(built[0], N_POINTS, seed=11), seed=12)


def test_generated_valve_step_matches_the_hand_reference_off_the_nominal_range(built) -> None:
    compare(built, edge_points(built[0]), seed=13)


def test_a_nonfinite_input_gives_the_fallback_with_the_spool_following_the_zero_sent(built) -> None:
    """A non-finite spool (or another input): xv = 0, θ̂ pinned, the spool estimate pinned then moved
    over one sample toward the 0 sent; row by row and in a batch, each backend as the reference."""
    model, spool, steps = built
    base = random_points(model, 3, seed=14)
    cases = []
    for k, arrays in enumerate(points(model, spool, base, seed=15)):
        if spool == "measured":
            arrays["y"][4] = math.nan
        elif k % 2:
            arrays["xv_hat"] = [math.inf, *arrays["xv_hat"][1:]]
        else:  # a finite estimate outside its bounds, another input not finite
            arrays["xv_hat"] = [3.0 * model["controller"]["xv_max"], *arrays["xv_hat"][1:]]
            arrays["ref"][0] = math.nan
        cases.append(arrays)
    wants = [expected(model, a) for a in cases]
    for step in steps.values():
        batch = step.step_batch(**{k: np.array([a[k] for a in cases]) for k in cases[0]})
        for i, (arrays, want) in enumerate(zip(cases, wants)):
            result = step.step(**arrays)
            assert not differences(result, want, None)
            assert not differences(batch, want, i)
            assert result.xv == 0.0 and want["status"] & 1
