"""Load a build behind one interface: `arcgen.load(build_dir, backend="python" | "c")`.

The loader trusts nothing it reads: the manifest is validated key by key, every file a backend uses
is checked against the manifest's sha256 before it is used (the checked bytes are the ones
executed or compiled), and the C build's real type must be the manifest's `precision`. The
manifest itself has no hash, so nothing is sized or taken from it alone: its inputs must be
arcgen.interface's entries, its outputs, state, constants and status bits those of the build's IR
(`<name>.ir.json`, hashed), and the C code must declare the interface's array sizes; other keys
(such as `loop_check`) are informational and never read.

The C backend is compiled with the system compiler into a shared library, cached by the content
hash of its sources and flags in a private folder (0700, owned by the user). Each library has the
sha256 of its bytes stored beside it; the bytes are verified before `dlopen` (through the verified
file descriptor), and a missing, empty or corrupt entry is compiled again. Symbolic links at the
cache folder or an entry are refused. Every file the runtime reads (manifest, build files, cache
entries) is opened with O_NONBLOCK and must be a regular file: a FIFO planted at its path is refused
in one line, not waited on.

Both backends take `(ref, y, theta_hat)` in that order, like the generated module, and validate
them the same way (`check_vector`, `check_table`): one line naming the argument and its shape.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import math
import os
import re
import shlex
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import types
from numbers import Real
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from arcgen.build import MANIFEST
from arcgen.interface import REF_NAMES, THETA_NAMES, Y_NAMES
from arcgen.model import NAME_PATTERN

BACKENDS = ("python", "c")
C_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")
RESULT_OUTPUTS = ("xv", "xv_raw", "e1", "z2", "z3", "alpha2", "alpha3")
INPUT_ORDER = ("ref", "y", "theta_hat")
INTERFACE = {"ref": REF_NAMES, "y": Y_NAMES, "theta_hat": THETA_NAMES}  # the entries of each input
SHA256 = re.compile(r"[0-9a-f]{64}\Z")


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


# -- the manifest --------------------------------------------------------------------------------


class _Manifest:
    """The keys of a manifest the runtime relies on, each checked; `where` names the file."""

    def __init__(self, data: Any, where: str) -> None:
        self.where = where
        if not isinstance(data, dict):
            self._fail("", "not a JSON object")
        self.data = data
        self.name = self._get("name", str)
        if not NAME_PATTERN.match(self.name) or len(self.name) > 200:
            self._fail("name", f"{self.name[:60]!r} is not a C identifier ([a-z_][a-z0-9_]*)")
        self.precision = self._get("precision", str)
        if self.precision not in ("double", "float"):
            self._fail("precision", f"{self.precision[:20]!r} is neither 'double' nor 'float'")
        files = self._get("files", dict)
        for file, digest in files.items():
            if not isinstance(digest, str) or not SHA256.match(digest):
                self._fail(f"files.{file}", "not a sha256 in hex")
        self.files: dict[str, str] = files
        backends = self._get("backends", dict)
        self.backend_files: dict[str, list[str]] = {}
        for backend, entry in backends.items():
            listed = entry.get("files") if isinstance(entry, dict) else None
            if not isinstance(listed, list) or not all(isinstance(f, str) and f in files for f in listed):
                self._fail(f"backends.{backend}.files", "not a list of files the manifest lists")
            bad = next((f for f in listed if "/" in f or "\\" in f or f.startswith(".")), None)
            if bad is not None:
                self._fail(f"backends.{backend}.files", f"{bad[:60]!r} is not a plain file name")
            self.backend_files[backend] = listed
        inputs = self._get("inputs", dict)
        # The sizes are arcgen.interface's, never the manifest's: a manifest that lists other entries
        # is refused (the C code's arrays have the interface's sizes, checked in its header).
        for group in INPUT_ORDER:
            names = inputs.get(group)
            if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
                self._fail(f"inputs.{group}", "missing or not a list of entry names")
            if tuple(names) != INTERFACE[group]:
                expected = INTERFACE[group]
                got = f"{len(names)} entr{'y' if len(names) == 1 else 'ies'}"
                self._fail(f"inputs.{group}", f"expected the {len(expected)} entries {', '.join(expected)} of "
                                              f"arcgen.interface, got {got} that are not these")
        self.sizes: dict[str, int] = {group: len(INTERFACE[group]) for group in INPUT_ORDER}
        self.entries: dict[str, tuple[str, ...]] = dict(INTERFACE)
        outputs = self._get("outputs", list)
        if sorted(outputs) != sorted(RESULT_OUTPUTS) or outputs[0] != "xv":
            self._fail("outputs", f"expected xv first and the outputs {', '.join(RESULT_OUTPUTS)}")
        self.outputs: list[str] = outputs
        state = self._get("state", dict)
        n_theta = self.sizes["theta_hat"]
        self.state: dict[str, np.ndarray] = {}
        for key in ("init", "min", "max"):
            values = state.get(key)
            if (not isinstance(values, list) or len(values) != n_theta
                    or not all(map(_is_finite_real, values))):
                self._fail(f"state.{key}", f"missing or not {n_theta} finite numbers")
            self.state[key] = np.array(values, dtype=float)
        names = state.get("next")
        if not isinstance(names, list) or len(names) != n_theta or not all(isinstance(n, str) for n in names):
            self._fail("state.next", f"missing or not {n_theta} output names")
        self.next_names: tuple[str, ...] = tuple(names)
        constants = self._get("constants", dict)
        self.constants: dict[str, float] = {}
        for key in ("Ts", "xv_max", "stroke_min", "stroke_max"):
            value = constants.get(key)
            if not _is_finite_real(value):
                self._fail(f"constants.{key}", "missing or not a finite number")
            self.constants[key] = float(value)
        bits = self._get("status_bits", dict)
        if not all(isinstance(b, int) and not isinstance(b, bool) and b > 0 for b in bits.values()):
            self._fail("status_bits", "not a table of positive integers")
        self.status_bits: dict[str, int] = bits

    def check_ir(self, build_dir: Path) -> None:
        """Refuse a manifest whose interface differs from its build's IR (`<name>.ir.json`, verified
        against its sha256): the inputs, outputs, state, constants and status bits the runtime uses
        are then those of the hashed IR, whatever else the manifest holds (informational keys are
        left alone and never used)."""
        file = f"{self.name}.ir.json"
        if file not in self.files:
            self._fail("files", f"{file} is not listed (the IR the interface is checked against)")
        digest = self.data.get("ir_sha256", self.files[file])
        if digest != self.files[file]:
            self._fail("ir_sha256", f"not the sha256 of {file}")
        text = self.verified(build_dir, file)
        try:
            ir = json.loads(text)
            found = {
                "name": ir["name"],
                "inputs": {g["name"]: list(g["entries"]) for g in ir["inputs"]},
                "outputs": [o["name"] for o in ir["outputs"] if o["role"] in ("command", "diagnostic")],
                "state": {"name": ir["state"]["name"], "init": ir["state"]["init"], "min": ir["state"]["min"],
                          "max": ir["state"]["max"], "next": ir["state"]["next_outputs"]},
                "constants": {c["name"]: c["value"] for c in ir["constants"]},
                "status_bits": {b["name"]: b["bit"] for b in ir["status"]},
            }
        except (ValueError, TypeError, KeyError, AttributeError, RecursionError):
            raise RuntimeBackendError(f"{build_dir / file}: not the IR of an arcgen build") from None
        for key, value in found.items():
            claimed = self.data[key]
            if key == "state":
                claimed = {k: claimed.get(k) for k in value}
            if claimed != value:
                self._fail(key, f"does not match {file} (edited after the build?)")

    def _get(self, key: str, kind: type) -> Any:
        if key not in self.data:
            self._fail(key, "missing")
        value = self.data[key]
        if not isinstance(value, kind):
            self._fail(key, f"expected a {'JSON ' + {dict: 'object', list: 'list', str: 'string'}[kind]}")
        return value

    def _fail(self, key: str, problem: str) -> None:
        raise RuntimeBackendError(f"{self.where}: {key + ': ' if key else ''}{problem}")

    def files_of(self, backend: str, required: tuple[str, ...]) -> list[str]:
        """The files of `backend` (backends.<backend>.files), which must include `required`."""
        if backend not in self.backend_files:
            self._fail(f"backends.{backend}", "missing: the build has no files for this backend")
        listed = self.backend_files[backend]
        for file in required:
            if file not in listed:
                self._fail(f"backends.{backend}.files", f"{file} is not listed")
        return listed

    def verified(self, build_dir: Path, file: str) -> bytes:
        """The bytes of `file` of the build, after checking them against the manifest's sha256."""
        if file not in self.files:
            raise RuntimeBackendError(f"{self.where}: files: {file} is not listed")
        path = build_dir / file
        try:
            data = read_regular(path)
        except OSError as exc:
            raise RuntimeBackendError(f"{path}: cannot read ({exc.strerror})") from None
        if hashlib.sha256(data).hexdigest() != self.files[file]:
            raise RuntimeBackendError(f"{path}: does not match the sha256 in {MANIFEST} (edited after the build?)")
        return data


