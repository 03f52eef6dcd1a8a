"""The step's sizes (4, 4, 6) are written once, in arcgen.interface; every consumer derives its names
and sizes from it, or, where a build is at hand (`arcgen eval`), from the build's manifest."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

from arcgen import interface
from arcgen.backends.mcu import rows
from arcgen.cli import main
from arcgen.model import THETA_KEYS, THETA_KINDS
from arcgen.sweep import tune
from arcgen.symbolic import arc

ROOT = Path(__file__).resolve().parents[1]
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


def test_eval_takes_its_input_and_output_columns_from_the_manifest_of_the_build(tmp_path):
    """A copy of the committed build whose manifest renames every input entry and every entry of
    the next state: eval reads and writes the renamed columns, with the same numbers."""
    manifest = json.loads((BUILD / "manifest.json").read_text())
    values = [0.01, 0.02, 0.0, 0.0, 0.012, 0.018, 3.0e6, 2.0e6, *manifest["state"]["init"]]
    inputs = [*manifest["inputs"]["ref"], *manifest["inputs"]["y"], *manifest["inputs"]["theta_hat"]]
    plain = _eval(BUILD, inputs, values, tmp_path / "plain.csv")
    assert plain[0] == [*inputs, *manifest["outputs"], *manifest["state"]["next"], "status"]
    plain_row = dict(zip(plain[0], plain[1]))

    renamed = tmp_path / "renamed"
    shutil.copytree(BUILD, renamed)
    changed = json.loads(json.dumps(manifest))
    changed["inputs"] = {g: [f"{g}_{i}" for i in range(len(e))] for g, e in manifest["inputs"].items()}
    changed["state"]["next"] = [f"next_{i}" for i in range(len(manifest["state"]["next"]))]
    (renamed / "manifest.json").write_text(json.dumps(changed))
    inputs2 = [*changed["inputs"]["ref"], *changed["inputs"]["y"], *changed["inputs"]["theta_hat"]]
    other = _eval(renamed, inputs2, values, tmp_path / "renamed.csv")
    assert other[0] == [*inputs2, *changed["outputs"], *changed["state"]["next"], "status"]
    other_row = dict(zip(other[0], other[1]))
    assert [other_row[o] for o in manifest["outputs"]] == [plain_row[o] for o in manifest["outputs"]]
    assert ([other_row[n] for n in changed["state"]["next"]]
            == [plain_row[n] for n in manifest["state"]["next"]])
    assert other_row["status"] == plain_row["status"]


# The size literals this issue removed, in the forms they had: none may come back in arcgen/.
SIZE_LITERALS = re.compile(r"range\(1, 7\)|range\(1, 5\)|range\(8\)|\[:7\]|len\(\w+\) == 6\b|\(1\.0,\) \* 6"
                           r"|\(0, 6\)|n_steps, [46]\)|\[:4\], \w+\[4:\]")


def test_no_module_of_arcgen_writes_the_step_sizes_as_literals_in_the_removed_forms():
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
             for p in sorted((ROOT / "arcgen").rglob("*")) if p.suffix in (".py", ".j2")
             for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if SIZE_LITERALS.search(line)]
    assert found == []
