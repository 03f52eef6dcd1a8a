"""Figures of an identification, as PNG files (matplotlib, Agg):

- `segments.png`: each piece's position, with the samples each fit drew on marked;
- `flows.png`: measured against predicted chamber flows in the quasi-steady samples (kq1, kq2);
- `pressure_rates.png`: measured and predicted pressure rates (beta_e, valve lag);
- `force.png`: the force balance, measured piston force against the fitted load (m, b, Fc);
- `residuals.png`: the residual of every fit over time;
- `output_error.png`: measured and simulated x1, P1, P2 in the output-error windows.

Each `<name>_figure` builds the figure (arcgen.sim.panels: no pyplot, fixed margins in inches, which
tests/identify/test_identify_roundtrip.py checks hold its labels) and `<name>` saves it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from arcgen.identify.pipeline import Identification
from arcgen.sim.panels import Margins, panels, save

DPI = 110
MAX_ROWS = 7
MAX_POINTS = 4000  # per curve: a long log is thinned evenly before it is drawn


def _thin(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every k-th sample, so that no curve has more than MAX_POINTS."""
    step = max(1, -(-len(arrays[0]) // MAX_POINTS))
    return tuple(a[::step] for a in arrays)


# room for: a y label and y tick labels of up to 7 characters left of a panel; its title above it;
# x tick labels (and the x label of the last row) below it
TITLED = Margins(left=1.0, right=0.2, bottom=0.55, top=0.35, hgap=0.6)
PAIRS = Margins(left=1.0, right=0.2, bottom=0.6, top=0.35, wgap=1.1, hgap=0.6)  # two columns, each labelled
STACKED = Margins(left=1.0, right=0.2, bottom=0.55, top=0.35, hgap=0.2)  # sharing x, one title


def segments_figure(result: Identification) -> Figure:
    feats = result.features[:MAX_ROWS]
    fig, axes = panels((9, 1.9 * len(feats) + 0.5), len(feats), 1, TITLED, DPI)
    for ax, f in zip(axes[:, 0], feats):
        t, x = f.piece.t, f.piece.x1 * 1e3
        ax.plot(*_thin(t, x), color="0.6", lw=0.8, label="x1")
        for mask, colour, label in ((f.steady, "tab:blue", "constant speed (kq)"),
                                    (f.accelerating, "tab:red", "accelerating (m)"),
                                    (f.transient, "tab:green", "pressure transient (βe)")):
            ax.plot(*_thin(t[mask], x[mask]), ".", ms=1.5, color=colour, label=label)
        ax.set_ylabel("x1 [mm]")
        ax.set_title(f.piece.name, fontsize=9)
    axes[0, 0].legend(fontsize=7, loc="upper right", markerscale=5)
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def flows_figure(result: Identification) -> Figure:
    fit = result.equation_error[0]
    fig, axes = panels((9, 4), 1, 2, PAIRS, DPI)
    for ax, chamber in zip(axes[0], ("1", "2")):
        measured = np.concatenate([s["measured" + chamber] for s in fit.series]) if fit.series else np.zeros(0)
        predicted = np.concatenate([s["predicted" + chamber] for s in fit.series]) if fit.series else np.zeros(0)
        ax.plot(*_thin(measured * 6e4, predicted * 6e4), ".", ms=2)
        if measured.size:
            lim = np.nanmax(np.abs(np.concatenate((measured, predicted)))) * 6e4
            ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
        ax.set_xlabel(f"A{chamber}·ẋ + leakage [l/min]")
        ax.set_ylabel(f"kq{chamber}·xv·√ΔP{chamber} [l/min]")
        ax.set_title(f"chamber {chamber}, quasi-steady samples")
    return fig


def _busiest(result: Identification, key: str, count: int = 2) -> list[int]:
    """The pieces with most samples marked by `key`."""
    order = sorted(range(len(result.features)),
                   key=lambda i: -int(np.count_nonzero(getattr(result.features[i], key))))
    return sorted(order[:count])


def pressure_rates_figure(result: Identification) -> Figure:
    fit = result.equation_error[1]
    rows = _busiest(result, "transient")
    fig, axes = panels((10, 2.6 * len(rows) + 0.4), len(rows), 2, PAIRS, DPI)
    for r, i in enumerate(rows):
        s = fit.series[i]
        for c, chamber in enumerate(("1", "2")):
            ax = axes[r, c]
            ax.plot(*_thin(s["t"], s["measured" + chamber] / 1e6), ".", ms=1.5, color="0.5",
                    label="measured (filtered)")
            ax.plot(*_thin(s["t"], s["predicted" + chamber] / 1e6), ".", ms=1.5, color="tab:blue", label="predicted")
            ax.set_ylabel(f"dP{chamber}/dt [MPa/s]")
            ax.set_title(result.features[i].piece.name, fontsize=9)
    axes[0, 0].legend(fontsize=7, markerscale=5)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return fig


def force_figure(result: Identification) -> Figure:
    fit = result.equation_error[2]
    rows = _busiest(result, "accelerating")
    fig, axes = panels((9, 2.6 * len(rows) + 0.4), len(rows), 1, TITLED, DPI)
    for ax, i in zip(axes[:, 0], rows):
        if i < len(fit.series):
            s = fit.series[i]
            ax.plot(*_thin(s["t"], s["measured"] / 1e3), ".", ms=1.5, color="0.5", label="A1·P1 − A2·P2")
            ax.plot(*_thin(s["t"], s["predicted"] / 1e3), ".", ms=1.5, color="tab:red",
                    label="m·ẍ + b·ẋ + Fc·tanh + F0")
        ax.set_ylabel("force [kN]")
        ax.set_title(result.features[i].piece.name, fontsize=9)
    axes[0, 0].legend(fontsize=7, markerscale=5)
    axes[-1, 0].set_xlabel("t [s]")
    return fig


# each equation-error fit's residual as drawn: (key of the series, label, scale to the unit, unit)
RESIDUALS = {
    "flow": ((("measured1", "predicted1", "chamber 1"), ("measured2", "predicted2", "chamber 2")), 6e4, "l/min"),
    "pressure": ((("measured1", "predicted1", "chamber 1"), ("measured2", "predicted2", "chamber 2")), 1e-6,
                 "MPa/s"),
    "force": ((("measured", "predicted", "piston force"),), 1e-3, "kN"),
}


def residuals_figure(result: Identification) -> Figure:
    fits = result.equation_error
    fig, axes = panels((9, 2.4 * len(fits) + 0.4), len(fits), 1, TITLED, DPI)
    for ax, fit, kind in zip(axes[:, 0], fits, ("flow", "pressure", "force")):
        channels, scale, unit = RESIDUALS[kind]
        for c, (measured, predicted, label) in enumerate(channels):
            offset = 0.0
            for k, s in enumerate(fit.series):
                if measured in s and predicted in s and len(s["t"]):
                    res = (s[measured] - s[predicted]) * scale
                    ax.plot(*_thin(s["t"] + offset, res), ".", ms=1, color=("tab:blue", "tab:orange")[c],
                            label=label if k == 0 else None)
                offset += float(s["t"][-1] - s["t"][0]) + 0.5 if len(s["t"]) else 0.0
        what = {"flow": "measured − predicted chamber flow", "pressure": "measured − predicted pressure rate",
                "force": "measured − predicted piston force"}[kind]
        ax.set_title(f"{fit.title}: {what}", fontsize=9)
        ax.set_ylabel(f"[{unit}]")
        if len(channels) > 1:
            ax.legend(fontsize=7, markerscale=5, loc="upper right")
    axes[-1, 0].set_xlabel("t [s], pieces one after the other")
    return fig


def output_error_figure(result: Identification) -> Figure:
    fit = result.output_error
    fig, axes = panels((9, 7), 3, 1, STACKED, DPI, sharex=True)
    axes = axes[:, 0]
    if fit is not None:
        offset = 0.0
        for g in fit.series:
            for w in range(min(len(g["t"]), 24)):
                t = np.arange(g["t"].shape[1]) * (g["t"][w, 1] - g["t"][w, 0]) + offset
                for ax, key, scale in zip(axes, ("x", "P1", "P2"), (1e3, 1e-6, 1e-6)):
                    # the simulation as a line, the measurement over it as points: both stay visible
                    ax.plot(t, g[key + "_sim"][w] * scale, color="tab:blue", lw=1.2, zorder=1,
                            label="simulated" if w == 0 and offset == 0.0 else None)
                    ax.plot(*_thin(t, g[key][w] * scale), ".", ms=1.2, color="black", zorder=2,
                            label="measured" if w == 0 and offset == 0.0 else None)
                offset = float(t[-1]) + 0.05
    for ax, label in zip(axes, ("x1 [mm]", "P1 [MPa]", "P2 [MPa]")):
        ax.set_ylabel(label)
    axes[0].set_title("output error: measured (black points) over simulated (blue line), windows one after the "
                      "other", fontsize=9)
    if fit is not None and fit.series:
        axes[0].legend(fontsize=7, markerscale=5, loc="upper right")
    axes[-1].set_xlabel("window time [s]")
    return fig


FIGURES: dict[str, Callable[[Identification], Figure]] = {
    "segments": segments_figure, "flows": flows_figure, "pressure_rates": pressure_rates_figure,
    "force": force_figure, "residuals": residuals_figure, "output_error": output_error_figure,
}


def write_all(result: Identification, out: Path) -> list[Path]:
    """Every figure into `out`, as `<name>.png`."""
    return [save(draw(result), out / f"{name}.png") for name, draw in FIGURES.items()]
