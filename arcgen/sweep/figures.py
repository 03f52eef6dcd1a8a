"""PNG figures of a sweep (matplotlib, Agg): error distributions per controller, the robustness
map over the first two varied parameters (p95 of the RMS error per cell), the worst runs'
error traces."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.ticker  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402 (after the backend is chosen)
import numpy as np  # noqa: E402

from arcgen.sweep.batch import RunRecord, Trace  # noqa: E402
from arcgen.sim.rig import PARAMETERS  # noqa: E402
from arcgen.sweep.robustness import MAP_CELLS, Ranges, map_cells  # noqa: E402

DPI = 90


def _experiments(records: Sequence[RunRecord]) -> list[str]:
    return list(dict.fromkeys(r.experiment for r in records))


def _controllers(records: Sequence[RunRecord]) -> list[str]:
    return list(dict.fromkeys(r.controller for r in records))


def distributions(records: Sequence[RunRecord], path: Path) -> Path:
    """Box plots of the RMS error [mm] of each controller, one panel per experiment."""
    experiments, controllers = _experiments(records), _controllers(records)
    fig, axes = plt.subplots(1, len(experiments), figsize=(3.2 * len(experiments) + 1, 3.4), squeeze=False)
    for ax, experiment in zip(axes[0], experiments):
        data = [[r.metric("rms_error_mm") for r in records if r.experiment == experiment and r.controller == c]
                for c in controllers]
        ax.boxplot(data, whis=(5, 95), showfliers=True)
        ax.set_xticks(range(1, len(controllers) + 1), controllers)
        ax.set_yscale("log")
        ax.set_title(experiment)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("RMS tracking error [mm] (whiskers 5–95 %)")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def robustness_map(records: Sequence[RunRecord], names: tuple[str, str], limit_mm: float, path: Path,
                   ranges: Ranges | None = None) -> Path:
    """p95 RMS error [mm] over a grid of the first two varied parameters, one panel per
    controller; cells whose p95 is within `limit_mm` (the controller survives them) are framed."""
    controllers = _controllers(records)
    fig, axes = plt.subplots(1, len(controllers), figsize=(3.7 * len(controllers) + 1.2, 3.6), squeeze=False,
                             constrained_layout=True)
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
        bar = fig.colorbar(image, ax=axes[0].tolist(), shrink=0.9, label="p95 RMS, worst experiment [mm]")
        plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")  # 0.2, 6: not 2×10⁻¹, 6×10⁰
        bar.ax.yaxis.set_major_formatter(plain)
        bar.ax.yaxis.set_minor_formatter(plain)
    fig.suptitle(f"p95 over the draws in each cell of the worst experiment's RMS error;\nframed: <= {limit_mm:g} mm",
                 fontsize=9)  # two lines: the figure of one controller is narrow
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def worst_traces(traces: Sequence[Trace], path: Path) -> Path:
    """The error x1 − x1d [mm] of the worst runs of each controller."""
    controllers = list(dict.fromkeys(t.record.controller for t in traces))
    fig, axes = plt.subplots(len(controllers), 1, figsize=(8, 2.3 * len(controllers) + 0.4), squeeze=False)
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
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_all(records: Sequence[RunRecord], traces: Sequence[Trace], varied: Sequence[str], limit_mm: float,
              out: Path, ranges: Ranges | None = None) -> list[Path]:
    written = [distributions(records, out / "error_distributions.png")]
    if len(varied) >= 2:
        written.append(robustness_map(records, (varied[0], varied[1]), limit_mm, out / "robustness_map.png", ranges))
    written.append(worst_traces(traces, out / "worst_runs.png"))
    return written
