"""A fixed set of input rows for the deployment targets: operating points and fault rows.

The same rows drive the FMU tests and the Cortex-M run, with θ̂ carried from row to row (starting at
θ0), so the adaptation (6) and its projection are exercised as well as the law (10)-(19). Fault rows
cover every status bit the inputs can cause: NaN and ±Inf in each input (bit 1), x1 beyond either
stroke end (bit 2), a large tracking error that saturates the valve command (bit 4), pressures
beyond [Pr, Ps] by less than the margin (legal: the dp_min floor) and far beyond it (bit 32, θ̂ held).
"""

from __future__ import annotations

import numpy as np

from arcgen.interface import REF_NAMES, Y_NAMES
from arcgen.model import ModelSpec

COLUMNS = REF_NAMES + Y_NAMES


def input_rows(spec: ModelSpec, n_regular: int = 48, seed: int = 20240607) -> np.ndarray:
    """(N, len(COLUMNS)) rows of ref (x1d, dx1d, ddx1d, dddx1d) and y (x1, x2, P1, P2), SI: `n_regular`
    operating points near a slow sine reference, each followed in turn by one of the fault rows."""
    rng = np.random.default_rng(seed)
    smin, smax = spec.plant.stroke
    ps, pr = spec.plant.Ps, spec.plant.Pr
    mid, amp = 0.5 * (smin + smax), 0.4 * (smax - smin)
    regular = []
    for k in range(n_regular):
        w = 2.0 * np.pi * 0.5
        t = k * 0.05
        ref = [mid + 0.5 * amp * np.sin(w * t), 0.5 * amp * w * np.cos(w * t),
               -0.5 * amp * w**2 * np.sin(w * t), -0.5 * amp * w**3 * np.cos(w * t)]
        y = [ref[0] + rng.normal(0.0, 0.002), ref[1] + rng.normal(0.0, 0.01),
             rng.uniform(pr + 0.2 * (ps - pr), pr + 0.8 * (ps - pr)),
             rng.uniform(pr + 0.2 * (ps - pr), pr + 0.8 * (ps - pr))]
        regular.append(ref + y)
    faults = []
    base = regular[0]
    for column in range(len(COLUMNS)):
        for bad in (np.nan, np.inf, -np.inf):
            row = list(base)
            row[column] = bad
            faults.append(row)
    for x1 in (smax + 0.05, smin - 0.05):
        faults.append([x1 - 0.003, 0.0, 0.0, 0.0, x1, 0.0, 0.5 * (ps + pr), 0.5 * (ps + pr)])
    for e1 in (0.05, -0.05):  # 5 cm of tracking error: far beyond what the valve can correct in one step
        faults.append([mid + e1, 0.0, 0.0, 0.0, mid, 0.0, 0.5 * (ps + pr), 0.5 * (ps + pr)])
    faults.append([mid, 0.0, 0.0, 0.0, mid, 0.0, ps + 2.0e5, pr - 2.0e5])
    faults.append([mid, 0.0, 0.0, 0.0, mid, 0.0, pr - 1.0e5, ps + 1.0e5])
    far = 0.25 * (ps - pr)  # beyond any margin: PRESSURE_RANGE
    faults.append([mid, 0.0, 0.0, 0.0, mid, 0.0, ps + far, 0.5 * (ps + pr)])
    faults.append([mid, 0.0, 0.0, 0.0, mid, 0.0, 0.5 * (ps + pr), pr - far])
    rows = []
    for k, row in enumerate(regular):
        rows.append(row)
        if k < len(faults):
            rows.append(faults[k])
    rows.extend(faults[len(regular):])
    return np.array(rows, dtype=float)
