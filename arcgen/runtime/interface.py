"""The step's interface as the runtime reads it from a build's verified IR: input arrays, the
command and diagnostics, the states, constants and status bits, and the result type built from them."""

from __future__ import annotations

import keyword
import operator
import re
from collections import namedtuple
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from arcgen.codegen.signature import InputGroup

from arcgen.runtime.checks import is_finite_real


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



def _names(values: Any) -> tuple[str, ...]:
    """A non-empty list of distinct identifiers, or ValueError."""
    if not isinstance(values, list) or not values or not all(isinstance(v, str) and IDENTIFIER.match(v)
                                                             for v in values):
        raise ValueError("not a list of identifiers")
    if len(set(values)) != len(values):
        raise ValueError("repeated names")
    return tuple(values)


def _numbers(values: Any, size: int) -> np.ndarray:
    if not isinstance(values, list) or len(values) != size or not all(map(is_finite_real, values)):
        raise ValueError("not finite numbers of the state's size")
    return np.array(values, dtype=float)


def interface_of(ir: dict) -> Interface:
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
        if not is_finite_real(c["value"]):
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


