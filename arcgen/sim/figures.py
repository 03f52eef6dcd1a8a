"""Figures of a comparison, as PNG files (matplotlib, Agg): the paper's Figs. 3–6 and more.

- `trajectories.png`: the references (Fig. 3), position and velocity;
- `errors_<experiment>.png`: tracking errors with the three controllers overlaid (Figs. 4–6),
  full scale and zoomed on the model-based controllers;
- `pressures.png`, `valve.png`, `theta.png`: chamber pressures, valve commands, and the
  estimates θ̂1, θ̂2 against time;
- `loop_bode.png`: the loop's return ratio at the valve command, its margins marked.

Each `<name>_figure` builds the figure (arcgen.sim.panels: no pyplot, fixed margins in inches, which
tests/sim/test_sim_figures.py checks hold its labels) and `<name>` saves it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.closed_loop import RunLog
from arcgen.sim.panels import Margins, panels, save

COLOURS = {"ARC": "tab:blue", "DRC": "tab:orange", "PID": "tab:green", "PID_best": "tab:olive"}
DPI = 110

# room for: a y label and y tick labels of up to 7 characters left of a panel; its title above it;
# x tick labels (and the x label of the last row) below it
STACKED = Margins(left=1.0, right=0.2, bottom=0.55, top=0.35, hgap=0.2)  # panels sharing x, one title
TITLED = Margins(left=1.0, right=0.2, bottom=0.55, top=0.35, hgap=0.6)  # each panel titled, its own x ticks
PRESSURES = Margins(left=0.9, right=0.15, bottom=0.55, top=0.3, wgap=0.15, hgap=0.6)  # y shared along a row
THETA = Margins(left=1.0, right=0.15, bottom=0.55, top=0.35, wgap=1.1, hgap=0.6)
BODE = Margins(left=0.9, right=0.2, bottom=0.6, top=0.35, hgap=0.2)  # + the legend's rows below
BODE_LEGEND_ROW = 0.36  # inches a legend entry of two lines takes


def _by_experiment(logs: Sequence[RunLog]) -> dict[str, list[RunLog]]:
    out: dict[str, list[RunLog]] = {}
    for log in logs:
        out.setdefault(log.run.experiment, []).append(log)
    return out


def trajectories(logs: Sequence[RunLog], path: Path) -> Path:
    """Desired position and velocity of every distinct reference (the paper's Fig. 3)."""
    return save(trajectories_figure(logs), path)


def trajectories_figure(logs: Sequence[RunLog]) -> Figure:
    """The figure of `trajectories`."""
    seen: dict[str, RunLog] = {}
    for log in logs:
        seen.setdefault(log.run.trajectory.name, log)
    fig, axes = panels((8, 6), 2, 1, STACKED, DPI, sharex=True)
    ax_x, ax_v = axes[:, 0]
    for name, log in seen.items():
        ax_x.plot(log.t, log.ref[:, 0] * 1e3, label=name)
        ax_v.plot(log.t, log.ref[:, 1], label=name)
    ax_x.set_ylabel("desired position x1d [mm]")
    ax_v.set_ylabel("desired velocity [m/s]")
    ax_v.set_xlabel("time [s]")
    ax_x.set_title("Reference trajectories")
    ax_x.legend()
    for ax in (ax_x, ax_v):
        ax.grid(alpha=0.3)
    return fig


def errors(experiment: str, logs: Sequence[RunLog], noise_mm: float, path: Path) -> Path:
    """Tracking errors x1 − x1d of the true position: all controllers, then ARC and DRC zoomed."""
    return save(errors_figure(experiment, logs, noise_mm), path)


def errors_figure(experiment: str, logs: Sequence[RunLog], noise_mm: float) -> Figure:
    """The figure of `errors`."""
    fig, axes = panels((9, 6.5), 2, 1, TITLED, DPI, sharex=True)
    axes = axes[:, 0]
    model_based = [log for log in logs if not log.run.controller.startswith("PID")]
    for ax, group in zip(axes, (logs, model_based)):
        for log in group:
            c = log.run.controller
            ax.plot(log.t, log.error * 1e3, color=COLOURS.get(c), lw=0.9, label=c)
        for sign in (-1, 1):
            ax.axhline(sign * noise_mm, color="grey", ls=":", lw=0.8)
        ax.set_ylabel("tracking error [mm]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right")
    axes[0].set_title(f"Tracking errors, {experiment} (dotted: ±1σ of the position noise)")
    if model_based:
        peak = max(float(np.max(np.abs(log.error))) for log in model_based) * 1e3
        axes[1].set_ylim(-1.15 * max(peak, noise_mm), 1.15 * max(peak, noise_mm))
    axes[1].set_title("ARC and DRC only")
    axes[1].set_xlabel("time [s]")
    return fig


def pressures(logs: Sequence[RunLog], spec: ModelSpec, path: Path) -> Path:
    """Chamber pressures P1, P2 of every run, one row per experiment and one column per controller."""
    return save(pressures_figure(logs, spec), path)


def pressures_figure(logs: Sequence[RunLog], spec: ModelSpec) -> Figure:
    """The figure of `pressures`."""
    groups = _by_experiment(logs)
    controllers = list(dict.fromkeys(log.run.controller for log in logs))
    fig, axes = panels((4 * len(controllers), 2.6 * len(groups)), len(groups), len(controllers), PRESSURES, DPI,
                       sharex="row", sharey=True)
    for i, (experiment, group) in enumerate(groups.items()):
        for log in group:
            ax = axes[i, controllers.index(log.run.controller)]
            ax.plot(log.t, log.state[:, 2] / 1e6, lw=0.8, label="P1 (head end)")
            ax.plot(log.t, log.state[:, 3] / 1e6, lw=0.8, label="P2 (rod end)")
            ax.axhline(spec.plant.Ps / 1e6, color="k", ls="--", lw=0.7, label="Ps")
            ax.set_title(f"{experiment}, {log.run.controller}", fontsize=9)
            ax.grid(alpha=0.3)
        axes[i, 0].set_ylabel("pressure [MPa]")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8)
    return fig


