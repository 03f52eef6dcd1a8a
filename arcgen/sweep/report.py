"""report.md of a sweep (templates/report/sweep.md.j2 lays out the values formatted here), and the
`arcgen sim` command that replays a run."""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arcgen.codegen.render import render
from arcgen.sweep.batch import RunRecord
from arcgen.sweep.outputs import summary
from arcgen.sim.rig import PARAMETERS
from arcgen.sweep.robustness import Ranges, map_cells, ranges_of, survival, worst_per_draw
from arcgen.sweep.sweep import SweepResult, SweepSpec

REPLAY_FLAG = "--rig"  # `arcgen sim --rig NAME=VALUE`: the true-rig values of a draw


def replay_command(sweep: SweepSpec, model: Path, trajectory: Path | None, valve: str | None, record: RunRecord,
                   noise_seed: int) -> str:
    """`arcgen sim` with the draw's noise seed and rig values: it reruns the draw's experiments
    with ARC, DRC and PID (the run is the row of `record.experiment` and `record.controller`)."""
    words = ["arcgen", "sim", str(model)]
    words += ["--trajectory", str(trajectory)] if trajectory is not None else ["--experiment", sweep.experiment_set]
    words += ["--backend", sweep.backend, "--seed", str(noise_seed)]
    if valve is not None:
        words += ["--valve", valve]
    for name, value in record.values:
        words += [REPLAY_FLAG, f"{name}={value!r}"]
    return shlex.join(words)


def _fmt(value: float) -> str:
    return "∞" if np.isinf(value) else f"{value:.3g}"


@dataclass(frozen=True)
class SweepReport:
    """What the report of a sweep states: the sweep and its result, the command's model, trajectory and valve,
    the survival limit, the figures drawn and each traced draw's noise seed (for its replay command)."""

    sweep: SweepSpec
    result: SweepResult
    model: Path
    trajectory: Path | None
    valve: str | None
    limit_mm: float
    figures: Sequence[Path]
    noise_seeds: dict[int, int]


TEMPLATE = "report/sweep.md.j2"


def write(path: Path, report: SweepReport) -> None:
    """Write report.md (templates/report/sweep.md.j2)."""
    path.write_text(render(TEMPLATE, context(report)), encoding="utf-8")


def context(report: SweepReport) -> dict[str, Any]:
    """The report's values, formatted: what the template lays out (a section left out is None)."""
    sweep, result, limit_mm = report.sweep, report.result, report.limit_mm
    varied = [v.name for v in sweep.varies]
    tracking = []
    for experiment, row in summary(result.records).items():
        for controller, m in row.items():
            rms, peak, sat = m["rms_error_mm"], m["max_abs_error_mm"], m["saturated_fraction"]
            tracking.append([experiment, controller, _fmt(rms["p50"]), _fmt(rms["p95"]), _fmt(rms["max"]),
                             _fmt(peak["p95"]), f"{sat['p95']:.3f}", f"{m['diverged']}"])
    worst = []
    for trace in result.traces:
        r = trace.record
        worst.append({"draw": r.draw, "experiment": r.experiment, "controller": r.controller,
                      "rms": _fmt(r.metric("rms_error_mm")), "max": _fmt(r.metric("max_abs_error_mm")),
                      "diverged": bool(r.metric("diverged")),
                      "rig_values": ", ".join(f"{n} = {v:.6g}" for n, v in r.values),
                      "command": replay_command(sweep, report.model, report.trajectory, report.valve, r,
                                                report.noise_seeds[r.draw])})
    return {
        "name": sweep.spec.name,
        "model": str(report.model),
        "experiment_set": sweep.experiment_set,
        "experiments": ", ".join(e.name for e in sweep.experiments),
        "controllers": ", ".join(sweep.controllers),
        "backend": sweep.backend,
        "draws": sweep.n_draws,
        "seed": sweep.seed,
        "valve": report.valve or "as arcgen sim by default",
        "parameters": [{"name": v.name, "unit": PARAMETERS[v.name].unit, "dist": v.dist.text,
                        "meaning": PARAMETERS[v.name].meaning} for v in sweep.varies],
        "where": result.where,
        "batches": result.batches,
        "batch_size": result.batch_size,
        "seconds": f"{result.seconds:.1f}",
        "steps_per_second": f"{result.run_steps_per_second:,.0f}",
        "samples": f"{result.run_samples:,}",
        "limit_mm": f"{limit_mm:g}",
        "tracking": tracking,
        "survival": [[c, f"{survival(result.records, c, limit_mm):.1%}"] for c in sweep.controllers],
        "robustness_map": (_map_section(result.records, sweep.controllers, (varied[0], varied[1]), limit_mm,
                                        ranges_of(sweep.varies)) if len(varied) >= 2 else None),
        "worst": worst,
        "figures": [p.name for p in report.figures],
    }


def _map_section(records: Sequence[RunRecord], controllers: Sequence[str], names: tuple[str, str],
                 limit_mm: float, ranges: Ranges) -> dict[str, Any]:
    """Per map cell, the share of draws each controller survives."""
    worst = {c: worst_per_draw(records, c) for c in controllers}
    first = controllers[0]
    xe, ye, _, _ = map_cells(records, first, names, ranges)
    values = {r.draw: dict(r.values) for r in records if r.controller == first}
    rows = []
    for j in range(len(ye) - 1):
        for i in range(len(xe) - 1):
            inside = [d for d, v in values.items()
                      if (xe[i] <= v[names[0]] < xe[i + 1] or i == len(xe) - 2 and v[names[0]] == xe[-1])
                      and (ye[j] <= v[names[1]] < ye[j + 1] or j == len(ye) - 2 and v[names[1]] == ye[-1])]
            if not inside:
                continue
            shares = [f"{np.mean([worst[c][d] <= limit_mm for d in inside]):.0%}" for c in controllers]
            rows.append([f"{xe[i]:.4g}–{xe[i + 1]:.4g}", f"{ye[j]:.4g}–{ye[j + 1]:.4g}", f"{len(inside)}", *shares])
    return {"names": list(names), "controllers": list(controllers), "rows": rows}
