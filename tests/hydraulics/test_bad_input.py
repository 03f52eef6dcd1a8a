"""Malformed model files: one line naming the file, the line and the key; a non-zero exit; no
traceback; nothing written.

Each case is a small edit of a valid model file (support's theorem configuration, in units other than
SI). `arcgen build` runs against an output folder that already holds a good build, which must be left
byte for byte as it was. Most cases call `arcgen.cli.main` in-process; a representative set also runs
the real console script.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from support import CONFIGS, to_yaml

import arcgen
from arcgen.cli import main
from arcgen.hydraulics.model import parse_model

ARCGEN = shutil.which("arcgen", path=str(Path(sys.executable).parent)) or "arcgen"
MODEL_FILE = "model.yaml"


def base_text() -> str:
    """The valid model file every case edits: every key present, values with units."""
    return to_yaml(CONFIGS["theorem_model"](), units=True)


# --- editing a block-style model file by key path -----------------------------------------------


def _parts(path: str) -> list[str | int]:
    return [int(p[1:-1]) if p.startswith("[") else p for p in re.findall(r"[^.\[\]]+|\[\d+\]", path)]


def line_of(text: str, path: str) -> int:
    """1-based line of the key at `path` (`plant.stroke[0]` for a list item; "" for the document)."""
    node, line = yaml.compose(text), 1
    for part in _parts(path):
        if isinstance(part, int):
            node = node.value[part]
            line = node.start_mark.line + 1
            continue
        for key, value in node.value:
            if key.value == part:
                node, line = value, key.start_mark.line + 1
                break
        else:
            raise KeyError(path)
    return line


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def _block_end(lines: list[str], i: int) -> int:
    """Index after the key at line i and everything nested under it."""
    j = i + 1
    while j < len(lines) and (_indent(lines[j]) > _indent(lines[i]) or (
            _indent(lines[j]) == _indent(lines[i]) and lines[j].lstrip().startswith("- ")
            and not lines[i].lstrip().startswith("- "))):
        j += 1
    return j


Edit = Callable[[str], tuple[str | bytes, int | None]]  # -> (new file, the line arcgen must report)


def set_value(path: str, value: str, report: str | None = None) -> Edit:
    """Replace the value at `path` with the YAML text `value`; report at `report` (default: path)."""
    def edit(text: str) -> tuple[str, int]:
        lines = text.splitlines()
        i = line_of(text, path) - 1
        item = re.match(r"\s*- ", lines[i]) if isinstance(_parts(path)[-1], int) else None
        head = item.group(0) if item else lines[i].split(":", 1)[0] + ": "
        lines[i: _block_end(lines, i)] = [head + value]
        new = "\n".join(lines) + "\n"
        return new, i + 1 if report is None else line_of(new, report)
    return edit


def delete(path: str) -> Edit:
    """Remove the key at `path`; arcgen reports the mapping that misses it, at that mapping's line."""
    def edit(text: str) -> tuple[str, int]:
        lines = text.splitlines()
        i = line_of(text, path) - 1
        del lines[i: _block_end(lines, i)]
        new = "\n".join(lines) + "\n"
        return new, line_of(new, path.rpartition(".")[0])
    return edit


def rename(path: str, new_key: str) -> Edit:
    def edit(text: str) -> tuple[str, int]:
        lines = text.splitlines()
        i = line_of(text, path) - 1
        lines[i] = re.sub(r"^(\s*)[^:\s]+:", rf"\g<1>{new_key}:", lines[i], count=1)
        return "\n".join(lines) + "\n", i + 1
    return edit


def insert(parent: str, line: str) -> Edit:
    """Add `line` (e.g. "Sc5: 1") as the last entry of the mapping at `parent` ("" for the top)."""
    def edit(text: str) -> tuple[str, int]:
        lines = text.splitlines()
        if parent:
            i = line_of(text, parent) - 1
            end = _block_end(lines, i)
            indent = " " * _indent(lines[i + 1])
        else:
            end, indent = len(lines), ""
        lines.insert(end, indent + line)
        return "\n".join(lines) + "\n", end + 1
    return edit


def both(first: Edit, second: Edit, report: str) -> Edit:
    """Two edits; arcgen reports at the key `report`."""
    def edit(text: str) -> tuple[str, int]:
        new = second(first(text)[0])[0]
        return new, line_of(new, report)
    return edit


def chain(*edits: Edit, report: str) -> Edit:
    """Edits one after the other; arcgen reports at the key `report`."""
    def edit(text: str) -> tuple[str, int]:
        for step in edits:
            text = step(text)[0]
        return text, line_of(text, report)
    return edit


def whole(content: str | bytes, line: int | None = None) -> Edit:
    return lambda text: (content, line)


def q(text: str) -> str:
    """A YAML double-quoted scalar."""
    return json.dumps(text)


# --- the cases ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    id: str
    edit: Edit
    key: str | None  # the key path the message must name (None: the file as a whole)
    line: bool = True  # whether YAML knows a line the message must give
    says: str = ""  # a fragment of the message, where the problem is worth pinning


