"""A fixed set of input rows for the deployment targets: operating points and fault rows.

The same rows drive the FMU tests and the Cortex-M run, with every state carried from row to row
(θ̂ from θ0, a spool estimate from its initial value), so the adaptation (6) and its projection are
exercised as well as the law (10)-(19). Fault rows cover every status bit the inputs can cause: NaN
and ±Inf in each input entry (bit 1), x1 beyond either stroke end (bit 2), a large tracking error
that saturates the valve command (bit 4), pressures beyond [Pr, Ps] by less than the margin (legal:
the dp_min floor) and far beyond it (bit 32, θ̂ held).

A row holds the entries of the step's input arrays that are not states, in the IR's order
(`columns`): by default the paper's `ref` (x1d … x1d⁽³⁾) and `y` (x1, x2, P1, P2), COLUMNS. Any
other law's columns are rows of the same kind: a reference entry x1d⁽ᵏ⁾ (`x1d` after k `d`s) is the
k-th derivative of the same sine, a measured spool `xv_meas` is drawn in ±xv_max; the paper's
columns keep their values, and the default rows are the same whatever other columns a law has.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from arcgen.hydraulics.interface import REF_NAMES, Y_NAMES
from arcgen.hydraulics.model import ModelSpec

COLUMNS = REF_NAMES + Y_NAMES
REFERENCE = re.compile(r"(d*)x1d\Z")  # x1d and its derivatives: dx1d, ddx1d, ..., one d per order
MEASUREMENTS = ("x1", "x2", "P1", "P2", "xv_meas")


def reference_order(column: str) -> int | None:
    """k of a reference entry x1d⁽ᵏ⁾ (`d`*k + `x1d`), None for any other column."""
    found = REFERENCE.match(column)
    return None if found is None else len(found.group(1))


def _check_columns(columns: Sequence[str]) -> None:
    unknown = [c for c in columns if reference_order(c) is None and c not in MEASUREMENTS]
    if unknown:
        raise ValueError(f"no input rows for the entries {', '.join(map(repr, unknown))} "
                         f"(known: x1d and its derivatives, {', '.join(MEASUREMENTS)})")
    if len(set(columns)) != len(columns):
        raise ValueError("repeated input entries")
    for needed in ("x1d", "x1"):  # the fault rows are placed around the reference and the position
        if needed not in columns:
            raise ValueError(f"the input entries have no {needed!r}")


def _sine(k: int, mid: float, amp: float, w: float, t: float) -> float:
    """The k-th derivative of mid + amp/2·sin(w·t) (the paper's four entries written as before)."""
    if k == 0:
        return mid + 0.5 * amp * np.sin(w * t)
    wave = np.sin if k % 2 == 0 else np.cos
    return (-0.5 if k % 4 >= 2 else 0.5) * amp * w**k * wave(w * t)


def input_rows(spec: ModelSpec, n_regular: int = 48, seed: int = 20240607,
               columns: Sequence[str] = COLUMNS) -> np.ndarray:
    """(N, len(columns)) rows of the input entries `columns` (by default the paper's ref (x1d, dx1d,
    ddx1d, dddx1d) and y (x1, x2, P1, P2)), SI: `n_regular` operating points near a slow sine
    reference, each followed in turn by one of the fault rows (NaN, +Inf, -Inf in each column, then
    the stroke, saturation and pressure rows). ValueError for a column it has no rows for."""
    columns = tuple(columns)
    _check_columns(columns)
    rng = np.random.default_rng(seed)
    others = np.random.default_rng([seed, 1])  # the draws of columns beyond the paper's
    smin, smax = spec.plant.stroke
    ps, pr = spec.plant.Ps, spec.plant.Pr
    xv_max = spec.controller.xv_max
    mid, amp = 0.5 * (smin + smax), 0.4 * (smax - smin)
    references = [k for k in map(reference_order, columns) if k is not None]
    regular = []
    for k in range(n_regular):
        w = 2.0 * np.pi * 0.5
        t = k * 0.05
        ref = {order: _sine(order, mid, amp, w, t) for order in range(max(references) + 1)}
        # the paper's draws in its order, the other columns' from their own generator: the paper's
        # columns are the same whatever others a law has
        values = {"x1": ref[0] + rng.normal(0.0, 0.002), "x2": ref.get(1, 0.0) + rng.normal(0.0, 0.01),
                  "P1": rng.uniform(pr + 0.2 * (ps - pr), pr + 0.8 * (ps - pr)),
                  "P2": rng.uniform(pr + 0.2 * (ps - pr), pr + 0.8 * (ps - pr))}
        if "xv_meas" in columns:
            values["xv_meas"] = others.uniform(-xv_max, xv_max)
        regular.append([ref[order] if order is not None else values[c]
                        for c, order in zip(columns, map(reference_order, columns))])

    def point(x1d: float, x1: float, p1: float, p2: float) -> list[float]:
        """A row at rest: the reference's derivatives, x2 and xv_meas zero."""
        values = {"x1": x1, "P1": p1, "P2": p2}
        return [x1d if order == 0 else 0.0 if order is not None else values.get(c, 0.0)
                for c, order in zip(columns, map(reference_order, columns))]

    faults = []
    base = regular[0]
    for column in range(len(columns)):
        for bad in (np.nan, np.inf, -np.inf):
            row = list(base)
            row[column] = bad
            faults.append(row)
    half = 0.5 * (ps + pr)
    for x1 in (smax + 0.05, smin - 0.05):
        faults.append(point(x1 - 0.003, x1, half, half))
    for e1 in (0.05, -0.05):  # 5 cm of tracking error: far beyond what the valve can correct in one step
        faults.append(point(mid + e1, mid, half, half))
    faults.append(point(mid, mid, ps + 2.0e5, pr - 2.0e5))
    faults.append(point(mid, mid, pr - 1.0e5, ps + 1.0e5))
    far = 0.25 * (ps - pr)  # beyond any margin: PRESSURE_RANGE
    faults.append(point(mid, mid, ps + far, half))
    faults.append(point(mid, mid, half, pr - far))
    rows = []
    for k, row in enumerate(regular):
        rows.append(row)
        if k < len(faults):
            rows.append(faults[k])
    rows.extend(faults[len(regular):])
    return np.array(rows, dtype=float)
