"""Figures laid out by fixed margins, for every PNG the project draws (the sim's, the sweep's, identify's).

A figure is a `Figure` on an Agg canvas of its own, without pyplot (nothing kept between figures,
no interactive-mode bookkeeping on each change), its panels placed by margins in inches: room for
the labels they carry, without the measuring pass of matplotlib's tight or constrained layout, which
costs about as much as drawing the figure. The tests check each figure's texts lie within it and
that no panel's texts lie over another panel (tests/figure_layout.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib.ticker
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


@dataclass(frozen=True)
class Margins:
    """Inches around a grid of panels: to the figure's edges, and between two panels."""

    left: float
    right: float
    bottom: float
    top: float
    wgap: float = 0.0
    hgap: float = 0.0


def panels(figsize: tuple[float, float], rows: int, cols: int, margins: Margins, dpi: float,
           **subplots: object) -> tuple[Figure, np.ndarray]:
    """A figure of `figsize` inches at `dpi` on an Agg canvas of its own, and its rows × cols panels
    (an array, always 2-D) placed by `margins`; `subplots` are Figure.subplots' sharex, sharey."""
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    width, height = figsize
    inner_w = width - margins.left - margins.right
    inner_h = height - margins.bottom - margins.top
    panel_w = (inner_w - (cols - 1) * margins.wgap) / cols
    panel_h = (inner_h - (rows - 1) * margins.hgap) / rows
    axes = fig.subplots(rows, cols, squeeze=False, gridspec_kw={
        "left": margins.left / width, "right": 1.0 - margins.right / width,
        "bottom": margins.bottom / height, "top": 1.0 - margins.top / height,
        "wspace": margins.wgap / panel_w, "hspace": margins.hgap / panel_h}, **subplots)
    return fig, axes


def save(fig: Figure, path: Path) -> Path:
    """`fig` as a PNG at its own dpi."""
    fig.savefig(path, dpi=fig.dpi)
    return path


def plain(v: float, _: object = None) -> str:
    """A tick label as a plain number: 0.2, 6, not 2×10⁻¹, 6×10⁰."""
    return f"{v:g}"


class PlainLog(matplotlib.ticker.LogFormatter):
    """The ticks of a log axis that matplotlib labels, labelled as plain numbers."""

    def _num_to_string(self, x: float, vmin: float, vmax: float) -> str:
        return plain(x)
