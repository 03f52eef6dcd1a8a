"""The step's sizes (4, 4, 6) are written once, in arcgen.hydraulics.interface; every consumer derives its names
and sizes from it, or, where a build is at hand (`arcgen eval`), from the build's manifest."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

from arcgen.hydraulics import interface
from arcgen.targets.mcu import rows
from arcgen.cli import main
from arcgen.hydraulics.model import THETA_KEYS, THETA_KINDS
from arcgen.sweep import tune
from arcgen.hydraulics import arc
ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "generated" / "swing_arm"


def test_law_model_rows_and_tuner_take_the_interface_tables_themselves_not_copies():
    assert (arc.REF, arc.Y, arc.THETA) == (interface.REF, interface.Y, interface.THETA)
    assert arc.THETA_NAMES is interface.THETA_NAMES and THETA_KEYS is interface.THETA_NAMES
    assert THETA_KINDS == ("acceleration",) * 2 + ("rate",) * 4  # from the units m/s^2 and 1/s
    assert rows.COLUMNS == interface.REF_NAMES + interface.Y_NAMES
    assert [g for g in tune.TUNABLE if g.startswith("gamma")] == [f"gamma{n[5:]}" for n in interface.THETA_NAMES]


def test_the_committed_build_lists_the_interface_names_as_its_inputs_and_next_state():
    manifest = json.loads((BUILD / "manifest.json").read_text())
    assert manifest["inputs"] == {"ref": list(interface.REF_NAMES), "y": list(interface.Y_NAMES),
                                  "theta_hat": list(interface.THETA_NAMES)}
    assert manifest["state"]["next"] == [f"{n}_next" for n in interface.THETA_NAMES]


def _eval(build: Path, header: list[str], values: list[float], out: Path) -> list[list[str]]:
    source = out.with_suffix(".in.csv")
    with source.open("w", newline="") as f:
        csv.writer(f).writerows([header, values])
    assert main(["eval", str(build), "--input", str(source), "--output", str(out)]) == 0
    with out.open(newline="") as f:
        return list(csv.reader(f))


def test_eval_takes_its_columns_from_the_build_and_refuses_a_manifest_that_renames_them(tmp_path, capsys):
    """eval's columns are the build's (the manifest's names, which the loader checks against
    arcgen.hydraulics.interface and the hashed IR). A copy whose manifest alone renames the input entries or the
    next state is an edited build: refused in one line, nothing written (the hardening issue: sizes
    and names come from what was verified, not from the one unhashed file)."""
    from arcgen.cli import main

    manifest = json.loads((BUILD / "manifest.json").read_text())
    values = [0.01, 0.02, 0.0, 0.0, 0.012, 0.018, 3.0e6, 2.0e6, *manifest["state"]["init"]]
    inputs = [*manifest["inputs"]["ref"], *manifest["inputs"]["y"], *manifest["inputs"]["theta_hat"]]
    plain = _eval(BUILD, inputs, values, tmp_path / "plain.csv")
    assert plain[0] == [*inputs, *manifest["outputs"], *manifest["state"]["next"], "status"]

    for edit in ("inputs", "next"):
        renamed = tmp_path / f"renamed_{edit}"
        shutil.copytree(BUILD, renamed)
        changed = json.loads(json.dumps(manifest))
        if edit == "inputs":
            changed["inputs"] = {g: [f"{g}_{i}" for i in range(len(e))] for g, e in manifest["inputs"].items()}
        else:
            changed["state"]["next"] = [f"next_{i}" for i in range(len(manifest["state"]["next"]))]
        (renamed / "manifest.json").write_text(json.dumps(changed))
        source = tmp_path / "in.csv"
        source.write_text(",".join(inputs) + "\n" + ",".join(map(repr, values)) + "\n")
        out = tmp_path / f"out_{edit}.csv"
        assert main(["eval", str(renamed), "--input", str(source), "--output", str(out)]) != 0
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "manifest.json" in err
        assert not out.exists()


# The size literals this issue removed, in the forms they had: none may come back in arcgen/.
SIZE_LITERALS = re.compile(r"range\(1, 7\)|range\(1, 5\)|range\(8\)|\[:7\]|len\(\w+\) == 6\b|\(1\.0,\) \* 6"
                           r"|\(0, 6\)|n_steps, [46]\)|\[:4\], \w+\[4:\]")


def test_no_module_of_arcgen_writes_the_step_sizes_as_literals_in_the_removed_forms():
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
             for p in sorted((ROOT / "arcgen").rglob("*")) if p.suffix in (".py", ".j2")
             for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if SIZE_LITERALS.search(line)]
    assert found == []


def test_the_valve_step_law_takes_the_interface_tables_that_extend_the_papers():
    """The valve step (docs/valve_step.md) grows the interface through arcgen.hydraulics.interface alone: x1d⁽⁴⁾
    after the paper's reference, xv_meas after its measurement, the state xv_hat (entry xs_hat)."""
    from arcgen.hydraulics.model import parse_model
    from arcgen.hydraulics import valve_step
    assert interface.REF_VALVE[: len(interface.REF)] == interface.REF
    assert interface.REF_VALVE[len(interface.REF):] == (("ddddx1d", "m/s^4"),)
    assert interface.Y_SPOOL == (*interface.Y, ("xv_meas", "V"))
    assert valve_step.REF_VALVE is interface.REF_VALVE and valve_step.Y_SPOOL is interface.Y_SPOOL
    text = (ROOT / "examples" / "swing_arm.yaml").read_text()
    for spool, y_names in (("measured", interface.Y_SPOOL_NAMES), ("estimated", interface.Y_NAMES)):
        spec = parse_model(text.replace("controller:\n", f'controller:\n  valve_step: {{k4: "60 1/s", spool: {spool}}}\n'),
                           "swing_arm.yaml")
        step = valve_step.valve_step_law(spec).step
        arrays = {g.name: tuple(map(str, g.symbols)) for g in step.inputs}
        expected = {"ref": interface.REF_VALVE_NAMES, "y": y_names, "theta_hat": interface.THETA_NAMES}
        if spool == "estimated":
            expected[interface.XV_HAT_ARRAY] = interface.XV_HAT_NAMES
        assert arrays == expected
        assert [s.name for s in step.states] == [n for n in expected if n.endswith("_hat")]
        assert step.states[-1].next_outputs == (interface.XV_HAT_NEXT if spool == "estimated"
                                                else tuple(f"{n}_next" for n in interface.THETA_NAMES))


