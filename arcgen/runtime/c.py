"""The C backend: the build's verified C compiled and called through ctypes."""

from __future__ import annotations

import ctypes
import re
import threading
from pathlib import Path

import numpy as np

from arcgen.codegen.files import MANIFEST

from arcgen.runtime.cache import load_library
from arcgen.runtime.checks import check_vector
from arcgen.runtime.interface import RuntimeBackendError, StepResult
from arcgen.runtime.manifest import Manifest
from arcgen.runtime.step import StepFunction


def row_start(size: int) -> str:
    """The start of row i of an array of `size` entries, as the batch shim writes it."""
    return "i" if size == 1 else f"{size} * i"


def _struct_fields(header: str, name: str) -> list[str] | None:
    """The field declarations `real a; real b[N];` of the header's `typedef struct {...} <name>;`."""
    found = re.search(rf"typedef struct \{{([^}}]*)\}} {name};", header)
    return None if found is None else [f.strip() for f in found.group(1).split(";") if f.strip()]


class CStep(StepFunction):
    backend = "c"

    def __init__(self, build_dir: Path, manifest: Manifest) -> None:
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