def valve(logs: Sequence[RunLog], spec: ModelSpec, path: Path) -> Path:
    """Valve commands of the three controllers, one panel per experiment."""
    return save(valve_figure(logs, spec), path)


def valve_figure(logs: Sequence[RunLog], spec: ModelSpec) -> Figure:
    """The figure of `valve`."""
    groups = _by_experiment(logs)
    fig, axes = panels((9, 2.6 * len(groups)), len(groups), 1, TITLED, DPI)
    for ax, (experiment, group) in zip(axes[:, 0], groups.items()):
        for log in group:
            c = log.run.controller
            ax.plot(log.t, log.xv, color=COLOURS.get(c), lw=0.6, label=c)
        for sign in (-1, 1):
            ax.axhline(sign * spec.controller.xv_max, color="k", ls="--", lw=0.7)
        ax.set_title(f"Valve command, {experiment}", fontsize=10)
        ax.set_ylabel("xv [V]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    return fig


def theta(logs: Sequence[RunLog], true_theta1: dict[str, float], path: Path) -> Path:
    """θ̂1 and θ̂2 of the adaptive controllers, with the true θ1 = Sc3·A1/m of each experiment."""
    return save(theta_figure(logs, true_theta1), path)


def theta_figure(logs: Sequence[RunLog], true_theta1: dict[str, float]) -> Figure:
    """The figure of `theta`."""
    groups = _by_experiment(logs)
    fig, axes = panels((10, 2.6 * len(groups)), len(groups), 2, THETA, DPI)
    for i, (experiment, group) in enumerate(groups.items()):
        for log in group:
            if log.theta is None:
                continue
            c = log.run.controller
            axes[i, 0].plot(log.t, log.theta[:, 0], color=COLOURS.get(c), label=c)
            axes[i, 1].plot(log.t, log.theta[:, 1], color=COLOURS.get(c), label=c)
        if experiment in true_theta1:
            axes[i, 0].axhline(true_theta1[experiment], color="k", ls="--", lw=0.8, label="true θ1")
        axes[i, 0].set_ylabel("θ̂1 [m/s²]")
        axes[i, 1].set_ylabel("θ̂2 [m/s²]")
        axes[i, 0].set_title(f"θ̂1 (inverse mass), {experiment}", fontsize=10)
        axes[i, 1].set_title(f"θ̂2 (disturbance), {experiment}", fontsize=10)
        for ax in axes[i]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    return fig


def write_all(logs: Sequence[RunLog], spec: ModelSpec, true_theta1: dict[str, float], noise_mm: float,
              out: Path) -> list[Path]:
    """Every figure of the comparison into `out`; returns the files written."""
    paths = [trajectories(logs, out / "trajectories.png")]
    for experiment, group in _by_experiment(logs).items():
        paths.append(errors(experiment, group, noise_mm, out / f"errors_{experiment}.png"))
    paths.append(pressures(logs, spec, out / "pressures.png"))
    paths.append(valve(logs, spec, out / "valve.png"))
    paths.append(theta(logs, true_theta1, out / "theta.png"))
    return paths


def loop_bode(systems: Sequence[tuple[str, tuple[np.ndarray, np.ndarray, np.ndarray]]], dt: float, path: Path,
              title: str) -> Path:
    """`loop_bode_figure` saved as a PNG."""
    return save(loop_bode_figure(systems, dt, title), path)


def loop_bode_figure(systems: Sequence[tuple[str, tuple[np.ndarray, np.ndarray, np.ndarray]]], dt: float,
                     title: str) -> Figure:
    """A Bode plot of the return ratios `systems` [(label, (A, B, C))] of arcgen.sim.linear, broken at the valve
    command: gain in dB and phase in degrees against frequency in Hz, each loop's phase margin marked at its
    gain crossover and its gain margin at its phase crossover (python-control's stability_margins), the legend
    below the axes."""
    import control

    from arcgen.sim.linear import frequency_response

    margins = Margins(BODE.left, BODE.right, BODE.bottom + BODE_LEGEND_ROW * len(systems), BODE.top, hgap=BODE.hgap)
    fig, axes = panels((9, 7), 2, 1, margins, DPI, sharex=True)
    ax_g, ax_p = axes[:, 0]
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    low, high = -180.0, 0.0
    for (label, abc), colour in zip(systems, colours):
        response = frequency_response(*abc, dt)
        hz = response.omega / (2 * np.pi)
        values = np.asarray(response.frdata).reshape(-1)
        gain_db = 20 * np.log10(np.abs(values))
        phase = np.degrees(np.unwrap(np.angle(values)))
        phase -= 360.0 * np.round(phase[0] / 360.0)  # the low-frequency phase within ±180°
        low, high = min(low, float(phase.min())), max(high, float(phase.max()))
        gm, pm, _, wpc, wgc, _ = control.stability_margins(response)
        margins_text = []
        if np.isfinite(pm) and np.isfinite(wgc):
            margins_text.append(f"phase margin {pm:+.1f}° at {wgc / (2 * np.pi):.1f} Hz")
            at = float(np.interp(wgc / (2 * np.pi), hz, phase))
            edge = 180.0 * (2 * np.floor(at / 360.0) + 1)  # the nearest odd multiple of 180° below
            ax_p.annotate("", xy=(wgc / (2 * np.pi), at), xytext=(wgc / (2 * np.pi), edge),
                          arrowprops={"arrowstyle": "<->", "color": colour, "lw": 1.5})
            ax_g.axvline(wgc / (2 * np.pi), color=colour, ls=":", lw=0.9)
        if np.isfinite(gm) and np.isfinite(wpc) and gm > 0:
            margins_text.append(f"gain margin {20 * np.log10(gm):+.1f} dB at {wpc / (2 * np.pi):.1f} Hz")
            ax_g.annotate("", xy=(wpc / (2 * np.pi), 0.0), xytext=(wpc / (2 * np.pi), -20 * np.log10(gm)),
                          arrowprops={"arrowstyle": "<->", "color": colour, "lw": 1.5})
        name = label + (":\n" + ", ".join(margins_text) if margins_text else "")  # the loop, then its margins
        ax_g.semilogx(hz, gain_db, color=colour, lw=1.4, label=name)
        ax_p.semilogx(hz, phase, color=colour, lw=1.4)
    ax_g.axhline(0.0, color="k", lw=0.8)
    for level in (-180.0, 180.0):
        ax_p.axhline(level, color="k", lw=0.8, ls="--")
    ax_g.set_ylabel("loop gain |L| [dB]")
    ax_p.set_ylabel("loop phase ∠L [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_p.set_yticks(np.arange(90 * np.floor(low / 90), 90 * np.ceil(high / 90) + 1, 90))
    ax_p.set_ylim(low - 15, high + 15)
    ax_g.set_title(title, fontsize=11)
    for ax in (ax_g, ax_p):
        ax.grid(alpha=0.3, which="both")
    fig.legend(*ax_g.get_legend_handles_labels(), loc="lower center", fontsize=8.5, ncol=1, frameon=False)
    return fig
