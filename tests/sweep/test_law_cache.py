"""The cache of derived code (arcgen.sim.user_cache.derived): the sweep's controllers derived once for
every process, an entry verified when read, derived again when cut short, edited or of another
generator, and nothing kept in a folder that is not private."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from arcgen.hydraulics.model import load_model
from arcgen.sim import user_cache
from arcgen.sim.controllers import drc_variant
from arcgen.sweep import batch

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv(user_cache.ENV, str(tmp_path / "cache"))
    return tmp_path / "cache" / user_cache.LAWS


def entry_of(cache: Path) -> Path:
    (entry,) = cache.iterdir()
    return entry


def derive_counting(calls: list[int]):  # noqa: ANN201
    def compute() -> dict[str, int]:
        calls.append(1)
        return {"value": 42}
    return compute


def derived(calls: list[int], identity: object = "model") -> tuple[dict[str, int], str]:
    return user_cache.derived("test", identity, derive_counting(calls), dict, dict)


def test_derived_once_then_read_back_verified(cache: Path) -> None:
    calls: list[int] = []
    assert derived(calls) == ({"value": 42}, "derived")
    assert derived(calls) == ({"value": 42}, "cache")
    assert len(calls) == 1
    data = json.loads(entry_of(cache).read_text())
    assert data["payload"] == {"value": 42} and data["key"] == user_cache.law_key("test", "model")
    assert derived(calls, "another model") == ({"value": 42}, "derived")  # another key
    assert len(calls) == 2


@pytest.mark.parametrize("damage", ["cut", "edited", "not json", "another format"])
def test_an_entry_that_does_not_verify_is_derived_again_and_replaced(cache: Path, damage: str) -> None:
    calls: list[int] = []
    derived(calls)
    entry = entry_of(cache)
    text = entry.read_text()
    if damage == "cut":
        entry.write_text(text[: len(text) // 2])
    elif damage == "edited":
        entry.write_text(text.replace('"value": 42', '"value": 43'))
    elif damage == "not json":
        entry.write_bytes(b"\xff\xfe")
    else:
        entry.write_text(text.replace('"format": 1', '"format": 0'))
    assert derived(calls) == ({"value": 42}, "derived")
    assert derived(calls) == ({"value": 42}, "cache")  # replaced by a whole entry
    assert len(calls) == 2


def test_a_decoder_that_refuses_the_entry_derives_again(cache: Path) -> None:
    calls: list[int] = []
    derived(calls)

    def refuse(data: object) -> dict[str, int]:
        raise ValueError("another shape")

    assert user_cache.derived("test", "model", derive_counting(calls), dict, refuse) == ({"value": 42}, "derived")
    assert len(calls) == 2


def test_another_generator_derives_again(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    derived(calls)
    monkeypatch.setattr(user_cache, "generator_digest", lambda: "an edited generator")
    assert derived(calls)[1] == "derived"
    assert len(calls) == 2


def test_the_generator_digest_covers_the_sources_and_templates() -> None:
    digest = user_cache.generator_digest()
    assert len(digest) == 64 and digest == user_cache.generator_digest()


def test_a_folder_that_is_not_private_is_not_used(cache: Path) -> None:
    cache.mkdir(parents=True)
    os.chmod(cache, 0o777)
    calls: list[int] = []
    assert derived(calls)[1] == "derived"
    assert derived(calls)[1] == "derived"
    assert list(cache.iterdir()) == []


def test_a_link_at_the_entry_is_no_entry(cache: Path, tmp_path: Path) -> None:
    calls: list[int] = []
    derived(calls)
    entry = entry_of(cache)
    planted = tmp_path / "planted.json"
    planted.write_text(entry.read_text())
    entry.unlink()
    entry.symlink_to(planted)
    assert derived(calls)[1] == "derived"


def test_the_sweep_controllers_from_the_cache_equal_the_derived_ones(cache: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    spec = load_model(MODEL)
    monkeypatch.setattr(batch, "_codes", {})
    arc, drc = batch.controller_code(spec), batch.controller_code(drc_variant(spec))
    assert len(list(cache.iterdir())) == 2
    monkeypatch.setattr(batch, "_codes", {})
    monkeypatch.setattr(batch, "_derive", lambda *a: pytest.fail("derived again"))
    assert batch.controller_code(spec) == arc
    assert batch.controller_code(drc_variant(spec)) == drc
    assert arc != drc


def test_the_loop_plant_and_sources_from_the_cache_equal_the_derived_ones(cache: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from arcgen.hydraulics.plant import PlantConfig
    from arcgen.sim import compiled, loopgen

    spec = load_model(MODEL)
    config = PlantConfig.realistic(spec, spec.plant.m)
    code = batch.compiled.ControllerCode("x", (), 4)
    for memo in ("_plant_codes", "_sources"):
        monkeypatch.setattr(compiled, memo, {})
    plant = compiled.plant_code(spec, config)
    sources = compiled.cached_loop_sources("swing_arm_loop", plant, [code], config.substeps, spec.source)
    assert plant == loopgen.lower_plant("swing_arm_loop", loopgen.plant_shape(spec, config))
    assert sources == loopgen.loop_sources("swing_arm_loop", plant, [code], config.substeps, spec.source)
    assert sorted(p.name.split("-")[0] + "-" + p.name.split("-")[1] for p in cache.iterdir()) == [
        "loop-plant", "loop-sources"]
    for memo in ("_plant_codes", "_sources"):
        monkeypatch.setattr(compiled, memo, {})
    monkeypatch.setattr(loopgen, "lower_plant", lambda *a: pytest.fail("derived again"))
    monkeypatch.setattr(loopgen, "loop_sources", lambda *a: pytest.fail("rendered again"))
    assert compiled.plant_code(spec, config) == plant
    assert compiled.cached_loop_sources("swing_arm_loop", plant, [code], config.substeps, spec.source) == sources


def test_the_sims_build_from_the_cache_is_byte_for_byte_the_build(cache: Path, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """`arcgen sim`'s controllers (arcgen.sim.controllers.generated_step): the build `arcgen build` writes,
    derived once, then written from the cache without sympy; a damaged entry derives again."""
    import numpy as np

    from arcgen.hydraulics import pipeline
    from arcgen.sim import controllers

    spec = load_model(MODEL)
    built = pipeline.build(spec, tmp_path / "reference").path
    first = controllers.generated_step(spec, tmp_path / "first", "python")
    monkeypatch.setattr(pipeline, "generate", lambda *a, **k: pytest.fail("derived again"))
    second = controllers.generated_step(spec, tmp_path / "second", "c")
    for folder in ("first", "second"):
        written = tmp_path / folder / spec.name
        assert sorted(p.name for p in written.iterdir()) == sorted(p.name for p in built.iterdir())
        for p in built.iterdir():
            assert (written / p.name).read_bytes() == p.read_bytes(), p.name
    rows = {"ref": np.array([[0.1, 0.2, 0.3, 0.4]]), "y": np.array([[0.1, 0.19, 4e6, 3e6]])}
    theta = first.initial_states(1)["theta_hat"]
    a, b = first.step_batch(**rows, theta_hat=theta), second.step_batch(**rows, theta_hat=theta)
    assert np.allclose(a.xv, b.xv, rtol=1e-12, atol=0.0)
    entry = entry_of(cache)
    entry.write_text(entry.read_text()[:100])
    monkeypatch.undo()
    monkeypatch.setenv(user_cache.ENV, str(cache.parent))
    controllers.generated_step(spec, tmp_path / "third", "python")  # derived again, replacing the entry
    assert json.loads(entry_of(cache).read_text())["kind"] == "build"


def test_the_folder_keeps_the_most_recently_used_entries(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Beyond KEEP_LAWS entries each new one removes the least recently used; a hit counts as a use,
    and what is not an entry's name (another file, a link) is never removed."""
    monkeypatch.setattr(user_cache, "KEEP_LAWS", 3)
    calls: list[int] = []
    for i in range(3):
        derived(calls, f"model {i}")
    names = {i: user_cache.law_key("test", f"model {i}")[:40] for i in range(6)}
    for age, i in enumerate(range(3)):  # model 0 the oldest, model 2 the newest
        os.utime(cache / f"test-{names[i]}.json", (1e9 + age, 1e9 + age))
    (cache / "notes.txt").write_text("mine\n")
    os.utime(cache / "notes.txt", (1.0, 1.0))
    (cache / f"test-{'0' * 40}.json").symlink_to(cache / "notes.txt")
    assert derived(calls, "model 0") == ({"value": 42}, "cache")  # used now: the newest
    derived(calls, "model 3")  # the fourth entry: the least recently used goes, model 1
    kept = sorted(p.name for p in cache.iterdir())
    assert kept == sorted(["notes.txt", f"test-{'0' * 40}.json",
                           *(f"test-{names[i]}.json" for i in (0, 2, 3))]), kept
    assert derived(calls, "model 1")[1] == "derived" and len(calls) == 5  # pruned: derived again
