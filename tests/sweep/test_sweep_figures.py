"""The sweep's figures (arcgen.sweep.figures) are laid out by fixed margins (tests/figure_layout.py)
for the parameters and error ranges a sweep can have."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from figure_layout import assert_laid_out

from arcgen.sweep import figures
from arcgen.sweep.batch import METRICS, RunRecord, Trace

EXPERIMENTS = ("slow", "slow_loaded", "fast")


def records_of(names: tuple[str, str], bounds: tuple[tuple[float, float], tuple[float, float]],
               controllers: tuple[str, ...], rms_range: tuple[float, float], n: int = 60) -> list[RunRecord]:
    """n draws of two parameters within `bounds`, RMS errors spread over `rms_range` [mm], a few diverged."""
    rng = np.random.default_rng(7)
    out = []
    for draw in range(n):
        values = tuple((name, float(rng.uniform(*b))) for name, b in zip(names, bounds))
        for experiment in EXPERIMENTS:
            for c in controllers:
                rms = float(np.exp(rng.uniform(*np.log(rms_range))))
                metrics = dict.fromkeys(METRICS, 0.0)
                metrics.update(rms_error_mm=rms, max_abs_error_mm=3 * rms, diverged=float(draw % 17 == 3))
                out.append(RunRecord(draw, experiment, c, values, tuple(metrics.items())))
    return out


CASES = [
    (("m", "valve_hz"), ((1500.0, 5000.0), (8.0, 25.0)), (0.05, 20.0)),
    (("Ps", "beta_e"), ((8e6, 2.1e7), (1e8, 5e8)), (0.002, 400.0)),
    (("kq_scale", "load_force"), ((0.95, 1.05), (-2500.0, 2500.0)), (0.5, 3.0)),
    (("Fc", "b"), ((0.0, 800.0), (0.0, 12000.0)), (1.0, 1.2)),
]


@pytest.mark.parametrize(("names", "bounds", "rms"), CASES)
@pytest.mark.parametrize("controllers", [("ARC", "DRC", "PID"), ("ARC",)])
def test_distributions_and_map_fit_their_figure(names: tuple[str, str], bounds: tuple, rms: tuple[float, float],
                                                controllers: tuple[str, ...]) -> None:
    records = records_of(names, bounds, controllers, rms)
    assert_laid_out(figures.distributions_figure(records))
    assert_laid_out(figures.robustness_map_figure(records, names, 1.0, dict(zip(names, bounds))))


@pytest.mark.parametrize("scale", [1e-4, 0.05, 3.0])
def test_worst_traces_fit_their_figure(scale: float) -> None:
    records = records_of(("m", "valve_hz"), ((1500.0, 5000.0), (8.0, 25.0)), ("ARC", "DRC", "PID"), (0.1, 10.0), 3)
    t = np.arange(1200) * 5e-3
    traces = [Trace(r, 1e-3, 5, (scale * np.sin(t * (1 + k)) - scale * 0.4).astype(np.float32))
              for k, r in enumerate(records[:9])]
    assert_laid_out(figures.worst_traces_figure(traces))


def test_write_all_writes_the_three_pngs(tmp_path: Path) -> None:
    records = records_of(("m", "valve_hz"), ((1500.0, 5000.0), (8.0, 25.0)), ("ARC", "PID"), (0.1, 10.0), 12)
    traces = [Trace(r, 1e-3, 5, np.zeros(100, dtype=np.float32)) for r in records[:4]]
    written = figures.write_all(records, traces, ["m", "valve_hz"], 1.0, tmp_path)
    assert [p.name for p in written] == ["error_distributions.png", "robustness_map.png", "worst_runs.png"]
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
