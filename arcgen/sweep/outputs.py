"""runs.csv and summary.json: only the draws' values and metrics, no wall-clock values, so the
same draws give the same bytes."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence

import numpy as np

from arcgen.sweep.batch import METRICS, RunRecord

PERCENTILES = {"p50": 50.0, "p95": 95.0}
DISTRIBUTED_METRICS = ("rms_error_mm", "max_abs_error_mm", "final_error_mm", "saturated_fraction")
INTEGER_METRICS = ("diverged", "status_bits")


def _cell(name: str, value: float) -> str:
    return str(int(value)) if name in INTEGER_METRICS else repr(float(value))


def runs_csv(records: Sequence[RunRecord], varied: Sequence[str]) -> str:
    """One row per draw × experiment × controller: draw, experiment, controller, the varied
    parameters (named as in --vary), then the metrics."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["draw", "experiment", "controller", *varied, *METRICS])
    for r in records:
        values = dict(r.values)
        metrics = dict(r.metrics)
        writer.writerow([r.draw, r.experiment, r.controller, *(repr(float(values[n])) for n in varied),
                         *(_cell(m, metrics[m]) for m in METRICS)])
    return out.getvalue()


def summary(records: Sequence[RunRecord]) -> dict[str, dict[str, dict[str, object]]]:
    """{experiment: {controller: {metric: {p50, p95, max}, diverged: count, status_bits: OR}}}."""
    groups: dict[str, dict[str, list[RunRecord]]] = {}
    for r in records:
        groups.setdefault(r.experiment, {}).setdefault(r.controller, []).append(r)
    table: dict[str, dict[str, dict[str, object]]] = {}
    for experiment, by_controller in groups.items():
        table[experiment] = {}
        for controller, rows in by_controller.items():
            entry: dict[str, object] = {}
            for metric in DISTRIBUTED_METRICS:
                values = np.array([r.metric(metric) for r in rows])
                entry[metric] = {**{k: float(np.percentile(values, q)) for k, q in PERCENTILES.items()},
                                 "max": float(values.max())}
            entry["diverged"] = int(sum(r.metric("diverged") for r in rows))
            bits = 0
            for r in rows:
                bits |= int(r.metric("status_bits"))
            entry["status_bits"] = bits
            entry["runs"] = len(rows)
            table[experiment][controller] = entry
    return table


def summary_json(records: Sequence[RunRecord]) -> str:
    return json.dumps(summary(records), indent=2) + "\n"
