"""The identification, stage by stage: logs → features → equation error → output error.

`identify` returns every fit (for the report) and the final estimates (for the model file): the
output-error values where that stage ran, the equation-error values otherwise.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from arcgen.identify.equation_error import Estimate, Fit, Known, flow_fit, force_fit, pressure_fit
from arcgen.identify.excitation import missing_motion, poorly_determined, refusal
from arcgen.identify.logs import IdentifyError, Log
from arcgen.identify.segments import Features, features
from arcgen.identify.signals import pieces
from arcgen.identify.trust import Verdict, verdict
from arcgen.hydraulics.model import IDENTIFIABLE, ModelSpec

Say = Callable[[str], None]


@dataclass
class Identification:
    """What `identify` found; `final` holds the values to write (SI), `tau` the valve's 1/(2π·bandwidth)
    [s] (a first-order valve's time constant, a second-order one's 1/ωn)."""

    wanted: tuple[str, ...]
    logs: list[Log]
    features: list[Features]
    equation_error: list[Fit]
    output_error: Fit | None
    final: dict[str, Estimate]
    tau: Estimate
    seconds: dict[str, float] = field(default_factory=dict)
    verdict: Verdict | None = None  # the check that the refined values explain the logs
    valve_order: int = 1  # the valve's order, chosen from the logs (or the model file's)
    zeta: Estimate | None = None  # a second-order valve's damping

    @property
    def valve_hz(self) -> float:
        return 1.0 / (2.0 * math.pi * self.tau.value)


def wanted_parameters(spec: ModelSpec) -> tuple[str, ...]:
    """The plant values the model file leaves to identification."""
    return tuple(k for k in IDENTIFIABLE if math.isnan(getattr(spec.plant, k)))


CONSISTENCY = 0.05  # of Ps - Pr: how far a chamber may read outside [Pr, Ps] (noise)
OUTSIDE_SHARE = 0.5  # of the samples: a decelerating load drives a chamber above Ps for a while, not mostly


def check_columns(log: Log, spec: ModelSpec) -> None:
    """Refuse supply and return pressures the chambers contradict: a supply not above the return
    (a column of 0), a chamber above the supply or below the return in most of the samples."""
    plant = spec.plant
    Ps = log.Ps if log.Ps is not None else np.full_like(log.t, plant.Ps)
    Pr = log.Pr if log.Pr is not None else np.full_like(log.t, plant.Pr)
    ps_name = "column Ps" if log.Ps is not None else "the model file's Ps"
    pr_name = "column Pr" if log.Pr is not None else "the model file's Pr"
    low = np.flatnonzero(~(Ps > Pr))
    if low.size:
        k = int(low[0])
        what = f"{ps_name} ({Ps[k]:.4g} Pa) is not above {pr_name} ({Pr[k]:.4g} Pa)"
        raise IdentifyError(f"{log.name}: {what} at t = {log.t[k]:.6g} s "
                            f"({100 * low.size / len(log.t):.0f} % of the samples): the supply must exceed the return")
    margin = CONSISTENCY * (Ps - Pr)
    for name in ("P1", "P2"):
        chamber = getattr(log, name)
        for above, column, edge in ((True, ps_name, Ps), (False, pr_name, Pr)):
            outside = chamber > edge + margin if above else chamber < edge - margin
            if outside.mean() > OUTSIDE_SHARE:
                k = int(np.flatnonzero(outside)[0])
                where = "below" if above else "above"
                raise IdentifyError(
                    f"{log.name}: {column} is {where} the chamber pressure {name} in {100 * outside.mean():.0f} % of "
                    f"the samples ({name} = {chamber[k]:.4g} Pa, {column.split()[-1]} = {edge[k]:.4g} Pa at "
                    f"t = {log.t[k]:.6g} s): the chambers must lie between Pr and Ps")


def check_finite(fit: Fit, wanted: Sequence[str]) -> None:
    """A NaN, an infinity or an interval of zero width in a stage is an error, never a value to write."""
    for name in wanted:
        e = fit.estimates.get(name)
        if e is not None and not (math.isfinite(e.value) and math.isfinite(e.sigma) and e.sigma > 0.0):
            raise IdentifyError(f"plant.{name}: the {fit.title} stage gave {e.value:.4g} ± {e.sigma:.3g}, not a "
                                "finite value with an interval: the logs contradict the model; check their columns")


def check_units(log: Log, spec: ModelSpec) -> None:
    """Refuse a log whose pressures or positions are plainly not in SI (bar, psi, mm)."""
    plant = spec.plant
    span = plant.Ps - plant.Pr
    for name in ("P1", "P2"):
        peak = float(max(abs(getattr(log, name).max() - plant.Pr), abs(getattr(log, name).min() - plant.Pr)))
        if peak < 0.02 * span:
            raise IdentifyError(f"{log.name}: column {name} stays within {peak:.3g} Pa of Pr, under 2 % of Ps − Pr = "
                                f"{span:.3g} Pa: pressures must be in Pa")
    lo, hi = plant.stroke
    length = hi - lo
    outside = float(((log.x1 < lo - length) | (log.x1 > hi + length)).mean())
    if outside > 0.5:
        raise IdentifyError(f"{log.name}: column x1 is outside the stroke [{lo:g}, {hi:g}] m by more than its length in "
                            f"{100 * outside:.0f} % of the samples: positions must be in m, on the model file's axis")


def implausible(estimates: dict[str, Estimate], wanted: Sequence[str]) -> dict[str, str]:
    """Equation-error values that no cylinder has: a sign convention of the logs, not a fit, is wrong."""
    out = {}
    for name in ("kq1", "kq2"):
        e = estimates.get(name)
        if name in wanted and e is not None and not e.value > 0:
            out[name] = (f"the flow through the valve and the motion disagree in sign (kq = {e.value:.3g}); "
                         "u > 0 must extend the rod (fill the head end, x1 increasing) and P1 must be the head end")
    for name, what in (("beta_e", "the pressure rates do not follow the flows"),
                       ("m", "the piston force does not follow the acceleration")):
        e = estimates.get(name)
        if name in wanted and e is not None and not (e.value > 0 and math.isfinite(e.value)):
            out[name] = f"{what} (a first estimate of {e.value:.3g}); check the pressure columns and their units"
    return out


def _widened(refined: Estimate, first: Estimate | None) -> Estimate:
    """The refined value with an interval that holds the first stage's value by a margin: two
    estimates of one parameter that weight the same data differently differ by the model's
    structural error (entrained air for βe, a friction that is not the controller's law for m, b,
    Fc), which no residual-based interval sees, and the refined value errs by as much as the
    first: σ at least their difference (on the rigs of `identify_rig` half of it left a fifth of
    the intervals short of the truth)."""
    if first is None or not math.isfinite(first.value):
        return refined
    sigma = max(refined.sigma, abs(refined.value - first.value))
    return dataclasses.replace(refined, sigma=sigma)


def tau_of(estimates: dict[str, Estimate], known: Known) -> float:
    """The valve's time constant: the model file's, or the one estimated."""
    return known.tau if known.tau is not None else estimates["tau"].value


def identify(spec: ModelSpec, logs: Sequence[Log], say: Say, refine: bool = True,
             accept_poor_fit: bool = False) -> Identification:
    """Run every stage; refuses (IdentifyError) a parameter the logs cannot identify, and values that
    do not explain the logs (`trust`) unless `accept_poor_fit`."""
    with np.errstate(all="ignore"):  # every stage checks its own numbers: no numpy warning reaches the user
        return _identify(spec, logs, say, refine, accept_poor_fit)


def _identify(spec: ModelSpec, logs: Sequence[Log], say: Say, refine: bool, accept_poor_fit: bool) -> Identification:
    wanted = wanted_parameters(spec)
    for log in logs:
        check_units(log, spec)
        check_columns(log, spec)
    seconds: dict[str, float] = {}
    mark = time.perf_counter()
    feats = [features(p, spec.plant) for log in logs for p in pieces(log, spec.plant.Ps, spec.plant.Pr)]
    if not feats:
        raise IdentifyError("no log holds a stretch of 0.3 s without gaps")
    seconds["segments"] = time.perf_counter() - mark
    total = sum(f.piece.t[-1] - f.piece.t[0] for f in feats)
    steady = sum(float(f.steady.sum()) * f.piece.dt for f in feats)
    accel = sum(float(f.accelerating.sum()) * f.piece.dt for f in feats)
    say(f"segments: {len(feats)} piece(s), {total:.1f} s; {steady:.2f} s at constant speed, "
        f"{accel:.2f} s accelerating ({seconds['segments']:.1f} s)")
    problems = missing_motion(feats, wanted)
    if problems:
        raise IdentifyError(refusal(problems))

    valve = getattr(spec.plant, "valve", None)  # a valve the model file states is not fitted
    if valve is None:
        known = Known(spec.plant, spec.controller.v_c)
    else:
        known = Known(spec.plant, spec.controller.v_c, 1.0 / (2.0 * math.pi * valve.bandwidth), valve.order,
                      valve.damping)
    mark = time.perf_counter()
    flow = flow_fit(feats, known)
    kq1 = flow.estimates["kq1"].value if "kq1" in flow.estimates else spec.plant.kq1
    kq2 = flow.estimates["kq2"].value if "kq2" in flow.estimates else spec.plant.kq2
    pressure = pressure_fit(feats, known, kq1, kq2)
    force = force_fit(feats, known)
    ee = [flow, pressure, force]
    first = {n: e for fit in ee for n, e in fit.estimates.items()}
    seconds["equation error"] = time.perf_counter() - mark
    say("equation error: " + ", ".join(f"{n} = {first[n].value:.4g}" for n in wanted if n in first)
        + f", valve {1.0 / (2.0 * math.pi * tau_of(first, known)):.3g} Hz ({seconds['equation error']:.1f} s)")
    signs = implausible(first, wanted)
    if signs:
        raise IdentifyError(refusal(signs))
    for fit in ee:
        check_finite(fit, wanted)
    final = {n: first[n] for n in wanted}
    tau = first["tau"] if known.tau is None else Estimate("tau", known.tau, 0.0, "given", "the model file")
    zeta = None if known.zeta is None else Estimate("zeta", known.zeta, 0.0, "given", "the model file")
    order = known.order
    oe = None
    if refine:
        from arcgen.identify.output_error import refine as output_error

        mark = time.perf_counter()
        oe = output_error(feats, known, first, wanted)
        seconds["output error"] = time.perf_counter() - mark
        final = {n: _widened(oe.estimates[n], first.get(n)) for n in wanted}
        tau = oe.estimates["tau"]
        order = oe.valve_order
        zeta = oe.estimates.get("zeta") if order == 2 else None
        shown = f"first-order {1.0 / (2.0 * math.pi * tau.value):.3g} Hz" if order == 1 else (
            f"second-order {1.0 / (2.0 * math.pi * tau.value):.3g} Hz, damping {zeta.value:.2g}")
        say("output error: " + ", ".join(f"{n} = {final[n].value:.4g}" for n in wanted)
            + f", valve {shown} ({seconds['output error']:.1f} s)")
        check_finite(oe, wanted)
        span = float(np.median([np.median(f.piece.Ps - f.piece.Pr) for f in feats]))
        kq1_found = final["kq1"].value if "kq1" in final else spec.plant.kq1
        full_flow = abs(kq1_found) * spec.controller.xv_max * math.sqrt(0.5 * span)
        found = verdict(oe, first, wanted, span, full_flow, spec.plant.Ctm)
        say(f"check: {found.summary}")
        if found.problems and not accept_poor_fit:
            raise IdentifyError("the identified values do not explain the logs, nothing written "
                                "(--accept-poor-fit writes them): " + "; ".join(found.problems))
    else:
        found = None
    problems = poorly_determined(final, wanted)
    if problems and found is not None and found.problems and accept_poor_fit:
        # a fit that does not explain the logs widens every interval: accepted with it, and said
        found = dataclasses.replace(found, problems=[*found.problems, refusal(problems)])
    elif problems:
        raise IdentifyError(refusal(problems))
    return Identification(wanted=wanted, logs=list(logs), features=feats, equation_error=ee, output_error=oe,
                          final=final, tau=tau, seconds=seconds, verdict=found, valve_order=order, zeta=zeta)
