"""Quantities with units in model files: a number is SI, a string is parsed by pint.

pint parses unit expressions with its own tokenizer; no text is ever evaluated as Python.
"""

from __future__ import annotations

import math
from functools import lru_cache

import pint

# The dimension each kind of model value must have, in pint's notation.
DIMENSIONS: dict[str, str] = {
    "length": "[length]",
    "area": "[length] ** 2",
    "volume": "[length] ** 3",
    "pressure": "[mass] / [length] / [time] ** 2",
    "mass": "[mass]",
    "force": "[mass] * [length] / [time] ** 2",
    "damping": "[mass] / [time]",
    "time": "[time]",
    "rate": "1 / [time]",
    "velocity": "[length] / [time]",
    "acceleration": "[length] / [time] ** 2",
    "voltage": "[mass] * [length] ** 2 / [time] ** 3 / [current]",
    "flow_gain": "[length] ** 3 / [time] / ([mass] * [length] ** 2 / [time] ** 3 / [current])"
    " / ([mass] / [length] / [time] ** 2) ** 0.5",
    "leakage": "[length] ** 3 / [time] / ([mass] / [length] / [time] ** 2)",
    "number": "",
}


class UnitError(ValueError):
    """A value that is not a finite quantity of the expected dimension."""


@lru_cache(maxsize=1)
def _registry() -> pint.UnitRegistry:
    return pint.UnitRegistry(autoconvert_offset_to_baseunit=False)


@lru_cache(maxsize=None)
def _dimensionality(kind: str):
    return _registry().get_dimensionality(DIMENSIONS[kind]) if DIMENSIONS[kind] else {}


def to_si(value: object, kind: str) -> float:
    """Convert a model-file value to an SI float of the given kind (a key of DIMENSIONS)."""
    if isinstance(value, bool) or value is None:
        raise UnitError(f"expected a number or a quantity with units, got {_show(value)}")
    if isinstance(value, (int, float)):
        number = float(value)
    elif isinstance(value, str):
        number = _parse_quantity(value, kind)
    else:
        raise UnitError(f"expected a number or a quantity with units, got {_show(value)}")
    if not math.isfinite(number):
        raise UnitError(f"must be finite, got {_show(value)}")
    return number


def _parse_quantity(text: str, kind: str) -> float:
    ureg = _registry()
    try:
        quantity = ureg.Quantity(text)
    except Exception:  # pint raises many kinds of parse errors; all mean the same to a user
        raise UnitError(f"cannot read {text!r} as a quantity with units") from None
    if not isinstance(quantity, ureg.Quantity):
        raise UnitError(f"cannot read {text!r} as a quantity with units")
    if quantity.dimensionality != _dimensionality(kind):
        want = DIMENSIONS[kind] or "dimensionless"
        raise UnitError(f"{text!r} has dimension {quantity.dimensionality or 'dimensionless'}, expected {want}")
    magnitude = quantity.to_base_units().magnitude
    if isinstance(magnitude, complex) or not isinstance(magnitude, (int, float)):
        raise UnitError(f"cannot read {text!r} as a real quantity")
    return float(magnitude)


def _show(value: object) -> str:
    return "nothing" if value is None else repr(value)
