"""Which draws a controller survives, and the robustness map over two varied parameters.

A draw counts by its worst experiment: the largest RMS error of its runs with that controller,
infinite if any of them diverged. It survives when that is at most the limit (`--limit-mm`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from arcgen.sweep.batch import RunRecord
from arcgen.sweep.draws import Vary

SURVIVAL_LIMIT_MM = 1.0  # a draw survives when its worst experiment's RMS error is at most this (--limit-mm)

MAP_CELLS = 6


def worst_per_draw(records: Sequence[RunRecord], controller: str) -> dict[int, float]:
    """{draw: the worst experiment's RMS error [mm], inf if a run diverged}."""
    worst: dict[int, float] = {}
    for r in records:
        if r.controller == controller:
            rms = np.inf if r.metric("diverged") else r.metric("rms_error_mm")
            worst[r.draw] = max(worst.get(r.draw, -np.inf), rms)
    return worst


def survival(records: Sequence[RunRecord], controller: str, limit_mm: float) -> float:
    """The fraction of draws the controller survives."""
    worst = np.array(list(worst_per_draw(records, controller).values()))
    return float(np.mean(worst <= limit_mm)) if len(worst) else 0.0


Ranges = Mapping[str, tuple[float, float]]


def ranges_of(varies: Sequence[Vary]) -> dict[str, tuple[float, float]]:
    """The map's axis range of each parameter drawn from uniform or loguniform: its bounds."""
    return {v.name: (v.dist.args[0], v.dist.args[1]) for v in varies if v.dist.kind in ("uniform", "loguniform")}


def cell_edges(values: np.ndarray, bounds: tuple[float, float] | None = None) -> np.ndarray:
    """MAP_CELLS equal cells over `bounds`, or over the values' range."""
    low, high = bounds if bounds is not None else (float(values.min()), float(values.max()))
    if high <= low:
        high = low + 1.0
    return np.linspace(low, high, MAP_CELLS + 1)


def map_cells(records: Sequence[RunRecord], controller: str, names: tuple[str, str], ranges: Ranges | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x edges, y edges, p95 [mm], diverged draws) per cell [row y, column x] of the draws'
    worst-experiment RMS; p95 is NaN for an empty cell and inf if a draw in it diverged."""
    worst = worst_per_draw(records, controller)
    values = {r.draw: dict(r.values) for r in records if r.controller == controller}
    draws = sorted(worst)
    x = np.array([values[d][names[0]] for d in draws])
    y = np.array([values[d][names[1]] for d in draws])
    w = np.array([worst[d] for d in draws])
    ranges = ranges or {}
    xe, ye = cell_edges(x, ranges.get(names[0])), cell_edges(y, ranges.get(names[1]))
    ix = np.clip(np.searchsorted(xe, x, side="right") - 1, 0, MAP_CELLS - 1)
    iy = np.clip(np.searchsorted(ye, y, side="right") - 1, 0, MAP_CELLS - 1)
    p95 = np.full((MAP_CELLS, MAP_CELLS), np.nan)
    diverged = np.zeros((MAP_CELLS, MAP_CELLS), dtype=int)
    for i in range(MAP_CELLS):
        for j in range(MAP_CELLS):
            cell = w[(ix == i) & (iy == j)]
            if len(cell):
                diverged[j, i] = int(np.sum(~np.isfinite(cell)))
                p95[j, i] = np.inf if diverged[j, i] else float(np.percentile(cell, 95))
    return xe, ye, p95, diverged
