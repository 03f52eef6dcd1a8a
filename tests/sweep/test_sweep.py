"""Robustness sweeps (arcgen.sweep): distributions, draws, the rig table, the lean loop, refusals,
and the outputs on the synchronous scheduler."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from arcgen.cli import main
from arcgen.hydraulics.model import load_model
from arcgen.sim.closed_loop import Run, simulate
from arcgen.sim.controllers import AdaptiveController
from arcgen.sim.experiments import LOADED_MASS, run_metrics
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point
from arcgen.sweep.batch import METRICS, outcome_metrics, step_function
from arcgen.sweep.distributions import DistributionError, parse
from arcgen.sweep.draws import VaryError, draw, draws, parse_varies
from arcgen.sweep.execute import Executor
from arcgen.sweep.loop import run_loop
from arcgen.sweep.outputs import runs_csv
from arcgen.sweep.plan import sweep_spec
from arcgen.sim.rig import PARAMETERS, true_rig
from arcgen.sweep.sweep import run_sweep

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
DT = SPEC.controller.Ts
SHORT = point_to_point("short", (0.0, 0.01), vmax=0.1, amax=1.0, jmax=10.0, dwell=0.05, dwell_start=0.02)
VARY = ("m=uniform(1500,5000)", "valve_hz=uniform(8,25)", "kq_scale=uniform(0.95,1.05)")
GAINS = PIVFGains(SGP=139.3, SGI=2402.3, SGV=4.71, SGVF=31.5, SGAF=0.29)


def write_short_csv(path: Path) -> Path:
    """A 0.25 s move of 10 mm (columns t, x)."""
    t = np.arange(251) * DT
    x = 0.005 * (1.0 - np.cos(np.pi * t / t[-1]))
    path.write_text("t,x\n" + "".join(f"{a:.3f},{b:.9f}\n" for a, b in zip(t, x)), encoding="utf-8")
    return path


@pytest.mark.parametrize(("text", "kind", "args"), [
    ("uniform(1500, 5000)", "uniform", (1500.0, 5000.0)),
    ("loguniform(1e8,5e8)", "loguniform", (1e8, 5e8)),
    ("normal(1, 0.05)", "normal", (1.0, 0.05)),
    ("choice(8,10,25)", "choice", (8.0, 10.0, 25.0)),
    ("2.4e8", "fixed", (2.4e8,)),
])
def test_distribution_texts_parse_to_their_kind_and_numbers(text: str, kind: str, args: tuple) -> None:
    dist = parse(text)
    assert (dist.kind, dist.args) == (kind, args)


@pytest.mark.parametrize(("text", "problem"), [
    ("uniform(5,1)", "lower bound"), ("uniform(1)", "takes 2"), ("gauss(1,2)", "unknown distribution"),
    ("normal(1,-1)", "sigma"), ("loguniform(0,1)", "positive"), ("choice()", "at least one"),
    ("uniform(1,__import__)", "not a number"), ("nan", "finite"), ("", "empty"),
])
def test_bad_distribution_texts_are_refused_naming_the_problem(text: str, problem: str) -> None:
    with pytest.raises(DistributionError, match=problem):
        parse(text)
    with pytest.raises(DistributionError, match=problem if problem != "not a number" else "cannot read"):
        parse(text, "mass")  # as for a parameter whose values may carry units


def test_distribution_values_may_carry_the_parameters_units() -> None:
    """`--vary m=uniform(1.5 t, 5 t)`, `--vary Ps=normal(150bar, 5 bar)`: SI values; a wrong dimension
    is one line naming it."""
    from arcgen.sweep.draws import parse_vary

    assert parse_vary("m=uniform(1.5 t, 5 t)").dist.args == (1500.0, 5000.0)
    assert parse_vary("Ps=normal(150bar, 5 bar)").dist.args == pytest.approx((1.5e7, 5e5))
    assert parse_vary("valve_hz=choice(10 Hz, 0.02 kHz)").dist.args == pytest.approx((10.0, 20.0))
    assert parse_vary("m=uniform(1500, 5000)").dist.args == (1500.0, 5000.0)
    with pytest.raises(ValueError, match="dimension \\[length\\], expected a mass"):
        parse_vary("m=uniform(1.5 m, 5 t)")
    with pytest.raises(ValueError, match="cannot read '1_000'"):
        parse_vary("m=uniform(1_000, 5000)")


def test_samples_stay_within_uniform_bounds_and_choice_values() -> None:
    rng = np.random.default_rng(0)
    uniform, choice = parse("uniform(8,25)"), parse("choice(1,2,3)")
    assert all(8 <= uniform.sample(rng) < 25 for _ in range(200))
    assert {choice.sample(rng) for _ in range(200)} == {1.0, 2.0, 3.0}


def test_first_32_draws_of_256_equal_the_32_draws() -> None:
    varies = parse_varies(VARY)
    assert draws(7, 256, varies)[:32] == draws(7, 32, varies)


def test_draws_differ_between_seeds_and_between_draws() -> None:
    varies = parse_varies(VARY)
    a, b = draws(1, 16, varies), draws(2, 16, varies)
    assert len({d.values for d in a}) == 16 and len({d.noise_seed for d in a}) == 16
    assert all(x.values != y.values for x, y in zip(a, b))


def test_adding_a_vary_leaves_the_other_parameters_and_the_noise_unchanged() -> None:
    two, three = parse_varies(VARY[:2]), parse_varies(VARY)
    for k in range(8):
        small, large = draw(3, k, two), draw(3, k, three)
        assert large.values[:2] == small.values and large.noise_seed == small.noise_seed


def test_normal_draws_outside_the_valid_range_are_drawn_again() -> None:
    (vary,) = parse_varies(["valve_hz=normal(2,10)"])
    values = [draw(1, k, [vary]).values[0][1] for k in range(200)]
    assert min(values) > 0.0 and any(v > 10.0 for v in values)


@pytest.mark.parametrize(("text", "problem"), [
    ("mass=uniform(1,2)", "unknown parameter 'mass'"), ("m", "expected NAME=DIST"),
    ("m=uniform(-5,5)", "must be > 0"), ("valve_hz=choice(10,0)", "must be > 0"), ("m=normal(-1,5)", "mean"),
])
def test_bad_vary_texts_are_refused_naming_the_problem(text: str, problem: str) -> None:
    with pytest.raises(VaryError, match=problem):
        parse_varies([text])


def test_a_parameter_varied_twice_is_refused() -> None:
    with pytest.raises(VaryError, match="more than once"):
        parse_varies(["m=1000", "m=2000"])


def test_true_rig_sets_each_parameter_of_the_plant() -> None:
    base = PlantConfig.realistic(SPEC, SPEC.plant.m)
    values = {"m": 3000.0, "beta_e": 2e8, "valve_hz": 15.0, "b": 500.0, "Fc": 400.0, "kq_scale": 1.05,
              "load_force": 600.0, "Ps": 6e6, "Pr": 2e5, "valve_damping": 0.5}
    plant = true_rig(base, SPEC.plant, values, LOADED_MASS)
    assert plant.mass == 3000.0 + LOADED_MASS - SPEC.plant.m  # the payload stays on top of the drawn arm
    assert (plant.beta_e, plant.valve_hz, plant.b, plant.Fc) == (2e8, 15.0, 500.0, 400.0)
    assert plant.Fs / plant.Fc == pytest.approx(base.Fs / base.Fc, rel=1e-15)
    assert (plant.kq1, plant.kq2) == (base.kq1 * 1.05, base.kq2 * 1.05)
    assert (plant.load_force, plant.Ps, plant.Pr, plant.valve_damping) == (600.0, 6e6, 2e5, 0.5)
    assert true_rig(base, SPEC.plant, {}, SPEC.plant.m) == base


def test_the_help_lists_every_rig_parameter_with_its_unit(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = capsys.readouterr().out
    for p in PARAMETERS.values():
        assert p.name in text and f"[{p.unit}]" in text
    assert {"m", "beta_e", "valve_hz", "b", "Fc", "Ps", "kq_scale", "load_force"} <= set(PARAMETERS)


def test_lean_loop_gives_the_errors_and_metrics_of_simulate_to_the_last_bit() -> None:
    base = PlantConfig.realistic(SPEC, SPEC.plant.m)
    plants = [true_rig(base, SPEC.plant, {"m": m, "valve_hz": hz, "Ps": ps, "load_force": f}, SPEC.plant.m)
              for m, hz, ps, f in ((1800.0, 9.0, 5e6, 300.0), (4500.0, 22.0, 8e6, -500.0))]
    runs = [Run("short", name, SHORT, plant, seed) for name in ("ARC", "PID") for plant, seed in zip(plants, (5, 6))]
    make = {"ARC": lambda: AdaptiveController(step_function(SPEC, "c")), "PID": lambda: PIVF([GAINS] * 2, DT)}
    logs = simulate(runs, {k: f() for k, f in make.items()}, SPEC.plant, SensorConfig(), DT)
    outcomes = run_loop(runs, {k: f() for k, f in make.items()}, SPEC.plant, SensorConfig(), DT, SPEC.controller.xv_max)
    for log, outcome in zip(logs, outcomes):
        assert np.array_equal(log.error, outcome.error)
        assert (log.status, log.diverged) == (outcome.status, outcome.diverged)
        assert np.array_equal(np.abs(log.xv) >= SPEC.controller.xv_max, outcome.saturated)
        mine = outcome_metrics(outcome, DT)
        for key, value in run_metrics(log).items():
            if key in mine:
                assert mine[key] == value


def short_sweep(n: int, batch: int | None, controllers: tuple[str, ...] = ("ARC", "PID")):
    """A sweep of the short move (one experiment)."""
    sweep = sweep_spec(SPEC, "paper", None, parse_varies(VARY), n, 11, controllers, "c", "first-order", batch, GAINS)
    return dataclasses.replace(sweep, experiment_set="short",
                               experiments=(dataclasses.replace(sweep.experiments[0], name="short", trajectory=SHORT),))


def test_runs_do_not_depend_on_batch_size_scheduler_or_number_of_draws() -> None:
    varied = [v.split("=")[0] for v in VARY]
    with Executor("synchronous", progress=False) as executor:
        whole = runs_csv(run_sweep(short_sweep(6, None), executor).records, varied)
    with Executor("threads", progress=False, workers=2) as executor:
        split = runs_csv(run_sweep(short_sweep(6, 1), executor).records, varied)
        fewer = runs_csv(run_sweep(short_sweep(4, 3), executor).records, varied)
    assert split == whole
    assert whole.splitlines()[: 1 + 4 * 2] == fewer.splitlines()


REFUSALS = [
    (["--vary", "mass=uniform(1,2)"], "unknown parameter 'mass'"),
    (["--vary", "m=triangle(1,2)"], "unknown distribution 'triangle'"),
    (["--vary", "m=uniform(5000,1500)"], "lower bound must be below"),
    (["--draws", "0"], "--draws 0"),
    (["--scheduler", "mpi://x"], "--scheduler"),
    (["--controllers", "ARC,LQR"], "unknown controller 'LQR'"),
    (["--vary", "Pr=uniform(11e6,12e6)"], "is not above the return pressure"),  # Ps 1500 psi = 10.3 MPa
    (["--valve", "third-order"], "--valve"),
]


@pytest.mark.parametrize(("extra", "problem"), REFUSALS)
def test_refusals_print_one_line_exit_nonzero_and_write_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture, extra: list[str], problem: str) -> None:
    out = tmp_path / "out"
    args = ["sweep", str(MODEL), "--draws", "8", "--vary", "valve_hz=uniform(8,25)", "--out", str(out),
            "--scheduler", "synchronous", "--quiet"]
    code = main(args + extra)
    err = capsys.readouterr().err
    assert code != 0
    assert len(err.strip().splitlines()) == 1 and problem in err and err.startswith("arcgen: ")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_sweep_writes_runs_summary_figures_report_and_replay_commands(tmp_path: Path) -> None:
    csv_path = write_short_csv(tmp_path / "short.csv")
    out = tmp_path / "out"
    args = ["sweep", str(MODEL), "--trajectory", str(csv_path), "--draws", "3", "--controllers", "ARC,DRC",
            "--scheduler", "synchronous", "--out", str(out), "--quiet", "--seed", "4"]
    for v in VARY:
        args += ["--vary", v]
    assert main(args) == 0
    rows = list(csv.reader(io.StringIO((out / "runs.csv").read_text())))
    assert rows[0] == ["draw", "experiment", "controller", "m", "valve_hz", "kq_scale", *METRICS]
    assert [(r[0], r[2]) for r in rows[1:]] == [(str(k), c) for k in range(3) for c in ("ARC", "DRC")]
    assert all(math.isfinite(float(x)) for r in rows[1:] for x in r[3:])
    summary = json.loads((out / "summary.json").read_text())
    entry = summary["short"]["ARC"]
    assert set(entry["rms_error_mm"]) == {"p50", "p95", "max"} and entry["diverged"] == 0
    rms = sorted(float(r[6]) for r in rows[1:] if r[2] == "ARC")
    assert entry["rms_error_mm"]["max"] == rms[-1]
    for name in ("error_distributions.png", "robustness_map.png", "worst_runs.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert report.count("`arcgen sim ") == 6 and "--seed " in report and "--rig m=" in report
    first = (out / "runs.csv").read_bytes()
    assert main(args) == 0
    assert (out / "runs.csv").read_bytes() == first


def test_a_workers_build_folder_is_removed_once_its_step_is_loaded() -> None:
    """Every sweep worker builds the law once; the folder it builds into is gone once the step is
    loaded (it used to stay in the temp folder for good), and the step still runs."""
    import dataclasses
    import tempfile

    from arcgen.sweep.batch import controller_code, step_function

    def folders() -> set[Path]:
        return set(Path(tempfile.gettempdir()).glob("arcgen-sweep-*"))

    before = folders()
    spec = dataclasses.replace(SPEC, controller=dataclasses.replace(SPEC.controller, kp=18.25))
    step = step_function(spec, "python")
    assert folders() - before == set()
    result = step.step(theta_hat=list(step.theta0), ref=(0.0, 0.0, 0.0, 0.0), y=(0.0, 0.0, 4.0e6, 5.0e6))
    assert result.status == 0
    code = controller_code(spec)  # the compiled loop's: its verified C sources kept, the folder gone
    assert folders() - before == set()
    assert code.name == spec.name and {f for f, _ in code.sources} == {f"{spec.name}.c", f"{spec.name}.h"}
