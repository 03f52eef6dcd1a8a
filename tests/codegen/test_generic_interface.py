"""The runtime and every backend are generic over the step's interface: a law with a new diagnostic
output, a new input (a fifth reference entry and a new input array) or a second state builds and
loads unchanged, through `arcgen.load` for Python and C (double and float) and through the FMU
backend (FMI 2 and 3), and the backends agree on it.

Each variant is the swing arm's ARC description with one change made here, as a new law would make
it (the valve step of docs/valve_step.md adds exactly these: `ddddx1d`, `xv_meas`, the state
`xv_hat` with `xv_hat_next`, the diagnostics `z4`, `xv_d`). The new values are checked against
their definitions, the ARC's own outputs against the unchanged build, Python against C to 1e-12
(double) and float against double to the float build's tolerance.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import arcgen
from arcgen.hydraulics.pipeline import build
from arcgen.codegen.ir import DIAGNOSTIC, NEXT_STATE, Fallback, InputArray, OutputSpec, State, StepDescription
from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.arc import arc_law

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
BASE = ROOT / "generated" / "swing_arm"
XV_MAX = 10.0
TAU_V = 0.01  # [s] the valve's time constant in the state variant's filter
RTOL = 1e-12
ARC_FIELDS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")

real = {"real": True}
DDDDX1D, XV_MEAS, XV_HAT, XV_HAT_C = sp.symbols("ddddx1d xv_meas xv_hat xv_hat_c", **real)


def _arc(spec) -> tuple[StepDescription, dict[str, sp.Expr]]:
    law = arc_law(spec)
    return law.step, law.outputs


def _insert(step: StepDescription, outputs: list[OutputSpec]) -> tuple[OutputSpec, ...]:
    """The step's outputs with new diagnostics after its own and new next states after its own."""
    values = [o for o in step.outputs if o.role != NEXT_STATE] + [o for o in outputs if o.role == DIAGNOSTIC]
    nexts = [o for o in step.outputs if o.role == NEXT_STATE] + [o for o in outputs if o.role == NEXT_STATE]
    return (*values, *nexts)


def _fallback(outputs: tuple[OutputSpec, ...]) -> Fallback:
    return Fallback(tuple((o.name, 0.0) for o in outputs if o.role != NEXT_STATE))


def with_diagnostic(spec) -> StepDescription:
    """One more diagnostic: z4 = e1 - z2 (any function of the law's quantities)."""
    step, out = _arc(spec)
    outputs = _insert(step, [OutputSpec("z4", out["e1"] - out["z2"], "1", "a new diagnostic, e1 - z2", DIAGNOSTIC)])
    return dataclasses.replace(step, outputs=outputs, fallback=_fallback(outputs))


def with_input(spec) -> StepDescription:
    """A fifth reference entry ddddx1d and a new input array meas = (xv_meas,), both read by new
    diagnostics: xv_d = xv_meas - xv and snap = ddddx1d * Ts."""
    step, out = _arc(spec)
    ref, y, theta = step.inputs
    ref = InputArray("ref", (*ref.symbols, DDDDX1D), (*ref.units, "m/s^4"), ref.doc + " and its fourth")
    meas = InputArray("meas", (XV_MEAS,), ("V",), "measured spool position")
    outputs = _insert(step, [
        OutputSpec("xv_d", XV_MEAS - out["xv"], "V", "measured spool minus the command", DIAGNOSTIC),
        OutputSpec("snap", DDDDX1D * spec.controller.Ts, "m/s^3", "the fourth derivative times Ts", DIAGNOSTIC)])
    return dataclasses.replace(step, inputs=(ref, y, meas, theta), outputs=outputs, fallback=_fallback(outputs))


