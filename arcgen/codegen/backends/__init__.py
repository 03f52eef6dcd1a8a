"""Backends: each renders a `StepIR` into the files of one target, and is one line of the registry.

A backend is a folder `arcgen/codegen/backends/<name>/` with `printer.py` (how its language writes an
expression) and `backend.py` (the `Backend`: its name, options and `render`), its templates in the
top-level `templates/<name>/`;
see README.md beside this file. `arcgen build` renders every registered backend.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

from arcgen.codegen.ir import StepIR


@runtime_checkable
class Backend(Protocol):
    """A target of `arcgen build`: a pure function of the IR and its options."""

    name: str
    options: Mapping[str, tuple[str, ...]]  # option -> allowed values, the first is the default

    def render(self, ir: StepIR, options: Mapping[str, str]) -> dict[str, bytes]:
        """The backend's files, {path inside the build folder: content}: a pure function.

        A backend whose target needs a binary may also have `compile(files, options) -> files`,
        which `arcgen build` calls on what `render` returned (the compiler is not part of render)."""
        ...


BACKENDS: dict[str, Backend] = {}


def register(backend: Backend) -> Backend:
    """Add a backend to the registry; `arcgen build` renders them in the order registered."""
    if not isinstance(backend, Backend) or not backend.name.isidentifier():
        raise TypeError(f"{backend!r} is not a Backend with an identifier for a name")
    if backend.name in BACKENDS:
        raise ValueError(f"a backend named {backend.name!r} is registered already")
    BACKENDS[backend.name] = backend
    return backend


def unregister(name: str) -> None:
    """Remove a backend from the registry."""
    del BACKENDS[name]


def resolve_options(backend: Backend, options: Mapping[str, str]) -> dict[str, str]:
    """The backend's own options out of `options`, defaults filled in, values checked. A backend's
    `aliases` ({option: the name a build gives it}, e.g. the FMU's {"fmi": "fmu"}) name options
    given under another name."""
    aliases = getattr(backend, "aliases", {})
    chosen = {}
    for key, allowed in sorted(backend.options.items()):
        value = options.get(key, options.get(aliases.get(key, key), allowed[0]))
        if value not in allowed:
            raise ValueError(f"{backend.name}: option {key} must be one of {', '.join(allowed)}, got {value!r}")
        chosen[key] = value
    return chosen


def _register_builtin() -> None:
    from arcgen.codegen.backends.c.backend import CBackend
    from arcgen.codegen.backends.fmu.backend import FmuBackend
    from arcgen.codegen.backends.python.backend import PythonBackend

    register(PythonBackend())
    register(CBackend())
    register(FmuBackend())


_register_builtin()
