"""Whether the identified values explain the logs they came from; identify writes nothing that fails.

Three checks after the output-error refinement, each naming the parameter (or the log and the
channel) and the likely cause:
- the residual: every window's RMS misfit of x1, P1, P2 in noise units; a log whose median window
  is above `MAX_RESIDUAL`, or more than `MAX_SHARE` of all windows above it, is not explained.
  The noise unit of a pressure is its noise σ from the logs, but at least `PRESSURE_RESOLUTION` of
  Ps − Pr (dp_min's default: the pressure resolution the controller's model is written to), so that
  a quieter sensor does not turn the same misfit into a refusal;
- the two stages: the equation-error and the refinement's value of a parameter differ by more than
  3 combined σ plus the first stage's known structural error (`ALLOWANCE`, a fraction of it);
- a fence: a parameter that ended on a bound of the refinement (`output_error.fences`);
- βe's structure: refitted as two moduli, of the chambers below and above the median pressure
  (`output_error.pressure_split`), it differs by more than βe's `ALLOWANCE` (and beyond the two
  halves' intervals): the bulk modulus depends on the pressure (entrained air) far more than a
  constant βe with a widened interval can stand for (a smaller spread only widens βe's interval);
- a leakage: the refinement's internal leakage beyond the model file's Ctm, when it is above its
  noise (3 σ) and passes more than `LEAK_SHARE` of the valve's full flow at half the supply: the
  model file's leakage is wrong (the values are written only with --accept-poor-fit).
The valve's two stages are compared by the delay they give: τ of a first-order lag, 2ζ/ωn of a
second-order valve.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from arcgen.identify.equation_error import Estimate, Fit, WindowResidual

MAX_RESIDUAL = 3.0  # noise units
MAX_SHARE = 0.25  # of the windows
PRESSURE_RESOLUTION = 0.01  # of Ps - Pr
ALLOWANCE = {"kq1": 0.05, "kq2": 0.05, "beta_e": 0.25, "m": 0.25, "b": 1.0, "Fc": 1.0, "tau": 0.5}
LEAK_SHARE = 0.02  # of the valve's full flow at half the supply
CAUSES = {
    "kq1": "a leakage the model file does not give, or a supply pressure other than the model file's",
    "kq2": "a leakage the model file does not give, or a supply pressure other than the model file's",
    "beta_e": "a leakage the model file does not give, or valve dynamics other than a first-order lag",
    "m": "valve dynamics or friction the force balance does not model",
    "b": "friction that is not the controller's law",
    "Fc": "friction that is not the controller's law",
    "tau": "a valve faster than the logs resolve, or not a lag of first or second order",
    "zeta": "a valve faster than the logs resolve, or not a lag of first or second order",
    "Ctm": "a leakage far larger than a cylinder has: the pressure columns or their units",
}
CHANNEL_CAUSES = {"x1": "motion the model does not follow (a leakage the model file does not give, friction that is not the "
                        "controller's law, a load)",
                  "P1": "pressure dynamics the model lacks (a leakage the model file does not give, "
                        "a valve of another order)",
                  "P2": "pressure dynamics the model lacks (a leakage the model file does not give, "
                        "a valve of another order)"}
UNITS = {"kq1": "m³/(s·V·√Pa)", "kq2": "m³/(s·V·√Pa)", "beta_e": "Pa", "m": "kg", "b": "N·s/m", "Fc": "N",
         "tau": "s", "zeta": "1", "Ctm": "m³/(s·Pa)"}


@dataclass(frozen=True)
class Verdict:
    """The residual (noise units: overall median window, worst log) and every problem found."""

    median: float
    worst_log: str
    worst: float
    share: float
    problems: list[str]

    @property
    def summary(self) -> str:
        return (f"residual {self.median:.2g} σ (median window), {self.worst:.2g} σ in {self.worst_log} (its median), "
                f"{100 * self.share:.0f} % of windows above {MAX_RESIDUAL:g} σ")


def scaled(w: WindowResidual, span: float) -> dict[str, float]:
    """The window's residual per channel in noise units (pressures at least PRESSURE_RESOLUTION·span)."""
    k = w.sigma_p / max(w.sigma_p, PRESSURE_RESOLUTION * span)
    return {"x1": w.x, "P1": w.P1 * k, "P2": w.P2 * k}


