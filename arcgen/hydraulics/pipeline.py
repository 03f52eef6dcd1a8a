"""`arcgen build`: model file → symbolic law → intermediate form → every registered backend's files, atomically."""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arcgen.codegen.backends import BACKENDS, resolve_options
from arcgen.codegen.files import BUILD_FORMAT, BUILD_MARKER, MANIFEST, write_folder
from arcgen.codegen.ir import LoweringError, StepDescription, StepIR, lower
from arcgen.hydraulics.model import ModelError, ModelSpec



@dataclass(frozen=True)
class BuildResult:
    path: Path
    ir: StepIR
    seconds: dict[str, float]  # derive, cse, render, write (and loop check)
    loop: Any = None  # what the `loop_check` given returned (arcgen.sim.loopcheck.LoopCheck)


Law = Callable[[ModelSpec], StepDescription]
LoopCheck = Callable[[ModelSpec, Path], Any]  # the built folder's margins, with .as_json()


def controller_law(spec: ModelSpec) -> StepDescription:
    """The step a model file describes: the ARC of arcgen.hydraulics.arc (ARC_SPEC §2-§3)."""
    from arcgen.hydraulics.arc import arc_law

    return arc_law(spec).step


def generate(spec: ModelSpec, precision: str = "double", fmu: int | None = None, *, law: Law | None = None,
             **options: object) -> tuple[StepIR, dict[str, bytes], dict[str, float]]:
    """All files of a build, in memory: {file name: bytes}, with the time of each stage.

    `law` turns the model into the step's description (default `controller_law`). Every registered
    backend renders the same IR; `precision`, `fmu` (the command line's --precision, --fmu) and
    `options` are backend options by name: a backend takes those it declares or aliases
    (`arcgen.codegen.backends.resolve_options`); None is the default. A backend with a `compile` step (a
    binary, such as the FMU's) gets its rendered files compiled after rendering."""
    given = {key: str(value) for key, value in {**options, "precision": precision, "fmu": fmu}.items()
             if value is not None}
    t0 = time.perf_counter()
    step = (law or controller_law)(spec)
    t1 = time.perf_counter()
    try:
        ir = lower(step)
    except LoweringError as exc:
        raise ModelError(str(exc)) from None
    t2 = time.perf_counter()
    files: dict[str, bytes] = {}
    rendered: dict[str, dict] = {}
    for backend in BACKENDS.values():
        own_options = resolve_options(backend, given)
        own = backend.render(ir, own_options)
        if not own:  # a target not asked for, e.g. the FMU without --fmu
            continue
        compile_files = getattr(backend, "compile", None)
        if compile_files is not None:
            own = compile_files(own, own_options)
        clash = sorted(set(own) & set(files))
        if clash:
            raise ValueError(f"backend {backend.name} writes {', '.join(clash)}, written already")
        files.update(own)
        rendered[backend.name] = {"files": sorted(own), "options": own_options}
    files[f"{ir.name}.ir.json"] = ir.to_json().encode()
    files[MANIFEST] = manifest(ir, precision, files, rendered)
    t3 = time.perf_counter()
    return ir, files, {"derive": t1 - t0, "cse": t2 - t1, "render": t3 - t2}


def manifest(ir: StepIR, precision: str, files: dict[str, bytes], backends: dict[str, dict]) -> bytes:
    """The machine-readable description of a build that the runtime reads: the step's interface
    (inputs with their sizes, outputs, state, constants, status bits) and each backend's files."""
    data = {
        BUILD_MARKER: BUILD_FORMAT,
        "name": ir.name,
        "source": ir.source,
        "precision": precision,
        "files": {name: hashlib.sha256(data).hexdigest() for name, data in sorted(files.items())},
        "backends": backends,
        "ir_sha256": ir.digest(),
        "ops_before_cse": ir.ops_before_cse,
        "ops_after_cse": ir.ops_after_cse,
        "inputs": {g.name: list(g.entries) for g in ir.inputs},
        "outputs": [o.name for o in ir.values],
        **_states(ir),
        "constants": {c.name: c.value for c in ir.constants},
        "status_bits": {b.name: b.bit for b in ir.status},
    }
    return (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()


def _states(ir: StepIR) -> dict:
    """The manifest's states: `"state"` for a step of one (as before several existed), `"states"`."""
    states = [{"name": s.name, "init": list(s.init), "min": list(s.min), "max": list(s.max),
               "next": list(s.next_outputs)} for s in ir.states]
    return {"states": states} if len(states) > 1 else {"state": states[0] if states else None}


def build(spec: ModelSpec, out_dir: str | Path = "generated", precision: str = "double", fmu: int | None = None,
          loop_check: LoopCheck | None = None, *, law: Law | None = None, **options: object) -> BuildResult:
    """Write `out_dir/<name>/` with every backend's files (`fmu` 2 or 3 adds `<name>.fmu`; the
    options and `law` as for `generate`). All files appear at once or
    not at all: an earlier build of the same name is replaced only after the new one is complete.

    With `loop_check` (the command line's is arcgen.sim.loopcheck.check_build: the built step's margins
    at every corner), its result for the written build is recorded in the manifest as `loop_check`
    (informational: not hashed, read by no loader). The check is given, not imported: the pipeline
    knows the hydraulics and the generator, not the simulated rig that checks them."""
    ir, files, seconds = generate(spec, precision, fmu, law=law, **options)
    t0 = time.perf_counter()
    target = write_folder(Path(out_dir) / ir.name, files)
    seconds["write"] = time.perf_counter() - t0
    loop = None
    if loop_check is not None:
        t0 = time.perf_counter()
        loop = loop_check(spec, target)
        data = json.loads(files[MANIFEST])
        data["loop_check"] = loop.as_json()
        files[MANIFEST] = (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()
        write_folder(target, files)
        seconds["loop check"] = time.perf_counter() - t0
    return BuildResult(path=target, ir=ir, seconds=seconds, loop=loop)
