"""Figures of a comparison, as PNG files (matplotlib, Agg): the paper's Figs. 3–6 and more.

- `trajectories.png`: the references (Fig. 3), position and velocity;
- `errors_<experiment>.png`: tracking errors with the three controllers overlaid (Figs. 4–6),
  full scale and zoomed on the model-based controllers;
- `pressures.png`, `valve.png`, `theta.png`: chamber pressures, valve commands, and the
  estimates θ̂1, θ̂2 against time.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend is chosen first)
import numpy as np  # noqa: E402

from arcgen.hydraulics.model import ModelSpec  # noqa: E402
from arcgen.sim.closed_loop import RunLog  # noqa: E402

COLOURS = {"ARC": "tab:blue", "DRC": "tab:orange", "PID": "tab:green", "PID_best": "tab:olive"}
DPI = 110


def _by_experiment(logs: Sequence[RunLog]) -> dict[str, list[RunLog]]:
    out: dict[str, list[RunLog]] = {}
    for log in logs:
        out.setdefault(log.run.experiment, []).append(log)
    return out


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def trajectories(logs: Sequence[RunLog], path: Path) -> Path:
    """Desired position and velocity of every distinct reference (the paper's Fig. 3)."""
    seen: dict[str, RunLog] = {}
    for log in logs:
        seen.setdefault(log.run.trajectory.name, log)
    fig, (ax_x, ax_v) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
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
    return _save(fig, path)


def errors(experiment: str, logs: Sequence[RunLog], noise_mm: float, path: Path) -> Path:
    """Tracking errors x1 − x1d of the true position: all controllers, then ARC and DRC zoomed."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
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
    return _save(fig, path)


def pressures(logs: Sequence[RunLog], spec: ModelSpec, path: Path) -> Path:
    """Chamber pressures P1, P2 of every run, one row per experiment and one column per controller."""
    groups = _by_experiment(logs)
    controllers = list(dict.fromkeys(log.run.controller for log in logs))
    fig, axes = plt.subplots(len(groups), len(controllers), figsize=(4 * len(controllers), 2.6 * len(groups)),
                             sharex="row", sharey=True, squeeze=False)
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
    return _save(fig, path)


def valve(logs: Sequence[RunLog], spec: ModelSpec, path: Path) -> Path:
    """Valve commands of the three controllers, one panel per experiment."""
    groups = _by_experiment(logs)
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 2.6 * len(groups)), squeeze=False)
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
    return _save(fig, path)


def theta(logs: Sequence[RunLog], true_theta1: dict[str, float], path: Path) -> Path:
    """θ̂1 and θ̂2 of the adaptive controllers, with the true θ1 = Sc3·A1/m of each experiment."""
    groups = _by_experiment(logs)
    fig, axes = plt.subplots(len(groups), 2, figsize=(10, 2.6 * len(groups)), squeeze=False)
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
    return _save(fig, path)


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
    """A Bode plot of the return ratios `systems` [(label, (A, B, C))] of arcgen.sim.linear, broken at the valve
    command: gain in dB and phase in degrees against frequency in Hz, each loop's phase margin marked at its
    gain crossover and its gain margin at its phase crossover (python-control's stability_margins), the legend
    below the axes."""
    import control

    from arcgen.sim.linear import frequency_response

    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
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
        name = label
        if np.isfinite(pm) and np.isfinite(wgc):
            name += f": phase margin {pm:+.1f}° at {wgc / (2 * np.pi):.1f} Hz"
            at = float(np.interp(wgc / (2 * np.pi), hz, phase))
            edge = 180.0 * (2 * np.floor(at / 360.0) + 1)  # the nearest odd multiple of 180° below
            ax_p.annotate("", xy=(wgc / (2 * np.pi), at), xytext=(wgc / (2 * np.pi), edge),
                          arrowprops={"arrowstyle": "<->", "color": colour, "lw": 1.5})
            ax_g.axvline(wgc / (2 * np.pi), color=colour, ls=":", lw=0.9)
        if np.isfinite(gm) and np.isfinite(wpc) and gm > 0:
            name += f", gain margin {20 * np.log10(gm):+.1f} dB at {wpc / (2 * np.pi):.1f} Hz"
            ax_g.annotate("", xy=(wpc / (2 * np.pi), 0.0), xytext=(wpc / (2 * np.pi), -20 * np.log10(gm)),
                          arrowprops={"arrowstyle": "<->", "color": colour, "lw": 1.5})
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
    fig.tight_layout(rect=(0, 0.01 + 0.028 * len(systems), 1, 1))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
