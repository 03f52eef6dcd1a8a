"""Load a build behind one interface: `arcgen.load(build_dir, backend="python" | "c")`.

The C backend is compiled with the system compiler into a shared library, cached by the content
hash of its sources and flags, and called through ctypes.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from arcgen.build import MANIFEST
from arcgen.render import render

BACKENDS = ("python", "c")
C_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")


class RuntimeBackendError(RuntimeError):
    """A build that cannot be loaded; the message is one line for the user."""


class StepResult(NamedTuple):
    """One evaluation (floats) or many (arrays, one entry per row)."""

    xv: float | np.ndarray
    xv_raw: float | np.ndarray
    e1: float | np.ndarray
    z2: float | np.ndarray
    z3: float | np.ndarray
    alpha2: float | np.ndarray
    alpha3: float | np.ndarray
    theta_next: np.ndarray
    status: int | np.ndarray


class StepFunction:
    """A generated controller step; `step` for one sample, `step_batch` for many rows at once."""

    backend = ""

    def __init__(self, build_dir: Path, manifest: dict) -> None:
        self.build_dir = build_dir
        self.manifest = manifest
        self.name: str = manifest["name"]
        state = manifest["state"]
        self.theta0 = np.array(state["init"], dtype=float)
        self.theta_min = np.array(state["min"], dtype=float)
        self.theta_max = np.array(state["max"], dtype=float)
        constants = manifest["constants"]
        self.Ts: float = constants["Ts"]
        self.xv_max: float = constants["xv_max"]
        self.stroke = (constants["stroke_min"], constants["stroke_max"])
        self.status_bits: dict[str, int] = manifest["status_bits"]

    def step(self, theta_hat, ref, y) -> StepResult:
        raise NotImplementedError

    def step_batch(self, theta_hat, ref, y) -> StepResult:
        raise NotImplementedError


class PythonStep(StepFunction):
    backend = "python"

    def __init__(self, build_dir: Path, manifest: dict) -> None:
        super().__init__(build_dir, manifest)
        path = build_dir / f"{self.name}.py"
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        spec = importlib.util.spec_from_file_location(f"arcgen_generated_{self.name}_{digest}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        self.module = module

    def step(self, theta_hat, ref, y) -> StepResult:
        *outputs, theta_next, status = self.module.step(tuple(ref), tuple(y), tuple(theta_hat))
        return StepResult(*outputs, np.array(theta_next, dtype=float), status)

    def step_batch(self, theta_hat, ref, y) -> StepResult:
        *outputs, theta_next, status = self.module.step_batch(
            np.atleast_2d(ref), np.atleast_2d(y), np.atleast_2d(theta_hat))
        return StepResult(*outputs, theta_next, status)


class CStep(StepFunction):
    backend = "c"

    def __init__(self, build_dir: Path, manifest: dict) -> None:
        super().__init__(build_dir, manifest)
        self.dtype = np.float32 if manifest["precision"] == "float" else np.float64
        self.n_out = len(manifest["outputs"])
        self.library_path = compile_library(build_dir, manifest)
        library = ctypes.CDLL(str(self.library_path))
        self._batch = getattr(library, f"{self.name}_batch")
        self._batch.restype = ctypes.c_int
        self._batch.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 5

    def step(self, theta_hat, ref, y) -> StepResult:
        result = self.step_batch([theta_hat], [ref], [y])
        return StepResult(*(float(v[0]) for v in result[:7]), result.theta_next[0], int(result.status[0]))

    def step_batch(self, theta_hat, ref, y) -> StepResult:
        ref = np.ascontiguousarray(np.atleast_2d(ref), dtype=self.dtype)
        y = np.ascontiguousarray(np.atleast_2d(y), dtype=self.dtype)
        theta = np.array(np.atleast_2d(theta_hat), dtype=self.dtype, order="C")
        n = ref.shape[0]
        if ref.shape != (n, 4) or y.shape != (n, 4) or theta.shape != (n, len(self.theta0)):
            raise ValueError("step_batch needs ref (N, 4), y (N, 4) and theta_hat (N, 6)")
        out = np.empty((n, self.n_out), dtype=self.dtype)
        status = np.empty(n, dtype=np.intc)
        self._batch(n, ref.ctypes.data, y.ctypes.data, theta.ctypes.data, out.ctypes.data, status.ctypes.data)
        outputs = out.astype(float).T
        return StepResult(*outputs, theta.astype(float), status.astype(np.int64))


def cache_dir() -> Path:
    root = os.environ.get("ARCGEN_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "arcgen"
    return Path(root)


def compiler() -> list[str]:
    command = shlex.split(os.environ.get("CC", "cc"))
    if not command or shutil.which(command[0]) is None:
        raise RuntimeBackendError(
            f"no C compiler found (looked for {command[0] if command else 'cc'!r}); install gcc or clang, or set CC")
    return command


def compile_library(build_dir: Path, manifest: dict) -> Path:
    """The shared library of a C build, compiled once per content hash."""
    name = manifest["name"]
    sources = {f"{name}.c": (build_dir / f"{name}.c").read_text(), f"{name}.h": (build_dir / f"{name}.h").read_text()}
    sources[f"{name}_batch.c"] = render("c/batch.c.j2", {"name": name, "n_theta": len(manifest["state"]["init"]),
                                                         "outputs": manifest["outputs"],
                                                         "template": "c/batch.c.j2"})
    cc = compiler()
    key = hashlib.sha256(json.dumps([cc, C_FLAGS, sorted(sources.items())]).encode()).hexdigest()[:20]
    library = cache_dir() / f"lib{name}-{key}.so"
    if library.exists():
        return library
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="arcgen-cc-") as tmp:
        for file, text in sources.items():
            Path(tmp, file).write_text(text)
        output = Path(tmp, library.name)
        command = [*cc, *C_FLAGS, "-o", str(output), f"{tmp}/{name}.c", f"{tmp}/{name}_batch.c", "-lm"]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            first = (result.stderr.strip().splitlines() or ["(no message)"])[0]
            raise RuntimeBackendError(f"compiling {name}.c failed: {first}")
        os.replace(output, library)  # atomic: a concurrent loader sees the whole library or none
    return library


def load(build_dir: str | Path, backend: str = "python") -> StepFunction:
    """The step function of a build directory (as written by `arcgen build`)."""
    build_dir = Path(build_dir)
    if backend not in BACKENDS:
        raise RuntimeBackendError(f"unknown backend {backend!r} (use one of {', '.join(BACKENDS)})")
    try:
        manifest = json.loads((build_dir / MANIFEST).read_text())
    except (OSError, ValueError):
        raise RuntimeBackendError(f"{build_dir}: not an arcgen build (no readable {MANIFEST})") from None
    return PythonStep(build_dir, manifest) if backend == "python" else CStep(build_dir, manifest)