def test_a_second_order_valves_step_4_takes_x1d5_and_a_spool_estimate_of_two_entries():
    """With plant.valve order 2 (docs/valve_step.md, Step 4) the reference gains x1d⁽⁵⁾ (dddddx1d)
    and the estimated spool is a state of two entries, its position and rate, through
    arcgen.hydraulics.interface alone."""
    from arcgen.hydraulics.model import parse_model
    from arcgen.hydraulics import valve_step
    assert interface.REF_VALVE2 == (*interface.REF_VALVE, ("dddddx1d", "m/s^5"))
    assert interface.XV_HAT2 == (*interface.XV_HAT, ("dxs_hat", "V/s"))
    assert interface.XV_HAT2_NEXT == (*interface.XV_HAT_NEXT, "dxv_hat_next")
    text = re.sub(r"^  valve: .*$", '  valve: {order: 2, bandwidth: "20 Hz", damping: 0.7}',
                  (ROOT / "examples" / "swing_arm.yaml").read_text(), count=1, flags=re.M)
    spec = parse_model(text.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s", k5: "150 1/s"}\n'),
                       "swing_arm.yaml")
    step = valve_step.valve_step_law(spec).step
    arrays = {g.name: tuple(map(str, g.symbols)) for g in step.inputs}
    assert arrays == {"ref": interface.REF_VALVE2_NAMES, "y": interface.Y_NAMES, "theta_hat": interface.THETA_NAMES,
                      interface.XV_HAT_ARRAY: interface.XV_HAT2_NAMES}
    assert [g.units for g in step.inputs if g.name == "ref"] == [tuple(u for _, u in interface.REF_VALVE2)]
    spool = step.states[-1]
    assert spool.entries == interface.XV_HAT2_NAMES and spool.next_outputs == interface.XV_HAT2_NEXT
    assert spool.init == (0.0, 0.0) and spool.max == (spec.controller.xv_max,
                                                       2.0 * 2.0 * math.pi * 20.0 * spec.controller.xv_max)