# Every file the runtime reads is opened with O_NONBLOCK: an open of a FIFO (or a read of a device)
# planted at its path would otherwise wait forever, before the regular-file check could refuse it.
_READ_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)


def _read_fd(fd: int, path: Path) -> bytes:
    """The bytes of the regular file open at `fd`; OSError for anything else (a FIFO, a device, a folder)."""
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        raise OSError(errno.EINVAL, "not a regular file", str(path))
    chunks = []
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
    return b"".join(chunks)


def read_regular(path: Path) -> bytes:
    """The bytes of the regular file at `path`, never blocking on a FIFO; OSError otherwise."""
    fd = os.open(path, _READ_FLAGS)
    try:
        return _read_fd(fd, path)
    finally:
        os.close(fd)


def read_manifest(build_dir: Path) -> _Manifest:
    """The checked manifest of a build folder, or a one-line RuntimeBackendError."""
    path = build_dir / MANIFEST
    try:
        data = json.loads(read_regular(path))
    except (OSError, ValueError, RecursionError):  # RecursionError: [[[...]]] nested too deep
        raise RuntimeBackendError(f"{build_dir}: not an arcgen build (no readable {MANIFEST})") from None
    manifest = _Manifest(data, str(path))
    manifest.check_ir(build_dir)
    return manifest


