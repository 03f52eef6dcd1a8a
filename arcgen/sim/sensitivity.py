"""The paper experiment under other assumptions: one assumption of the default rig changed at a
time (ARC_SPEC §4's Ps range, the valve model, the gain-setting βe bound, the velocity estimate).

Each case rebuilds the controllers when the model file changes (Ps, θ3min), retunes the PID by
the vendor procedure on its rig (cached), and runs ARC, DRC and PID on slow, slow_loaded, fast.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from arcgen.hydraulics.model import ModelSpec
from arcgen.sim import vendor_tuning
from arcgen.sim.controllers import AdaptiveController, drc_variant, generated_step
from arcgen.sim.experiments import metrics_table, paper_experiments, run_experiments
from arcgen.sim.linear import loop_margins
from arcgen.sim.pid import PIVF
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.report import SensitivityResult
from arcgen.sim.sensors import PSI, SensorConfig
from arcgen.sim.vendor_tuning import VendorSettings


@dataclass(frozen=True)
class Case:
    """One changed assumption: the model file, the rig and the sensors it gives."""

    label: str
    change: str
    spec: ModelSpec
    rig: PlantConfig
    sensors: SensorConfig


def with_supply(spec: ModelSpec, ps: float) -> ModelSpec:
    """The model file with another supply pressure (the controller knows the rig's supply)."""
    name = f"{spec.name}_ps{round(ps / PSI)}"
    return dataclasses.replace(spec, name=name, plant=dataclasses.replace(spec.plant, Ps=ps))


def with_beta_bound(spec: ModelSpec, beta_min: float) -> ModelSpec:
    """The model file with θ3min for βe ≥ beta_min (θ3 is proportional to βe, (4))."""
    theta = list(spec.controller.theta)
    theta[2] = dataclasses.replace(theta[2], min=theta[2].min * beta_min / 1.0e8)
    name = f"{spec.name}_beta{beta_min:.0e}".replace("+", "").replace(".", "")
    return dataclasses.replace(spec, name=name, controller=dataclasses.replace(spec.controller, theta=tuple(theta)))


def cases(spec: ModelSpec, rig: PlantConfig, sensors: SensorConfig) -> list[Case]:
    """The default and one case per changed assumption (module docstring)."""
    second = dataclasses.replace(rig, valve_order=2, valve_hz=15.0, valve_damping=1.0)
    out = [Case("default", "as the rest of this report", spec, rig, sensors)]
    for psi in (1200.0, 2000.0):
        changed = with_supply(spec, psi * PSI)
        out.append(Case(f"Ps {psi:.0f} psi", f"supply {psi:.0f} psi in the model file and on the rig", changed,
                        dataclasses.replace(rig, Ps=changed.plant.Ps), sensors))
    out.append(Case("2nd-order valve", "valve ωn = 15 Hz, ζ = 1", spec, second, sensors))
    bounded = with_beta_bound(spec, 2.0e8)
    out.append(Case("βe ≥ 2e8", "θ3min for βe ≥ 2e8 Pa (was 1e8)", bounded, rig, sensors))
    out.append(Case("2nd-order valve, βe ≥ 2e8", "both of the above", bounded, second, sensors))
    out.append(Case("observer 10 Hz", "velocity: the pressure-aided observer, poles at 10 Hz (was the "
                    f"{sensors.velocity_cutoff_hz:g} Hz filtered difference)", spec, rig,
                    dataclasses.replace(sensors, velocity="observer", observer_hz=10.0)))
    out.append(Case("difference 20 Hz", "velocity: the filtered difference at 20 Hz, the least open-loop error "
                    f"(was {sensors.velocity_cutoff_hz:g} Hz)", spec, rig,
                    dataclasses.replace(sensors, velocity="difference", velocity_cutoff_hz=20.0)))
    return out


def run_case(case: Case, backend: str, cache: Path, seed: int,
             say: Callable[[str], None]) -> SensitivityResult:
    """The paper experiment with ARC, DRC and a vendor-tuned PID under one case."""
    spec = case.spec
    ts, xv_max = spec.controller.Ts, spec.controller.xv_max
    arc = generated_step(spec, cache / "build", backend)
    drc = generated_step(drc_variant(spec), cache / "build", backend)
    vendor, _ = vendor_tuning.cached_or_tuned(cache, spec.plant, case.rig, case.sensors, ts, xv_max,
                                              VendorSettings())
    factories = {
        "ARC": lambda n: AdaptiveController(arc),
        "DRC": lambda n: AdaptiveController(drc),
        "PID": lambda n: PIVF([vendor.gains] * n, ts, xv_max),
    }
    logs = run_experiments(spec, paper_experiments(spec, seed), factories, case.rig, case.sensors)
    metrics = metrics_table(logs, xv_max)
    say(f"sensitivity, {case.label}: " + "; ".join(
        f"{e} ARC/DRC/PID RMS " + "/".join(f"{float(row[c]['rms_error_mm']):.3f}" for c in ("ARC", "DRC", "PID"))
        for e, row in metrics.items()))
    margins = loop_margins(arc, spec.plant, case.rig, case.sensors, ts)
    return SensitivityResult(case.label, case.change, metrics, margins)
