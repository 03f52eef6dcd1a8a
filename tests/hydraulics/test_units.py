"""Units in model files: a number is SI, a string is a quantity converted to SI; the same model spelt
in SI numbers and in other units gives the same build."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from reference.arc_reference import INCH, PSI, paper_model
from support import CONFIGS, random_points, to_yaml

import arcgen
from arcgen.hydraulics.pipeline import MANIFEST, build, generate
from arcgen.codegen.ir import expr_to_tree
from arcgen.hydraulics.model import ValveSpec, ModelError, ModelSpec, load_model, parse_model
from arcgen.hydraulics.units import UnitError, to_si

ROOT = Path(__file__).resolve().parents[2]
SPEC_RTOL = 1e-15
STEP_RTOL = 1e-12
SPELLED_CONFIGS = ("theorem_model", "friction_leak_model")  # every controller option / every plant term


# --- to_si ------------------------------------------------------------------------------------


@pytest.mark.parametrize(("text", "kind", "si"), [
    ("3.1416 in^2", "area", 3.1416 * INCH**2),
    ("1000 psi", "pressure", 1000 * PSI),
    ("1 ms", "time", 1e-3),
    ("85.88 mV", "voltage", 0.08588),
    ("0.1820 in^3/(s*V*psi^0.5)", "flow_gain", 0.1820 * INCH**3 / math.sqrt(PSI)),
    ("30.48 in^3", "volume", 30.48 * INCH**3),
    ("2200 kg", "mass", 2200.0),
    ("4850.169768067307 lb", "mass", 2200.0),
    ("-200 mm", "length", -0.2),
    ("1.5 N*s/mm", "damping", 1500.0),
    ("0.4 kN", "force", 400.0),
    ("0.006 L/(min*bar)", "leakage", 1e-12),
    ("19 1/s", "rate", 19.0),
    ("19/s", "rate", 19.0),
    ("1140 1/min", "rate", 19.0),
    ("19 Hz", "rate", 19.0),
    ("10 mm/s", "velocity", 0.01),
    ("300 mm/s^2", "acceleration", 0.3),
    ("5 m s^-2", "acceleration", 5.0),
    ("2 %", "number", 0.02),
    ("0.5", "number", 0.5),
])
def test_a_quantity_string_is_converted_to_si(text: str, kind: str, si: float) -> None:
    assert to_si(text, kind) == pytest.approx(si, rel=SPEC_RTOL, abs=0.0)


@pytest.mark.parametrize("value", [0, 3, -2.5, 1e-300, 6894757.293168361])
def test_a_plain_number_is_taken_as_si_unchanged(value: float) -> None:
    result = to_si(value, "pressure")
    assert type(result) is float and result == value


@pytest.mark.parametrize(("text", "kind"), [
    ("3.1416 in", "area"), ("30 in^2", "volume"), ("1000 N", "pressure"), ("2200 N", "mass"),
    ("0.2 m/s", "length"), ("1 s", "rate"), ("19 m/s", "rate"), ("1 m", "time"), ("85 mA", "voltage"),
    ("0.18 in^3/s", "flow_gain"), ("0.18 in^3/(s*V)", "flow_gain"), ("1e-12 m^3/s", "leakage"),
    ("10 mm/s^2", "velocity"), ("10 mm/s", "acceleration"), ("1500 N*s", "damping"), ("400 kg", "force"),
    ("2 m", "number"), ("2200", "mass"), ("20 degC", "number"),
])
def test_a_quantity_of_the_wrong_dimension_is_rejected(text: str, kind: str) -> None:
    with pytest.raises(UnitError) as info:
        to_si(text, kind)
    assert repr(text) in str(info.value)


@pytest.mark.parametrize("text", [
    "__import__('os').system('touch PWNED')", "2**3 kg", "9**9**9 kg", "1 kg**9**9**9", "1 kg + 1 lb",
    "[2200][0] kg", "2200 if True else 0", "(lambda: 2200)() kg", "kg", "", "2200 kg kg^(", "1e400 kg", "nan kg",
    "1" + "0" * 400 + " kg",
])
def test_text_that_is_not_a_number_and_a_unit_is_rejected(text: str) -> None:
    with pytest.raises(UnitError):
        to_si(text, "mass")


@pytest.mark.parametrize("value", [True, None, [1.0], {"value": 1.0}, 10**400, float("nan"), float("-inf")])
def test_a_value_that_is_neither_a_finite_number_nor_a_string_is_rejected(value: object) -> None:
    with pytest.raises(UnitError):
        to_si(value, "mass")


def test_a_plain_number_in_exponent_form_is_a_number_and_a_quoted_one_a_quantity() -> None:
    text = to_yaml(CONFIGS["friction_leak_model"](), units=False)
    spec = parse_model(re.sub(r"Ctm: .*", "Ctm: 2e-12", text), "model.yaml")  # YAML 1.1 alone reads a string
    assert spec.plant.Ctm == 2e-12
    with pytest.raises(ModelError, match=r"model\.yaml:\d+: plant\.Ctm: '2e-12' has dimension"):
        parse_model(re.sub(r"Ctm: .*", "Ctm: '2e-12'", text), "model.yaml")


def test_the_example_model_in_the_papers_units_is_the_papers_model_in_si() -> None:
    spec = load_model(ROOT / "examples" / "swing_arm.yaml")
    paper = paper_model()
    for section in ("plant", "scaling"):
        for key, value in paper[section].items():
            got = getattr(getattr(spec, section), key)
            assert np.allclose(got, value, rtol=SPEC_RTOL, atol=0.0), (section, key, got, value)
    for key in ("Ts", "kp", "k2", "k3", "w2", "w3", "v_c", "dp_min", "xv_max"):
        assert getattr(spec.controller, key) == pytest.approx(paper["controller"][key], rel=SPEC_RTOL, abs=0.0)


# --- one model, two spellings -----------------------------------------------------------------


def flat(value: Any, path: str = "") -> dict[str, Any]:
    """Every leaf of a (nested) spec by its path: spec.plant.A1, ...controller.theta[2].min."""
    if dataclasses.is_dataclass(value):
        value = dataclasses.asdict(value)
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in flat(item, f"{path}.{key}").items()}
    if isinstance(value, (list, tuple)):
        return {k: v for i, item in enumerate(value) for k, v in flat(item, f"{path}[{i}]").items()}
    return {path: value}


def spec_differences(a: ModelSpec, b: ModelSpec, rtol: float) -> list[str]:
    fa, fb = flat(a), flat(b)
    assert fa.keys() == fb.keys()
    bad = []
    for key, x in fa.items():
        y = fb[key]
        if isinstance(x, float) and isinstance(y, float):
            if not abs(x - y) <= rtol * max(abs(x), abs(y)):
                bad.append(f"{key}: {x!r} != {y!r}")
        elif x != y or type(x) is not type(y):
            bad.append(f"{key}: {x!r} != {y!r}")
    return bad


def masked_tree(tree: Any) -> Any:
    """An expression tree with its float constants blanked out: the structure only."""
    if isinstance(tree, list):
        if tree and tree[0] == "float":
            return ["float"]
        return [masked_tree(t) for t in tree]
    return tree


NUMBER = re.compile(r"(?<![\w.])(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")


def masked_text(text: str) -> str:
    return NUMBER.sub("#", text)


@dataclasses.dataclass(frozen=True)
class Spelling:
    spec: ModelSpec
    files: dict[str, bytes]
    ir: Any
    build_dir: Path


@pytest.fixture(scope="module")
def spellings(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, bool], Spelling]:
    """Each config of SPELLED_CONFIGS as a model file in SI numbers (False) and in other units
    (True), both named model.yaml, generated and built."""
    out = {}
    for name in SPELLED_CONFIGS:
        for units in (False, True):
            spec = parse_model(to_yaml(CONFIGS[name](), units=units), "model.yaml")
            ir, files, _ = generate(spec)
            path = build(spec, tmp_path_factory.mktemp(f"{name}-{units}")).path
            out[name, units] = Spelling(spec, files, ir, path)
    return out


@pytest.mark.parametrize("name", CONFIGS)
def test_si_and_other_units_parse_to_the_same_model_spec(name: str) -> None:
    model = CONFIGS[name]()
    si = parse_model(to_yaml(model, units=False), "model.yaml")
    other = parse_model(to_yaml(model, units=True), "model.yaml")
    assert "in^2" in to_yaml(model, units=True)
    assert spec_differences(si, other, SPEC_RTOL) == []
    assert si.plant.A1 == model["plant"]["A1"] and si.theta0 == tuple(
        model["controller"]["theta"][f"theta{i}"]["init"] for i in range(1, 7))


@pytest.mark.parametrize("name", SPELLED_CONFIGS)
def test_si_and_other_units_generate_files_of_the_same_structure(
        spellings: dict[tuple[str, bool], Spelling], name: str) -> None:
    si, other = spellings[name, False], spellings[name, True]
    assert (si.ir.ops_before_cse, si.ir.ops_after_cse) == (other.ir.ops_before_cse, other.ir.ops_after_cse)
    assert [n for n, _ in si.ir.assignments] == [n for n, _ in other.ir.assignments]
    for (_, a), (_, b) in zip(si.ir.assignments, other.ir.assignments):
        assert masked_tree(expr_to_tree(a)) == masked_tree(expr_to_tree(b))
    assert [masked_tree(expr_to_tree(o.expr)) for o in si.ir.outputs] == \
        [masked_tree(expr_to_tree(o.expr)) for o in other.ir.outputs]
    assert si.files.keys() == other.files.keys()
    for file in si.files:
        if file == MANIFEST:
            a, b = json.loads(si.files[file]), json.loads(other.files[file])
            for data in (a, b):
                data.pop("files"), data.pop("ir_sha256")
            assert masked_text(json.dumps(a, sort_keys=True)) == masked_text(json.dumps(b, sort_keys=True))
        else:
            assert masked_text(si.files[file].decode()) == masked_text(other.files[file].decode()), file


@pytest.mark.parametrize("backend", ["python", "c"])
@pytest.mark.parametrize("name", SPELLED_CONFIGS)
def test_si_and_other_units_give_step_functions_that_agree_to_1e_12(
        spellings: dict[tuple[str, bool], Spelling], name: str, backend: str,
        tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ARCGEN_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "units-cache"))
    points = random_points(CONFIGS[name](), 300, seed=7)
    ref, y, theta = (np.array([p[i] for p in points], dtype=float) for i in range(3))
    a = arcgen.load(spellings[name, False].build_dir, backend=backend).step_batch(ref, y, theta)
    b = arcgen.load(spellings[name, True].build_dir, backend=backend).step_batch(ref, y, theta)
    np.testing.assert_array_equal(a.status, b.status)
    for field, x, z in zip(a._fields, a, b):
        x, z = np.asarray(x, dtype=float), np.asarray(z, dtype=float)
        assert np.all(np.isfinite(x)), field
        assert np.all(np.abs(x - z) <= STEP_RTOL * np.maximum(np.abs(x), np.abs(z))), field


EXACT_VALUES = {  # unit spelling -> its SI value, which the conversion gives exactly
    "plant": {"A1": ("20 cm^2", 0.002), "A2": ("1250 mm^2", 0.00125), "Vh1": ("250000 mm^3", 0.00025),
              "Vh2": ("400000 mm^3", 0.0004), "kq1": ("20 mm^3/(s*V*Pa^0.5)", 2e-08),
              "kq2": ("19 mm^3/(s*V*Pa^0.5)", 1.9e-08), "beta_e": ("1.2 GPa", 1.2e9), "Ps": ("210 bar", 2.1e7),
              "Pr": ("3 bar", 3e5), "m": ("150 kg", 150.0), "b": ("0.8 kN*s/m", 800.0), "Fc": ("120 N", 120.0),
              "Ctm": ("1e-13 m^3/(s*Pa)", 1e-13), "Cem1": ("0 L/(min*bar)", 0.0),
              "Cem2": ("5e-14 m^3/(s*Pa)", 5e-14)},
    "scaling": {"Sc3": ("100 bar", 1e7), "Sc4": ("100 mV", 0.1)},
    "controller": {"Ts": ("0.5 ms", 0.0005), "kp": ("30 Hz", 30.0), "k2": ("25 1/s", 25.0), "k3": ("40/s", 40.0),
                   "delta_d": ("300 mm/s^2", 0.3), "v_c": ("20 mm/s", 0.02), "dp_min": ("2 bar", 2e5),
                   "xv_max": ("8000 mV", 8.0)},
}
EXACT_THETA = {  # unit, its size in SI, SI bounds
    "theta1": ("m/s^2", 1.0, 60.0, 200.0), "theta2": ("cm/s^2", 0.01, -50.0, 50.0),
    "theta3": ("1/ms", 1000.0, 0.5, 4.0), "theta4": ("1/s", 1.0, 0.0, 2.0), "theta5": ("1/s", 1.0, 0.0, 2.0),
    "theta6": ("1/s", 1.0, 0.0, 2.0),
}


def exact_model_text(units: bool) -> str:
    lines = ["name: exact_units"]
    for section, values in EXACT_VALUES.items():
        lines.append(f"{section}:")
        for key, (spelt, si) in values.items():
            lines.append(f"  {key}: {spelt!r}" if units else f"  {key}: {si!r}")
        if section == "plant":
            lines.append("  stroke: ['-100 mm', '250 mm']" if units else "  stroke: [-0.1, 0.25]")
        if section == "controller":
            lines += ["  w2: 1", "  w3: 2", "  gain_form: theorem", "  eps2: 4", "  eps3: 1.0e+5",
                      "  c_theta3: [1, 2, 0.5, 1, 1, 1]", "  theta:"]
            for key, (unit, size, lo, hi) in EXACT_THETA.items():
                bounds = f"min: '{lo / size!r} {unit}', max: '{hi / size!r} {unit}'" if units else \
                    f"min: {lo!r}, max: {hi!r}"
                lines.append(f"    {key}: {{{bounds}, gamma: 0.1}}")
    return "\n".join(lines) + "\n"


def test_where_the_conversion_is_exact_both_spellings_build_identical_bytes(tmp_path: Path) -> None:
    texts = {units: exact_model_text(units) for units in (False, True)}
    specs = {units: parse_model(text, "model.yaml") for units, text in texts.items()}
    assert "'20 cm^2'" in texts[True] and "0.002" in texts[False]
    assert specs[False] == specs[True]
    dirs = {units: build(specs[units], tmp_path / str(units)).path for units in texts}
    files = {units: {p.name: p.read_bytes() for p in sorted(d.iterdir())} for units, d in dirs.items()}
    assert len(files[False]) >= 5
    assert files[False] == files[True]


# --- plant.valve_bandwidth --------------------------------------------------------------------


@pytest.mark.parametrize(("text", "hz"), [
    ("10 Hz", 10.0), ("0.25 kHz", 250.0), ("10 1/s", 10.0), ("600 rpm", 10.0), ("10 cycle/s", 10.0),
    (f"{20 * math.pi!r} rad/s", 10.0),
])
def test_a_frequency_is_in_hz_and_an_angular_frequency_is_divided_by_two_pi(text: str, hz: float) -> None:
    assert to_si(text, "frequency") == pytest.approx(hz, rel=SPEC_RTOL, abs=0.0)


def test_the_valve_bandwidth_is_optional_and_read_as_a_positive_frequency() -> None:
    text = to_yaml(CONFIGS["paper_model"](), units=True)
    assert parse_model(text, "model.yaml").plant.valve_bandwidth is None
    with_bandwidth = text.replace("\nplant:\n", "\nplant:\n  valve_bandwidth: '40 Hz'\n", 1)
    assert parse_model(with_bandwidth, "model.yaml").plant.valve_bandwidth == 40.0
    for bad, says in (("'-5 Hz'", "positive"), ("'5 m'", "dimension"), ("0", "positive")):
        with pytest.raises(ModelError, match=rf"model\.yaml:\d+: plant\.valve_bandwidth: .*{says}"):
            parse_model(text.replace("\nplant:\n", f"\nplant:\n  valve_bandwidth: {bad}\n", 1), "model.yaml")


def test_plant_valve_gives_the_order_bandwidth_and_damping_and_valve_bandwidth_is_order_one() -> None:
    text = to_yaml(CONFIGS["paper_model"](), units=True)
    first = parse_model(text.replace("\nplant:\n", "\nplant:\n  valve_bandwidth: '40 Hz'\n", 1), "model.yaml")
    assert first.plant.valve == ValveSpec(1, 40.0)
    second = parse_model(text.replace("\nplant:\n", "\nplant:\n  valve: {order: 2, bandwidth: '0.1 kHz', "
                                                   "damping: 0.7}\n", 1), "model.yaml")
    assert second.plant.valve == ValveSpec(2, 100.0, 0.7) and second.plant.valve_bandwidth == 100.0


# The paper's flow gains as a datasheet gives them (README's worked example): Q_N = kq·u_N·√(Δp_N/2).
PAPER_KQ1 = 0.1820 * 0.0254**3 / 6894.757293168361**0.5
PAPER_KQ2 = 0.1886 * 0.0254**3 / 6894.757293168361**0.5


def test_rated_flow_at_a_rated_drop_across_the_valve_gives_kq_per_land() -> None:
    """40.3 l/min at 70 bar (35 bar per land) and 10 V, flow ratio 1.0363: the paper's kq1, kq2 within 0.1 %;
    and the formula exactly, in other units (gal/min, psi, mV)."""
    text = to_yaml(CONFIGS["paper_model"](), units=True)
    lines = [x for x in text.splitlines() if not x.strip().startswith(("kq1:", "kq2:"))]
    rated = "\n".join(lines).replace("\nplant:\n", "\nplant:\n  rated_flow: '40.3 l/min'\n  rated_drop: '70 bar'\n"
                                      "  rated_signal: '10 V'\n  flow_ratio: 1.0363\n", 1)
    plant = parse_model(rated, "model.yaml").plant
    assert plant.kq1 == pytest.approx(PAPER_KQ1, rel=1e-3) and plant.kq2 == pytest.approx(PAPER_KQ2, rel=1e-3)
    other = rated.replace("'40.3 l/min'", "'10 gallon/minute'").replace("'70 bar'", "'1000 psi'").replace(
        "'10 V'", "'7500 mV'").replace("  flow_ratio: 1.0363\n", "")
    plant = parse_model(other, "model.yaml").plant
    expected = 10 * 3.785411784e-3 / 60 / (7.5 * (1000 * 6894.757293168361 / 2) ** 0.5)
    assert plant.kq1 == pytest.approx(expected, rel=1e-12) and plant.kq2 == plant.kq1


# --- bounded work on any text -----------------------------------------------------------------


def test_a_long_quantity_is_refused_before_any_pattern_or_pint_reads_it(monkeypatch: pytest.MonkeyPatch) -> None:
    import arcgen.hydraulics.units as units

    class Untouchable:
        def fullmatch(self, text: str) -> None:
            raise AssertionError("the quantity pattern ran on a long text")

    monkeypatch.setattr(units, "QUANTITY_PATTERN", Untouchable())
    monkeypatch.setattr(units, "_registry", lambda: pytest.fail("pint read a long text"))
    with pytest.raises(UnitError) as info:
        to_si("1" * 32000 + "!", "mass")
    message = str(info.value)
    assert "longer than 100 characters" in message and "…" in message and len(message) < 150


@pytest.mark.parametrize("text", ["\u0662\u0662\u0660\u0660 kg", "2_200 kg", "\uff12\uff12\uff10\uff10 kg",
                                  "2200 k\u0662g"])
def test_a_quantity_takes_ascii_digits_only(text: str) -> None:
    with pytest.raises(UnitError, match="cannot read"):
        to_si(text, "mass")


@pytest.mark.parametrize("name", ["total", "stroke_rig", "arm2", "swing_arm", "a" * 48, "exp_rig", "mathx"])
def test_ordinary_names_are_accepted(name: str) -> None:
    text = to_yaml(CONFIGS["paper_model"](), units=False)
    spec = parse_model(re.sub(r"(?m)^name: .*$", f"name: {name}", text), "model.yaml")
    assert spec.name == name