# -- argument checks, the same for every backend --------------------------------------------------

_FAST_REALS = frozenset({float, int, np.float64, np.float32, np.int64, np.int32})
_FLOATS = frozenset({float, np.float64, np.float32})  # already doubles (or exactly convertible)


def _is_real(value: object) -> bool:
    """A real number: int, float or a numpy real scalar; not bool, str, None or complex."""
    if type(value) in _FAST_REALS:
        return True
    return (isinstance(value, (Real, np.floating, np.integer))
            and not isinstance(value, (bool, np.bool_)))


def _is_finite_real(value: object) -> bool:
    """A real number a double holds finitely (an int such as 10**400 is not one)."""
    return _is_real(value) and _fits_a_double(value) and math.isfinite(value)  # type: ignore[arg-type]


def _shape_text(value: object) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    if isinstance(value, (str, bytes)) or value is None:
        return f"{type(value).__name__} {value!r:.40}"
    try:
        n = len(value)  # type: ignore[arg-type]
    except TypeError:
        return f"a {type(value).__name__}"
    return f"a {type(value).__name__} of {n} value{'s' if n != 1 else ''}"


def check_vector(value: object, name: str, size: int) -> tuple[float, ...]:
    """`value` as a tuple of exactly `size` real numbers (finite or not), or a one-line ValueError."""
    kind = type(value)
    if kind is tuple:
        values = value
    elif kind is list:
        values = tuple(value)  # type: ignore[arg-type]
    elif kind is np.ndarray:
        values = tuple(value.tolist()) if value.dtype.kind in "fiu" and value.ndim == 1 else ()  # type: ignore[union-attr]
    elif isinstance(value, (str, bytes)):
        values = ()
    else:
        try:
            values = tuple(value)  # type: ignore[arg-type]
        except TypeError:
            values = ()
    if len(values) == size:
        kinds = set(map(type, values))
        if kinds <= _FLOATS:
            return values  # type: ignore[return-value]
        if kinds <= _FAST_REALS or all(map(_is_real, values)):
            try:
                return tuple(map(float, values))
            except (OverflowError, ValueError, TypeError):  # 10**400, Fraction(10**400): no double holds it
                i, bad = next((i, v) for i, v in enumerate(values) if not _fits_a_double(v))
                raise ValueError(f"step: {name} must be {size} real numbers, got {_shape_text(value)} whose "
                                 f"entry {i} ({_number_text(bad)}) is beyond the range of a double") from None
    raise ValueError(f"step: {name} must be {size} real numbers, got {_shape_text(value)}")


