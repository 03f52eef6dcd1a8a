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

from pathlib import Path

from arcgen.runtime.cache import C_FLAGS, cache_dir, compiler, load_library, private_cache_dir
from arcgen.runtime.c import CStep
from arcgen.runtime.checks import check_table, check_vector
from arcgen.runtime.interface import Interface, RuntimeBackendError, StateArray, StepResult, result_type
from arcgen.runtime.manifest import read_manifest, read_regular
from arcgen.runtime.step import PythonStep, StepFunction

__all__ = ["BACKENDS", "C_FLAGS", "INPUT_ORDER", "CStep", "Interface", "PythonStep", "RuntimeBackendError",
           "StateArray", "StepFunction", "StepResult", "cache_dir", "check_table", "check_vector", "compiler",
           "load", "load_library", "private_cache_dir", "read_manifest", "read_regular", "result_type"]

BACKENDS = ("python", "c")
INPUT_ORDER = ("ref", "y", "theta_hat")  # the ARC's arrays, for `arcgen eval`'s column groups


def load(build_dir: str | Path, backend: str = "python") -> StepFunction:
    """The step function of a build directory (as written by `arcgen build`), checked against its manifest."""
    build_dir = Path(build_dir)
    if backend not in BACKENDS:
        raise RuntimeBackendError(f"unknown backend {backend!r} (use one of {', '.join(BACKENDS)})")
    manifest = read_manifest(build_dir)
    return PythonStep(build_dir, manifest) if backend == "python" else CStep(build_dir, manifest)
