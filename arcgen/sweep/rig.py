"""The parameters of the simulated true rig that a sweep may vary (`--vary NAME=DIST`).

Each has a unit (SI), a range of valid values, and how it sets the true plant of a run
(`arcgen.sim.plant.PlantConfig`, and the cylinder geometry for the supply pressure while the
plant takes it from there). The controller never sees these values: it keeps the model file's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

from arcgen.model import PlantParams
from arcgen.sim.plant import PlantConfig

PLANT_FIELDS = frozenset(f.name for f in dataclasses.fields(PlantConfig))


@dataclass(frozen=True)
class RigParameter:
    """A NAME of `--vary`: its unit, meaning, and the open or closed lower bound of its values."""

    name: str
    unit: str
    meaning: str
    lower: float = 0.0
    lower_open: bool = True
    upper: float = math.inf

    def valid(self, value: float) -> bool:
        above = value > self.lower if self.lower_open else value >= self.lower
        return math.isfinite(value) and above and value <= self.upper

    def range_text(self) -> str:
        low = f"{'>' if self.lower_open else '>='} {self.lower:g}" if math.isfinite(self.lower) else "any"
        return low if not math.isfinite(self.upper) else f"{low}, <= {self.upper:g}"


PARAMETERS: dict[str, RigParameter] = {p.name: p for p in (
    RigParameter("m", "kg", "moving mass of the unloaded arm; an experiment with a payload "
                 "(slow_loaded) adds the payload's equivalent mass on top"),
    RigParameter("beta_e", "Pa", "bulk modulus of the oil and hoses (entrained air as in the realistic rig)"),
    RigParameter("valve_hz", "Hz", "servovalve bandwidth"),
    RigParameter("valve_damping", "1", "damping ratio of the second-order valve (--valve second-order)"),
    RigParameter("b", "N*s/m", "viscous friction coefficient", lower_open=False),
    RigParameter("Fc", "N", "Coulomb friction; the static friction Fs keeps its ratio to Fc"),
    RigParameter("Ps", "Pa", "supply pressure (gauge)"),
    RigParameter("kq_scale", "1", "factor on both true flow gains kq1, kq2 (1.05 = +5 % flow-gain error)"),
    RigParameter("F_d", "N", "constant disturbance force on the load (+ pushes towards +x1)",
                 lower=-math.inf, lower_open=False),
)}


def help_table() -> str:
    """The parameters with units, for `arcgen sweep --help`."""
    width = max(len(n) for n in PARAMETERS)
    units = max(len(p.unit) for p in PARAMETERS.values()) + 2
    return "\n".join(f"  {p.name:<{width}}  {'[' + p.unit + ']':<{units}}  {p.meaning} ({p.range_text()})"
                     for p in PARAMETERS.values())


def supply_pressure_per_run() -> bool:
    """Whether the plant takes the supply pressure per run (else from the shared geometry)."""
    return "Ps" in PLANT_FIELDS


def true_rig(base: PlantConfig, geometry: PlantParams, values: Mapping[str, float],
             experiment_mass: float) -> tuple[PlantConfig, PlantParams]:
    """The true plant and geometry of one run: `base` with the drawn `values` applied.

    `experiment_mass` is the mass the experiment simulates at the model's nominal mass
    (`geometry.m`); a drawn `m` replaces the nominal mass and keeps the experiment's extra
    payload. `F_d` [N] enters the load equation (1) as dn = F_d/m.
    """
    changes: dict[str, float] = {}
    mass = experiment_mass
    if "m" in values:
        mass = values["m"] + (experiment_mass - geometry.m)
    changes["mass"] = mass
    for name in ("beta_e", "valve_hz", "valve_damping", "b"):
        if name in values:
            changes[name] = values[name]
    if "Fc" in values:
        changes["Fc"] = values["Fc"]
        changes["Fs"] = base.Fs * values["Fc"] / base.Fc if base.Fc > 0 else values["Fc"]
    if "kq_scale" in values:
        changes["kq1"] = base.kq1 * values["kq_scale"]
        changes["kq2"] = base.kq2 * values["kq_scale"]
    if "F_d" in values:
        changes["dn"] = base.dn + values["F_d"] / mass
    if "Ps" in values and supply_pressure_per_run():
        changes["Ps"] = values["Ps"]
    elif "Ps" in values:
        geometry = dataclasses.replace(geometry, Ps=values["Ps"])
    return dataclasses.replace(base, **changes), geometry
