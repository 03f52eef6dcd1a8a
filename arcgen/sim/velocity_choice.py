"""The rig's velocity estimate, chosen by closed-loop behaviour.

Candidates: the pressure-aided observer with its poles at 5, 10, 20, 40 Hz and the filtered
difference at each cut-off of `sensors.CUTOFFS` (10–70 Hz). Each runs the ARC on the paper's
slow, slow_loaded and fast moves (noise seed 1) with both valve models of `arcgen sim --valve`:
the default first-order 10 Hz lag and the second-order ωn = 15 Hz, ζ = 1 spool. The rule: the
candidate whose largest ratio of ARC's RMS error to the best candidate's, over those six runs, is
least (the valve model is not known, so no run may be far off; a sum would be decided by the
runs that limit-cycle). The table is committed as `velocity_choice.json`, keyed by a hash of
its inputs; `arcgen sim --velocity-study` recomputes it into the cache folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from arcgen.hydraulics.model import ModelSpec
from arcgen.sim.controllers import AdaptiveController, generated_step
from arcgen.sim.experiments import metrics_table, paper_experiments, run_experiments
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import CUTOFFS, SensorConfig
from arcgen.sim.shipped import lookup, shipped, store

COMMITTED = "velocity_choice.json"
OBSERVER_HZ = (5.0, 10.0, 20.0, 40.0)
VALVES = {"first-order 10 Hz": {"valve_order": 1, "valve_hz": 10.0},
          "second-order 15 Hz, ζ 1": {"valve_order": 2, "valve_hz": 15.0, "valve_damping": 1.0}}
EXPERIMENTS = ("slow", "slow_loaded", "fast")
SEED = 1


def candidates(base: SensorConfig) -> dict[str, SensorConfig]:
    """The candidate estimates, by name, on the rig's other sensors (`base`: noise, offsets)."""
    configs = [dataclasses.replace(base, velocity="observer", observer_hz=hz) for hz in OBSERVER_HZ]
    configs += [dataclasses.replace(base, velocity="difference", velocity_cutoff_hz=hz) for hz in CUTOFFS]
    return {candidate_name(c): c for c in configs}


def candidate_name(sensors: SensorConfig) -> str:
    """The name `candidates` gives the velocity estimate of these sensors."""
    if sensors.exact:
        return "exact"
    if sensors.velocity == "observer":
        return f"observer {sensors.observer_hz:g} Hz"
    return f"difference {sensors.velocity_cutoff_hz:g} Hz"


# The controller settings the key holds: the law's gains, bounds and options by name (not the whole
# ControllerSpec, so that a new option at its default leaves the key as it was).
LAW_SETTINGS = ("Ts", "kp", "k2", "k3", "w2", "w3", "gain_form", "eps2", "eps3", "delta_d", "c_theta3", "v_c",
                "dp_min", "xv_max", "pressure_margin", "freeze_adaptation_on_saturation")


def study_key(spec: ModelSpec, rig: PlantConfig, base: SensorConfig) -> str:
    """A hash of the inputs of `compare`: the model's plant, scaling, the law's settings and θ
    specs, the rig and sensors (without the fields each candidate and valve sets), the candidates.

    The generated code itself is not in it: a change of the law that changes ARC's errors at the
    same settings needs `arcgen sim --velocity-study` again.
    """
    rig = dataclasses.replace(rig, **VALVES[next(iter(VALVES))])
    base = dataclasses.replace(base, velocity="difference", velocity_cutoff_hz=20.0, observer_hz=10.0)
    c = spec.controller
    law = {name: getattr(c, name) for name in LAW_SETTINGS if hasattr(c, name)}
    law["theta"] = [asdict(t) for t in c.theta]
    blob = {"plant": asdict(spec.plant), "scaling": asdict(spec.scaling), "law": law,
            "rig": rig.describe(), "sensors": base.describe(), "valves": VALVES,
            "observer_hz": OBSERVER_HZ, "cutoffs": CUTOFFS, "seed": SEED, "rule": "minimax-ratio-1"}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class VelocityStudy:
    """ARC's RMS error [mm] per candidate, valve and experiment, and the choice by the rule."""

    key: str
    rms_mm: dict[str, dict[str, dict[str, float]]]  # candidate → valve → experiment → RMS
    max_mm: dict[str, dict[str, float]]  # candidate → valve → max |e| on the fast move
    saturated: dict[str, dict[str, float]]  # candidate → valve → share of the slow run at ±xv_max

    def worst_ratio(self, name: str) -> float:
        """The largest ratio of this candidate's RMS to the best candidate's, over the six runs."""
        ratios = []
        for valve, row in self.rms_mm[name].items():
            for experiment, rms in row.items():
                best = min(self.rms_mm[other][valve][experiment] for other in self.rms_mm)
                ratios.append(rms / best)
        return max(ratios)

    def choice(self) -> str:
        return min(self.rms_mm, key=self.worst_ratio)

    def to_json(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> VelocityStudy:
        return cls(**data)


def compare(spec: ModelSpec, rig: PlantConfig, base: SensorConfig, cache: Path, backend: str = "c",
            progress: Callable[[str], None] | None = None) -> VelocityStudy:
    """Run every candidate with both valves on the three experiments (module docstring)."""
    step = generated_step(spec, cache / "build", backend)
    factories = {"ARC": lambda n: AdaptiveController(step)}
    experiments = [e for e in paper_experiments(spec, SEED) if e.name in EXPERIMENTS]
    rms: dict[str, dict[str, dict[str, float]]] = {}
    peak: dict[str, dict[str, float]] = {}
    saturated: dict[str, dict[str, float]] = {}
    for name, sensors in candidates(base).items():
        for valve, fields in VALVES.items():
            metrics = metrics_table(run_experiments(spec, experiments, factories,
                                                    dataclasses.replace(rig, **fields), sensors),
                                    spec.controller.xv_max)
            rms.setdefault(name, {})[valve] = {e: float(metrics[e]["ARC"]["rms_error_mm"]) for e in EXPERIMENTS}
            peak.setdefault(name, {})[valve] = float(metrics["fast"]["ARC"]["max_abs_error_mm"])
            saturated.setdefault(name, {})[valve] = float(metrics["slow"]["ARC"]["saturated_fraction"])
            if progress is not None:
                progress(f"velocity study: {name}, {valve}: ARC RMS "
                         + " / ".join(f"{v:.3f}" for v in rms[name][valve].values()) + " mm")
    return VelocityStudy(study_key(spec, rig, base), rms, peak, saturated)


def committed_results() -> dict[str, dict]:
    """The studies shipped with the package, by key."""
    return shipped(COMMITTED)


def committed_or_cached(spec: ModelSpec, rig: PlantConfig, base: SensorConfig, cache: Path) -> VelocityStudy | None:
    """The study of these inputs if it was shipped or computed before, else None (it takes minutes)."""
    key = study_key(spec, rig, base)
    found = lookup(key, COMMITTED, cache / f"velocity_choice_{key}.json")
    return None if found is None else VelocityStudy.from_json(found[0])


def write_cache(study: VelocityStudy, cache: Path) -> Path:
    return store(study.to_json(), cache / f"velocity_choice_{study.key}.json")