def _fits_a_double(value: object) -> bool:
    try:
        float(value)  # type: ignore[arg-type]
    except (OverflowError, ValueError, TypeError):
        return False
    return True


def _number_text(value: object) -> str:
    """A short description of a number no double holds (an int's digits may be too many to print)."""
    if isinstance(value, int):
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    return f"a {type(value).__name__}"


def check_table(value: object, name: str, size: int) -> np.ndarray:
    """`value` as a float64 array of shape (N, size) (one row of `size` is N = 1), or a one-line ValueError."""
    expected = f"step_batch: {name} must be real numbers of shape (N, {size})"
    if isinstance(value, (str, bytes)) or value is None:
        raise ValueError(f"{expected}, got {_shape_text(value)}")
    if not isinstance(value, np.ndarray):
        try:
            objects = np.asarray(value, dtype=object)
        except ValueError:
            raise ValueError(f"{expected}, got rows of different lengths") from None
        flat = objects.ravel().tolist()
        if not set(map(type, flat)) <= _FAST_REALS:
            for v in flat:
                if isinstance(v, (list, tuple, np.ndarray)):
                    raise ValueError(f"{expected}, got rows of different lengths")
                if not _is_real(v):
                    raise ValueError(f"{expected}, got a value of type {type(v).__name__}")
        try:
            value = objects.astype(float) if objects.size else np.zeros(objects.shape)
        except (OverflowError, ValueError, TypeError):  # 10**400: an integer no double holds
            raise ValueError(f"{expected}, got a value beyond the range of a double") from None
    elif value.dtype.kind not in "fiu":
        raise ValueError(f"{expected}, got {_shape_text(value)}")
    if value.ndim == 1 and value.shape[0] == size:
        value = value[np.newaxis, :]
    if value.ndim != 2 or value.shape[1] != size:
        raise ValueError(f"{expected}, got {_shape_text(value)}")
    return np.ascontiguousarray(value, dtype=np.float64)


class StepFunction:
    """A generated controller step; `step` for one sample, `step_batch` for many rows at once.

    Both take `(ref, y, theta_hat)`: ref = (x1d, dx1d, ddx1d, dddx1d), y = (x1, x2, P1, P2),
    theta_hat = θ̂ of this sample (theta1..theta6); the sizes are arcgen.interface's (a manifest
    listing other inputs is refused); step_batch takes one row of each per evaluation.
    """

    backend = ""

    def __init__(self, build_dir: Path, manifest: _Manifest) -> None:
        self.build_dir = build_dir
        self.manifest = manifest.data
        self.name: str = manifest.name
        self.precision = manifest.precision
        self.sizes = manifest.sizes
        self.entries = manifest.entries  # the entry names of ref, y and theta_hat
        self.outputs = manifest.outputs
        self.next_names = manifest.next_names  # the names of theta_next's entries
        self.theta0 = manifest.state["init"]
        self.theta_min = manifest.state["min"]
        self.theta_max = manifest.state["max"]
        self.Ts: float = manifest.constants["Ts"]
        self.xv_max: float = manifest.constants["xv_max"]
        self.stroke = (manifest.constants["stroke_min"], manifest.constants["stroke_max"])
        self.status_bits: dict[str, int] = manifest.status_bits

    def _tables(self, ref: object, y: object, theta_hat: object) -> tuple[np.ndarray, ...]:
        sizes = self.sizes
        tables = (check_table(ref, "ref", sizes["ref"]), check_table(y, "y", sizes["y"]),
                  check_table(theta_hat, "theta_hat", sizes["theta_hat"]))
        rows = [t.shape[0] for t in tables]
        if len(set(rows)) != 1:
            raise ValueError(f"step_batch: ref, y and theta_hat must have the same number of rows, "
                             f"got {rows[0]}, {rows[1]} and {rows[2]}")
        return tables

    def step(self, ref, y, theta_hat) -> StepResult:
        raise NotImplementedError

    def step_batch(self, ref, y, theta_hat) -> StepResult:
        raise NotImplementedError