def with_state(spec) -> StepDescription:
    """A second state xv_hat (one entry, bounds +-xv_max, init 0): the spool after a first-order valve,
    xv_hat_next = xs + (xv - xs)*(1 - exp(-Ts/tau)) with xs = clamp(xv_hat); diagnostic z4 = xs - xv."""
    step, out = _arc(spec)
    a = 1.0 - math.exp(-spec.controller.Ts / TAU_V)
    xs = XV_HAT_C
    state = State("xv_hat", ("xv_hat",), (0.0,), (-XV_MAX,), (XV_MAX,), ("xv_hat_next",))
    outputs = _insert(step, [
        OutputSpec("z4", xs - out["xv"], "V", "the spool estimate minus the command", DIAGNOSTIC),
        OutputSpec("xv_hat_next", xs + (out["xv"] - xs) * a, "V", "spool estimate for the next sample", NEXT_STATE)])
    guard = (XV_HAT_C, sp.Min(sp.Max(XV_HAT, -XV_MAX), XV_MAX))
    return dataclasses.replace(
        step, inputs=(*step.inputs, InputArray("xv_hat", (XV_HAT,), ("V",), "spool estimate for this sample")),
        state=None, states=(*step.states, state), definitions=(guard, *step.definitions),
        finite_when_inputs_are=step.finite_when_inputs_are | {XV_HAT_C}, outputs=outputs,
        fallback=_fallback(outputs))


VARIANTS = {"diagnostic": with_diagnostic, "input": with_input, "state": with_state}


@pytest.fixture(scope="module")
def spec():
    return load_model(MODEL)


@pytest.fixture(scope="module")
def builds(spec, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    """(variant, precision) -> build folder."""
    return {(name, precision): build(spec, tmp_path_factory.mktemp(f"{name}-{precision}"), precision=precision,
                                     law=law).path
            for name, law in VARIANTS.items() for precision in ("double", "float")}


def points(step: arcgen.StepFunction, n: int, seed: int = 3) -> dict[str, np.ndarray]:
    """n rows of every input array: the ARC's around the swing arm's operating range, new entries random."""
    rng = np.random.default_rng(seed)
    rows = {
        "ref": np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-2, 2, n),
                                rng.uniform(-20, 20, n)]),
        "y": np.column_stack([rng.uniform(-0.15, 0.15, n), rng.uniform(-0.2, 0.2, n), rng.uniform(1e6, 6e6, n),
                              rng.uniform(1e6, 6e6, n)]),
        "theta_hat": np.tile(step.theta0, (n, 1)) * rng.uniform(0.9, 1.1, (n, 6)),
    }
    if step.sizes["ref"] == 5:
        rows["ref"] = np.column_stack([rows["ref"], rng.uniform(-200, 200, n)])
    extra = {g: rng.uniform(-XV_MAX, XV_MAX, (n, step.sizes[g])) for g in step.input_names if g not in rows}
    return {g: {**rows, **extra}[g] for g in step.input_names}


def close(a, b, rtol: float = RTOL, atol: float = 1e-12) -> bool:
    return bool(np.all(np.abs(np.asarray(a, float) - np.asarray(b, float))
                       <= rtol * np.maximum(np.abs(a), np.abs(b)) + atol))


@pytest.mark.parametrize("name", VARIANTS)
def test_the_variant_loads_with_its_interface_from_the_ir(builds, name: str) -> None:
    for backend in ("python", "c"):
        step = arcgen.load(builds[name, "double"], backend=backend)
        expected = {"diagnostic": ("ref", "y", "theta_hat"), "input": ("ref", "y", "meas", "theta_hat"),
                    "state": ("ref", "y", "theta_hat", "xv_hat")}[name]
        assert step.input_names == expected
        fields = {"diagnostic": (*ARC_FIELDS, "z4", "theta_next", "status"),
                  "input": (*ARC_FIELDS, "xv_d", "snap", "theta_next", "status"),
                  "state": (*ARC_FIELDS, "z4", "theta_next", "xv_next", "status")}[name]
        assert step.result_fields == fields
        assert step.sizes["ref"] == (5 if name == "input" else 4)
        assert [s.name for s in step.states] == (["theta_hat", "xv_hat"] if name == "state" else ["theta_hat"])


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", VARIANTS)
def test_python_and_c_agree_on_the_variant_row_by_row_and_in_batches(builds, name: str, precision: str) -> None:
    steps = {b: arcgen.load(builds[name, precision], backend=b) for b in ("python", "c")}
    rows = points(steps["python"], 300)
    batches = {b: s.step_batch(**rows) for b, s in steps.items()}
    rtol, atol = (RTOL, 1e-12) if precision == "double" else (2e-3, 1e-4)
    for field in steps["python"].result_fields:
        a, b = getattr(batches["python"], field), getattr(batches["c"], field)
        if field == "status":
            assert np.mean(a == b) > (0.999 if precision == "double" else 0.98), field
        else:
            assert close(a, b, rtol, atol * max(1.0, float(np.max(np.abs(a))))), field
    for i in (0, 1, 7):
        arrays = [rows[g][i] for g in steps["c"].input_names]
        scalar = {b: s.step(*arrays) for b, s in steps.items()}
        for b in steps:
            row = scalar[b]
            assert row.status == batches[b].status[i]
            for field in row._fields[:-1]:
                assert close(getattr(row, field), getattr(batches[b], field)[i], rtol, atol * 10), (b, field)