def rms(channels: Mapping[str, float]) -> float:
    return math.sqrt(sum(v * v for v in channels.values()) / len(channels))


def verdict(oe: Fit, first: Mapping[str, Estimate], wanted: Sequence[str], span: float,
            full_flow: float | None = None, Ctm: float = 0.0) -> Verdict:
    """Check the refinement `oe` against the logs and the first stage's values `first`; `full_flow`
    [m³/s] is the valve's full flow at half the supply, `Ctm` the model file's internal leakage."""
    problems: list[str] = []
    windows = [scaled(w, span) for w in oe.windows]
    values = np.array([rms(c) for c in windows]) if windows else np.zeros(1)
    logs = sorted({w.log for w in oe.windows})
    medians = {log: float(np.median([v for w, v in zip(oe.windows, values) if w.log == log])) for log in logs}
    worst_log = max(medians, key=medians.get) if medians else "-"
    worst = medians.get(worst_log, 0.0)
    share = float(np.mean(values > MAX_RESIDUAL))
    median = float(np.median(values))
    if worst > MAX_RESIDUAL or share > MAX_SHARE:
        bad = [c for w, c in zip(oe.windows, windows) if w.log == worst_log]
        channel = max(("x1", "P1", "P2"), key=lambda ch: float(np.median([c[ch] for c in bad])))
        problems.append(f"the refined model leaves a residual of {worst:.2g} σ in {worst_log} (median of its windows, "
                        f"worst in {channel}; {100 * share:.0f} % of all windows above {MAX_RESIDUAL:g} σ): "
                        f"likely {CHANNEL_CAUSES[channel]}")
    for name in (*wanted, "tau"):
        if name not in first or name not in oe.estimates or oe.estimates[name].stage != "output error":
            continue
        a, b = first[name], oe.estimates[name]
        if name == "tau" and "zeta" in oe.estimates:  # a second-order valve: its delay 2ζ/ωn
            z = oe.estimates["zeta"].value
            b = Estimate("tau", 2.0 * z * b.value, 2.0 * z * b.sigma, b.stage, b.data)
        sa = a.sigma if math.isfinite(a.sigma) else 0.0
        allowed = 3.0 * math.hypot(sa, b.sigma) + ALLOWANCE[name] * abs(a.value)
        if abs(b.value - a.value) > allowed:
            shown = "valve τ" if name == "tau" else name
            problems.append(f"{shown}: equation error {_pm(a.value, sa)}, refinement {_pm(b.value, b.sigma)} "
                            f"{UNITS[name]} ({100 * (b.value / a.value - 1):+.0f} %): the stages disagree beyond their "
                            f"intervals; likely {CAUSES[name]}")
    split = oe.interval_sources.get("pressure split")
    if split is not None and "beta_e" in wanted and abs(split[1] - split[0]) > math.log1p(ALLOWANCE["beta_e"]) and split[4] > 0:
        problems.append(f"beta_e: fitted separately on the chambers below and above {split[5] / 1e6:.2g} MPa, the two "
                        f"differ by {100 * (math.exp(split[1] - split[0]) - 1):+.0f} %, more than a constant βe can "
                        "stand for: likely a pressure-dependent bulk modulus (entrained air?)")
    leak = oe.estimates.get("Ctm")
    if leak is not None and full_flow is not None and leak.sigma > 0 and leak.value > 3.0 * leak.sigma:
        flow = leak.value * 0.5 * span
        if flow > LEAK_SHARE * full_flow:
            problems.append(f"Ctm: the logs show an internal leakage of {leak.value:.2g} ± {2 * leak.sigma:.1g} "
                            f"m³/(s·Pa) beyond the model file's {Ctm:g} ({6e4 * flow:.2g} l/min at "
                            f"{0.5 * span / 1e6:.3g} MPa, {100 * flow / full_flow:.0f} % of the valve's full flow): "
                            f"likely a worn piston seal or a bypass; give plant.Ctm: {Ctm + leak.value:.2g}")
    for name, where in oe.at_bound.items():
        shown = {"tau": "valve τ", "zeta": "valve damping"}.get(name, name)
        problems.append(f"{shown}: the refinement ended at {where}; likely {CAUSES.get(name, 'a model the logs contradict')}")
    return Verdict(median, worst_log, worst, share, problems)


def _pm(value: float, sigma: float) -> str:
    return f"{value:.4g} ± {sigma:.2g}"
