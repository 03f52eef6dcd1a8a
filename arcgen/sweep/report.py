"""report.md of a sweep, and the `arcgen sim` command that replays a run."""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from arcgen.sweep.batch import RunRecord
from arcgen.sweep.outputs import summary
from arcgen.sim.rig import PARAMETERS
from arcgen.sweep.robustness import Ranges, map_cells, ranges_of, survival, worst_per_draw
from arcgen.sweep.sweep import SweepResult, SweepSpec

REPLAY_FLAG = "--rig"  # `arcgen sim --rig NAME=VALUE`: the true-rig values of a draw


def sim_has_rig_flag() -> bool:
    """Whether `arcgen sim` takes the true-rig values of a draw (`--rig NAME=VALUE`)."""
    import argparse

    from arcgen.cli.sim import add_parser

    parser = argparse.ArgumentParser()
    sim = add_parser(parser.add_subparsers())
    return any(REPLAY_FLAG in action.option_strings for action in sim._actions)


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


def write(path: Path, sweep: SweepSpec, result: SweepResult, model: Path, trajectory: Path | None, valve: str | None,
          limit_mm: float, figures: Sequence[Path], noise_seeds: dict[int, int]) -> None:
    varied = [v.name for v in sweep.varies]
    table = summary(result.records)
    lines = [
        f"# Robustness sweep of {sweep.spec.name}", "",
        f"Model `{model}`; experiments `{sweep.experiment_set}` "
        f"({', '.join(e.name for e in sweep.experiments)}); controllers {', '.join(sweep.controllers)} "
        f"({sweep.backend} backend); {sweep.n_draws} draws, seed {sweep.seed}; valve "
        f"{valve or 'as arcgen sim by default'}.", "",
        "## The rig's parameters drawn", "",
        "| name | unit | distribution | meaning |", "| --- | --- | --- | --- |",
        *(f"| `{v.name}` | {PARAMETERS[v.name].unit} | `{v.dist.text}` | {PARAMETERS[v.name].meaning} |"
          for v in sweep.varies),
        "",
        "Everything else is the realistic rig of `arcgen sim` (LuGre friction, entrained air, leakage, "
        "laminar orifices, end stops, sensor noise and quantisation). The controllers keep the model file's "
        "values. Draw k's values and noise seed depend only on (seed, k).", "",
        f"Run on {result.where}: {result.batches} batch(es) of up to {result.batch_size} draws, "
        f"{result.seconds:.1f} s, {result.run_steps_per_second:,.0f} run-steps/s "
        f"({result.run_samples:,} run-samples).", "",
        "## Tracking error", "",
        "RMS and max |e| of the true position [mm]; a draw survives when no run diverged and its worst "
        f"experiment's RMS error is at most {limit_mm:g} mm.", "",
        "| experiment | controller | RMS p50 | RMS p95 | RMS max | max abs p95 | saturated p95 | diverged |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for experiment, row in table.items():
        for controller, m in row.items():
            rms, peak, sat = m["rms_error_mm"], m["max_abs_error_mm"], m["saturated_fraction"]
            lines.append(f"| {experiment} | {controller} | {_fmt(rms['p50'])} | {_fmt(rms['p95'])} | "
                         f"{_fmt(rms['max'])} | {_fmt(peak['p95'])} | {sat['p95']:.3f} | {m['diverged']} |")
    lines += ["", "| controller | draws survived |", "| --- | --- |"]
    for controller in sweep.controllers:
        lines.append(f"| {controller} | {survival(result.records, controller, limit_mm):.1%} |")
    if len(varied) >= 2:
        lines += ["", _map_section(result.records, sweep.controllers, (varied[0], varied[1]), limit_mm,
                                       ranges_of(sweep.varies))]
    lines += ["", "## Worst runs", "",
              "Each command replays the draw with `arcgen sim` (the same noise and rig values; it runs all "
              "of the experiment set's experiments and ARC, DRC, PID).", ""]
    if not sim_has_rig_flag():
        lines += [f"`arcgen sim` does not take `{REPLAY_FLAG} NAME=VALUE` yet: until it does, these commands "
                  "replay the draw's sensor noise on the nominal rig only.", ""]
    for trace in result.traces:
        r = trace.record
        values = ", ".join(f"{n} = {v:.6g}" for n, v in r.values)
        lines += [f"- draw {r.draw}, {r.experiment}, {r.controller}: RMS {_fmt(r.metric('rms_error_mm'))} mm, "
                  f"max {_fmt(r.metric('max_abs_error_mm'))} mm{', diverged' if r.metric('diverged') else ''}"
                  f"{'; ' + values if values else ''}",
                  f"  `{replay_command(sweep, model, trajectory, valve, r, noise_seeds[r.draw])}`"]
    lines += ["", "## Files", "", "- `runs.csv`: one row per draw × experiment × controller",
              "- `summary.json`: {experiment: {controller: {metric: {p50, p95, max}, diverged, ...}}}",
              *(f"- `{p.name}`" for p in figures), ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def _map_section(records: Sequence[RunRecord], controllers: Sequence[str], names: tuple[str, str],
                 limit_mm: float, ranges: Ranges) -> str:
    """Per map cell, the share of draws each controller survives."""
    header = f"### Robustness map: draws survived per cell of {names[0]} × {names[1]}"
    lines = [header, "", f"| {names[0]} | {names[1]} | draws | " + " | ".join(controllers) + " |",
             "| --- | --- | --- | " + " | ".join("---" for _ in controllers) + " |"]
    worst = {c: worst_per_draw(records, c) for c in controllers}
    first = controllers[0]
    xe, ye, _, _ = map_cells(records, first, names, ranges)
    values = {r.draw: dict(r.values) for r in records if r.controller == first}
    for j in range(len(ye) - 1):
        for i in range(len(xe) - 1):
            inside = [d for d, v in values.items()
                      if (xe[i] <= v[names[0]] < xe[i + 1] or i == len(xe) - 2 and v[names[0]] == xe[-1])
                      and (ye[j] <= v[names[1]] < ye[j + 1] or j == len(ye) - 2 and v[names[1]] == ye[-1])]
            if not inside:
                continue
            shares = [f"{np.mean([worst[c][d] <= limit_mm for d in inside]):.0%}" for c in controllers]
            lines.append(f"| {xe[i]:.4g}–{xe[i + 1]:.4g} | {ye[j]:.4g}–{ye[j + 1]:.4g} | {len(inside)} | "
                         + " | ".join(shares) + " |")
    return "\n".join(lines)

