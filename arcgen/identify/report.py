"""`--report DIR`: report.md (logs, segments, every fit with its condition number, the estimates
of both stages with ±2σ intervals) and the PNG figures of `figures`. The figures are drawn into a
private temporary folder; every file then goes into DIR through arcgen.codegen.files, with the identified
model file, all checked before any is written (no link followed, no file replaced that arcgen did
not write there). report.md is templates/report/identify.md.j2: the values are formatted here."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from arcgen.codegen.render import render

from arcgen.identify.equation_error import Estimate
from arcgen.identify.output_error import WINDOW
from arcgen.identify.pipeline import Identification
from arcgen.identify.segments import FLOW_FILTER, FORCE_FILTER
from arcgen.hydraulics.model import ModelSpec

UNITS = {"kq1": "m³/(s·V·√Pa)", "kq2": "m³/(s·V·√Pa)", "beta_e": "Pa", "m": "kg", "b": "N·s/m", "Fc": "N",
         "F0": "N", "tau": "s", "zeta": "1", "Ctm": "m³/(s·Pa)"}
# The files of a report (`figures.write_all` draws the PNGs): checked before the identification runs.
FILES = ("report.md", "segments.png", "flows.png", "pressure_rates.png", "force.png", "residuals.png",
         "output_error.png")


def _cell(e: Estimate | None) -> str:
    if e is None:
        return "–"
    if not math.isfinite(e.sigma):
        return f"{e.value:.5g}"
    return f"{e.value:.5g} ± {2 * e.sigma:.2g}"


@dataclass(frozen=True)
class IdentifyReport:
    """What the report of an identification states: the result, the model file it started from (its spec and
    path) and the text of the identified model file."""

    result: Identification
    spec: ModelSpec
    model: Path
    identified: str


TEMPLATE = "report/identify.md.j2"


def report_files(report: IdentifyReport) -> dict[str, bytes]:
    """report.md and the figures, by file name."""
    from arcgen.identify import figures  # matplotlib: loaded only when figures are drawn

    with tempfile.TemporaryDirectory(prefix="arcgen-report-") as tmp:  # mkdtemp: private to this process
        pngs = figures.write_all(report.result, Path(tmp))
        files = {"report.md": markdown(report, pngs).encode("utf-8")}
        files.update((p.name, p.read_bytes()) for p in pngs)
    return files


def write_report(out: Path, report: IdentifyReport) -> list[Path]:
    """report.md and the figures into the output folder `out`; returns the files."""
    from arcgen.codegen.files import write_into

    return write_into(out, report_files(report))


def markdown(report: IdentifyReport, pngs: list[Path]) -> str:
    """report.md, its figures `pngs` (templates/report/identify.md.j2)."""
    return render(TEMPLATE, context(report, pngs))


def context(report: IdentifyReport, pngs: list[Path]) -> dict[str, Any]:
    """The report's values, formatted: what the template lays out (a section left out is None)."""
    result = report.result
    if result.valve_order == 2 and result.zeta is not None:
        valve = {"order": 2, "hz": f"{result.valve_hz:.3g}", "damping": f"{result.zeta.value:.2g}"}
    else:
        valve = {"order": 1, "hz": f"{result.valve_hz:.3g}", "tau_ms": f"{result.tau.value * 1e3:.3g}"}
    oe_fit = result.output_error
    order = None
    if oe_fit is not None and len(oe_fit.order_costs) == 2:
        c1, c2 = oe_fit.order_costs[1], oe_fit.order_costs[2]
        order = {"first": f"{c1:.6g}", "second": f"{c2:.6g}", "change": f"{100 * (1 - c2 / c1):+.2f}",
                 "kept": oe_fit.valve_order}
    verdict = None
    if result.verdict is not None:
        verdict = {"summary": result.verdict.summary, "problems": "; ".join(result.verdict.problems) or None}
    logs = []
    for f in result.features:
        dt = f.piece.dt
        logs.append([f.piece.name, f"{f.piece.t[-1] - f.piece.t[0]:.2f}", f"{dt * 1e3:.3g}", f"{f.sigma_x * 1e3:.3g}",
                     f"{f.sigma_p / 1e3:.3g}", f"{f.steady.sum() * dt:.2f}", f"{f.accelerating.sum() * dt:.2f}",
                     f"{f.transient.sum() * dt:.2f}"])
    ee = {n: e for fit in result.equation_error for n, e in fit.estimates.items()}
    oe = oe_fit.estimates if oe_fit is not None else {}
    estimates = []
    for n in [*result.wanted, "tau", "zeta", "F0", "Ctm"]:
        if n not in ee and n not in oe:
            continue
        written = (f"{result.final[n].value:.6g}" if n in result.final else
                   "–" if n != "tau" else f"{result.valve_hz:.4g} Hz")
        estimates.append([f"`{n}`", UNITS[n], _cell(ee.get(n)), _cell(oe.get(n)), written])
    fits = [[fit.title, f"{fit.samples}", f"{fit.seconds:.1f}", f"{fit.cond:.3g}", f"{fit.rms:.3g} {fit.unit}"]
            for fit in [*result.equation_error, *([oe_fit] if oe_fit is not None else [])]]
    return {
        "model_name": report.model.name,
        "parameters": ", ".join(f"`{n}`" for n in result.wanted),
        "valve": valve,
        "valve_order": order,
        "verdict": verdict,
        "logs": logs,
        "estimates": estimates,
        "fits": fits,
        "flow_window_ms": f"{FLOW_FILTER.window * 1e3:.0f}", "flow_order": FLOW_FILTER.order,
        "force_window_ms": f"{FORCE_FILTER.window * 1e3:.0f}", "force_order": FORCE_FILTER.order,
        "v_c": f"{report.spec.controller.v_c:g}",
        "window": f"{WINDOW:g}",
        "timing": ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items()),
        "figures": [{"stem": p.stem, "name": p.name} for p in pngs],
        "identified": report.identified.rstrip(),
    }
