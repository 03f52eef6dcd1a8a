"""The compiled closed loop (arcgen.sim.compiled) pinned to the numpy loop (arcgen.sim.closed_loop):
the same controller C, the same noise bit for bit, errors equal to 1e-9 mm on the paper's
experiments and on 32 sweep draws of both valve orders (the fast move's first move)."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from short_move import write_move_csv

from arcgen.cli import main
from arcgen.hydraulics.model import load_model
from arcgen.sim import compiled
from arcgen.sim.closed_loop import Run, simulate
from arcgen.sim.controllers import AdaptiveController, drc_variant, generated_step
from arcgen.sim.experiments import paper_experiments
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.rig import true_rig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import Sinusoid, point_to_point
from arcgen.sweep.draws import draws, parse_varies

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
DT = SPEC.controller.Ts
GAINS = PIVFGains(SGP=139.3, SGI=2402.3, SGV=4.71, SGVF=31.5, SGAF=0.29)
TOLERANCE_MM = 1e-9


@pytest.fixture(scope="module")
def steps(tmp_path_factory):
    out = tmp_path_factory.mktemp("compiled")
    return generated_step(SPEC, out, "c"), generated_step(drc_variant(SPEC), out, "c")


def both_loops(runs, make_controllers, sensors):
    """The numpy loop's logs and the compiled loop's, for the same runs and controllers."""
    reference = simulate(runs, make_controllers(), SPEC.plant, sensors, DT)
    plans = compiled.plans_of(make_controllers())
    return reference, compiled.simulate_compiled(SPEC, runs, plans, sensors, DT)


def assert_same(reference, logs) -> None:
    for a, b in zip(reference, logs, strict=True):
        where = f"{a.run.experiment} {a.run.controller}"
        assert len(a.error) == len(b.error), where
        assert np.max(np.abs(a.error - b.error)) * 1e3 <= TOLERANCE_MM, where
        assert np.max(np.abs(a.state - b.state) / (1.0 + np.abs(a.state))) <= 1e-9, where
        assert (a.status, a.diverged) == (b.status, b.diverged), where
        if a.theta is not None:
            assert np.max(np.abs(a.theta - b.theta)) <= 1e-9, where


@pytest.mark.parametrize("seed", [1, 7, 2**40 + 3, 123456789012345678])
def test_the_noise_is_numpys_standard_normal_bit_for_bit(seed: int, tmp_path: Path) -> None:
    plant = PlantConfig.realistic(SPEC, SPEC.plant.m)
    runs = [Run("x", "PID", Sinusoid("s", 0.0, 0.01, 1.0, 0.01), plant, seed)]
    library = compiled.loop_library_for(SPEC, runs, {"PID": compiled.ControllerPlan(pid_gains=np.zeros((1, 5)))})
    n = 300_000  # the tail (1 in 2300 draws of layer 0) and the wedges are reached many times
    out = np.empty(n)
    state = np.array(compiled.rng_state(seed), dtype=np.uint64)
    library.normals(state.ctypes.data, n, out.ctypes.data)
    expected = np.random.default_rng(seed).standard_normal(n)
    assert np.array_equal(out.view(np.uint64), expected.view(np.uint64))


def test_paper_experiments_compiled_equal_the_numpy_loop_to_1e_9_mm(steps) -> None:
    arc, drc = steps
    plant = PlantConfig.realistic(SPEC, SPEC.plant.m)
    experiments = paper_experiments(SPEC, 1)
    names = ("ARC", "DRC", "PID")
    runs = [Run(e.name, n, e.trajectory, dataclasses.replace(plant, mass=e.mass), e.seed)
            for e in experiments for n in names]

    def make():
        return {"ARC": AdaptiveController(arc), "DRC": AdaptiveController(drc), "PID": PIVF([GAINS] * 3, DT)}

    reference, logs = both_loops(runs, make, SensorConfig.rig())
    assert_same(reference, logs)
    for a, b in zip(reference, logs):
        assert np.array_equal(a.y, b.y) and np.array_equal(a.xv, b.xv), "the measurements and commands are the same"
    arc_fast = next(b for b in logs if b.run.experiment == "fast" and b.run.controller == "ARC")
    assert arc_fast.status & 4, "the fast move saturates the valve (status bit 4)"


def test_32_sweep_draws_of_both_valve_orders_compiled_equal_the_numpy_loop(steps) -> None:
    arc, _ = steps
    base = PlantConfig.realistic(SPEC, SPEC.plant.m)
    varies = parse_varies(["m=uniform(1500,5000)", "valve_hz=uniform(8,25)", "kq_scale=uniform(0.95,1.05)",
                           "valve_order=choice(1,2)", "valve_damping=uniform(0.7,1)", "load_force=normal(0,200)",
                           "Fc=loguniform(1,600)", "b=uniform(0,3000)"])  # Fc scales the bristles' σ0, σ1: parameters
    move = point_to_point("fast_out", (-0.15, 0.15), vmax=0.3, amax=3.0, jmax=30.0, dwell=0.4, dwell_start=0.1)
    for order in (1, 2):
        runs = []
        for d in draws(1, 32, varies):
            rig = true_rig(base, SPEC.plant, d.as_dict(), SPEC.plant.m)
            if rig.valve_order == order:
                runs += [Run("fast", c, move, rig, d.noise_seed) for c in ("ARC", "PID")]
        count = len(runs) // 2

        def make(count=count):
            return {"ARC": AdaptiveController(arc), "PID": PIVF([GAINS] * count, DT)}

        reference, logs = both_loops(runs, make, SensorConfig.rig())
        assert_same(reference, logs)


def test_a_runs_outcome_does_not_depend_on_the_lane_or_the_runs_beside_it(steps) -> None:
    """The loop advances the plants of compiled.LANES runs together: each run's error, saturation and
    status are bit for bit the same in a batch of 21 (three blocks, runs of three lengths and three
    controllers) as beside the longest run alone (the noise of a run depends on the batch's longest,
    so that one is kept)."""
    arc, drc = steps
    base = PlantConfig.realistic(SPEC, SPEC.plant.m)
    varies = parse_varies(["m=uniform(1500,5000)", "valve_hz=uniform(8,25)"])
    runs = []
    for i, d in enumerate(draws(3, 7, varies)):
        rig = true_rig(base, SPEC.plant, d.as_dict(), SPEC.plant.m)
        move = Sinusoid("sine", 0.0, 0.05, 2.0, 0.2 + 0.05 * (i % 3))
        runs += [Run("sine", c, move, rig, d.noise_seed) for c in ("ARC", "DRC", "PID")]
    assert len(runs) > 2 * compiled.LANES
    plans = compiled.plans_of({"ARC": AdaptiveController(arc), "DRC": AdaptiveController(drc),
                               "PID": PIVF([GAINS] * 7, DT)})
    together = compiled.run_compiled(SPEC, runs, plans, SensorConfig.rig(), DT)
    longest = int(np.argmax(together.lengths))
    for i, run in enumerate(runs):
        pair = compiled.run_compiled(SPEC, [run] if i == longest else [run, runs[longest]], plans,
                                     SensorConfig.rig(), DT)
        big = slice(together.offsets[i], together.offsets[i] + together.lengths[i])
        small = slice(0, pair.lengths[0])
        assert pair.lengths[0] == together.lengths[i]
        assert np.array_equal(together.error[big].view(np.uint64), pair.error[small].view(np.uint64)), i
        assert np.array_equal(together.saturated[big], pair.saturated[small]), i
        assert (together.status[i], together.diverged[i]) == (pair.status[0], pair.diverged[0]), i


def test_exact_sensors_and_the_observer_compiled_equal_the_numpy_loop(steps) -> None:
    arc, _ = steps
    move = Sinusoid("sine", 0.0, 0.05, 1.0, 1.0)
    ideal = PlantConfig.ideal(SPEC, mass=2500.0)
    rigs = [ideal, ideal.replace(Ctm=2e-13)]  # Ctm > 0 adds its terms: a plant of another structure
    runs = [Run("sine", "ARC", move, rig, 3) for rig in rigs]
    for sensors in (SensorConfig.ideal(), dataclasses.replace(SensorConfig.rig(), velocity="observer")):
        reference, logs = both_loops(runs, lambda: {"ARC": AdaptiveController(arc)}, sensors)
        assert_same(reference, logs)


def test_arcgen_sim_and_sweep_give_the_numpy_loops_numbers_with_the_compiled_loop(tmp_path: Path) -> None:
    """`--loop compiled` (the default) and `--loop numpy` of `arcgen sim` (metrics and each sample's
    status bits in --save-traces) and `arcgen sweep` (runs.csv, both valve orders) agree to 1e-9 mm."""
    move = write_move_csv(tmp_path / "move.csv")
    sims, sweeps = {}, {}
    for loop in ("compiled", "numpy"):
        out = tmp_path / f"sim-{loop}"
        assert main(["sim", str(MODEL), "--trajectory", str(move), "--controllers", "ARC,DRC", "--backend", "c",
                     "--loop", loop, "--save-traces", "--quiet", "--out", str(out)]) == 0
        sims[loop] = (json.loads((out / "metrics.json").read_text()),
                      {c: np.loadtxt(out / f"traces_move_{c}.csv", delimiter=",", skiprows=1) for c in ("ARC", "DRC")})
        out = tmp_path / f"sweep-{loop}"
        assert main(["sweep", str(MODEL), "--trajectory", str(move), "--draws", "4", "--vary", "m=uniform(1500,5000)",
                     "--vary", "valve_order=choice(1,2)", "--controllers", "ARC,DRC", "--scheduler", "synchronous",
                     "--loop", loop, "--quiet", "--out", str(out)]) == 0
        with (out / "runs.csv").open() as handle:
            sweeps[loop] = list(csv.DictReader(handle))
    for c in ("ARC", "DRC"):
        a, b = sims["compiled"][0]["move"][c], sims["numpy"][0]["move"][c]
        for metric in ("rms_error_mm", "max_abs_error_mm", "final_error_mm", "saturated_fraction"):
            assert abs(a[metric] - b[metric]) <= TOLERANCE_MM, (c, metric)
        ta, tb = sims["compiled"][1][c], sims["numpy"][1][c]
        assert ta.shape == tb.shape and np.max(np.abs(ta - tb) / (1.0 + np.abs(tb))) <= 1e-9
    assert {r["m"] for r in sweeps["compiled"]} == {r["m"] for r in sweeps["numpy"]}
    assert len({float(r["valve_order"]) for r in sweeps["compiled"]}) == 2
    for a, b in zip(sweeps["compiled"], sweeps["numpy"], strict=True):
        assert (a["draw"], a["experiment"], a["controller"], a["status_bits"]) == \
            (b["draw"], b["experiment"], b["controller"], b["status_bits"])
        for metric in ("rms_error_mm", "max_abs_error_mm", "final_error_mm"):
            assert abs(float(a[metric]) - float(b[metric])) <= TOLERANCE_MM
