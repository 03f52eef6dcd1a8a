"""The parameters of the simulated true rig that a sweep varies (`arcgen sweep --vary NAME=DIST`)
and `arcgen sim --rig NAME=VALUE` sets.

Each has a unit (SI), a range of valid values, and how it sets the true plant of a run
(`arcgen.hydraulics.plant.PlantConfig`; every numeric field of it may differ within one batch). The
controller never sees these values: it keeps the model file's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

from arcgen.hydraulics.model import ModelSpec, PlantParams
from arcgen.hydraulics.plant import PlantConfig, valve_fields


@dataclass(frozen=True)
class RigParameter:
    """A NAME of `--vary`: its unit, meaning, and the open or closed lower bound of its values."""

    name: str
    unit: str
    meaning: str
    lower: float = 0.0
    lower_open: bool = True
    upper: float = math.inf
    choices: tuple[float, ...] = ()  # a structural choice: only these values
    kind: str = "number"  # its kind of quantity (arcgen.hydraulics.units): a value may carry units of it

    def value(self, text: str) -> float:
        """The SI value of a command-line text: a decimal (SI) or a quantity with units of this kind
        (`150bar`, `1.5 t`); ValueError with a one-line message."""
        from arcgen.hydraulics.numbers import quantity

        return quantity(text, self.kind)

    def valid(self, value: float) -> bool:
        if self.choices:
            return value in self.choices
        above = value > self.lower if self.lower_open else value >= self.lower
        return math.isfinite(value) and above and value <= self.upper

    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(f"{c:g}" for c in self.choices)
        low = f"{'>' if self.lower_open else '>='} {self.lower:g}" if math.isfinite(self.lower) else "any"
        return low if not math.isfinite(self.upper) else f"{low}, <= {self.upper:g}"


PARAMETERS: dict[str, RigParameter] = {p.name: p for p in (
    RigParameter("m", "kg", "moving mass of the unloaded arm; an experiment with a payload "
                 "(slow_loaded) adds the payload's equivalent mass on top", kind="mass"),
    RigParameter("beta_e", "Pa", "bulk modulus of the oil and hoses (entrained air as in the realistic rig)",
                 kind="pressure"),
    RigParameter("valve_hz", "Hz", "servovalve bandwidth", kind="frequency"),
    RigParameter("valve_damping", "1", "damping ratio of the second-order valve (--valve second-order, "
                 "or valve_order 2)"),
    RigParameter("valve_order", "1", "servovalve order: 1, a first-order lag at valve_hz; 2, a second-order "
                 "spool at valve_hz with valve_damping (e.g. choice(1,2))", choices=(1.0, 2.0)),
    RigParameter("b", "N*s/m", "viscous friction coefficient", lower_open=False, kind="damping"),
    RigParameter("Fc", "N", "Coulomb friction; the static friction Fs and the LuGre bristles' stiffness and "
                 "damping keep their ratios to Fc", kind="force"),
    RigParameter("Ps", "Pa", "supply pressure (gauge; above Pr)", kind="pressure"),
    RigParameter("Pr", "Pa", "return pressure (gauge; below Ps)", lower_open=False, kind="pressure"),
    RigParameter("kq_scale", "1", "factor on both true flow gains kq1, kq2 (1.05 = +5 % flow-gain error)"),
    RigParameter("load_force", "N", "constant disturbance force on the rod (+ pushes towards +x1)",
                 lower=-math.inf, lower_open=False, kind="force"),
)}


def help_table() -> str:
    """The parameters with units, for `arcgen sweep --help`."""
    width = max(len(n) for n in PARAMETERS)
    units = max(len(p.unit) for p in PARAMETERS.values()) + 2
    return "\n".join(f"  {p.name:<{width}}  {'[' + p.unit + ']':<{units}}  {p.meaning} ({p.range_text()})"
                     for p in PARAMETERS.values())


def true_rig(base: PlantConfig, geometry: PlantParams, values: Mapping[str, float],
             experiment_mass: float) -> PlantConfig:
    """The true plant of one run: `base` with the drawn `values` applied.

    `experiment_mass` is the mass the experiment simulates at the model's nominal mass
    (`geometry.m`); a drawn `m` replaces the nominal mass and keeps the experiment's extra
    payload.
    """
    changes: dict[str, float] = {}
    mass = experiment_mass
    if "m" in values:
        mass = values["m"] + (experiment_mass - geometry.m)
    changes["mass"] = mass
    for name in ("beta_e", "valve_hz", "valve_damping", "b", "Ps", "Pr", "load_force"):
        if name in values:
            changes[name] = values[name]
    if "Fc" in values:  # with Fs and the bristles' σ0, σ1 in proportion (PlantConfig.with_coulomb)
        scaled = base.with_coulomb(values["Fc"])
        changes.update(Fc=scaled.Fc, Fs=scaled.Fs, sigma0=scaled.sigma0, sigma1=scaled.sigma1)
    if "valve_order" in values:
        changes["valve_order"] = int(values["valve_order"])
        if base.valve_hz is None:
            changes.setdefault("valve_hz", 10.0)
    if "kq_scale" in values:
        changes["kq1"] = base.kq1 * values["kq_scale"]
        changes["kq2"] = base.kq2 * values["kq_scale"]
    return dataclasses.replace(base, **changes)


DEFAULT_FIRST_ORDER_HZ = 10.0  # Hz: `--valve first-order` of a model file without a first-order valve


def valve_option(text: str | None, spec: ModelSpec) -> dict[str, object]:
    """PlantConfig fields of the servovalve `arcgen sim --valve` and `arcgen sweep --valve` give the
    simulated rig (first-order[:HZ], second-order[:HZ[:ZETA]], ideal; None: the model file's
    `plant.valve`), over the model file's valve of that order; ValueError with a one-line message."""
    declared = spec.plant.valve
    if text is None:
        return valve_fields(declared)
    kind, *numbers = text.split(":")
    defaults = {"first-order": (1, [DEFAULT_FIRST_ORDER_HZ]), "second-order": (2, [15.0, 1.0]), "ideal": (1, [])}
    if kind not in defaults:
        raise ValueError(f"{text!r}: expected first-order[:HZ], second-order[:HZ[:ZETA]] or ideal")
    order, values = defaults[kind]
    if declared is not None and declared.order == order and kind != "ideal":  # the model's valve of that order
        values = [declared.bandwidth] + ([declared.damping] if order == 2 else [])
    if len(numbers) > len(values):
        raise ValueError(f"{text!r}: {kind} takes at most {len(values)} number(s)")
    try:
        given = [float(v) for v in numbers]
    except ValueError:
        raise ValueError(f"{text!r}: not a number") from None
    if any(not (v > 0 and v < float("inf")) for v in given):
        raise ValueError(f"{text!r}: bandwidth and damping must be positive")
    values = given + values[len(given):]
    if kind == "ideal":
        return {"valve_hz": None}
    out: dict[str, object] = {"valve_order": order, "valve_hz": values[0]}
    if order == 2:
        out["valve_damping"] = values[1]
    return out