class PythonStep(StepFunction):
    """The Python backend: the build's verified module, executed.

    A float build's module computes in float (numpy.float32, see arcgen.backends.python.backend)
    with the literals, inward-rounded bounds and exact constant comparisons of the C float step, so
    the two backends of one build agree on the status bits and on non-finite and overflowing values:
    an input no float holds (x2 = 1e39, P1 = 1e300) is NONFINITE_INPUT in both, a value that
    overflows the float range inside the law (x2 = 1e19) NUMERIC_FAULT in both. Rounding the inputs
    to float here and computing in double would only cover the first. The module's PRECISION must
    be the manifest's (one without it, of an older arcgen, computes in double).
    """

    backend = "python"

    def __init__(self, build_dir: Path, manifest: _Manifest) -> None:
        super().__init__(build_dir, manifest)
        file = f"{self.name}.py"
        manifest.files_of("python", (file,))
        source = manifest.verified(build_dir, file)
        digest = hashlib.sha256(source).hexdigest()[:16]
        module = types.ModuleType(f"arcgen_generated_{self.name}_{digest}")
        module.__file__ = str(build_dir / file)
        try:
            exec(compile(source, module.__file__, "exec"), module.__dict__)  # the verified bytes
        except Exception as exc:  # noqa: BLE001 - any failure of a generated module is one line
            raise RuntimeBackendError(f"{build_dir / file}: cannot be loaded ({type(exc).__name__}: {exc})") from None
        if (getattr(module, "OUTPUTS", None) != tuple(manifest.outputs)
                or len(getattr(module, "THETA0", ())) != self.sizes["theta_hat"]):
            raise RuntimeBackendError(f"{build_dir / file}: its OUTPUTS and THETA0 are not those of {MANIFEST}")
        # The module computes in its PRECISION (a module without one, of an older arcgen, in double):
        # a float build's Python step must compute in float, as its C step does.
        precision = getattr(module, "PRECISION", "double")
        if precision != manifest.precision:
            raise RuntimeBackendError(f"{build_dir / MANIFEST}: precision: {manifest.precision!r} but {file} computes "
                                      f"in {str(precision)[:20]!r} (rebuild it with this arcgen)")
        self.module = module
        self._index = [manifest.outputs.index(o) for o in RESULT_OUTPUTS]

    def step(self, ref, y, theta_hat) -> StepResult:
        sizes = self.sizes
        r = self.module.step(check_vector(ref, "ref", sizes["ref"]), check_vector(y, "y", sizes["y"]),
                             check_vector(theta_hat, "theta_hat", sizes["theta_hat"]))
        return StepResult._make((*[r[i] for i in self._index], np.array(r[-2], dtype=float), r[-1]))

    def step_batch(self, ref, y, theta_hat) -> StepResult:
        *outputs, theta_next, status = self.module.step_batch(*self._tables(ref, y, theta_hat))
        return StepResult(*(np.asarray(outputs[i], dtype=np.float64) for i in self._index),
                          np.asarray(theta_next, dtype=np.float64), status)