FIRST_ORDER_VALVE = 'valve: {order: 1, bandwidth: "25 Hz"}'
SECOND_ORDER_VALVE = 'valve: {order: 2, bandwidth: "25 Hz", damping: 0.7}'
BOMB = "\n".join(["lol0: &l0 [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]"]
                 + [f"lol{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, 7)])

CASES = [
    # YAML itself
    Case("yaml_tab_indent", insert("plant", "\tFc: 0"), None, says="YAML syntax error"),
    Case("yaml_mapping_in_a_value", set_value("plant.m", "2200 kg: heavy"), None, says="YAML syntax error"),
    Case("yaml_control_character", whole(base_text().replace("theorem_all_adapted", "a\x07b")), None,
         line=False, says="YAML error"),
    Case("not_utf8", whole(base_text().encode().replace(b"Fc: 0.0 kN", b"Fc: \xff kN")), None, line=False,
         says="not UTF-8"),
    Case("empty_file", whole(""), None, line=False, says="empty"),
    Case("only_a_comment", whole("# a model file\n"), None, line=False, says="empty"),
    Case("document_is_a_list", whole("- plant\n- scaling\n", 1), "document", says="mapping"),
    Case("document_is_a_string", whole("swing arm\n", 1), "document", says="mapping"),
    Case("section_is_a_number", set_value("plant", "5"), "plant", says="mapping"),
    Case("theta_entry_is_a_list", set_value("controller.theta.theta4", "[0, 1]"), "controller.theta.theta4"),
    Case("duplicate_key", insert("plant", "m: 3000 kg"), "plant.m", says="duplicate"),
    Case("yaml_alias_loop", set_value("plant.Fc", "&x [*x]"), "plant.Fc", says="alias"),
    Case("yaml_alias_bomb", insert("", BOMB), None, line=False, says="more than 10000 values"),
    Case("deeply_nested", set_value("plant.b", "[" * 3000 + "]" * 3000), None, line=False, says="nested"),
    # missing, misspelt and unknown keys
    Case("missing_section", delete("scaling"), "scaling", says="missing"),
    Case("missing_name", delete("name"), "name", says="missing"),
    Case("missing_area", delete("plant.A1"), "plant.A1", says="missing"),
    Case("missing_stroke", delete("plant.stroke"), "plant.stroke", says="missing"),
    Case("missing_sc4", delete("scaling.Sc4"), "scaling.Sc4", says="missing"),
    Case("missing_gain_form", delete("controller.gain_form"), "controller.gain_form", says="missing"),
    Case("missing_theta6", delete("controller.theta.theta6"), "controller.theta.theta6", says="missing"),
    Case("missing_theta_min", delete("controller.theta.theta1.min"), "controller.theta.theta1.min",
         says="missing"),
    Case("misspelt_section", rename("controller", "controler"), "controler", says="'controller'"),
    Case("misspelt_plant_key", rename("plant.beta_e", "beta"), "plant.beta", says="'beta_e'"),
    Case("misspelt_option", rename("controller.eps2", "epsilon2"), "controller.epsilon2", says="'eps2'"),
    Case("misspelt_gamma", rename("controller.theta.theta2.gamma", "gama"), "controller.theta.theta2.gama",
         says="'gamma'"),
    Case("unknown_scaling_key", insert("scaling", "Sc5: 1"), "scaling.Sc5", says="unknown"),
    Case("unknown_theta", insert("controller.theta", "theta7: {min: 0, max: 1}"), "controller.theta.theta7",
         says="unknown"),
    Case("unknown_top_key", insert("", "simulation: {t_end: 10}"), "simulation", says="unknown"),
    # wrong dimensions
    Case("area_as_length", set_value("plant.A1", q("3.1416 in")), "plant.A1", says="dimension"),
    Case("volume_as_flow", set_value("plant.Vh2", q("0.9 L/s")), "plant.Vh2", says="dimension"),
    Case("flow_gain_without_pressure", set_value("plant.kq1", q("0.182 in^3/(s*V)")), "plant.kq1",
         says="dimension"),
    Case("pressure_as_force", set_value("plant.Ps", q("1000 N")), "plant.Ps", says="dimension"),
    Case("mass_as_weight", set_value("plant.m", q("21582 N")), "plant.m", says="dimension"),
    Case("mass_without_unit", set_value("plant.m", q("2200")), "plant.m", says="dimension"),
    Case("stroke_as_time", set_value("plant.stroke[1]", q("200 ms")), "plant.stroke[1]", says="dimension"),
    Case("voltage_as_current", set_value("scaling.Sc4", q("85.88 mA")), "scaling.Sc4", says="dimension"),
    Case("sample_time_as_length", set_value("controller.Ts", q("1 m")), "controller.Ts", says="dimension"),
    Case("gain_as_velocity", set_value("controller.kp", q("19 m/s")), "controller.kp", says="dimension"),
    Case("delta_d_as_velocity", set_value("controller.delta_d", q("300 mm/s")), "controller.delta_d",
         says="dimension"),
    Case("theta1_as_rate", set_value("controller.theta.theta1.max", q("5.7 1/s")), "controller.theta.theta1.max",
         says="dimension"),
    Case("theta3_as_acceleration", set_value("controller.theta.theta3.min", q("0.24 m/s^2")),
         "controller.theta.theta3.min", says="dimension"),
    Case("weight_with_units", set_value("controller.w2", q("2 m")), "controller.w2", says="dimension"),
    Case("gamma_with_units", set_value("controller.theta.theta1.gamma", q("0.02 1/s")),
         "controller.theta.theta1.gamma", says="dimension"),
    # values out of range
    Case("zero_area", set_value("plant.A2", q("0 cm^2")), "plant.A2", says="positive"),
    Case("negative_volume", set_value("plant.Vh1", q("-30 in^3")), "plant.Vh1", says="positive"),
    Case("zero_mass", set_value("plant.m", "0"), "plant.m", says="positive"),
    Case("negative_friction", set_value("plant.Fc", q("-0.1 kN")), "plant.Fc", says="negative"),
    Case("nan_number", set_value("plant.m", ".nan"), "plant.m", says="finite"),
    Case("nan_quantity", set_value("plant.beta_e", q("nan MPa")), "plant.beta_e", says="finite"),
    Case("infinite_number", set_value("plant.kq2", ".inf"), "plant.kq2", says="finite"),
    Case("overflowing_quantity", set_value("plant.Ps", q("1e400 psi")), "plant.Ps", says="finite"),
    Case("integer_beyond_float", set_value("plant.b", "1" + "0" * 400), "plant.b", says="finite"),
    Case("integer_of_5000_digits", set_value("plant.b", "1" + "0" * 5000), "plant.b"),
    Case("negative_scale", set_value("scaling.Sc3", q("-28 bar")), "scaling.Sc3", says="positive"),
    Case("weights_far_outside_any_plausible_value",
         both(set_value("controller.w2", "1.0e+300"), set_value("controller.w3", "1.0e-300"),
              report="controller.w2"), "controller.w2", says="outside the plausible range [1e-09, 1e+09]"),
    Case("subnormal_scale", set_value("scaling.Sc3", "1.0e-310"), "scaling.Sc3", says="too small"),
    Case("subnormal_v_c", set_value("controller.v_c", q("1e-318 m/s")), "controller.v_c", says="too small"),
    Case("scale_far_outside_any_plausible_value", set_value("scaling.Sc4", q("1e308 V")), "scaling.Sc4",
         says="1e+308 V is outside the plausible range [1e-09, 1e+06] V"),
    Case("theta_range_overflows", set_value("controller.theta.theta2.max", "1.0e+308", report="controller.theta"),
         "controller.theta", says="too far apart"),
    Case("zero_gain", set_value("controller.k3", "0"), "controller.k3", says="positive"),
    Case("negative_eps", set_value("controller.eps3", "-1"), "controller.eps3", says="positive"),
    Case("zero_c_theta3_entry", set_value("controller.c_theta3[2]", "0"), "controller.c_theta3[2]",
         says="positive"),
    Case("c_theta3_too_short", set_value("controller.c_theta3", "[1, 2, 3]"), "controller.c_theta3", says="6"),
    Case("negative_delta_d", set_value("controller.delta_d", q("-1 mm/s^2")), "controller.delta_d",
         says="negative"),
    Case("negative_xv_max", set_value("controller.xv_max", q("-10 V")), "controller.xv_max", says="positive"),
    Case("negative_pressure_margin", insert("controller", 'pressure_margin: "-3 bar"'), "controller.pressure_margin",
         says="positive"),
    Case("pressure_margin_not_a_pressure", insert("controller", 'pressure_margin: "3 m"'),
         "controller.pressure_margin", says="[length]"),
    Case("freeze_flag_not_a_boolean", set_value("controller.freeze_adaptation_on_saturation", "1"),
         "controller.freeze_adaptation_on_saturation", says="must be true or false, got 1"),
    Case("freeze_flag_a_quoted_word", set_value("controller.freeze_adaptation_on_saturation", '"true"'),
         "controller.freeze_adaptation_on_saturation", says="must be true or false"),
    Case("freeze_flag_in_yaml_1_1_form", set_value("controller.freeze_adaptation_on_saturation", "yes"),
         "controller.freeze_adaptation_on_saturation", says="YAML 1.1 boolean form"),
    Case("dp_min_above_supply", set_value("controller.dp_min", q("110 bar")), "controller.dp_min", says="Ps - Pr"),
    Case("return_above_supply", set_value("plant.Pr", q("110 bar"), report="plant.Ps"), "plant.Ps", says="Pr"),
    Case("theta_min_above_max", set_value("controller.theta.theta1.min", q("6 m/s^2")),
         "controller.theta.theta1.min", says="less than max"),
    Case("theta_range_not_finite", both(set_value("controller.theta.theta2.min", "-1.0e+308"),
                                        set_value("controller.theta.theta2.max", "1.0e+308"),
                                        report="controller.theta.theta2.max"),
         "controller.theta.theta2.max", says="too large"),
    Case("theta_min_equal_max", set_value("controller.theta.theta2.min", q("500.0 cm/s^2")),
         "controller.theta.theta2.min", says="less than max"),
    Case("stroke_min_above_max", set_value("plant.stroke[0]", q("300 mm"), report="plant.stroke"), "plant.stroke",
         says="less than max"),
    Case("init_above_max", set_value("controller.theta.theta2.init", q("600 cm/s^2")),
         "controller.theta.theta2.init", says="outside"),
    Case("init_below_min", set_value("controller.theta.theta5.init", q("-0.1 1/s")),
         "controller.theta.theta5.init", says="outside"),
    Case("nominal_init_outside_bounds", set_value("controller.theta.theta1", "{min: 3, max: 5, gamma: 0.02}"),
         "controller.theta.theta1", says="nominal"),
    Case("theta1_lower_bound_zero", set_value("controller.theta.theta1.min", q("0 m/s^2")),
         "controller.theta.theta1.min", says="positive"),
    Case("theta3_lower_bound_negative", set_value("controller.theta.theta3.min", q("-0.1 1/s")),
         "controller.theta.theta3.min", says="positive"),
    Case("negative_gamma", set_value("controller.theta.theta4.gamma", "-0.03"), "controller.theta.theta4.gamma",
         says="negative"),
    Case("unknown_gain_form", set_value("controller.gain_form", "adaptive"), "controller.gain_form",
         says="constant, theorem"),
    Case("gain_form_as_number", set_value("controller.gain_form", "1"), "controller.gain_form",
         says="constant, theorem"),
    Case("chamber_1_empty_at_stroke_end", set_value("plant.stroke[0]", q("-300 mm"), report="plant.stroke"),
         "plant.stroke", says="chamber 1"),
    Case("chamber_2_empty_at_stroke_end", set_value("plant.stroke[1]", q("900 mm"), report="plant.stroke"),
         "plant.stroke", says="chamber 2"),
    Case("stroke_not_a_pair", set_value("plant.stroke", "[-0.2, 0, 0.2]"), "plant.stroke", says="[min, max]"),
    Case("stroke_a_single_number", set_value("plant.stroke", "0.2"), "plant.stroke", says="[min, max]"),
    # names
    Case("name_with_dash", set_value("name", "swing-arm"), "name", says="identifier"),
    Case("name_with_capitals", set_value("name", "SwingArm"), "name", says="identifier"),
    Case("name_starting_with_digit", set_value("name", q("2arm")), "name", says="identifier"),
    Case("name_a_number", set_value("name", "12"), "name", says="identifier"),
    Case("name_with_code", set_value("name", q("a(); system(\"touch PWNED\"); //")), "name", says="identifier"),
    # a string (or something else) where a number belongs
    Case("word_for_a_number", set_value("controller.w3", "half"), "controller.w3", says="cannot read"),
    Case("list_for_a_number", set_value("plant.b", "[1, 2]"), "plant.b", says="expected a number"),
    Case("boolean_for_a_number", set_value("plant.Fc", "true"), "plant.Fc", says="expected a number"),
    Case("null_for_a_number", set_value("controller.Ts", "~"), "controller.Ts", says="expected a number"),
    Case("date_for_a_number", set_value("controller.Ts", "2001-12-14"), "controller.Ts", says="expected a number"),
    # text that must never run
    Case("python_call", set_value("plant.A1", q("__import__('os').system('touch PWNED')")), "plant.A1",
         says="cannot read"),
    Case("python_exec", set_value("plant.m", q("exec('open(\"PWNED\", \"w\")') kg")), "plant.m",
         says="cannot read"),
    Case("python_expression", set_value("plant.m", q("2200 if True else 0")), "plant.m", says="cannot read"),
    Case("python_indexing", set_value("plant.m", q("[2200][0] kg")), "plant.m", says="cannot read"),
    Case("python_lambda", set_value("controller.w2", q("(lambda: 2)()")), "controller.w2", says="cannot read"),
    Case("arithmetic", set_value("plant.m", q("1100*2 kg")), "plant.m", says="cannot read"),
    Case("power_tower", set_value("plant.m", q("9**9**9 kg")), "plant.m", says="cannot read"),
    Case("unit_power_tower", set_value("plant.m", q("1 kg**9**9**9")), "plant.m", says="cannot read"),
    Case("yaml_python_tag", set_value("plant.b", "!!python/name:os.system"), "plant.b", says="cannot read"),
    Case("yaml_python_apply", set_value("plant.Fc", '!!python/object/apply:os.system ["touch PWNED"]'),
         "plant.Fc", says="expected a number"),
    # YAML 1.1 number forms PyYAML reads and YAML 1.2 does not: never a silent 2200 kg from "36:40"
    Case("yaml11_sexagesimal", set_value("plant.m", "36:40"), "plant.m", says="'36:40' is a YAML 1.1 number"),
    Case("yaml11_sexagesimal_float", set_value("plant.m", "36:40.5"), "plant.m", says="YAML 1.1"),
    Case("yaml11_hexadecimal", set_value("plant.m", "0x898"), "plant.m", says="'0x898' is a YAML 1.1 number"),
    Case("yaml11_octal", set_value("plant.m", "04230"), "plant.m", says="YAML 1.1"),
    Case("yaml11_octal_0o", set_value("plant.m", "0o4230"), "plant.m", says="cannot read"),
    Case("yaml11_binary", set_value("plant.m", "0b100010011000"), "plant.m", says="YAML 1.1"),
    Case("yaml11_underscore", set_value("plant.m", "2_200"), "plant.m", says="'2_200' is a YAML 1.1 number"),
    Case("yaml11_underscore_float", set_value("plant.m", "2_200.0"), "plant.m", says="YAML 1.1"),
    Case("underscore_in_a_quantity", set_value("plant.m", q("2_200 kg")), "plant.m", says="cannot read"),
    Case("arabic_indic_digits", set_value("plant.m", "\u0662\u0662\u0660\u0660"), "plant.m", says="cannot read"),
    Case("arabic_indic_digits_exponent", set_value("plant.m", "\u0662\u0662e3"), "plant.m", says="cannot read"),
    Case("arabic_indic_digits_in_a_quantity", set_value("plant.m", q("\u0662\u0662\u0660\u0660 kg")), "plant.m",
         says="cannot read"),
    # a value of 32 000 characters: refused at once, and the message quotes only its start
    Case("very_long_quantity", set_value("plant.m", q("1" * 32000 + "!")), "plant.m",
         says="longer than 100 characters"),
    Case("very_long_word", set_value("controller.gain_form", "x" * 5000), "controller.gain_form",
         says="constant, theorem"),
    # plausible ranges: far outside any hydraulic axis, it is a unit slip (and overflows the law)
    Case("return_pressure_far_negative", set_value("plant.Pr", q("-1e300 psi")), "plant.Pr",
         says="outside what a hydraulic axis can have, -1 bar to 100 bar"),
    Case("sample_time_far_too_long", set_value("controller.Ts", q("1e300 s")), "controller.Ts",
         says="outside what a hydraulic axis can have, 0.001 ms to 100 ms"),
    Case("adaptation_rate_far_too_large", set_value("controller.theta.theta3.gamma", "1.0e+308"),
         "controller.theta.theta3.gamma", says="outside the plausible range [0, 1e+12]"),
    Case("valve_limit_far_too_small", set_value("controller.xv_max", q("1e-300 V")), "controller.xv_max",
         says="outside the plausible range [1e-06, 10000] V"),
    Case("friction_far_too_large", set_value("plant.Fc", q("1e15 N")), "plant.Fc",
         says="outside what a hydraulic axis can have, 0 kN to 1e+05 kN"),
    # what a hydraulic axis can have: `Ps: 200` meant as bar is 200 Pa (issue: it built silently)
    Case("supply_pressure_without_a_unit", set_value("plant.Ps", "200"), "plant.Ps",
         says="200 Pa (0.002 bar) is outside what a hydraulic axis can have, 1 bar to 700 bar "
              "(a number without a unit is read in Pa)"),
    Case("supply_pressure_in_megabar", set_value("plant.Ps", q("2 kbar")), "plant.Ps",
         says="outside what a hydraulic axis can have, 1 bar to 700 bar"),
    Case("cylinder_area_of_a_pin", set_value("plant.A1", q("0.001 cm^2")), "plant.A1",
         says="outside what a hydraulic axis can have"),
    Case("bulk_modulus_of_air", set_value("plant.beta_e", q("1e5 Pa")), "plant.beta_e",
         says="outside what a hydraulic axis can have, 10 MPa to 5000 MPa"),
    Case("bandwidth_far_too_high", insert("plant", "valve_bandwidth: 1 GHz"), "plant.valve_bandwidth",
         says="outside what a hydraulic axis can have, 0.1 Hz to 2000 Hz"),
    # plant.valve and the datasheet form of the flow gains
    Case("valve_order_three", insert("plant", 'valve: {order: 3, bandwidth: "10 Hz"}'), "plant.valve.order",
         says="must be 1 (a first-order lag) or 2"),
    Case("valve_damping_on_a_first_order_valve", insert("plant", 'valve: {order: 1, bandwidth: "10 Hz", damping: 0.7}'),
         "plant.valve.damping", says="a first-order valve has no damping"),
    Case("valve_negative_bandwidth", insert("plant", 'valve: {order: 2, bandwidth: "-15 Hz", damping: 1}'),
         "plant.valve.bandwidth", says="must be positive"),
    Case("valve_bandwidth_as_a_time", insert("plant", 'valve: {order: 1, bandwidth: "10 ms"}'),
         "plant.valve.bandwidth", says="expected a frequency"),
    Case("second_order_valve_without_damping", insert("plant", 'valve: {order: 2, bandwidth: "15 Hz"}'),
         "plant.valve.damping", says="missing key"),
    Case("valve_and_valve_bandwidth", both(insert("plant", 'valve: {order: 1, bandwidth: "10 Hz"}'),
                                          insert("plant", 'valve_bandwidth: "10 Hz"'), "plant.valve_bandwidth"),
         "plant.valve_bandwidth", says="not both"),
    Case("kq1_and_rated_flow", insert("plant", 'rated_flow: "40 l/min"'), "plant.rated_flow", says="not both"),
    Case("rated_flow_of_the_wrong_dimension",
         both(both(rename("plant.kq1", "rated_flow"), rename("plant.kq2", "rated_drop"), "plant.rated_flow"),
              insert("plant", 'rated_signal: "10 V"'), "plant.rated_flow"),
         "plant.rated_flow", says="expected a flow"),
    Case("rated_drop_in_litres_per_minute",
         chain(rename("plant.kq1", "rated_flow"), set_value("plant.rated_flow", q("40 l/min")),
               rename("plant.kq2", "rated_drop"), set_value("plant.rated_drop", q("70 l/min")),
               insert("plant", 'rated_signal: "10 V"'), report="plant.rated_drop"),
         "plant.rated_drop", says="expected a pressure"),
    Case("theta_bound_far_away", set_value("controller.theta.theta2.min", q("-1e20 m/s^2")),
         "controller.theta.theta2.min", says="outside the plausible range"),
    # names that are C identifiers but would break or shadow the C around them
    Case("name_underscore", set_value("name", "_"), "name", says="leading underscore"),
    Case("name_clashing_with_the_math_h_guard", set_value("name", "_math"), "name", says="leading underscore"),
    Case("name_with_double_underscore", set_value("name", "arm__one"), "name", says="double underscore"),
    # names that are another model's companion builds (its velocity estimate, its simulated cylinder)
    Case("name_of_a_velocity_estimate", set_value("name", "swing_arm_velocity"), "name", says="must not end in '_velocity'"),
    Case("name_of_a_simulated_cylinder", set_value("name", "arm_plant"), "name", says="must not end in '_plant'"),
    Case("name_a_c_keyword", set_value("name", "double"), "name", says="keyword"),
    Case("name_a_c23_keyword", set_value("name", "constexpr"), "name", says="keyword"),
    Case("name_a_math_function", set_value("name", "sqrt"), "name", says="standard library"),
    Case("name_a_math_float_function", set_value("name", "atan2f"), "name", says="standard library"),
    Case("name_a_math_macro", set_value("name", "isfinite"), "name", says="standard library"),
    Case("name_a_library_function", set_value("name", "malloc"), "name", says="standard library"),
    Case("name_in_the_math_h_macro_space", set_value("name", "fp_arm"), "name", says="FP_"),
    Case("name_math", set_value("name", "math"), "name", says="MATH_"),
    Case("name_of_5000_characters", set_value("name", "a" * 5000), "name", says="at most 48 characters"),
    # keys that would break the message's one line
    Case("key_with_a_newline", insert("plant", '"bad\\nkey": 1'), "plant.bad\\nkey", says="unknown key"),
    Case("key_with_a_tab", insert("scaling", '"Sc\\t3": 1'), "scaling.Sc\\t3", says="unknown key"),
    Case("key_with_a_line_separator", insert("scaling", '"Sc\\u20283": 1'), "scaling.Sc\\u20283",
         says="unknown key"),
    # a chamber that vanishes at a stroke end: h1 = Vh/V1 is then a ratio of rounding errors
    Case("chamber_volume_vanishes_at_the_stroke_end", set_value("plant.stroke", '["-0.245 m", "0.2 m"]'),
         "plant.stroke", says="it must keep at least 1 % of Vh1"),
    Case("key_in_the_wrong_case", insert("plant", 'vh1: "30 in^3"'), "plant.vh1", says="did you mean 'Vh1'?"),
    Case("key_of_1000_characters", insert("controller", "k" * 1000 + ": 1"), None,
         says="controller.kkkkkkkk"),
    # controller.valve_step (beyond the paper, docs/valve_step.md)
    Case("valve_step_true_without_its_gain", insert("controller", "valve_step: true"), "controller.valve_step.k4",
         says="missing key (the valve step's gain [1/s] has no default"),
    Case("valve_step_a_word", insert("controller", "valve_step: fast"), "controller.valve_step",
         says="must be false, true or a mapping {k4, w4, k5, w5, spool}, got 'fast'"),
    Case("valve_step_null", insert("controller", "valve_step: null"), "controller.valve_step",
         says="must be false, true or a mapping"),
    Case("valve_step_misspelt_key", insert("controller", 'valve_step: {k4: "50 1/s", spol: measured}'),
         "controller.valve_step.spol", says="did you mean 'spool'?"),
    Case("valve_step_gain_negative", insert("controller", 'valve_step: {k4: "-50 1/s"}'),
         "controller.valve_step.k4", says="must be positive"),
    Case("valve_step_gain_a_speed", insert("controller", 'valve_step: {k4: "50 m/s"}'),
         "controller.valve_step.k4", says="expected"),
    Case("valve_step_gain_far_too_large", insert("controller", 'valve_step: {k4: "1e12 1/s"}'),
         "controller.valve_step.k4", says="outside the plausible range [1e-06, 1e+09] 1/s"),
    Case("valve_step_weight_zero", insert("controller", 'valve_step: {k4: "50 1/s", w4: 0}'),
         "controller.valve_step.w4", says="must be positive"),
    Case("valve_step_spool_unknown", insert("controller", 'valve_step: {k4: "50 1/s", spool: guessed}'),
         "controller.valve_step.spool", says="must be one of estimated, measured, got 'guessed'"),
    Case("valve_step_without_a_valve", insert("controller", 'valve_step: {k4: "50 1/s"}'),
         "controller.valve_step", says="needs plant.valve"),
    # step 4 of a second-order valve: k5 required there, k5 and w5 refused with a first-order valve
    Case("valve_step_second_order_without_k5",
         both(insert("plant", SECOND_ORDER_VALVE), insert("controller", 'valve_step: {k4: "50 1/s"}'),
              "controller.valve_step"),
         "controller.valve_step.k5", says="missing key (a second-order valve's step 4 needs its gain"),
    Case("valve_step_k5_with_a_first_order_valve",
         both(insert("plant", FIRST_ORDER_VALVE), insert("controller", 'valve_step: {k4: "50 1/s", k5: "90 1/s"}'),
              "controller.valve_step"),
         "controller.valve_step.k5", says="a first-order valve has no step 4"),
    Case("valve_step_w5_with_a_first_order_valve",
         both(insert("plant", FIRST_ORDER_VALVE), insert("controller", 'valve_step: {k4: "50 1/s", w5: 0.5}'),
              "controller.valve_step"),
         "controller.valve_step.w5", says="a first-order valve has no step 4"),
    Case("valve_step_measured_spool_of_a_second_order_valve",
         both(insert("plant", SECOND_ORDER_VALVE),
              insert("controller", 'valve_step: {k4: "50 1/s", k5: "90 1/s", spool: measured}'),
              "controller.valve_step"),
         "controller.valve_step.spool", says="measured cannot be used with a second-order valve"),
    Case("valve_step_k5_negative",
         both(insert("plant", SECOND_ORDER_VALVE), insert("controller", 'valve_step: {k4: "50 1/s", k5: "-9 1/s"}'),
              "controller.valve_step"),
         "controller.valve_step.k5", says="must be positive"),
    Case("valve_step_k5_a_length",
         both(insert("plant", SECOND_ORDER_VALVE), insert("controller", 'valve_step: {k4: "50 1/s", k5: "9 mm"}'),
              "controller.valve_step"),
         "controller.valve_step.k5", says="expected"),
    Case("valve_step_k5_far_too_large",
         both(insert("plant", SECOND_ORDER_VALVE), insert("controller", 'valve_step: {k4: "50 1/s", k5: "1e12 1/s"}'),
              "controller.valve_step"),
         "controller.valve_step.k5", says="outside the plausible range [1e-06, 1e+09] 1/s"),
    Case("valve_step_w5_zero",
         both(insert("plant", SECOND_ORDER_VALVE),
              insert("controller", 'valve_step: {k4: "50 1/s", k5: "90 1/s", w5: 0}'), "controller.valve_step"),
         "controller.valve_step.w5", says="must be positive"),
]
CASE_BY_ID = {case.id: case for case in CASES}
assert len(CASE_BY_ID) == len(CASES)
BY_SUBPROCESS = ("yaml_tab_indent", "not_utf8", "missing_theta_min", "pressure_as_force", "theta_min_above_max",
                 "python_call", "yaml_alias_bomb", "yaml_python_apply", "yaml11_sexagesimal", "very_long_quantity",
                 "name_clashing_with_the_math_h_guard", "key_with_a_newline", "adaptation_rate_far_too_large",
                 "valve_order_three", "kq1_and_rated_flow")


# --- fixtures and checks ------------------------------------------------------------------------


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every entry under `folder` (hidden ones too): file bytes, or None for a folder."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


@dataclass(frozen=True)
class Workspace:
    root: Path
    out: Path
    before: dict[str, bytes | None]
    env: dict[str, str]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """An output folder holding a good build of the base model (and an unrelated file)."""
    root = tmp_path_factory.mktemp("bad-input")
    out = root / "out"
    (root / MODEL_FILE).write_text(base_text())
    assert main(["build", str(root / MODEL_FILE), "--out", str(out)]) == 0
    (out / "notes.txt").write_text("not arcgen's\n")
    before = snapshot(out)
    assert any(name.endswith(".c") for name in before) and any(name.endswith(".py") for name in before)
    env = {**os.environ, "ARCGEN_CACHE_DIR": str(root / "cache")}
    return Workspace(root, out, before, env)


def write_case(case: Case, folder: Path) -> tuple[Path, int | None]:
    content, line = case.edit(base_text())
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / MODEL_FILE
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path, line


def check_message(case: Case, stderr: str, line: int | None) -> None:
    assert "Traceback" not in stderr
    assert stderr.endswith("\n") and stderr.count("\n") == 1, f"not one line: {stderr!r}"
    message = stderr.rstrip("\n")
    assert message.startswith("arcgen: "), message
    assert MODEL_FILE in message, message
    if case.line:
        assert line is not None and message.startswith(f"arcgen: {MODEL_FILE}:{line}: "), (line, message)
    if case.key is not None:
        assert re.search(rf"(?<![\w.]){re.escape(case.key)}(?![\w])", message), message
    assert case.says in message, message


def test_the_base_model_file_is_valid_and_editing_it_by_key_path_works(workspace: Workspace) -> None:
    text = base_text()
    same = set_value("plant.m", yaml.safe_load(text)["plant"]["m"])(text)[0]
    assert same == text
    spec = parse_model(insert("controller", "v_c: 10.0 mm/s")(delete("controller.v_c")(text)[0])[0])
    assert spec.controller.v_c == pytest.approx(0.01)
    assert workspace.before == snapshot(workspace.out)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_a_malformed_model_file_gets_one_line_naming_the_key_and_changes_nothing(
        workspace: Workspace, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: Case,
        monkeypatch: pytest.MonkeyPatch) -> None:
    path, line = write_case(case, tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        rc = main(["build", str(path), "--out", str(workspace.out)])
    except BaseException as exc:  # noqa: BLE001 - anything escaping main is a traceback for the user
        pytest.fail(f"main raised {type(exc).__name__}: {exc}")
    captured = capsys.readouterr()
    assert rc != 0
    assert captured.out == ""
    check_message(case, captured.err, line)
    assert len(captured.err) < 400, "a message quotes at most the start of a long value"
    assert snapshot(workspace.out) == workspace.before
    assert not (tmp_path / "PWNED").exists()


@dataclass(frozen=True)
class Run:
    folder: Path
    line: int | None
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture(scope="module")
def command_runs(workspace: Workspace) -> dict[str, Run]:
    """`arcgen build` of every BY_SUBPROCESS case, all started at once, each in a folder of its own."""
    started = {}
    for case_id in BY_SUBPROCESS:
        folder = workspace.root / "command" / case_id
        path, line = write_case(CASE_BY_ID[case_id], folder)
        job = subprocess.Popen([ARCGEN, "build", str(path), "--out", str(workspace.out)], cwd=folder,
                               env=workspace.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        started[case_id] = (folder, line, job)
    runs = {}
    for case_id, (folder, line, job) in started.items():
        stdout, stderr = job.communicate(timeout=120)
        runs[case_id] = Run(folder, line, job.returncode, stdout, stderr)
    return runs


@pytest.mark.parametrize("case_id", BY_SUBPROCESS)
def test_the_arcgen_command_rejects_a_malformed_model_file_cleanly(workspace: Workspace,
                                                                   command_runs: dict[str, Run],
                                                                   case_id: str) -> None:
    run = command_runs[case_id]
    assert run.returncode != 0
    assert run.stdout == ""
    check_message(CASE_BY_ID[case_id], run.stderr, run.line)
    assert snapshot(workspace.out) == workspace.before
    assert not (run.folder / "PWNED").exists()


def test_a_missing_model_file_is_one_line_and_changes_nothing(workspace: Workspace, tmp_path: Path) -> None:
    done = subprocess.run([ARCGEN, "build", str(tmp_path / "absent.yaml"), "--out", str(workspace.out)],
                          cwd=tmp_path, env=workspace.env, capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert done.stderr.startswith("arcgen: ") and done.stderr.count("\n") == 1
    assert "absent.yaml" in done.stderr and "Traceback" not in done.stderr
    assert snapshot(workspace.out) == workspace.before


def test_an_output_folder_that_is_a_file_is_one_line(workspace: Workspace, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "out").write_text("a file\n")
    rc = main(["build", str(workspace.root / MODEL_FILE), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc != 0
    assert err.startswith("arcgen: ") and err.count("\n") == 1 and "out" in err
    assert (tmp_path / "out").read_text() == "a file\n"


def test_a_model_file_name_is_never_code_in_the_generated_files(workspace: Workspace, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """A file name may hold quotes; the generated files quote a harmless form of it."""
    evil = 'x""";__import__("os").system("touch PWNED");""" #.yaml'
    (tmp_path / evil).write_text(base_text())
    done = subprocess.run([ARCGEN, "build", evil, "--out", "out"], cwd=tmp_path, env=workspace.env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    build_dir = tmp_path / "out" / CONFIGS["theorem_model"]()["name"]
    for file in build_dir.iterdir():
        assert 'system("touch' not in file.read_text(), file.name
    monkeypatch.chdir(tmp_path)
    arcgen.load(build_dir, backend="python")
    assert not (tmp_path / "PWNED").exists()
