"""PNG figures of a sweep (matplotlib, Agg): error distributions per controller, the robustness
map over the first two varied parameters (p95 of the RMS error per cell), the worst runs'
error traces.

Drawn as every figure of the project is (arcgen.sim.panels: no pyplot, fixed margins in inches
around the panels), with plain tick labels (0.2, 3, 10) where matplotlib would typeset 2×10⁻¹ as
mathematics (tests/sweep/test_sweep_figures.py checks every text lies within its figure and no two
panels' texts overlap).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.colors
import matplotlib.patches
import matplotlib.ticker
import numpy as np
from matplotlib.figure import Figure

from arcgen.sweep.batch import RunRecord, Trace
from arcgen.sim.panels import Margins, PlainLog, panels, plain, save
from arcgen.sim.rig import PARAMETERS
from arcgen.sweep.robustness import MAP_CELLS, Ranges, map_cells

DPI = 90


# room for: a y label and y tick labels of up to 6 characters on the left of a panel; a title
# above it; x tick labels (and an x label) below it
DISTRIBUTIONS = Margins(left=0.85, right=0.15, bottom=0.35, top=0.3, wgap=0.5)
MAP = Margins(left=0.8, right=1.15, bottom=0.55, top=0.75, wgap=0.85)  # right: the colour bar and its labels
MAP_BAR = (0.2, 0.13)  # the colour bar's gap to the last panel and its width [in]
TRACES = Margins(left=0.8, right=0.15, bottom=0.5, top=0.3, hgap=0.6)


def _experiments(records: Sequence[RunRecord]) -> list[str]:
    return list(dict.fromkeys(r.experiment for r in records))


def _controllers(records: Sequence[RunRecord]) -> list[str]:
    return list(dict.fromkeys(r.controller for r in records))


def distributions(records: Sequence[RunRecord], path: Path) -> Path:
    """Box plots of the RMS error [mm] of each controller, one panel per experiment."""
    return save(distributions_figure(records), path)


def distributions_figure(records: Sequence[RunRecord]) -> Figure:
    """The figure of `distributions`."""
    experiments, controllers = _experiments(records), _controllers(records)
    fig, axes = panels((3.2 * len(experiments) + 1, 3.4), 1, len(experiments), DISTRIBUTIONS, DPI)
    for ax, experiment in zip(axes[0], experiments):
        data = [[r.metric("rms_error_mm") for r in records if r.experiment == experiment and r.controller == c]
                for c in controllers]
        ax.boxplot(data, whis=(5, 95), showfliers=True)
        ax.set_xticks(range(1, len(controllers) + 1), controllers)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(PlainLog())
        ax.yaxis.set_minor_formatter(PlainLog(labelOnlyBase=False))
        ax.set_title(experiment)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("RMS tracking error [mm] (whiskers 5–95 %)")
    return fig


def robustness_map(records: Sequence[RunRecord], names: tuple[str, str], limit_mm: float, path: Path,
                   ranges: Ranges | None = None) -> Path:
    """p95 RMS error [mm] over a grid of the first two varied parameters, one panel per
    controller; cells whose p95 is within `limit_mm` (the controller survives them) are framed."""
    return save(robustness_map_figure(records, names, limit_mm, ranges), path)


def robustness_map_figure(records: Sequence[RunRecord], names: tuple[str, str], limit_mm: float,
                          ranges: Ranges | None = None) -> Figure:
    """The figure of `robustness_map`."""
    controllers = _controllers(records)
    figsize = (3.7 * len(controllers) + 1.2, 3.6)
    fig, axes = panels(figsize, 1, len(controllers), MAP, DPI)
    image = None
    cells = {c: map_cells(records, c, names, ranges) for c in controllers}
    finite = [v for _, _, p, _ in cells.values() for v in p.ravel() if np.isfinite(v)]
    vmin = max(min(finite, default=0.01), 1e-3)
    vmax = max(max(finite, default=1.0), vmin * 1.01)
    norm = matplotlib.colors.LogNorm(vmin, vmax)
    for ax, controller in zip(axes[0], controllers):
        xe, ye, p95, diverged = cells[controller]
        image = ax.pcolormesh(xe, ye, np.where(np.isinf(p95), vmax, p95), norm=norm, cmap="viridis")
        for i in range(MAP_CELLS):
            for j in range(MAP_CELLS):
                if np.isnan(p95[j, i]):
                    continue
                dark = np.isfinite(p95[j, i]) and norm(p95[j, i]) < 0.6
                label = f"{diverged[j, i]}✕" if diverged[j, i] else f"{p95[j, i]:.2g}"
                ax.text((xe[i] + xe[i + 1]) / 2, (ye[j] + ye[j + 1]) / 2, label, ha="center", va="center",
                        fontsize=6.5, color="white" if dark else "black")
                if p95[j, i] <= limit_mm:
                    ax.add_patch(matplotlib.patches.Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j],
                                                              fill=False, edgecolor="red", lw=1.5))
        ax.set_title(f"{controller}: p95 RMS [mm]")
        ax.set_xlabel(f"{names[0]} [{PARAMETERS[names[0]].unit}]")
        ax.set_ylabel(f"{names[1]} [{PARAMETERS[names[1]].unit}]")
    if image is not None:
        width, height = figsize
        gap, bar_w = MAP_BAR
        panel_h = height - MAP.bottom - MAP.top
        # beside the last panel, 90 % of its height, centred
        cax = fig.add_axes(((width - MAP.right + gap) / width, (MAP.bottom + 0.05 * panel_h) / height,
                            bar_w / width, 0.9 * panel_h / height))
        bar = fig.colorbar(image, cax=cax, label="p95 RMS, worst experiment [mm]")
        formatter = matplotlib.ticker.FuncFormatter(plain)
        bar.ax.yaxis.set_major_formatter(formatter)
        bar.ax.yaxis.set_minor_formatter(formatter)
    fig.suptitle(f"p95 over the draws in each cell of the worst experiment's RMS error;\nframed: <= {limit_mm:g} mm",
                 fontsize=9)  # two lines: the figure of one controller is narrow
    return fig


def worst_traces(traces: Sequence[Trace], path: Path) -> Path:
    """The error x1 − x1d [mm] of the worst runs of each controller."""
    return save(worst_traces_figure(traces), path)


def worst_traces_figure(traces: Sequence[Trace]) -> Figure:
    """The figure of `worst_traces`."""
    controllers = list(dict.fromkeys(t.record.controller for t in traces))
    fig, axes = panels((8, 2.3 * len(controllers) + 0.4), len(controllers), 1, TRACES, DPI)
    for ax, controller in zip(axes[:, 0], controllers):
        for t in (t for t in traces if t.record.controller == controller):
            time = np.arange(len(t.error)) * t.dt * t.every
            ax.plot(time, t.error * 1e3, lw=0.8, label=f"draw {t.record.draw}, {t.record.experiment}, "
                    f"RMS {t.record.metric('rms_error_mm'):.3g} mm")
        ax.set_title(f"{controller}: worst runs")
        ax.set_ylabel("error [mm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def write_all(records: Sequence[RunRecord], traces: Sequence[Trace], varied: Sequence[str], limit_mm: float,
              out: Path, ranges: Ranges | None = None) -> list[Path]:
    written = [distributions(records, out / "error_distributions.png")]
    if len(varied) >= 2:
        written.append(robustness_map(records, (varied[0], varied[1]), limit_mm, out / "robustness_map.png", ranges))
    written.append(worst_traces(traces, out / "worst_runs.png"))
    return written