class CStep(StepFunction):
    backend = "c"

    def __init__(self, build_dir: Path, manifest: _Manifest) -> None:
        super().__init__(build_dir, manifest)
        name = self.name
        files = manifest.files_of("c", (f"{name}.h", f"{name}.c", f"{name}_batch.c"))
        sources = {f: manifest.verified(build_dir, f).decode("utf-8", "replace") for f in files}
        header = sources[f"{name}.h"]
        real = re.search(rf"^typedef (double|float) {name}_real;$", header, re.M)
        if real is None:
            raise RuntimeBackendError(f"{build_dir / (name + '.h')}: no 'typedef double|float {name}_real;'")
        if real.group(1) != manifest.precision:
            raise RuntimeBackendError(f"{build_dir / MANIFEST}: precision: {manifest.precision!r} but "
                                      f"{name}.h declares {real.group(1)}")
        diag = re.search(rf"typedef struct \{{([^}}]*)\}} {name}_diag;", header)
        fields = [f.strip() for d in re.findall(rf"{name}_real ([a-z0-9_, ]+);", diag.group(1) if diag else "")
                  for f in d.split(",")]
        if sorted(fields) != sorted(manifest.outputs[1:]):
            raise RuntimeBackendError(f"{build_dir / (name + '.h')}: {name}_diag does not hold the outputs "
                                      f"{', '.join(manifest.outputs[1:])}")
        self._check_sizes(build_dir, sources, len(fields))
        self.dtype = np.float32 if manifest.precision == "float" else np.float64
        ctype = ctypes.c_float if manifest.precision == "float" else ctypes.c_double
        library, self.library_path = load_library(name, sources)
        # The scalar entry point, on preallocated buffers; PyDLL: a 100 ns call keeps the GIL.
        scalar = ctypes.PyDLL(library._name, handle=library._handle)
        # One buffer: ref | y | state (theta_hat in, theta_next out) | xv | diag, filled and read
        # with one slice each.
        n_in = self.sizes["ref"] + self.sizes["y"]
        n_theta = self.sizes["theta_hat"]
        self._buffer = (ctype * (n_in + n_theta + 1 + len(fields)))()
        self._n_in, self._n_theta = n_in, n_theta
        size = ctypes.sizeof(ctype)
        offsets = (n_in, 0, self.sizes["ref"], n_in + n_theta, n_in + n_theta + 1)  # state, ref, y, xv, diag
        self._step = getattr(scalar, f"{name}_step")  # (state*, ref*, y*, xv*, diag*) -> int
        self._step.restype = ctypes.c_int  # no argtypes: the byref arguments below are all it gets
        self._lock = threading.Lock()
        self._args = tuple(ctypes.byref(self._buffer, k * size) for k in offsets)
        self._diag_index = [fields.index(o) for o in RESULT_OUTPUTS[1:]]
        self._batch = getattr(library, f"{name}_batch")
        self._batch.restype = ctypes.c_int
        self._batch.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * 5
        self._out_index = [manifest.outputs.index(o) for o in RESULT_OUTPUTS]

    def _check_sizes(self, build_dir: Path, sources: dict[str, str], n_diag: int) -> None:
        """The array sizes the verified C code was written for must be the interface's, which size the
        buffers handed to it: the step's `ref[4]`, `y[4]` and `N_THETA`, the batch shim's row strides."""
        name, upper, sizes = self.name, self.name.upper(), self.sizes
        header, batch = sources[f"{name}.h"], sources[f"{name}_batch.c"]
        step = re.search(rf"\bint {name}_step\({name}_state \*s,\s*const {name}_real ref\[(\d+)\],"
                         rf"\s*const {name}_real y\[(\d+)\],", header)
        theta = re.search(rf"^#define {upper}_N_THETA (\d+)$", header, re.M)
        found = (int(step.group(1)) if step else None, int(step.group(2)) if step else None,
                 int(theta.group(1)) if theta else None)
        expected = (sizes["ref"], sizes["y"], sizes["theta_hat"])
        if found != expected or f"{name}_real theta_hat[{upper}_N_THETA];" not in header:
            raise RuntimeBackendError(
                f"{build_dir / (name + '.h')}: does not declare the step on ref[{expected[0]}], y[{expected[1]}] "
                f"and theta_hat[{expected[2]}] of arcgen.interface")
        strides = (f"&ref[{sizes['ref']} * i], &y[{sizes['y']} * i], &out[{1 + n_diag} * i]",
                   f"s.theta_hat[j] = theta_hat[({upper}_N_THETA * i) + j];",
                   f"theta_hat[({upper}_N_THETA * i) + j] = s.theta_hat[j];")
        if 1 + n_diag != len(self.outputs) or not all(text in batch for text in strides):
            raise RuntimeBackendError(f"{build_dir / (name + '_batch.c')}: its rows are not ref[{sizes['ref']}], "
                                      f"y[{sizes['y']}], theta_hat[{sizes['theta_hat']}] and "
                                      f"{len(self.outputs)} outputs")

    def step(self, ref, y, theta_hat) -> StepResult:
        sizes, buffer = self.sizes, self._buffer
        values = (check_vector(ref, "ref", sizes["ref"]) + check_vector(y, "y", sizes["y"])
                  + check_vector(theta_hat, "theta_hat", sizes["theta_hat"]))
        n_in, n_theta = self._n_in, self._n_theta
        with self._lock:  # the buffer is this object's: one call at a time
            buffer[:n_in + n_theta] = values
            status = self._step(*self._args)
            out = buffer[n_in:]
        diag = out[n_theta + 1:]
        return StepResult._make((out[n_theta], *[diag[i] for i in self._diag_index],
                                 np.array(out[:n_theta], dtype=np.float64), status))

    def step_batch(self, ref, y, theta_hat) -> StepResult:
        ref, y, theta = self._tables(ref, y, theta_hat)
        with np.errstate(over="ignore"):  # float build: a double beyond FLT_MAX becomes inf, status 1
            ref, y = np.ascontiguousarray(ref, dtype=self.dtype), np.ascontiguousarray(y, dtype=self.dtype)
            theta = np.array(theta, dtype=self.dtype, order="C")  # written in place: theta_next
        n = ref.shape[0]
        out = np.empty((n, len(self.outputs)), dtype=self.dtype)
        status = np.empty(n, dtype=np.intc)
        if n:
            self._batch(n, ref.ctypes.data, y.ctypes.data, theta.ctypes.data, out.ctypes.data,
                        status.ctypes.data)
        columns = out.astype(np.float64, copy=False).T
        return StepResult(*(columns[i] for i in self._out_index), theta.astype(np.float64, copy=False),
                          status.astype(np.int64))


