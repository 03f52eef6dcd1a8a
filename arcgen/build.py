"""`arcgen build`: model file → symbolic law → intermediate form → every registered backend's files, atomically."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from arcgen.backends import BACKENDS, resolve_options
from arcgen.ir import LoweringError, StepIR, lower
from arcgen.model import ModelError, ModelSpec
from arcgen.symbolic.arc import arc_law

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class BuildResult:
    path: Path
    ir: StepIR
    seconds: dict[str, float]  # derive, cse, render, write


def generate(spec: ModelSpec, precision: str = "double",
             fmu: int | None = None) -> tuple[StepIR, dict[str, bytes], dict[str, float]]:
    """All files of a build, in memory: {file name: bytes}, with the time of each stage.

    Every registered backend renders the same IR; `precision` is the option of that name of the
    backends that have one, `fmu` the `fmi` option (the FMU backend writes `<name>.fmu` of that
    FMI version; nothing without it)."""
    t0 = time.perf_counter()
    law = arc_law(spec)
    t1 = time.perf_counter()
    try:
        ir = lower(law.step)
    except LoweringError as exc:
        raise ModelError(str(exc)) from None
    t2 = time.perf_counter()
    files: dict[str, bytes] = {}
    rendered: dict[str, dict] = {}
    for backend in BACKENDS.values():
        options = resolve_options(backend, {"precision": precision, "fmi": str(fmu) if fmu else "none"})
        own = backend.render(ir, options)
        if not own:  # a target not asked for, e.g. the FMU without --fmu
            continue
        clash = sorted(set(own) & set(files))
        if clash:
            raise ValueError(f"backend {backend.name} writes {', '.join(clash)}, written already")
        files.update(own)
        rendered[backend.name] = {"files": sorted(own), "options": options}
    files[f"{ir.name}.ir.json"] = ir.to_json().encode()
    files[MANIFEST] = manifest(ir, precision, files, rendered)
    t3 = time.perf_counter()
    return ir, files, {"derive": t1 - t0, "cse": t2 - t1, "render": t3 - t2}


def manifest(ir: StepIR, precision: str, files: dict[str, bytes], backends: dict[str, dict]) -> bytes:
    """The machine-readable description of a build that the runtime reads: the step's interface
    (inputs with their sizes, outputs, state, constants, status bits) and each backend's files."""
    data = {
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
        "state": {"name": ir.state.name, "init": list(ir.state.init), "min": list(ir.state.min),
                  "max": list(ir.state.max), "next": list(ir.state.next_outputs)},
        "constants": {c.name: c.value for c in ir.constants},
        "status_bits": {b.name: b.bit for b in ir.status},
    }
    return (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()


def build(spec: ModelSpec, out_dir: str | Path = "generated", precision: str = "double",
          fmu: int | None = None) -> BuildResult:
    """Write `out_dir/<name>/` (with `<name>.fmu` of FMI `fmu` if given). All files appear at once or
    not at all: an earlier build of the same name is replaced only after the new one is complete."""
    ir, files, seconds = generate(spec, precision, fmu)
    t0 = time.perf_counter()
    target = write_folder(Path(out_dir) / ir.name, files)
    seconds["write"] = time.perf_counter() - t0
    return BuildResult(path=target, ir=ir, seconds=seconds)


def write_folder(target: Path, files: dict[str, str | bytes]) -> Path:
    """Write `files` as the folder `target`, atomically: staged next to it, then swapped in."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        for name, text in files.items():
            (staging / name).write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
        _replace_dir(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


def _replace_dir(new: Path, target: Path) -> None:
    """Swap `new` into place of `target` with renames, so a reader sees the old or the new build."""
    os.chmod(new, 0o755)
    if not target.exists():
        os.rename(new, target)
        return
    retired = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
    os.rename(target, retired / target.name)
    try:
        os.rename(new, target)
    except OSError:
        os.rename(retired / target.name, target)
        raise
    finally:
        shutil.rmtree(retired, ignore_errors=True)
