"""Quantities with units in model files: a number is SI, a string is parsed by pint.

pint parses unit expressions with its own tokenizer; no text is ever evaluated as Python.

What pint made of a text is kept in the user's cache (`units/conversions.json` under the cache root
of arcgen.sim.user_cache: $ARCGEN_CACHE_DIR, else $XDG_CACHE_HOME/arcgen or ~/.cache/arcgen), by the
text and its kind, for this module's source and this pint: a model file read again converts its
quantities without importing pint or building its registry (a second of CPU). Only values that
converted are kept, as the floats they were (JSON keeps every bit); a text that fails is refused by
pint each time, with its message. The file holds the sha256 of its table: one that does not match,
or that arcgen cannot use (a link, another user's folder), is no table; it is written atomically.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import threading
from functools import cache, lru_cache
from pathlib import Path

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
    "frequency": "1 / [time]",  # in Hz: an angular frequency (rad/s, rpm) is divided by 2π
    "velocity": "[length] / [time]",
    "acceleration": "[length] / [time] ** 2",
    "voltage": "[mass] * [length] ** 2 / [time] ** 3 / [current]",
    "flow_gain": "[length] ** 3 / [time] / ([mass] * [length] ** 2 / [time] ** 3 / [current])"
    " / ([mass] / [length] / [time] ** 2) ** 0.5",
    "leakage": "[length] ** 3 / [time] / ([mass] / [length] / [time] ** 2)",
    "flow": "[length] ** 3 / [time]",
    "number": "",
}


# The SI unit of each kind, as messages print it.
SI_UNITS: dict[str, str] = {
    "length": "m", "area": "m^2", "volume": "m^3", "pressure": "Pa", "mass": "kg", "force": "N",
    "damping": "N*s/m", "time": "s", "rate": "1/s", "frequency": "Hz", "velocity": "m/s",
    "acceleration": "m/s^2", "voltage": "V", "flow_gain": "m^3/(s*V*Pa^0.5)", "leakage": "m^3/(s*Pa)", "flow": "m^3/s",
    "number": "",
}
# The longest quantity string read: "4850.169768067307 lb" or "0.1820 in^3/(s*V*psi^0.5)" are 20-30.
# Checked before any pattern or pint sees the text, so that no text costs more than a bounded time.
MAX_QUANTITY = 100
# The longest part of a value a message quotes.
MAX_SHOWN = 40


class UnitError(ValueError):
    """A value that is not a finite quantity of the expected dimension."""


# The one form a quantity may take: a number, then a unit made of names, `*`, `/`, a space, one level
# of parentheses and small numeric exponents (`^` or `**`), e.g. "3.1416 in^2", "0.18 in^3/(s*V*psi^0.5)",
# "19 1/s", "19/s". pint alone would also accept arithmetic ("2**3 kg", "1 kg + 1 lb", "[1,2][0] kg") and
# exponent towers that take forever to compute ("9**9**9 kg"); none of that is a quantity.
# Digits are ASCII only (Python's float() also reads "١٢٣" and "1_000"); every repetition is unambiguous
# (a digit run is one \d+, never \d+\d*), so a match takes time linear in the text.
_NUMBER = r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf(?:inity)?)(?![0-9.])"
_NAME = r"(?:[^\W\d_][^\W\d]*|%)"
_POWER = r"(?:\s*(?:\^|\*\*)\s*(?:[+-]?[0-9]{1,2}(?:\.[0-9]{1,6})?|\(\s*[+-]?[0-9]{1,2}(?:\s*/\s*[0-9]{1,2})?\s*\)))?"
_GROUP = rf"\(\s*{_NAME}{_POWER}(?:\s*[*/]\s*{_NAME}{_POWER}|\s+{_NAME}{_POWER})*\s*\)"
_FACTOR = rf"(?:{_NAME}|{_GROUP}){_POWER}"
_UNIT = rf"(?:1?\s*/\s*)?{_FACTOR}(?:\s*[*/]\s*{_FACTOR}|\s+{_FACTOR})*"
QUANTITY_PATTERN = re.compile(rf"\s*{_NUMBER}\s*(?:{_UNIT})?\s*", re.IGNORECASE)


CONVERSIONS = "conversions.json"  # in the folder `units` of the cache root
MAX_CONVERSIONS = 1 << 20  # bytes of the file; a model file's quantities are a few kB
_conversions_lock = threading.Lock()


def _cache_folder() -> Path:
    from arcgen.codegen.files import cache_root

    return cache_root() / "units"


@lru_cache(maxsize=1)
def _converter() -> str:
    """What converts: this module's source and pint's version (its files' metadata, not pint itself)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        pint_version = version("pint")
    except PackageNotFoundError:
        pint_version = "?"
    return hashlib.sha256(Path(__file__).read_bytes() + b"\0" + pint_version.encode()).hexdigest()


def _table_digest(values: dict[str, float]) -> str:
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()


@lru_cache(maxsize=1)
def _conversions() -> dict[str, float]:
    """The kept conversions of this converter, {kind NUL text: SI value} ({} when there are none)."""
    from arcgen.codegen.files import private_folder_problem, read_regular

    folder = _cache_folder()
    if private_folder_problem(folder) is not None:
        return {}
    raw = read_regular(folder / CONVERSIONS, MAX_CONVERSIONS)
    if raw is None:
        return {}
    try:
        data = json.loads(raw.decode("utf-8"))
        values = data["values"]
        if (data["converter"] != _converter() or data["sha256"] != _table_digest(values)
                or not all(isinstance(k, str) and type(v) is float and math.isfinite(v) for k, v in values.items())):
            return {}
        return dict(values)
    except (ValueError, KeyError, TypeError, AttributeError):  # cut short, edited, another shape
        return {}


def _remember(key: str, number: float) -> None:
    """Keep one conversion (the table rewritten whole, atomically; not kept if it cannot be)."""
    from arcgen.codegen.files import OutputError, private_folder_problem, write_file

    with _conversions_lock:
        values = _conversions()
        values[key] = number
        folder = _cache_folder()
        if private_folder_problem(folder) is not None:
            return
        text = json.dumps({"converter": _converter(), "sha256": _table_digest(values), "values": values},
                          sort_keys=True)
        if len(text) < MAX_CONVERSIONS:
            try:
                write_file(folder / CONVERSIONS, text + "\n")
            except (OSError, OutputError):
                pass


@lru_cache(maxsize=1)
def _registry():
    """pint's registry, imported on first use (a model file with SI numbers only never loads pint)."""
    import pint

    return pint.UnitRegistry(autoconvert_offset_to_baseunit=False)


@cache
def _dimensionality(kind: str):
    return _registry().get_dimensionality(DIMENSIONS[kind]) if DIMENSIONS[kind] else {}


def to_si(value: object, kind: str) -> float:
    """Convert a model-file value to an SI float of the given kind (a key of DIMENSIONS)."""
    if isinstance(value, bool) or value is None:
        raise UnitError(f"expected a number or a quantity with units, got {_show(value)}")
    if isinstance(value, (int, float)):
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the range of a float
            raise UnitError("must be finite, got an integer too large for a float") from None
    elif isinstance(value, str):
        number = _parse_quantity(value, kind)
    else:
        raise UnitError(f"expected a number or a quantity with units, got {_show(value)}")
    if not math.isfinite(number):
        raise UnitError(f"must be finite, got {_show(value)}")
    return number


def _parse_quantity(text: str, kind: str) -> float:
    if len(text) > MAX_QUANTITY:
        raise UnitError(f"cannot read {clip(text)!r} as a quantity with units: longer than {MAX_QUANTITY} characters")
    if not QUANTITY_PATTERN.fullmatch(text):
        raise UnitError(f"cannot read {text!r} as a quantity with units (a number, then a unit)")
    key = f"{kind}\0{text}"
    known = _conversions().get(key)
    if known is not None:
        return known
    number = _convert(text, kind)
    if math.isfinite(number):
        _remember(key, number)
    return number


def _convert(text: str, kind: str) -> float:
    """pint's SI value of a text that has the form of a quantity."""
    ureg = _registry()
    try:
        quantity = ureg.Quantity(text)
    except Exception:  # noqa: BLE001 - pint raises many kinds of parse errors, all one to a user
        raise UnitError(f"cannot read {text!r} as a quantity with units") from None
    if not isinstance(quantity, ureg.Quantity):
        raise UnitError(f"cannot read {text!r} as a quantity with units")
    if quantity.dimensionality != _dimensionality(kind):
        article = "an" if kind[0] in "aeiou" else "a"
        want = f"{article} {kind.replace('_', ' ')} ({DIMENSIONS[kind] or 'dimensionless'})"
        raise UnitError(f"{text!r} has dimension {quantity.dimensionality or 'dimensionless'}, expected {want}")
    try:
        magnitude = quantity.to_base_units().magnitude
        number = float(magnitude) if isinstance(magnitude, (int, float)) else None
    except (ArithmeticError, ValueError):  # e.g. more digits or a larger exponent than a float holds
        raise UnitError(f"{text!r} is out of range") from None
    if number is None:
        raise UnitError(f"cannot read {text!r} as a real quantity")
    if kind == "frequency":
        angle = dict(quantity.to_base_units().unit_items()).get("radian", 0)
        if angle not in (0, 1):
            raise UnitError(f"{text!r} is not a frequency (Hz) or an angular frequency (rad/s)")
        if angle == 1:  # rad/s, rpm, cycle/s: f = ω / 2π
            number /= 2.0 * math.pi
    return number


def _show(value: object) -> str:
    return "nothing" if value is None else clip(repr(value), MAX_SHOWN + 2)


def clip(text: str, limit: int = MAX_SHOWN) -> str:
    """At most `limit` characters of `text`, an ellipsis marking a cut."""
    return text if len(text) <= limit else text[: limit - 1] + "…"
