"""`--report DIR`: report.md (logs, segments, every fit with its condition number, the estimates
of both stages with ±2σ intervals) and the PNG figures of `figures`. The figures are drawn into a
private temporary folder; every file then goes into DIR through arcgen.codegen.files, with the identified
model file, all checked before any is written (no link followed, no file replaced that arcgen did
not write there)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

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


def report_files(result: Identification, spec: ModelSpec, model: Path, identified: str) -> dict[str, bytes]:
    """report.md and the figures, by file name."""
    from arcgen.identify import figures  # matplotlib: loaded only when figures are drawn

    with tempfile.TemporaryDirectory(prefix="arcgen-report-") as tmp:  # mkdtemp: private to this process
        pngs = figures.write_all(result, Path(tmp))
        files = {"report.md": _markdown(result, spec, model, identified, pngs).encode("utf-8")}
        files.update((p.name, p.read_bytes()) for p in pngs)
    return files


def write_report(out: Path, result: Identification, spec: ModelSpec, model: Path, identified: str) -> list[Path]:
    """report.md and the figures into the output folder `out`; returns the files."""
    from arcgen.codegen.files import write_into

    return write_into(out, report_files(result, spec, model, identified))


def _markdown(result: Identification, spec: ModelSpec, model: Path, identified: str, pngs: list[Path]) -> str:
    lines = [f"# Identification of `{model.name}`", ""]
    if result.valve_order == 2 and result.zeta is not None:
        valve = f"a second-order valve of {result.valve_hz:.3g} Hz, damping {result.zeta.value:.2g}"
    else:
        valve = f"a first-order valve of {result.valve_hz:.3g} Hz (τ = {result.tau.value * 1e3:.3g} ms)"
    lines += ["Parameters identified: " + ", ".join(f"`{n}`" for n in result.wanted) + f"; {valve}.", ""]
    oe_fit = result.output_error
    if oe_fit is not None and len(oe_fit.order_costs) == 2:
        c1, c2 = oe_fit.order_costs[1], oe_fit.order_costs[2]
        lines += [f"Valve order: the refinement's cost is {c1:.6g} with a first-order valve and {c2:.6g} with a "
                  f"second-order one ({100 * (1 - c2 / c1):+.2f} %); order {oe_fit.valve_order} kept (a second order "
                  "must lower it by 2 % and by more than the BIC penalty of its extra parameter, or by 0.3 % with a "
                  "damping below 0.5, a resonance no lag has).", ""]
    if result.verdict is not None:
        lines += [f"Check: {result.verdict.summary}." + ("" if not result.verdict.problems else
                                                          " Problems: " + "; ".join(result.verdict.problems)), ""]
    lines += ["## Logs", "", "| piece | duration [s] | grid [ms] | σ(x1) [mm] | σ(P) [kPa] | constant speed [s] "
              "| accelerating [s] | pressure transients [s] |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for f in result.features:
        dt = f.piece.dt
        lines.append(f"| {f.piece.name} | {f.piece.t[-1] - f.piece.t[0]:.2f} | {dt * 1e3:.3g} | {f.sigma_x * 1e3:.3g} "
                     f"| {f.sigma_p / 1e3:.3g} | {f.steady.sum() * dt:.2f} | {f.accelerating.sum() * dt:.2f} "
                     f"| {f.transient.sum() * dt:.2f} |")
    lines += ["", "Noise levels are estimated from the logs (fourth differences); samples near the stroke ends "
              "and chambers near cavitation are not used. See `segments.png`.", ""]
    names = list(result.wanted) + ["tau", "zeta", "F0", "Ctm"]
    ee = {n: e for fit in result.equation_error for n, e in fit.estimates.items()}
    oe = result.output_error.estimates if result.output_error is not None else {}
    lines += ["## Estimates (±2σ)", "", "| parameter | unit | equation error | output error | written |",
              "| --- | --- | --- | --- | --- |"]
    for n in names:
        if n not in ee and n not in oe:
            continue
        written = f"{result.final[n].value:.6g}" if n in result.final else ("–" if n != "tau" else
                                                                             f"{result.valve_hz:.4g} Hz")
        lines.append(f"| `{n}` | {UNITS[n]} | {_cell(ee.get(n))} | {_cell(oe.get(n))} | {written} |")
    lines += ["", "tau is 1/(2π·bandwidth) of the valve (a first-order valve's time constant, a second-order one's "
              "1/ωn); zeta a second-order valve's damping. F0 is a constant force in the load equation (e.g. a "
              "weight) and Ctm an internal leakage beyond the model file's; both are fitted, not written. "
              "Intervals of the refinement: for each parameter the largest of three variances — the residual "
              "variance × (JᵀJ)⁻¹ inflated by the residuals' correlation time, a block bootstrap over 1 s blocks of "
              "windows and a leave-one-log-out jackknife (both linearised) — and the written interval holds the "
              "equation-error value too (σ at least half the two stages' difference). They hold for the model's "
              "structure; a bulk modulus that varies with pressure (entrained air) or a friction other than "
              "the controller's law biases beyond them.", ""]
    lines += ["## Fits", "", "| fit | samples | seconds | condition number | residual RMS |",
              "| --- | --- | --- | --- | --- |"]
    fits = [*result.equation_error, *([result.output_error] if result.output_error is not None else [])]
    for fit in fits:
        lines.append(f"| {fit.title} | {fit.samples} | {fit.seconds:.1f} | {fit.cond:.3g} | {fit.rms:.3g} {fit.unit} |")
    lines += ["", "## Method", "",
              f"1. Flow equation (2)-(3), quasi-steady samples (constant speed, command held, pressures steady): "
              f"A·ẋ + leakage = kq·xv·√ΔP per chamber, linear least squares → kq1, kq2. One filter of "
              f"{FLOW_FILTER.window * 1e3:.0f} ms (the double integral of the order-{FLOW_FILTER.order} "
              "Savitzky-Golay second-derivative kernel) on every term, derivatives taken as its central "
              "differences: the same gain and phase on both sides.",
              "2. Pressure dynamics, all valid samples: the same equations with the compressibility term "
              "(1/βe)·V·Ṗ, the spool xv a first-order lag of the command; 1/βe by linear least squares for each "
              "τ, τ by a bounded scalar search.",
              f"3. Force balance (1) in motion: A1·P1 − A2·P2 = m·ẍ + b·ẋ + Fc·tanh(ẋ/v_c) + F0, bounded linear "
              f"least squares (b, Fc ≥ 0); filter {FORCE_FILTER.window * 1e3:.0f} ms, order {FORCE_FILTER.order}; "
              f"v_c = {spec.controller.v_c:g} m/s from the model file (the controller's friction law).",
              f"4. Output error: windows of {WINDOW:g} s, each simulated from the measured state under the logged "
              "command (RK4), x1, P1, P2 compared with the logs in units of their noise (as logged, before the "
              "interpolation onto the grid; samples bridging lost ones left out); all parameters at once, an "
              "internal leakage beyond the model file's included, by scipy.optimize.least_squares (soft-L1 "
              "loss), fenced in around the values of 1-3 and started from several valve bandwidths; with a "
              "first-order and with a second-order valve, the order kept as above. The values written are "
              "these.", "",
              "## Timing", "", ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items()), "",
              "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in pngs]
    lines += ["", "## The identified model file", "", "```yaml", identified.rstrip(), "```", ""]
    return "\n".join(lines)