@pytest.mark.parametrize("name", VARIANTS)
def test_the_arc_outputs_of_the_variant_are_the_unchanged_builds(builds, name: str) -> None:
    base = arcgen.load(BASE, backend="c")
    for backend in ("python", "c"):
        step = arcgen.load(builds[name, "double"], backend=backend)
        rows = points(step, 200)
        got = step.step_batch(**rows)
        ref = rows["ref"][:, :4]
        expected = base.step_batch(ref, rows["y"], rows["theta_hat"])
        for field in (*ARC_FIELDS, "theta_next", "status"):
            assert close(getattr(got, field), getattr(expected, field)), (backend, field)


def test_the_new_values_are_what_the_law_defines(builds, spec) -> None:
    a = 1.0 - math.exp(-spec.controller.Ts / TAU_V)
    for backend in ("python", "c"):
        diagnostic = arcgen.load(builds["diagnostic", "double"], backend=backend)
        r = diagnostic.step_batch(**points(diagnostic, 50))
        assert close(r.z4, r.e1 - r.z2)
        inputs = arcgen.load(builds["input", "double"], backend=backend)
        rows = points(inputs, 50)
        r = inputs.step_batch(**rows)
        assert close(r.xv_d, rows["meas"][:, 0] - r.xv) and close(r.snap, rows["ref"][:, 4] * spec.controller.Ts)
        state = arcgen.load(builds["state", "double"], backend=backend)
        rows = points(state, 50)
        r = state.step_batch(**rows)
        xs = np.clip(rows["xv_hat"][:, 0], -XV_MAX, XV_MAX)
        assert close(r.z4, xs - r.xv) and close(r.xv_next[:, 0], xs + (r.xv - xs) * a)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_both_states_are_carried_and_kept_after_a_fault(builds, backend: str) -> None:
    step = arcgen.load(builds["state", "double"], backend=backend)
    ref, y = (0.02, 0.0, 0.0, 0.0), (0.0, 0.0, 3.0e6, 3.0e6)
    theta, xv_hat = step.theta0, (0.0,)
    for _ in range(5):
        r = step.step(ref, y, theta, xv_hat)
        theta, xv_hat = r.theta_next, r.xv_next
    assert 0.0 < xv_hat[0] <= r.xv  # the spool follows the command from 0
    assert r.xv_hat_next is r.xv_next and r.theta_hat_next is r.theta_next  # by the state's own name too
    by_name, in_order = step.step(ref, y, theta_hat=theta, xv_hat=xv_hat), step.step(ref, y, theta, xv_hat)
    assert all(np.array_equal(a, b) for a, b in zip(by_name, in_order))
    fault = step.step(ref, (0.0, math.nan, 3.0e6, 3.0e6), theta, (12.0,))
    assert fault.status == step.status_bits["NONFINITE_INPUT"] and fault.xv == 0.0
    assert list(fault.xv_next) == [XV_MAX] and np.array_equal(fault.theta_next, np.clip(theta, step.theta_min,
                                                                                         step.theta_max))
    assert list(step.step(ref, (0.0, math.nan, 3e6, 3e6), theta, (math.nan,)).xv_next) == [0.0]
    rows = [(ref, (0.0, math.nan, 3e6, 3e6), theta, (v,)) for v in (12.0, math.nan, -3.0)]
    rows.append((ref, (0.0, 1e300, 3e6, 3e6), theta, (-12.0,)))  # a numeric fault, if not a clean step
    batch = step.step_batch(*(np.array([r[k] for r in rows]) for k in range(4)))
    for i, row in enumerate(rows):
        scalar = step.step(*row)
        assert batch.status[i] == scalar.status and list(batch.xv_next[i]) == list(scalar.xv_next), i
        assert list(batch.theta_next[i]) == list(scalar.theta_next), i


