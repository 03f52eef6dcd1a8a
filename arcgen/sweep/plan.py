"""From command-line choices to a `SweepSpec`: experiments, base rig, PID gains, checks.

Everything here is checked before anything is written or any cluster is started.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.experiments import Experiment, paper_experiments, reference_order, sine_experiments
from arcgen.sim.pid import PIVFGains
from arcgen.sim.rig import valve_option
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import from_csv
from arcgen.sim.vendor_tuning import VendorSettings, cached_or_tuned
from arcgen.sweep.batch import CONTROLLERS
from arcgen.sweep.draws import Vary, draws
from arcgen.sweep.sweep import SweepSpec



class SetupError(ValueError):
    """A command-line choice that cannot be used; one line."""


def parse_controllers(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise SetupError("--controllers: name at least one of " + ", ".join(CONTROLLERS))
    for name in names:
        if name not in CONTROLLERS:
            raise SetupError(f"--controllers: unknown controller {name!r} (use {', '.join(CONTROLLERS)})")
        if names.count(name) > 1:
            raise SetupError(f"--controllers: {name} given more than once")
    return names


def experiments_of(spec: ModelSpec, experiment: str, trajectory: Path | None) -> tuple[str, tuple[Experiment, ...]]:
    """The experiment set's name and experiments, seeds as offsets from a draw's noise seed."""
    if trajectory is not None:
        try:
            reference = from_csv(trajectory, spec.controller.Ts, order=reference_order(spec))
        except (OSError, ValueError) as exc:
            raise SetupError(str(exc)) from None
        return "trajectory", (Experiment(reference.name, reference, spec.plant.m, 0),)
    if experiment == "sine":
        return "sine", tuple(sine_experiments(spec, 0))
    return "paper", tuple(paper_experiments(spec, 0))


def base_plant(spec: ModelSpec, valve: str | None) -> PlantConfig:
    """The realistic rig of `arcgen sim` (PlantConfig.realistic) with the servovalve `--valve` gives it
    (arcgen.sim.rig.valve_option, as `arcgen sim` reads it)."""
    try:
        return dataclasses.replace(PlantConfig.realistic(spec, spec.plant.m), **valve_option(valve, spec))
    except ValueError as exc:
        raise SetupError(f"--valve: {exc}") from None


def pid_gains(spec: ModelSpec, plant: PlantConfig, sensors: SensorConfig, cache: Path,
              say: Callable[[str], None]) -> PIVFGains:
    """The gains of `arcgen sim`'s `PID` on this rig (the vendor-style procedure): shipped, cached,
    or tuned now."""
    result, _ = cached_or_tuned(cache, spec.plant, plant, sensors, spec.controller.Ts, spec.controller.xv_max,
                                VendorSettings(), progress=say)
    return result.gains


def sweep_spec(spec: ModelSpec, experiment: str, trajectory: Path | None, varies: Sequence[Vary], n_draws: int,
               seed: int, controllers: tuple[str, ...], backend: str, valve: str | None, batch: int | None,
               gains: PIVFGains | None, loop: str = "compiled") -> SweepSpec:
    if n_draws < 1:
        raise SetupError(f"--draws {n_draws}: need at least 1 draw")
    if batch is not None and batch < 1:
        raise SetupError(f"--batch-size {batch}: need at least 1 draw per batch")
    if seed < 0:
        raise SetupError(f"--seed {seed}: must not be negative")
    names = {v.name for v in varies}
    if names & {"Ps", "Pr"}:
        for d in draws(seed, n_draws, varies):
            values = d.as_dict()
            ps, pr = values.get("Ps", spec.plant.Ps), values.get("Pr", spec.plant.Pr)
            if not ps > pr:
                raise SetupError(f"draw {d.index}: supply pressure Ps = {ps:g} Pa is not above the return "
                                 f"pressure Pr = {pr:g} Pa")
    name, experiments = experiments_of(spec, experiment, trajectory)
    return SweepSpec(spec=spec, experiment_set=name, experiments=experiments, varies=tuple(varies),
                     n_draws=n_draws, seed=seed, controllers=controllers, backend=backend,
                     base_plant=base_plant(spec, valve), sensors=SensorConfig.rig(spec), pid_gains=gains, batch_size=batch,
                     loop=loop)
