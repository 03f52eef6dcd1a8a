"""The argument checks of every backend: one line naming the argument and its shape."""

from __future__ import annotations

import math
from numbers import Real

import numpy as np




_FAST_REALS = frozenset({float, int, np.float64, np.float32, np.int64, np.int32})
_FLOATS = frozenset({float, np.float64, np.float32})  # already doubles (or exactly convertible)


def _is_real(value: object) -> bool:
    """A real number: int, float or a numpy real scalar; not bool, str, None or complex."""
    if type(value) in _FAST_REALS:
        return True
    return (isinstance(value, (Real, np.floating, np.integer))
            and not isinstance(value, (bool, np.bool_)))


def is_finite_real(value: object) -> bool:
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