# -- the compile cache ---------------------------------------------------------------------------


def cache_dir() -> Path:
    root = os.environ.get("ARCGEN_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "arcgen"
    return Path(root)


def compiler() -> list[str]:
    command = shlex.split(os.environ.get("CC", "cc"))
    if not command or shutil.which(command[0]) is None:
        raise RuntimeBackendError(
            f"no C compiler found (looked for {command[0] if command else 'cc'!r}); install gcc or clang, or set CC")
    return command


def _check_owned(st: os.stat_result, path: Path, what: str) -> None:
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise RuntimeBackendError(f"{path}: {what} owned by another user (uid {st.st_uid}); refusing to use it")
    if st.st_mode & 0o022:
        raise RuntimeBackendError(f"{path}: {what} is group- or world-writable; refusing to use it")


def private_cache_dir() -> Path:
    """The cache folder: created 0700, refused when it is a link, another user's or writable by others."""
    from arcgen.files import private_folder_problem

    path = cache_dir()
    problem = private_folder_problem(path)
    if problem is not None:
        raise RuntimeBackendError(f"{path}: not used as the compile cache: {problem}")
    if stat.S_IMODE(os.lstat(path).st_mode) != 0o700:
        os.chmod(path, 0o700)
    return path


def _read_entry(path: Path) -> tuple[int, bytes] | None:
    """(an open descriptor, its bytes) of a cache entry, None if absent; links and foreign files refused."""
    try:
        fd = os.open(path, _READ_FLAGS | getattr(os, "O_NOFOLLOW", 0))  # O_NONBLOCK: a FIFO does not block
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP or os.path.islink(path):
            raise RuntimeBackendError(f"{path}: a cache entry is a symbolic link; refusing to use it") from None
        raise RuntimeBackendError(f"{path}: cannot read the cache entry ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RuntimeBackendError(f"{path}: a cache entry is not a regular file; refusing to use it")
        _check_owned(st, path, "a cache entry")
        return fd, _read_fd(fd, path)
    except BaseException:
        os.close(fd)
        raise


def load_library(name: str, sources: dict[str, str]) -> tuple[ctypes.CDLL, Path]:
    """The shared library of a C build's sources, compiled once per content hash and verified."""
    cc = compiler()
    key = hashlib.sha256(json.dumps([cc, C_FLAGS, sorted(sources.items())]).encode()).hexdigest()[:20]
    cache = private_cache_dir()
    library, digest_file = cache / f"lib{name}-{key}.so", cache / f"lib{name}-{key}.sha256"
    for attempt in range(2):
        entry = _read_entry(library)
        if entry is not None:
            fd, data = entry
            try:
                stored = _read_entry(digest_file)
                if stored is not None:
                    os.close(stored[0])
                if stored is not None and data and stored[1].decode("ascii", "replace").strip() == hashlib.sha256(data).hexdigest():
                    return _dlopen(fd, library), library
            finally:
                os.close(fd)
        if attempt == 0:
            _compile(cc, name, sources, cache, library, digest_file)
    raise RuntimeBackendError(f"{library}: the compiled library does not match its sha256 after compiling")


# Libraries dlopen'ed through /proc/self/fd/N, by (device, inode): their descriptors stay open, as
# glibc knows a loaded library by that name and a reused number would alias a different file.
_LOADED: dict[tuple[int, int], tuple[int, ctypes.CDLL]] = {}


def _dlopen(fd: int, library: Path) -> ctypes.CDLL:
    """dlopen the verified descriptor itself (Linux), so the bytes checked are the bytes loaded."""
    st = os.fstat(fd)
    if (st.st_dev, st.st_ino) in _LOADED:
        return _LOADED[st.st_dev, st.st_ino][1]
    linux = sys.platform.startswith("linux") and os.path.isdir("/proc/self/fd")
    keep = os.dup(fd) if linux else -1
    try:
        handle = ctypes.CDLL(f"/proc/self/fd/{keep}" if linux else str(library))
    except OSError as exc:
        if keep >= 0:
            os.close(keep)
        raise RuntimeBackendError(f"{library}: cannot be loaded ({str(exc).splitlines()[0]})") from None
    _LOADED[st.st_dev, st.st_ino] = keep, handle
    return handle


def _compile(cc: list[str], name: str, sources: dict[str, str], cache: Path, library: Path, digest_file: Path) -> None:
    with tempfile.TemporaryDirectory(prefix=".arcgen-cc-", dir=cache) as tmp:
        for file, text in sources.items():
            Path(tmp, file).write_text(text)
        output = Path(tmp, library.name)
        command = [*cc, *C_FLAGS, "-o", library.name, *sorted(f for f in sources if f.endswith(".c")), "-lm"]
        result = subprocess.run(command, capture_output=True, text=True, cwd=tmp)
        if result.returncode != 0:
            first = (result.stderr.strip().splitlines() or ["(no message)"])[0]
            raise RuntimeBackendError(f"compiling {name}.c failed: {first}")
        os.chmod(output, 0o700)
        digest = Path(tmp, digest_file.name)
        digest.write_text(hashlib.sha256(output.read_bytes()).hexdigest() + "\n")
        os.chmod(digest, 0o600)
        os.replace(output, library)  # atomic: a concurrent loader sees the whole library or none
        os.replace(digest, digest_file)


def load(build_dir: str | Path, backend: str = "python") -> StepFunction:
    """The step function of a build directory (as written by `arcgen build`), checked against its manifest."""
    build_dir = Path(build_dir)
    if backend not in BACKENDS:
        raise RuntimeBackendError(f"unknown backend {backend!r} (use one of {', '.join(BACKENDS)})")
    manifest = read_manifest(build_dir)
    return PythonStep(build_dir, manifest) if backend == "python" else CStep(build_dir, manifest)
