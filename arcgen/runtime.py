"""Load a build behind one interface: `arcgen.load(build_dir, backend="python" | "c")`.

The runtime is generic over the step's interface: its input arrays (names, entries, units, sizes),
its outputs with their roles (one command, the diagnostics, the next states), its states (each an
input array with its initial value, bounds and next outputs), its constants and status bits are
read from the build's IR (`<name>.ir.json`, verified against its sha256), and the call signature
and the result type are built from them. A law with another diagnostic, input array or state
loads unchanged.

The loader trusts nothing it reads: the manifest is validated key by key, every file a backend uses
is checked against the manifest's sha256 before it is used (the checked bytes are the ones
executed or compiled), and the C build's real type must be the manifest's `precision`. The
manifest itself has no hash, so nothing is sized or taken from it alone: its inputs, outputs,
states, constants and status bits must be those of the build's IR, and the verified code must have
been written for the IR's sizes (the C header's array parameters, state and diagnostics, the batch
shim's strides, the Python module's arguments); other keys (such as `loop_check`) are
informational and never read.

The C backend is compiled with the system compiler into a shared library, cached by the content
hash of its sources and flags in a private folder (0700, owned by the user). Each library has the
sha256 of its bytes stored beside it; the bytes are verified before `dlopen` (through the verified
file descriptor), and a missing, empty or corrupt entry is compiled again. Symbolic links at the
cache folder or an entry are refused. Every file the runtime reads (manifest, build files, cache
entries) is opened with O_NONBLOCK and must be a regular file: a FIFO planted at its path is refused
in one line, not waited on.

Both backends take the IR's input arrays in its order, positionally or by name (`step(ref, y,
theta_hat)` for the ARC, like the generated module), and validate them the same way
(`check_vector`, `check_table`): one line naming the argument and its shape.
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import json
import keyword
import math
import operator
import os
import re
import stat
import subprocess
import sys
import tempfile
import threading
import types
from collections import namedtuple
from dataclasses import dataclass
from functools import lru_cache
from numbers import Real
from pathlib import Path
from typing import Any

import numpy as np

from arcgen.codegen.files import MANIFEST
from arcgen.codegen.cnames import NAME_PATTERN
from arcgen.codegen import toolchain
from arcgen.codegen.signature import InputGroup

BACKENDS = ("python", "c")
C_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")
INPUT_ORDER = ("ref", "y", "theta_hat")  # the ARC's arrays, for `arcgen eval`'s column groups
SHA256 = re.compile(r"[0-9a-f]{64}\Z")
IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
VALUE_ROLES = ("command", "diagnostic")  # the outputs a caller receives besides the next states


class RuntimeBackendError(RuntimeError):
    """A build that cannot be loaded; the message is one line for the user."""


class StepResult(tuple):
    """One evaluation (floats) or many (arrays, one entry per row): the base of every build's result
    type, a named tuple of the step's command and diagnostics (by name: `r.xv`, `r.e1`), each
    state's next value (`r.<base>_next`: `r.theta_next` for theta_hat, also `r.theta_hat_next`)
    and `r.status`."""

    __slots__ = ()
    _fields: tuple[str, ...] = ()


@lru_cache(maxsize=64)
def result_type(fields: tuple[str, ...], aliases: tuple[tuple[str, str], ...] = ()) -> type:
    """The `StepResult` subclass with these fields (one class per interface) and read-only aliases
    (alias, field)."""
    row = namedtuple("StepResultRow", fields)  # type: ignore[misc]
    extra = {alias: property(operator.itemgetter(fields.index(field)), doc=f"Alias of {field}.")
             for alias, field in aliases}
    return type("StepResult", (row, StepResult), {"__slots__": (), "__doc__": StepResult.__doc__, **extra})


@dataclass(frozen=True)
class StateArray:
    """A state the step carries: the input array `name`, its initial value and bounds, the outputs
    that are its next value, and the result field that holds them (`<base>_next`)."""

    name: str
    entries: tuple[str, ...]
    init: np.ndarray
    min: np.ndarray
    max: np.ndarray
    next: tuple[str, ...]

    @property
    def base(self) -> str:
        return self.name.removesuffix("_hat")

    @property
    def field(self) -> str:
        return f"{self.base}_next"


@dataclass(frozen=True)
class Interface:
    """The step's interface, read from the build's verified IR."""

    inputs: tuple[InputGroup, ...]
    outputs: tuple[tuple[str, str], ...]  # (name, role) of the command and the diagnostics, in row order
    states: tuple[StateArray, ...]
    constants: dict[str, float]
    status_bits: dict[str, int]

    @property
    def values(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.outputs)

    @property
    def command(self) -> str:
        return self.outputs[0][0]

    @property
    def fields(self) -> tuple[str, ...]:
        return (*self.values, *(s.field for s in self.states), "status")

    @property
    def aliases(self) -> tuple[tuple[str, str], ...]:
        """`<name>_next` for each state whose result field is `<base>_next` (theta_hat_next)."""
        fields = set(self.fields)
        return tuple((f"{s.name}_next", s.field) for s in self.states
                     if f"{s.name}_next" != s.field and f"{s.name}_next" not in fields)

    def state_of(self, name: str) -> StateArray | None:
        return next((s for s in self.states if s.name == name), None)


# -- the manifest --------------------------------------------------------------------------------


def _state_claims(data: dict) -> list | None:
    """The manifest's states: `"state"` (a step of one) or `"states"` (a step of several)."""
    if data.get("states") is not None:
        return data["states"] if isinstance(data["states"], list) else None
    state = data.get("state")
    return None if state is None else [state]


