"""The step's interface as plain data, shared by the IR (arcgen.codegen.ir) and the runtime that
loads a build from its manifest (arcgen.runtime): no sympy, no numpy, so the runtime stays light."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class InputGroup:
    """An input array of the lowered step: its name, entry names and units (SI), what it is."""

    name: str
    entries: tuple[str, ...]
    units: tuple[str, ...]
    doc: str

    @property
    def size(self) -> int:
        return len(self.entries)
