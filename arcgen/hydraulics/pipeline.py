"""`arcgen build`: model file → symbolic law → intermediate form → every registered backend's files, atomically."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # not POSIX: writers are not serialised
    fcntl = None  # type: ignore[assignment]

from arcgen.codegen.backends import BACKENDS, resolve_options
from arcgen.codegen.files import MANIFEST
from arcgen.codegen.ir import LoweringError, StepDescription, StepIR, lower
from arcgen.hydraulics.model import ModelError, ModelSpec

BUILD_MARKER = "arcgen_build"  # the manifest key that makes a folder an arcgen build (a later build may replace it)
BUILD_FORMAT = 1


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


def write_folder(target: Path, files: dict[str, str | bytes]) -> Path:
    """Write `files` as the folder `target`, atomically: staged next to it, then swapped in.

    `target` is replaced only when it is an earlier arcgen build (`is_arcgen_build`); anything else
    there is refused with a `BuildFolderError` and left untouched. Writers of the same parent folder
    are serialised by an flock on it, and on Linux the swap is one renameat2(RENAME_EXCHANGE), so a
    reader of `target` always finds the old or the new build, never none.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with _locked(target.parent):
        _check_replaceable(target)  # before staging: a refused build writes nothing at all
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        for name, text in files.items():
            (staging / name).write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))
        os.chmod(staging, 0o755)
        with _locked(target.parent):
            _check_replaceable(target)
            _replace_dir(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


class BuildFolderError(RuntimeError):
    """An output folder that is not an earlier arcgen build; one line for the user."""


def is_arcgen_build(folder: Path) -> str | None:
    """None when `folder` is an arcgen build folder (so a new build may replace it), else the reason.

    An arcgen build: a real folder whose manifest carries BUILD_MARKER (or, written before the
    marker existed, names the folder and matches every file's sha256), holding nothing but regular
    files its manifest lists.
    """
    try:
        manifest_path = folder / MANIFEST
        if not manifest_path.is_file() or manifest_path.is_symlink():
            return f"it has no {MANIFEST}"
        data = json.loads(manifest_path.read_bytes())
    except (OSError, ValueError):
        return f"its {MANIFEST} is not an arcgen manifest"
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict):
        return f"its {MANIFEST} is not an arcgen manifest"
    for entry in sorted(os.listdir(folder)):
        path = folder / entry
        if entry != MANIFEST and (entry not in files or path.is_symlink() or not path.is_file()):
            return f"{entry} is not a file arcgen wrote there"
    if data.get(BUILD_MARKER) != BUILD_FORMAT:
        legacy = data.get("name") == folder.name and all(
            (folder / f).is_file() and hashlib.sha256((folder / f).read_bytes()).hexdigest() == h
            for f, h in files.items())
        if not legacy:
            return f"its {MANIFEST} was not written by arcgen"
    return None


def _check_replaceable(target: Path) -> None:
    if not os.path.lexists(target):
        return
    if target.is_symlink():
        reason = "it is a symbolic link"
    elif not target.is_dir():
        reason = "it is not a folder"
    else:
        reason = is_arcgen_build(target)
    if reason is not None:
        raise BuildFolderError(f"{target}: not replaced, it is not an earlier arcgen build ({reason}); "
                               "move it away or choose another output folder")


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """An exclusive flock on `folder` itself (no lock file), held by one writer at a time."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2(source: Path, dest: Path, flags: int) -> bool:
    """renameat2(2) through libc; False where it is unavailable (not Linux, old libc, a filesystem
    without the flag), so the caller falls back to plain renames."""
    if not sys.platform.startswith("linux"):
        return False
    function = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if function is None:
        return False
    function.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    function.restype = ctypes.c_int
    if function(_AT_FDCWD, os.fsencode(source), _AT_FDCWD, os.fsencode(dest), flags) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(dest))


def _replace_dir(new: Path, target: Path) -> None:
    """Swap `new` into place of `target`; afterwards `new` holds the old build (if any).

    Linux: one atomic exchange, a reader sees the old or the new build. Elsewhere two renames, with
    a moment without `target`. The caller holds the parent's lock.
    """
    if not os.path.lexists(target):
        if not _renameat2(new, target, _RENAME_NOREPLACE):
            os.rename(new, target)
        return
    if _renameat2(new, target, _RENAME_EXCHANGE):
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