class _Manifest:
    """The keys of a manifest the runtime relies on, each checked; `where` names the file. The
    interface (`interface`, `sizes`, `entries`, ...) is that of the build's IR, set by `check_ir`."""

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
        for group, names in inputs.items():
            if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
                self._fail(f"inputs.{group}", "missing or not a list of entry names")
        outputs = self._get("outputs", list)
        if not outputs or not all(isinstance(o, str) for o in outputs):
            self._fail("outputs", "not a list of output names")
        key = "states" if data.get("states") is not None else "state"
        states = _state_claims(data)
        if states is None:
            self._fail(key, "missing")
        for state in states:
            if not isinstance(state, dict):
                self._fail(key, "expected a JSON object")
            for field in ("init", "min", "max"):
                values = state.get(field)
                if not isinstance(values, list) or not values or not all(map(_is_finite_real, values)):
                    self._fail(f"{key}.{field}", "missing or not a list of finite numbers")
            names = state.get("next")
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                self._fail(f"{key}.next", "missing or not a list of output names")
        constants = self._get("constants", dict)
        for name, value in constants.items():
            if not _is_finite_real(value):
                self._fail(f"constants.{name}", "missing or not a finite number")
        bits = self._get("status_bits", dict)
        if not all(isinstance(b, int) and not isinstance(b, bool) and b > 0 for b in bits.values()):
            self._fail("status_bits", "not a table of positive integers")

    def check_ir(self, build_dir: Path) -> None:
        """Read the interface from the build's IR (`<name>.ir.json`, verified against its sha256) and
        refuse a manifest whose interface differs from it: the inputs, outputs, states, constants and
        status bits the runtime uses are the hashed IR's, whatever else the manifest holds
        (informational keys are left alone and never used)."""
        file = f"{self.name}.ir.json"
        if file not in self.files:
            self._fail("files", f"{file} is not listed (the IR the interface is checked against)")
        digest = self.data.get("ir_sha256", self.files[file])
        if digest != self.files[file]:
            self._fail("ir_sha256", f"not the sha256 of {file}")
        text = self.verified(build_dir, file)
        try:
            ir = json.loads(text)
            interface = _interface_of(ir)
            states = [{"name": s.name, "init": s.init.tolist(), "min": s.min.tolist(), "max": s.max.tolist(),
                       "next": list(s.next)} for s in interface.states]
            state_key = "states" if "states" in ir else "state"  # as the IR and the manifest write them
            found = {
                "name": ir["name"],
                "inputs": {g.name: list(g.entries) for g in interface.inputs},
                "outputs": list(interface.values),
                state_key: states,
                "constants": interface.constants,
                "status_bits": interface.status_bits,
            }
        except (ValueError, TypeError, KeyError, AttributeError, IndexError, RecursionError):
            raise RuntimeBackendError(f"{build_dir / file}: not the IR of an arcgen build") from None
        claims = {key: self.data.get(key) for key in found}
        listed = _state_claims(self.data) if state_key in self.data else None
        claims[state_key] = None if listed is None or len(listed) != len(states) else [
            {k: s.get(k) for k in v} if isinstance(s, dict) else s for s, v in zip(listed, states)]
        for key, value in found.items():
            if claims[key] != value:
                self._fail(key, f"does not match {file} (edited after the build?)")
        self.interface = interface
        self.sizes: dict[str, int] = {g.name: g.size for g in interface.inputs}
        self.entries: dict[str, tuple[str, ...]] = {g.name: g.entries for g in interface.inputs}
        self.outputs: list[str] = list(interface.values)
        self.constants: dict[str, float] = interface.constants
        self.status_bits: dict[str, int] = interface.status_bits

    def _get(self, key: str, kind: type) -> Any:
        if key not in self.data or self.data[key] is None:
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


