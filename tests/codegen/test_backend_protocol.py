"""The contract between the math and the code: a backend is one class registered in one line, and
`lower()` needs nothing but the neutral step description."""

from __future__ import annotations

import ast
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path

import pytest
from support import CONFIGS, to_yaml

from arcgen.codegen.backends import BACKENDS, register, resolve_options, unregister
from arcgen.hydraulics.pipeline import MANIFEST, build
from arcgen.codegen.ir import COMMAND, DIAGNOSTIC, NEXT_STATE, StepIR
from arcgen.hydraulics.model import parse_model

ROOT = Path(__file__).resolve().parents[2]


class MarkdownBackend:
    """A toy target: the IR as a Markdown page (interface, outputs by role, status bits, assignments)."""

    name = "markdown"
    options: dict[str, tuple[str, ...]] = {"heading": ("#", "##")}

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        h = options["heading"]
        lines = [f"{h} {ir.name}", "", f"From {ir.source}; {ir.ops_after_cse} ops.", "", f"{h}# Inputs", ""]
        lines += [f"- `{g.name}[{g.size}]`: {', '.join(g.entries)} [{', '.join(g.units)}]" for g in ir.inputs]
        lines += ["", f"{h}# Outputs", ""] + [f"- `{o.name}` ({o.role}, {o.unit}): {o.doc}" for o in ir.outputs]
        lines += ["", f"{h}# Status", ""] + [f"- {b.bit} `{b.name}`: {b.doc}" for b in ir.status]
        lines += ["", f"{h}# Assignments", "", "```"] + [f"{n} = {e}" for n, e in ir.assignments] + ["```", ""]
        return {f"{ir.name}.md": "\n".join(lines).encode()}


@pytest.fixture
def markdown():
    register(MarkdownBackend())  # the one line a new backend needs
    yield BACKENDS["markdown"]
    unregister("markdown")


@pytest.fixture(scope="module")
def spec():
    return parse_model(to_yaml(CONFIGS["theorem_model"]()), "theorem.yaml")


def test_a_backend_registered_in_one_line_is_built_and_listed_in_the_manifest(markdown, spec, tmp_path: Path) -> None:
    result = build(spec, tmp_path)
    page = (result.path / f"{spec.name}.md").read_text()
    manifest = json.loads((result.path / MANIFEST).read_text())
    assert manifest["backends"]["markdown"] == {"files": [f"{spec.name}.md"], "options": {"heading": "#"}}
    assert manifest["files"][f"{spec.name}.md"] == hashlib.sha256(page.encode()).hexdigest()
    assert all(f"\n{name} = " in page for name, _ in result.ir.assignments)
    assert "- 16 `NUMERIC_FAULT`" in page and "`xv` (command, V)" in page


def test_without_the_registration_the_toy_backend_is_not_built(spec, tmp_path: Path) -> None:
    result = build(spec, tmp_path)
    assert "markdown" not in BACKENDS and not (result.path / f"{spec.name}.md").exists()
    assert sorted(json.loads((result.path / MANIFEST).read_text())["backends"]) == ["c", "python"]


def test_backend_options_take_defaults_and_refuse_unknown_values(markdown) -> None:
    assert resolve_options(markdown, {"precision": "float"}) == {"heading": "#"}
    assert resolve_options(markdown, {"heading": "##"}) == {"heading": "##"}
    with pytest.raises(ValueError, match="heading must be one of"):
        resolve_options(markdown, {"heading": "###"})
    assert resolve_options(BACKENDS["c"], {"precision": "float"}) == {"precision": "float"}


def test_the_registry_refuses_a_second_backend_of_a_name_and_a_non_backend(markdown) -> None:
    with pytest.raises(ValueError, match="registered already"):
        register(MarkdownBackend())
    with pytest.raises(TypeError):
        register(object())


def test_lower_imports_nothing_of_the_model_or_the_symbolic_side() -> None:
    tree = ast.parse((ROOT / "arcgen" / "codegen" / "ir.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    # the plain-data interface it shares with the runtime (arcgen.codegen.signature) and nothing else
    assert {m for m in imported if m and m.startswith("arcgen")} <= {"arcgen.codegen.signature"}, imported


def test_every_output_has_a_role_and_the_state_is_the_next_state_outputs(spec) -> None:
    from arcgen.codegen.ir import lower
    from arcgen.hydraulics.arc import arc_law

    ir = lower(arc_law(spec).step)
    assert [o.name for o in ir.role(COMMAND)] == ["xv"]
    assert [o.name for o in ir.role(NEXT_STATE)] == list(ir.state.next_outputs) == [f"theta{i}_next" for i in range(1, 7)]
    assert len(ir.role(DIAGNOSTIC)) + 7 == len(ir.outputs)
    assert [b.bit for b in ir.status] == [1, 2, 4, 8, 16, 32]
    assert [n for n, _ in ir.fallback.outputs] == [o.name for o in ir.values]
