"""The figures of `arcgen sim` (arcgen.sim.figures) are laid out by fixed margins (tests/figure_layout.py):
every label within its figure and clear of the other panels, at the scales a run can have (errors of
micrometres to a diverging metre, pressures to 35 MPa, estimates of either sign), and the files are PNGs."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from figure_layout import assert_laid_out

from arcgen.hydraulics.model import load_model
from arcgen.sim import figures
from arcgen.sim.closed_loop import RunLog

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENTS = ("slow", "slow_loaded", "fast")
CONTROLLERS = ("ARC", "DRC", "PID", "PID_best")


@pytest.fixture(scope="module")
def spec():
    return load_model(ROOT / "examples" / "swing_arm.yaml")


def logs_of(scale: float, pressure: float, theta: float, n: int = 400) -> list[RunLog]:
    """A run of every experiment and controller: errors of amplitude `scale` [m], pressures up to
    `pressure` [Pa], estimates of size `theta`."""
    t = np.linspace(0.0, 4.0, n)
    out = []
    for e, experiment in enumerate(EXPERIMENTS):
        for c, controller in enumerate(CONTROLLERS):
            ref = np.column_stack([0.1 * np.sin(t + e), 0.1 * np.cos(t + e)])
            state = np.column_stack([ref[:, 0] + scale * (c + 1) * np.sin(7 * t), ref[:, 1],
                                     pressure * (0.5 + 0.5 * np.sin(t)), pressure * (0.5 - 0.4 * np.cos(t))])
            adaptive = not controller.startswith("PID")
            run = SimpleNamespace(experiment=experiment, controller=controller,
                                  trajectory=SimpleNamespace(name=f"{experiment} move"))
            out.append(RunLog(run=run, t=t, ref=ref, state=state, y=state, xv=10.0 * np.sin(3 * t + c),
                              theta=np.column_stack([theta * (1 + 0.1 * np.sin(t)), -theta * np.cos(t)])
                              if adaptive else None, z=None, status=0, diverged=False))
    return out


SCALES = [(2e-7, 2e6, 0.8), (3e-3, 2.1e7, 4e3), (1.5, 3.5e7, -2e5)]


@pytest.mark.parametrize(("scale", "pressure", "theta"), SCALES)
def test_sim_figures_fit(spec, scale: float, pressure: float, theta: float) -> None:
    logs = logs_of(scale, pressure, theta)
    assert_laid_out(figures.trajectories_figure(logs))
    for experiment in EXPERIMENTS:
        group = [log for log in logs if log.run.experiment == experiment]
        assert_laid_out(figures.errors_figure(experiment, group, 0.01))
    assert_laid_out(figures.pressures_figure(logs, spec))
    assert_laid_out(figures.valve_figure(logs, spec))
    assert_laid_out(figures.theta_figure(logs, {"slow": theta, "fast": 2 * theta}))


def test_one_experiment_and_two_controllers_fit(spec) -> None:
    logs = [log for log in logs_of(1e-3, 2e7, 10.0) if log.run.experiment == "fast"
            and log.run.controller in ("ARC", "PID")]
    assert_laid_out(figures.pressures_figure(logs, spec))
    assert_laid_out(figures.valve_figure(logs, spec))
    assert_laid_out(figures.theta_figure(logs, {}))


def loop(gain: float, pole: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of L(z) = −C(zI − A)⁻¹B: an integrator and a lag, crossing over with a phase margin."""
    a = np.array([[1.0, 1.0], [0.0, pole]])
    return a, np.array([0.0, 1.0]), np.array([-gain * (1.0 - pole), 0.0])


@pytest.mark.parametrize("count", [1, 2, 4])
def test_loop_bode_fits_with_its_legend(count: int, tmp_path: Path) -> None:
    systems = [(f"worst corner: θ1 at its bound, βe 2e8 Pa, valve 8 Hz, 0.25 m/s, 2 samples late ({k})",
                loop(0.02 * (k + 1), 0.9)) for k in range(count)]
    fig = figures.loop_bode_figure(systems, 1e-3, "swing_arm: return ratio at the valve command")
    assert len(fig.legends) == 1 and len(fig.legends[0].get_texts()) == count
    assert "phase margin" in fig.legends[0].get_texts()[0].get_text()
    assert_laid_out(fig)
    path = figures.loop_bode(systems, 1e-3, tmp_path / "bode.png", "title")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_write_all_writes_pngs(spec, tmp_path: Path) -> None:
    written = figures.write_all(logs_of(1e-3, 2e7, 10.0), spec, {"slow": 10.0}, 0.01, tmp_path)
    assert [p.name for p in written] == ["trajectories.png", "errors_slow.png", "errors_slow_loaded.png",
                                         "errors_fast.png", "pressures.png", "valve.png", "theta.png"]
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
