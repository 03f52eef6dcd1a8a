"""The build's manifest, checked key by key, and the regular-file reads that never block."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import stat
from pathlib import Path
from typing import Any


from arcgen.codegen.files import MANIFEST
from arcgen.codegen.cnames import NAME_PATTERN

from arcgen.runtime.checks import is_finite_real
from arcgen.runtime.interface import RuntimeBackendError, interface_of


SHA256 = re.compile(r"[0-9a-f]{64}\Z")


def _state_claims(data: dict) -> list | None:
    """The manifest's states: `"state"` (a step of one) or `"states"` (a step of several)."""
    if data.get("states") is not None:
        return data["states"] if isinstance(data["states"], list) else None
    state = data.get("state")
    return None if state is None else [state]


class Manifest:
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
                if not isinstance(values, list) or not values or not all(map(is_finite_real, values)):
                    self._fail(f"{key}.{field}", "missing or not a list of finite numbers")
            names = state.get("next")
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                self._fail(f"{key}.next", "missing or not a list of output names")
        constants = self._get("constants", dict)
        for name, value in constants.items():
            if not is_finite_real(value):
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
            interface = interface_of(ir)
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



# Every file the runtime reads is opened with O_NONBLOCK: an open of a FIFO (or a read of a device)
# planted at its path would otherwise wait forever, before the regular-file check could refuse it.
READ_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)


def read_fd(fd: int, path: Path) -> bytes:
    """The bytes of the regular file open at `fd`; OSError for anything else (a FIFO, a device, a folder)."""
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        raise OSError(errno.EINVAL, "not a regular file", str(path))
    chunks = []
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
    return b"".join(chunks)


def read_regular(path: Path) -> bytes:
    """The bytes of the regular file at `path`, never blocking on a FIFO; OSError otherwise."""
    fd = os.open(path, READ_FLAGS)
    try:
        return read_fd(fd, path)
    finally:
        os.close(fd)


def read_manifest(build_dir: Path) -> Manifest:
    """The checked manifest of a build folder, or a one-line RuntimeBackendError."""
    path = build_dir / MANIFEST
    try:
        data = json.loads(read_regular(path))
    except (OSError, ValueError, RecursionError):  # RecursionError: [[[...]]] nested too deep
        raise RuntimeBackendError(f"{build_dir}: not an arcgen build (no readable {MANIFEST})") from None
    manifest = Manifest(data, str(path))
    manifest.check_ir(build_dir)
    return manifest


