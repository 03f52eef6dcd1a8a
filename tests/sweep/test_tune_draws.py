"""`arcgen tune`'s draws (arcgen.sweep.tune.tuning_draws): the N draws every candidate is scored on are
chosen among the sweep's first P draws, deterministically, and cover the box they were drawn in: the
pool's draw nearest each of its 2^d corners (in ranks), the centre's, then the farthest from those
taken. They are the pool's own draws (values and noise seeds), so a validation over the first P draws
has them among its own."""

from __future__ import annotations

import dataclasses
from itertools import product
from pathlib import Path

import numpy as np
from short_move import write_move_csv

from arcgen.hydraulics.model import load_model
from arcgen.sweep.draws import draws, parse_varies
from arcgen.sweep.execute import Executor
from arcgen.sweep.plan import sweep_spec
from arcgen.sweep.tune import Tuner, _ranks, tuning_draws

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
VARIES = ["m=uniform(1500,5000)", "valve_hz=uniform(8,25)", "kq_scale=uniform(0.95,1.05)"]
SPEC = load_model(MODEL)


def sweep_of(varies: list[str], n_draws: int = 256, seed: int = 1):
    return sweep_spec(SPEC, "paper", None, parse_varies(varies), n_draws, seed, ("ARC",), "c", None, None, None)


def test_the_tuning_draws_are_deterministic_and_the_pools_own() -> None:
    sweep = sweep_of(VARIES)
    chosen = tuning_draws(sweep, 12)
    assert chosen == tuning_draws(sweep_of(VARIES), 12)  # a function of the pool alone
    assert chosen == tuning_draws(dataclasses.replace(sweep, spec=load_model(MODEL)), 12)
    indices = [d.index for d in chosen]
    assert len(set(indices)) == 12 and indices == sorted(indices) and max(indices) < 256
    pool = draws(1, 256, sweep.varies)
    assert all(d == pool[d.index] for d in chosen)  # the same values and noise seed as the sweep's draw
    assert tuning_draws(sweep_of(VARIES, seed=2), 12) != chosen  # another seed, other draws
    assert tuning_draws(sweep, 256) == tuple(pool) == tuning_draws(sweep, 300)  # N >= P: the pool itself


def test_the_tuning_draws_cover_the_corners_of_the_drawn_box() -> None:
    sweep = sweep_of(VARIES)
    pool = draws(1, 256, sweep.varies)
    values = np.array([[v for _, v in d.values] for d in pool])
    ranks = np.column_stack([_ranks(values[:, j]) for j in range(3)])
    chosen = {d.index for d in tuning_draws(sweep, 12)}
    for corner in product((0.0, 1.0), repeat=3):
        distance = np.linalg.norm(ranks - np.array(corner), axis=1)
        assert int(np.argmin(distance)) in chosen, corner
    assert int(np.argmin(np.linalg.norm(ranks - 0.5, axis=1))) in chosen
    # in the rig's terms: the heaviest arms on the slowest valves (where the valve saturates) are there, and so
    # are the lightest on the slowest (where high gains cycle) and both on the fastest: each corner of m × valve_hz
    # has a draw in the outer fifth of both
    picked = values[sorted(chosen)]
    for heavy, fast in product((False, True), repeat=2):
        m_side = picked[:, 0] > np.quantile(values[:, 0], 0.8) if heavy else picked[:, 0] < np.quantile(values[:, 0], 0.2)
        hz_side = picked[:, 1] > np.quantile(values[:, 1], 0.8) if fast else picked[:, 1] < np.quantile(values[:, 1], 0.2)
        assert np.any(m_side & hz_side), (heavy, fast)
    # each of the three parameters spans most of its range among 12 draws
    for j in range(3):
        assert np.ptp(picked[:, j]) > 0.85 * np.ptp(values[:, j])


def test_a_fixed_parameter_is_no_dimension_and_the_rest_fill_by_maximin() -> None:
    sweep = sweep_of(["m=uniform(1500,2500)", "valve_hz=7"])
    pool = draws(1, 256, sweep.varies)
    masses = [d.as_dict()["m"] for d in pool]
    two = tuning_draws(sweep, 2)  # one dimension, 2 corners > n - 1: the centre's draw, then the farthest
    assert len(two) == 2 and {d.as_dict()["m"] for d in two} & {min(masses), max(masses)}
    three = tuning_draws(sweep, 3)  # 2 corners and the centre
    assert {d.as_dict()["m"] for d in three} >= {min(masses), max(masses)}
    seven = sorted(d.as_dict()["m"] for d in tuning_draws(sweep, 7))
    gaps = np.diff(seven)
    assert gaps.max() < 2.5 * (1000 / 6)  # spread over the range, not clustered
    assert tuning_draws(sweep_of(["valve_hz=7"]), 3) == tuple(draws(1, 3, sweep_of(["valve_hz=7"]).varies))


def test_a_candidate_is_scored_on_the_tuning_draws_alone(tmp_path: Path) -> None:
    sweep = sweep_spec(SPEC, "paper", write_move_csv(tmp_path / "move.csv"),
                       parse_varies(["m=uniform(1500,5000)", "valve_hz=uniform(8,25)"]), 64, 1, ("ARC",), "c",
                       None, None, None)
    chosen = tuning_draws(sweep, 5)  # 4 corners and the centre
    with Executor("synchronous", progress=False) as executor:
        tuner = Tuner(sweep, ("kp",), executor, 0.1, 1.0, lambda _: None, chosen)
        candidate = tuner.evaluate([tuner.start])[0]
    assert sorted({r.draw for r in candidate.records}) == [d.index for d in chosen]
    assert {r.values for r in candidate.records} == {d.values for d in chosen}