def _names(values: Any) -> tuple[str, ...]:
    """A non-empty list of distinct identifiers, or ValueError."""
    if not isinstance(values, list) or not values or not all(isinstance(v, str) and IDENTIFIER.match(v)
                                                             for v in values):
        raise ValueError("not a list of identifiers")
    if len(set(values)) != len(values):
        raise ValueError("repeated names")
    return tuple(values)


def _numbers(values: Any, size: int) -> np.ndarray:
    if not isinstance(values, list) or len(values) != size or not all(map(_is_finite_real, values)):
        raise ValueError("not finite numbers of the state's size")
    return np.array(values, dtype=float)


def _interface_of(ir: dict) -> Interface:
    """The interface of an IR's JSON, every part checked for consistency (ValueError otherwise):
    distinct identifiers, one command first among the values, each state an input array with an
    initial value and bounds of its size and as many next outputs, the next-state outputs those of
    the states in order, result fields that are distinct identifiers."""
    inputs = []
    for g in ir["inputs"]:
        entries = _names(g["entries"])
        units = g["units"]
        if not isinstance(units, list) or len(units) != len(entries) or not all(isinstance(u, str) for u in units):
            raise ValueError("units")
        inputs.append(InputGroup(str(g["name"]), entries, tuple(units), str(g.get("doc", ""))))
    _names([g.name for g in inputs])
    _names([e for g in inputs for e in g.entries])
    roles = [(o["name"], o["role"]) for o in ir["outputs"]]
    _names([n for n, _ in roles])
    values = tuple((n, r) for n, r in roles if r in VALUE_ROLES)
    if not values or values[0][1] != "command" or sum(r == "command" for _, r in values) != 1:
        raise ValueError("one command, first among the values")
    sizes = {g.name: g for g in inputs}
    listed = ir["states"] if "states" in ir else [] if ir["state"] is None else [ir["state"]]
    states = []
    for s in listed:
        group = sizes[s["name"]]
        if tuple(s["entries"]) != group.entries:
            raise ValueError("state entries")
        states.append(StateArray(group.name, group.entries, _numbers(s["init"], group.size),
                                 _numbers(s["min"], group.size), _numbers(s["max"], group.size),
                                 _names(s["next_outputs"])))
        if len(states[-1].next) != group.size:
            raise ValueError("next outputs")
    if not states:
        raise ValueError("no state")
    if tuple(n for n, r in roles if r == "next_state") != tuple(n for s in states for n in s.next):
        raise ValueError("next-state outputs")
    constants = {}
    for c in ir["constants"]:
        if not _is_finite_real(c["value"]):
            raise ValueError("constant")
        constants[str(c["name"])] = float(c["value"])
    bits = {str(b["name"]): b["bit"] for b in ir["status"]}
    if not all(isinstance(b, int) and not isinstance(b, bool) and b > 0 for b in bits.values()):
        raise ValueError("status bits")
    interface = Interface(tuple(inputs), values, tuple(states), constants, bits)
    fields = interface.fields
    if len(set(fields)) != len(fields) or any(keyword.iskeyword(f) or not IDENTIFIER.match(f) for f in fields):
        raise ValueError("result fields")
    return interface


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
    """A generated step; `step` for one sample, `step_batch` for many rows at once.

    Both take the step's input arrays (`input_names`, the IR's order), positionally or by name: for
    the ARC `(ref, y, theta_hat)`, ref = (x1d, dx1d, ddx1d, dddx1d), y = (x1, x2, P1, P2),
    theta_hat = θ̂ of this sample; step_batch takes one row of each per evaluation. Both return a
    `StepResult` of this build's fields (`result_fields`): the command and the diagnostics, each
    state's next value `<base>_next` (`theta_next` for theta_hat) and `status`. Every size, name and
    bound is the build's verified IR's: `inputs`, `sizes`, `entries`, `units`, `outputs` (the
    command, then the diagnostics), `roles`, `states` (each with `init`, `min`, `max`, `next`),
    `constants`, `status_bits`. For the ARC's callers: `theta0`, `theta_min`, `theta_max` are the
    first state's, and `Ts`, `xv_max`, `stroke` the constants of those names (None where the step
    has none).
    """

    backend = ""

    def __init__(self, build_dir: Path, manifest: _Manifest) -> None:
        interface = manifest.interface
        self.build_dir = build_dir
        self.manifest = manifest.data
        self.name: str = manifest.name
        self.precision = manifest.precision
        self.interface = interface
        self.inputs = interface.inputs
        self.input_names: tuple[str, ...] = tuple(g.name for g in interface.inputs)
        self.sizes = manifest.sizes  # every input array's size, by name
        self.entries = manifest.entries  # every input array's entry names, by name
        self.units = {g.name: g.units for g in interface.inputs}
        self.outputs = manifest.outputs  # the command, then the diagnostics
        self.roles = dict(interface.outputs)
        self.command: str = interface.command
        self.states = interface.states
        self.next_names = tuple(n for s in interface.states for n in s.next)  # the next states' entries
        self.result_fields = interface.fields
        self.result_type = result_type(interface.fields, interface.aliases)
        self._make = self.result_type._make
        self._checks = tuple((g.name, g.size) for g in interface.inputs)
        first = interface.states[0]  # θ̂ of the ARC: its initial value and bounds
        self.theta0 = first.init
        self.theta_min = first.min
        self.theta_max = first.max
        self.constants = manifest.constants
        self.Ts: float | None = self.constants.get("Ts")
        self.xv_max: float | None = self.constants.get("xv_max")
        ends = (self.constants.get("stroke_min"), self.constants.get("stroke_max"))
        self.stroke = None if None in ends else ends
        self.status_bits: dict[str, int] = manifest.status_bits

    def initial_states(self, rows: int | None = None) -> dict[str, np.ndarray]:
        """Each state's initial value by the state's name (`rows` rows of it, for step_batch): with
        the plain arrays, the arguments of a first call, `step(ref, y, **step.initial_states())`."""
        if rows is None:
            return {s.name: s.init.copy() for s in self.states}
        return {s.name: np.tile(s.init, (rows, 1)) for s in self.states}

    def next_states(self, result: StepResult) -> dict[str, np.ndarray]:
        """Each state's next value in a result, by the state's name: the states of the next call."""
        return {s.name: getattr(result, s.field) for s in self.states}

    def _arrays(self, method: str, args: tuple, named: dict) -> tuple:
        """The arrays of a call in the IR's order, from positional and keyword arguments."""
        names = self.input_names
        if not named and len(args) == len(names):
            return args
        if not args and len(named) == len(names) and all(n in named for n in names):
            return tuple([named[n] for n in names])
        if len(args) > len(names):
            raise TypeError(f"{method}() takes the {len(names)} arrays {', '.join(names)}, got {len(args)}")
        values = dict(zip(names, args))
        for key, value in named.items():
            if key not in names:
                raise TypeError(f"{method}() got an unexpected array {key!r} (the step takes {', '.join(names)})")
            if key in values:
                raise TypeError(f"{method}() got the array {key!r} twice")
            values[key] = value
        missing = [n for n in names if n not in values]
        if missing:
            raise TypeError(f"{method}() missing the array{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        return tuple(values[n] for n in names)

    def _vectors(self, arrays: tuple) -> list[tuple[float, ...]]:
        return [check_vector(a, name, size) for a, (name, size) in zip(arrays, self._checks)]

    def _tables(self, arrays: tuple) -> tuple[np.ndarray, ...]:
        tables = tuple(check_table(a, g.name, g.size) for a, g in zip(arrays, self.inputs))
        rows = [t.shape[0] for t in tables]
        if len(set(rows)) != 1:
            names = self.input_names
            listed = f"{', '.join(names[:-1])} and {names[-1]}" if len(names) > 1 else names[0]
            counts = f"{', '.join(map(str, rows[:-1]))} and {rows[-1]}" if len(rows) > 1 else str(rows[0])
            raise ValueError(f"step_batch: {listed} must have the same number of rows, got {counts}")
        return tables

    def step(self, *arrays, **named) -> StepResult:
        raise NotImplementedError

    def step_batch(self, *arrays, **named) -> StepResult:
        raise NotImplementedError


class PythonStep(StepFunction):
    """The Python backend: the build's verified module, executed.

    A float build's module computes in float (numpy.float32, see arcgen.codegen.backends.python.backend)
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
        # The module must have been written for the IR's interface: its outputs, each state's
        # initial value, its arguments and the entries it unpacks them into.
        entries = ", ".join(e for g in self.inputs for e in g.entries)
        code = getattr(module.step, "__code__", None)
        if (getattr(module, "OUTPUTS", None) != tuple(self.outputs)
                or any(len(getattr(module, f"{s.base.upper()}0", ())) != len(s.entries) for s in self.states)
                or code is None or code.co_varnames[:code.co_argcount] != self.input_names
                or f"\n    {entries} = ".encode() not in source):
            raise RuntimeBackendError(f"{build_dir / file}: its OUTPUTS, state and arguments are not those of "
                                      f"{self.name}.ir.json")
        # The module computes in its PRECISION (a module without one, of an older arcgen, in double):
        # a float build's Python step must compute in float, as its C step does.
        precision = getattr(module, "PRECISION", "double")
        if precision != manifest.precision:
            raise RuntimeBackendError(f"{build_dir / MANIFEST}: precision: {manifest.precision!r} but {file} computes "
                                      f"in {str(precision)[:20]!r} (rebuild it with this arcgen)")
        self.module = module
        self._n_values = len(self.outputs)

    def step(self, *arrays, **named) -> StepResult:
        r = self.module.step(*self._vectors(self._arrays("step", arrays, named)))
        n = self._n_values
        return self._make((*r[:n], *[np.array(s, dtype=float) for s in r[n:-1]], r[-1]))

    def step_batch(self, *arrays, **named) -> StepResult:
        r = self.module.step_batch(*self._tables(self._arrays("step_batch", arrays, named)))
        return self.result_type._make((*(np.asarray(v, dtype=np.float64) for v in r[:-1]), r[-1]))


def row_start(size: int) -> str:
    """The start of row i of an array of `size` entries, as the batch shim writes it."""
    return "i" if size == 1 else f"{size} * i"


def _struct_fields(header: str, name: str) -> list[str] | None:
    """The field declarations `real a; real b[N];` of the header's `typedef struct {...} <name>;`."""
    found = re.search(rf"typedef struct \{{([^}}]*)\}} {name};", header)
    return None if found is None else [f.strip() for f in found.group(1).split(";") if f.strip()]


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
        diag = [f"{name}_real {o}" for o in self.outputs[1:]]
        if _struct_fields(header, f"{name}_diag") != diag:
            raise RuntimeBackendError(f"{build_dir / (name + '.h')}: {name}_diag does not hold the outputs "
                                      f"{', '.join(self.outputs[1:])}")
        self._check_sizes(build_dir, sources)
        self.dtype = np.float32 if manifest.precision == "float" else np.float64
        ctype = ctypes.c_float if manifest.precision == "float" else ctypes.c_double
        library, self.library_path = load_library(name, sources)
        # The scalar entry point, on preallocated buffers; PyDLL: a 100 ns call keeps the GIL.
        scalar = ctypes.PyDLL(library._name, handle=library._handle)
        # One buffer: the plain arrays | the states (in: this sample's, out: the next's, as the
        # state struct lays them out: arrays of one type, no padding) | the command | diag, filled
        # and read with one slice each.
        arguments = [i for i, g in enumerate(self.inputs) if self.interface.state_of(g.name) is None]
        carried = [i for i, g in enumerate(self.inputs) if self.interface.state_of(g.name) is not None]
        self._order = (*arguments, *carried)  # the arrays in the buffer's order
        self._in_order = self._order == tuple(range(len(self.inputs)))
        n_args = sum(self.inputs[i].size for i in arguments)
        n_state = sum(self.inputs[i].size for i in carried)
        self._buffer = (ctype * (n_args + n_state + len(self.outputs)))()
        self._n_args, self._n_state = n_args, n_state
        self._state_slices = []
        start = 0
        for s in self.states:
            self._state_slices.append((start, start + len(s.entries)))
            start += len(s.entries)
        size = ctypes.sizeof(ctype)
        starts = np.cumsum([0] + [self.inputs[i].size for i in arguments])
        offsets = (n_args, *starts[:-1], n_args + n_state, n_args + n_state + 1)  # state, arrays, command, diag
        self._step = getattr(scalar, f"{name}_step")  # (state*, arrays*..., command*, diag*) -> int
        self._step.restype = ctypes.c_int  # no argtypes: the byref arguments below are all it gets
        self._lock = threading.Lock()
        self._args = tuple(ctypes.byref(self._buffer, int(k) * size) for k in offsets)
        self._batch = getattr(library, f"{name}_batch")
        self._batch.restype = ctypes.c_int
        self._batch.argtypes = [ctypes.c_int] + [ctypes.c_void_p] * (len(self.inputs) + 2)

    def _check_sizes(self, build_dir: Path, sources: dict[str, str]) -> None:
        """The array sizes the verified C code was written for must be the IR's, which size the
        buffers handed to it: the step's array parameters, the state struct (each state `real
        name[<NAME>_N_<BASE>]`, the macro the state's size), the diag struct, and the batch shim's
        parameters and row strides."""
        name, upper, interface = self.name, self.name.upper(), self.interface
        header, batch = sources[f"{name}.h"], sources[f"{name}_batch.c"]
        real = f"{name}_real"
        arrays = [g for g in self.inputs if interface.state_of(g.name) is None]
        macros = {s.name: f"{upper}_N_{s.base.upper()}" for s in self.states}
        parameters = r",\s*".join(rf"const {real} {g.name}\[{g.size}\]" for g in arrays)
        step = re.search(rf"\bint {name}_step\({name}_state \*s,\s*{parameters},\s*{real} \*{self.command},"
                         rf"\s*{name}_diag \*diag\);", header)
        defined = {s.name: re.search(rf"^#define {macros[s.name]} (\d+)$", header, re.M) for s in self.states}
        fields = [f"{real} {s.name}[{macros[s.name]}]" for s in self.states]
        described = ", ".join(f"{g.name}[{g.size}]" for g in self.inputs)
        if (step is None or _struct_fields(header, f"{name}_state") != fields
                or any(d is None or int(d.group(1)) != len(s.entries) for s, d in zip(self.states, defined.values()))):
            raise RuntimeBackendError(f"{build_dir / (name + '.h')}: does not declare the step on {described} "
                                      f"of {name}.ir.json")
        n_out = len(self.outputs)
        signature = re.search(rf"\bint {name}_batch\(int n, " + r",\s*".join(
            [rf"const {real} \*{g.name}" for g in arrays] + [rf"{real} \*{s.name}" for s in self.states]
            + [rf"{real} \*out", r"int \*status"]) + r"\)\n\{", batch)
        strides = [f"&{g.name}[{row_start(g.size)}]" for g in arrays] + [f"&out[{row_start(n_out)}]"]
        for s in self.states:  # a state of one entry is copied without a loop (no multiplication by 1)
            one = len(s.entries) == 1
            strides.append(f"s.{s.name}[0] = {s.name}[i];" if one else
                           f"s.{s.name}[j] = {s.name}[({macros[s.name]} * i) + j];")
            strides.append(f"{s.name}[i] = s.{s.name}[0];" if one else
                           f"{s.name}[({macros[s.name]} * i) + j] = s.{s.name}[j];")
        if signature is None or not all(text in batch for text in strides):
            raise RuntimeBackendError(f"{build_dir / (name + '_batch.c')}: its rows are not {described} and "
                                      f"{n_out} outputs")

    def step(self, *arrays, **named) -> StepResult:
        if named or len(arrays) != len(self._checks):
            arrays = self._arrays("step", arrays, named)
        values: tuple[float, ...] = ()
        if self._in_order:  # the states are the last arrays, as the buffer holds them
            for value, (name, size) in zip(arrays, self._checks):
                values += check_vector(value, name, size)
        else:
            vectors = self._vectors(arrays)
            for i in self._order:
                values += vectors[i]
        buffer, n_args, n_state = self._buffer, self._n_args, self._n_state
        with self._lock:  # the buffer is this object's: one call at a time
            buffer[:n_args + n_state] = values
            status = self._step(*self._args)
            out = buffer[n_args:]
        states = [np.array(out[a:b], dtype=np.float64) for a, b in self._state_slices]
        return self._make((*out[n_state:], *states, status))

    def step_batch(self, *arrays, **named) -> StepResult:
        tables = self._tables(self._arrays("step_batch", arrays, named))
        with np.errstate(over="ignore"):  # float build: a double beyond FLT_MAX becomes inf, status 1
            # the plain arrays read-only, the states written in place: their next values
            ordered = [np.ascontiguousarray(tables[i], dtype=self.dtype) if self.interface.state_of(g.name) is None
                       else np.array(tables[i], dtype=self.dtype, order="C")
                       for i, g in ((i, self.inputs[i]) for i in self._order)]
        n = ordered[0].shape[0]
        out = np.empty((n, len(self.outputs)), dtype=self.dtype)
        status = np.empty(n, dtype=np.intc)
        if n:
            self._batch(n, *(a.ctypes.data for a in ordered), out.ctypes.data, status.ctypes.data)
        columns = out.astype(np.float64, copy=False).T
        states = ordered[len(ordered) - len(self.states):]
        return self.result_type._make((*columns, *(s.astype(np.float64, copy=False) for s in states),
                                       status.astype(np.int64)))


# -- the compile cache ---------------------------------------------------------------------------


def cache_dir() -> Path:
    root = os.environ.get("ARCGEN_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "arcgen"
    return Path(root)


def compiler() -> list[str]:
    """arcgen.codegen.toolchain's compiler; its absence is a RuntimeBackendError of the same line."""
    try:
        return toolchain.compiler()
    except toolchain.NoCompiler as exc:
        raise RuntimeBackendError(str(exc)) from None


def _check_owned(st: os.stat_result, path: Path, what: str) -> None:
    if hasattr(os, "geteuid") and st.st_uid != os.geteuid():
        raise RuntimeBackendError(f"{path}: {what} owned by another user (uid {st.st_uid}); refusing to use it")
    if st.st_mode & 0o022:
        raise RuntimeBackendError(f"{path}: {what} is group- or world-writable; refusing to use it")


def private_cache_dir() -> Path:
    """The cache folder: created 0700, refused when it is a link, another user's or writable by others."""
    from arcgen.codegen.files import private_folder_problem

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


def load_library(name: str, sources: dict[str, str], flags: tuple[str, ...] = ()) -> tuple[ctypes.CDLL, Path]:
    """The shared library of a C build's sources, compiled once per content hash and verified;
    `flags`: compiler flags after C_FLAGS (the compiled loop's optimisation)."""
    cc = compiler()
    key = hashlib.sha256(json.dumps([cc, [*C_FLAGS, *flags], sorted(sources.items())]).encode()).hexdigest()[:20]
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
            _compile(cc, name, sources, cache, library, digest_file, flags)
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


def _compile(cc: list[str], name: str, sources: dict[str, str], cache: Path, library: Path, digest_file: Path,
             flags: tuple[str, ...] = ()) -> None:
    with tempfile.TemporaryDirectory(prefix=".arcgen-cc-", dir=cache) as tmp:
        for file, text in sources.items():
            Path(tmp, file).write_text(text)
        output = Path(tmp, library.name)
        command = [*cc, *C_FLAGS, *flags, "-o", library.name, *sorted(f for f in sources if f.endswith(".c")), "-lm"]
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
