"""The rig's velocity estimate is the closed-loop study's choice (arcgen.sim.velocity_choice)."""

from __future__ import annotations

from pathlib import Path

from arcgen.hydraulics.model import load_model
from arcgen.sim import velocity_choice
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.velocity_choice import VelocityStudy, candidate_name, candidates, study_key

SPEC = load_model(Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml")


def _study(rms: dict[str, list[float]]) -> VelocityStudy:
    table = {n: {"a": {"slow": v[0], "fast": v[1]}, "b": {"slow": v[2], "fast": v[3]}} for n, v in rms.items()}
    zeros = {n: {"a": 0.0, "b": 0.0} for n in rms}
    return VelocityStudy("k", table, zeros, zeros)


def test_the_rule_prefers_never_far_from_the_best_to_best_in_most_runs() -> None:
    """A candidate best in three runs but 10× off in the fourth loses to one within 1.5× everywhere."""
    study = _study({"sharp": [1.0, 1.0, 1.0, 10.0], "steady": [1.4, 1.5, 1.3, 1.0]})
    assert study.worst_ratio("sharp") == 10.0
    assert study.worst_ratio("steady") == 1.5
    assert study.choice() == "steady"


def test_every_candidate_has_its_own_name_and_the_key_ignores_the_estimate_chosen() -> None:
    base = SensorConfig.rig()
    named = candidates(base)
    assert len(named) == len(velocity_choice.OBSERVER_HZ) + len(velocity_choice.CUTOFFS)
    assert all(candidate_name(config) == name for name, config in named.items())
    rig = PlantConfig.realistic(SPEC, SPEC.plant.m)
    assert study_key(SPEC, rig, base) == study_key(SPEC, rig, named["observer 10 Hz"])


def test_shipped_study_is_for_the_shipped_rig_and_chose_its_velocity_estimate() -> None:
    rig = PlantConfig.realistic(SPEC, SPEC.plant.m)
    key = study_key(SPEC, rig, SensorConfig.rig())
    shipped = velocity_choice.committed_results()
    assert key in shipped, "rerun: arcgen sim examples/swing_arm.yaml --velocity-study, and ship the table"
    study = VelocityStudy.from_json(shipped[key])
    assert set(study.rms_mm) == set(candidates(SensorConfig.rig()))
    assert study.choice() == candidate_name(SensorConfig.rig())