@pytest.mark.parametrize("name", VARIANTS)
def test_a_caller_that_carries_the_states_by_name_runs_every_variant(builds, name: str) -> None:
    """The loop a simulator runs, written once for any law: plain arrays in, every state carried."""
    for backend in ("python", "c"):
        step = arcgen.load(builds[name, "double"], backend=backend)
        rows = points(step, 4)
        plain = {g: rows[g] for g in step.input_names if step.interface.state_of(g) is None}
        states = step.initial_states(rows=4)
        scalar = step.initial_states()
        for _ in range(3):
            batch = step.step_batch(**plain, **states)
            one = step.step(**{g: v[0] for g, v in plain.items()}, **scalar)
            states, scalar = step.next_states(batch), step.next_states(one)
            assert all(close(states[s][0], scalar[s]) for s in states)
        assert set(states) == {s.name for s in step.states} and all(np.all(np.isfinite(v)) for v in states.values())


def test_a_call_without_the_new_array_names_it(builds) -> None:
    step = arcgen.load(builds["state", "double"], backend="c")
    with pytest.raises(TypeError, match="step\\(\\) missing the array xv_hat"):
        step.step((0.0,) * 4, (0.0, 0.0, 3e6, 3e6), step.theta0)
    with pytest.raises(ValueError, match="step: xv_hat must be 1 real numbers"):
        step.step((0.0,) * 4, (0.0, 0.0, 3e6, 3e6), step.theta0, (0.0, 0.0))


@pytest.mark.skipif(shutil.which("cppcheck") is None, reason="needs cppcheck: apt-get install -y cppcheck")
@pytest.mark.parametrize("name", VARIANTS)
def test_the_variants_c_has_only_the_recorded_misra_deviations(builds, name: str) -> None:
    from test_runtime_misra import check

    check(builds[name, "double"])


# -- the FMU backend -----------------------------------------------------------------------------

fmpy = pytest.importorskip("fmpy", reason="needs FMPy: pip install fmpy==0.3.32")
from fmpy.validation import validate_fmu  # noqa: E402
from fmu_slave import start_slave  # noqa: E402


def run_fmu(path: Path, rows: dict[str, np.ndarray], n: int, Ts: float) -> dict[str, list[float]]:
    """The FMU's real outputs after each of n doSteps of Ts on the rows' plain inputs."""
    fmu, description = start_slave(path, "generic")
    version = int(description.fmiVersion[0])
    variables = {v.name: v for v in description.modelVariables}
    get, put = (fmu.getReal, fmu.setReal) if version == 2 else (fmu.getFloat64, fmu.setFloat64)
    inputs = [v.name for v in description.modelVariables if v.causality == "input"]
    outputs = [v.name for v in description.modelVariables if v.causality == "output" and v.type != "Int32"
               and v.type != "Integer"]
    seen: dict[str, list[float]] = {o: [] for o in outputs}
    flat = np.column_stack([rows[g] for g in rows])
    for k in range(n):
        put([variables[i].valueReference for i in inputs], [float(v) for v in flat[k]])
        fmu.doStep(k * Ts, Ts)
        for o, value in zip(outputs, get([variables[o].valueReference for o in outputs])):
            seen[o].append(value)
    fmu.terminate()
    fmu.freeInstance()
    return seen


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")
@pytest.mark.parametrize(("name", "version", "precision"), [("diagnostic", 3, "double"), ("input", 3, "double"),
                                                            ("input", 2, "float"), ("state", 3, "float"),
                                                            ("state", 2, "double")])
def test_the_fmu_of_the_variant_validates_and_equals_the_c_step(spec, tmp_path: Path, name: str, version: int,
                                                                precision: str) -> None:
    folder = build(spec, tmp_path, precision, version, law=VARIANTS[name]).path
    path = folder / "swing_arm.fmu"
    assert validate_fmu(str(path)) == []
    step = arcgen.load(folder, backend="c")
    n = 20
    rows = points(step, n)
    plain = {g: rows[g] for g in step.input_names if step.interface.state_of(g) is None}
    seen = run_fmu(path, plain, n, step.Ts)
    state = {s.name: s.init.copy() for s in step.states}
    for k in range(n):
        r = step.step(**{g: rows[g][k] for g in plain}, **state)
        state = {s.name: getattr(r, s.field) for s in step.states}
        for field in step.outputs:
            assert seen[field][k] == getattr(r, field), (k, field)
        for s in step.states:
            assert [seen[e][k] for e in s.entries] == list(getattr(r, s.field)), (k, s.name)
