"""A user's own cylinder with `arcgen sim`: the PID tunings bounded and batched, cached per rig in the
user's cache, `--controllers`, progress bars with an ETA, and `--save-traces` (CSV and .mat)."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.io import loadmat
from short_move import write_move_csv

import arcgen.sim.closed_loop as closed_loop
from arcgen.cli import main
from arcgen.codegen.files import OutputError
from arcgen.hydraulics.model import load_model
from arcgen.sim import pid_start, traces, tuning, user_cache, vendor_tuning
from arcgen.sim.experiments import slow_move
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.progress import Meter
from arcgen.sim.sensors import SensorConfig
from arcgen.sim.trajectory import point_to_point
from arcgen.sim.tuning import TuningResult, TuningSettings, cached_or_tuned, rest_to_rest_pieces, tune_pid
from arcgen.sim.vendor_tuning import VendorSettings, VendorTuning

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
SPEC = load_model(MODEL)
DT, UMAX = SPEC.controller.Ts, SPEC.controller.xv_max
RIG = PlantConfig.realistic(SPEC, SPEC.plant.m)
SENSORS = SensorConfig.rig()
TWO_MOVES = point_to_point("two", (-0.01, 0.01, -0.01), 0.1, 0.2, 2.0, dwell=0.4)


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    """A private user cache for the test (ARCGEN_CACHE_DIR)."""
    root = tmp_path / "user-cache"
    monkeypatch.setenv(user_cache.ENV, str(root))
    return root / user_cache.SUBFOLDER


class Batches:
    """Counts the closed-loop batches a tuning runs: (runs, their trajectories' names, the plant's substeps)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, *modules) -> None:
        self.calls: list[tuple[int, set[str], set[int]]] = []
        real = closed_loop.simulate

        def counting(runs, *args, **kwargs):
            self.calls.append((len(runs), {r.trajectory.name for r in runs}, {r.plant.substeps for r in runs}))
            return real(runs, *args, **kwargs)

        for module in modules:
            monkeypatch.setattr(module, "simulate", counting)


# --- 1. the PID baseline fast: a model-based start, bounded batched searches ----------------------------


def test_the_model_based_start_is_the_order_of_magnitude_of_the_least_rms_gains() -> None:
    """pid_start from the swing arm's hydraulics: each gain within a factor of 3 of the shipped PID_best."""
    start = pid_start.start_gains(SPEC.plant, RIG, DT)
    shipped = [PIVFGains(**r["gains"]) for r in tuning.committed_results().values()]
    assert shipped, "no shipped PID_best tuning"
    for name in ("SGP", "SGI", "SGV", "SGVF", "SGAF"):
        ratio = getattr(shipped[0], name) / getattr(start, name)
        assert 1 / 3 <= ratio <= 3, (name, ratio)
    h = pid_start.hydraulics(SPEC.plant, RIG, DT)
    assert 4.5 < h.omega_h / (2 * math.pi) < 5.5  # the swing arm's hydraulic mode, about 5 Hz
    assert h.volts_per_speed_retract > h.volts_per_speed_extend  # a single-rod cylinder: more volts retracting
    assert pid_start.coarse_substeps(SPEC.plant, RIG, DT, 0.1) == 1
    stiff = dataclasses.replace(RIG, beta_e=100 * RIG.beta_e, sigma0=20 * RIG.sigma0)
    assert pid_start.coarse_substeps(SPEC.plant, stiff, DT, 0.1) == RIG.substeps  # never above the rig's own


def test_the_slow_move_splits_into_its_rest_to_rest_motions() -> None:
    move = slow_move(SPEC)
    first, second = (p.trajectory for p in rest_to_rest_pieces(move, 0.5, 1.0))
    assert first.duration == pytest.approx(0.5 + 3.6 + 1.0) and second.duration == pytest.approx(first.duration)
    t = np.arange(0.0, first.duration, 0.01)
    np.testing.assert_allclose(first.evaluate(t), move.evaluate(t), atol=1e-12)
    later = move.starts[9] - 0.5  # the second motion begins after the 2 s dwell; the piece 0.5 s before it
    np.testing.assert_allclose(second.evaluate(t), move.evaluate(t + later), atol=1e-9)


def test_pid_best_is_one_batch_per_generation_coarse_then_fine(monkeypatch) -> None:
    """Differential evolution on the motions side by side, then continued on the whole move from the coarse
    elite: generations + 1 and fine_generations + 1 batches, whatever the cylinder; a bar with an ETA."""
    batches = Batches(monkeypatch, tuning)
    settings = TuningSettings(population=6, generations=1, elite=5, fine_generations=1)
    stream = io.StringIO()
    result = tune_pid(SPEC.plant, RIG, SENSORS, TWO_MOVES, DT, UMAX, settings, 5, Meter(stream=stream))
    coarse = [(settings.population * 2, {"two:1", "two:2"}, {1})] * (settings.generations + 1)
    fine = [(settings.elite, {"two"}, {1})] * (settings.fine_generations + 1)
    assert batches.calls == coarse + fine
    assert result.evaluations == settings.population * 2 + settings.elite * 2
    assert len(result.history_mm) == 4 and result.history_mm[-1] == result.rms_mm
    assert result.history_mm[-1] <= result.history_mm[-2]  # the fine stage keeps its best
    assert result.start == pid_start.start_gains(SPEC.plant, RIG, DT)
    lo, hi = np.array(result.settings.log10_lower), np.array(result.settings.log10_upper)
    found = np.log10(result.gains.as_array())
    assert np.all(lo <= found + 1e-12) and np.all(found <= hi + 1e-12)  # inside the box the result names
    assert result.rms_mm < 1.0  # a 20 mm move: well below a millimetre
    text = stream.getvalue()
    assert "PID_best tuning" in text and "100%" in text and "<" in text  # a bar with its ETA


def test_the_vendor_procedure_is_six_bounded_batches_from_the_cylinders_own_scale(monkeypatch) -> None:
    batches = Batches(monkeypatch, vendor_tuning)
    quick = VendorSettings(step_record=1.2, sgp_steps=8, sgv_steps=4, sgi_steps=4, sgp_retune_steps=2,
                           feedforward_grid=3, move=(-0.02, 0.02))
    result = vendor_tuning.tune_vendor(SPEC.plant, RIG, SENSORS, DT, UMAX, quick)
    assert [rows for rows, _, _ in batches.calls] == [8, 4, 5, 4, 3, 3]
    assert all(substeps == {1} for _, _, substeps in batches.calls)
    assert result.log[-1] == "27 simulated tests in all" and "from 10 V/m" in result.log[0]
    g = result.gains
    assert min(g.SGP, g.SGV, g.SGVF) > 0 and g.SGI >= 0 and g.SGAF >= 0
    resolved = VendorSettings().resolved(SPEC.plant, RIG, DT)  # the swing arm: the paper's ladders and move
    assert (resolved.sgp_start, resolved.sgv_start, resolved.sgi_start, resolved.sgaf_max) == (10.0, 0.05, 1.0, 2.0)
    assert resolved.move == (-0.15, 0.15, -0.15) and resolved.speed == 0.1
    short = dataclasses.replace(SPEC.plant, stroke=(-0.1, 0.1))
    assert VendorSettings().resolved(short, RIG, DT).move == (-0.075, 0.075, -0.075)  # within a short stroke


def test_the_shipped_tunings_are_keyed_by_the_current_procedures() -> None:
    key = tuning.tuning_key(SPEC.plant, RIG, SENSORS, slow_move(SPEC), DT, UMAX, TuningSettings(), 1)
    assert set(tuning.committed_results()) == {key}, "retune: arcgen sim examples/swing_arm.yaml --retune"
    vendor = vendor_tuning.vendor_key(SPEC.plant, RIG, SENSORS, DT, UMAX, VendorSettings())
    assert set(vendor_tuning.committed_results()) == {vendor}
    shipped = TuningResult.from_json(tuning.committed_results()[key])
    assert shipped.procedure == tuning.PROCEDURE and shipped.rms_mm < 0.3  # PID_best stays a strong baseline
    with pytest.MonkeyPatch.context() as patch:  # another procedure is another key
        patch.setattr(tuning, "PROCEDURE_TAG", "other")
        patch.setattr(vendor_tuning, "PROCEDURE_TAG", "other")
        assert tuning.tuning_key(SPEC.plant, RIG, SENSORS, slow_move(SPEC), DT, UMAX, TuningSettings(), 1) != key
        assert vendor_tuning.vendor_key(SPEC.plant, RIG, SENSORS, DT, UMAX, VendorSettings()) != vendor


# --- 2. cached per rig in the user's cache ----------------------------------------------------------------


def test_the_cache_folder_is_arcgen_cache_else_xdg_else_home(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ARCGEN_CACHE_DIR", str(tmp_path / "a"))
    assert user_cache.folder() == tmp_path / "a" / "tunings"
    monkeypatch.delenv("ARCGEN_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache.root() == tmp_path / "xdg" / "arcgen"
    monkeypatch.setenv("XDG_CACHE_HOME", "")  # empty: unset, not the working folder
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert user_cache.root() == tmp_path / "home" / ".cache" / "arcgen"
    # one root for every cache: the compiled libraries and the unit conversions live under it too
    from arcgen.hydraulics import units
    from arcgen.runtime import cache_dir

    assert cache_dir() == user_cache.root() and units._cache_folder() == user_cache.root() / "units"


def _fake_result(key: str, sgp: float = 100.0) -> TuningResult:
    return TuningResult(key=key, gains=PIVFGains(sgp, 1000.0, 2.0, 25.0, 0.4), rms_mm=0.2, evaluations=1,
                        history_mm=(0.2,), settings=TuningSettings(), noise_seed=1, trajectory="slow")


@pytest.fixture
def fake_tuner(monkeypatch) -> list[str]:
    """tune_pid replaced by a stand-in that records the key of each tuning it is asked for."""
    calls: list[str] = []

    def fake(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed, progress=None):
        key = tuning.tuning_key(geometry, plant, sensors, trajectory, dt, u_max, settings, noise_seed)
        calls.append(key)
        return _fake_result(key)

    monkeypatch.setattr(tuning, "tune_pid", fake)
    return calls


def _tuned(plant: PlantConfig = RIG, **kwargs) -> tuple[TuningResult, str]:
    return cached_or_tuned(None, SPEC.plant, plant, SENSORS, TWO_MOVES, DT, UMAX, TuningSettings(), 1, **kwargs)


def test_a_tuning_is_kept_by_the_rigs_hash_in_the_user_cache(cache, fake_tuner) -> None:
    result, source = _tuned()
    assert source == "tuned" and fake_tuner == [result.key]
    entry = cache / f"pid_{result.key}.json"
    assert json.loads(entry.read_text())["key"] == result.key
    assert _tuned() == (result, "cache") and len(fake_tuner) == 1  # any output folder: the same entry
    other = dataclasses.replace(RIG, mass=1.5 * RIG.mass)  # another rig, another key
    assert _tuned(other)[1] == "tuned" and len(fake_tuner) == 2 and fake_tuner[1] != result.key
    assert _tuned(retune=True)[1] == "tuned" and len(fake_tuner) == 3
    assert sorted(p.name for p in cache.iterdir()) == sorted(f"pid_{k}.json" for k in set(fake_tuner))


def test_a_planted_link_or_fifo_is_no_cache_entry(cache, fake_tuner, tmp_path, capsys) -> None:
    key = tuning.tuning_key(SPEC.plant, RIG, SENSORS, TWO_MOVES, DT, UMAX, TuningSettings(), 1)
    cache.mkdir(parents=True, mode=0o700)
    planted = tmp_path / "planted.json"
    planted.write_text(json.dumps(_fake_result(key, sgp=1e6).to_json()))
    entry = cache / f"pid_{key}.json"
    entry.symlink_to(planted)
    result, source = _tuned(progress=print)
    assert source == "tuned" and result.gains.SGP == 100.0  # the link was not read
    assert entry.is_symlink() and json.loads(planted.read_text())["gains"]["SGP"] == 1e6  # nor written through
    assert "not cached" in capsys.readouterr().out
    entry.unlink()
    os.mkfifo(entry)
    assert _tuned()[1] == "tuned"  # not read (and no hang on the FIFO)


def test_a_cache_folder_that_others_can_write_is_not_used(cache, fake_tuner, capsys) -> None:
    cache.mkdir(parents=True)
    cache.chmod(0o777)
    assert _tuned(progress=print)[1] == "tuned"
    assert "is not used (it is group- or world-writable)" in capsys.readouterr().out
    assert list(cache.iterdir()) == []


# --- 3-5. `arcgen sim`: --controllers, progress bars, --save-traces ------------------------------------------


@pytest.mark.parametrize("value", ["ARC,XYZ", "", "arc"])
def test_controllers_option_refuses_an_unknown_name_with_one_line(tmp_path, capsys, value: str) -> None:
    assert main(["sim", str(MODEL), "--controllers", value, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("arcgen: --controllers: ") and "ARC, DRC, PID, PID_best" in err[0]


def test_sensitivity_needs_the_three_controllers_it_compares(tmp_path, capsys) -> None:
    assert main(["sim", str(MODEL), "--controllers", "ARC,DRC", "--sensitivity", "--out", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def sims(tmp_path_factory) -> dict:
    """`arcgen sim` twice on a short move with ARC and PID (the vendor procedure replaced by a stand-in that
    counts its calls; PID_best must not be tuned at all), into two output folders, one user cache; the first
    with progress on stderr and --save-traces, the second quiet."""
    root = tmp_path_factory.mktemp("user-sims")
    move = write_move_csv(root / "move.csv")
    calls: dict[str, int] = {"vendor": 0, "best": 0}

    def fake_vendor(geometry, plant, sensors, dt, u_max, settings, progress=None):
        calls["vendor"] += 1
        key = vendor_tuning.vendor_key(geometry, plant, sensors, dt, u_max, settings)
        return VendorTuning(key, PIVFGains(72.76, 16.0, 0.05, 21.76, 0.3333), ("stand-in",))

    def no_best(*args, **kwargs):
        calls["best"] += 1
        raise AssertionError("PID_best was tuned although --controllers left it out")

    out = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(user_cache.ENV, str(root / "cache"))
        patch.setattr(vendor_tuning, "tune_vendor", fake_vendor)
        patch.setattr(tuning, "tune_pid", no_best)
        capture = io.StringIO()
        patch.setattr("sys.stderr", capture)
        for run, extra in (("first", ["--save-traces"]), ("second", ["--quiet"])):
            folder = root / run
            code = main(["sim", str(MODEL), "--trajectory", str(move), "--controllers", "PID,ARC", "--out",
                         str(folder), "--valve", "first-order:12", *extra])  # a rig with no shipped tuning
            out[run] = {"code": code, "out": folder, "err": capture.getvalue(), "calls": dict(calls)}
            capture.seek(0)
            capture.truncate()
    out["cache"] = root / "cache" / user_cache.SUBFOLDER
    return out


def test_controllers_option_runs_only_those_and_tunes_only_their_pid(sims) -> None:
    for run in ("first", "second"):
        assert sims[run]["code"] == 0
        metrics = json.loads((sims[run]["out"] / "metrics.json").read_text())
        assert list(metrics["move"]) == ["ARC", "PID"]  # in the order of ARC, DRC, PID, PID_best
    assert sims["first"]["calls"] == {"vendor": 1, "best": 0}
    assert sims["second"]["calls"] == {"vendor": 1, "best": 0}  # the other folder found the user cache's entry
    assert [p.name.startswith("pid_vendor_") for p in sims["cache"].iterdir()] == [True]
    assert not (sims["first"]["out"] / "cache" / "pid_vendor").exists()
    assert "experiment `trajectory (ARC, PID)`" in (sims["first"]["out"] / "report.md").read_text()


def test_progress_bars_with_an_eta_on_stderr_and_none_when_quiet(sims) -> None:
    err = sims["first"]["err"]
    for phase in ("building ARC", "simulation", "writing the traces"):
        assert f"{phase}: 100%|" in err
    assert "<00:00" in err or "<0" in err  # elapsed<remaining
    assert "PID gains, vendor procedure (tuned)" in err
    assert sims["second"]["err"] == ""


def test_save_traces_writes_a_csv_per_experiment_and_controller_and_one_mat_file(sims) -> None:
    folder = sims["first"]["out"]
    metrics = json.loads((folder / "metrics.json").read_text())
    mat = loadmat(folder / "traces.mat", simplify_cells=True)
    for controller in ("ARC", "PID"):
        path = folder / f"traces_move_{controller}.csv"
        header = path.read_text().splitlines()[0].split(",")
        assert header[:13] == ["t_s", "x1d_m", "dx1d_m_per_s", "x1_m", "x1_measured_m", "x2_m_per_s",
                               "x2_measured_m_per_s", "P1_Pa", "P1_measured_Pa", "P2_Pa", "P2_measured_Pa", "xv_V",
                               "status"]
        assert (header[13:] == ["theta1_m_per_s2", "theta2_m_per_s2", "theta3_per_s", "theta4_per_s", "theta5_per_s",
                                "theta6_per_s"]) == (controller == "ARC")
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        assert data.shape == (801, len(header))
        column = dict(zip(header, data.T))
        np.testing.assert_allclose(np.diff(column["t_s"]), SPEC.controller.Ts, rtol=1e-6)
        rms = math.sqrt(np.mean((column["x1_m"] - column["x1d_m"]) ** 2)) * 1e3
        assert rms == pytest.approx(metrics["move"][controller]["rms_error_mm"], rel=1e-6)
        assert np.max(np.abs(column["xv_V"])) <= UMAX
        stored = mat["traces"]["move"][controller]
        assert sorted(stored) == sorted(header)
        np.testing.assert_allclose(stored["x1_m"], column["x1_m"], rtol=1e-9, atol=1e-15)
        np.testing.assert_array_equal(stored["status"], column["status"])
    arc = np.loadtxt(folder / "traces_move_ARC.csv", delimiter=",", skiprows=1)
    assert arc[0, 13] == pytest.approx(SPEC.theta0[0])  # θ̂1 starts at θ0
    assert set(np.unique(arc[:, 12]).astype(int)) <= set(range(64))  # status bits of the step
    assert list(mat["controllers"]) == ["ARC", "PID"] and list(np.atleast_1d(mat["experiments"])) == ["move"]


def test_traces_refuse_to_replace_a_file_arcgen_did_not_write(tmp_path) -> None:
    """arcgen.codegen.files' rule for an output folder: a traces file there that arcgen did not write is refused,
    and nothing is written."""
    tiny = point_to_point("tiny", (0.0, 0.001), 0.1, 0.2, 2.0, dwell=0.01)
    logs = closed_loop.simulate([closed_loop.Run("tiny", "PID", tiny, RIG, 1)],
                                {"PID": PIVF([PIVFGains(100.0, 0.0, 2.0, 25.0, 0.4)], DT)}, SPEC.plant, SENSORS, DT)
    status = traces.statuses(logs, {})
    assert traces.write(tmp_path / "a", logs, status)[0].name == "traces_tiny_PID.csv"
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / traces.MAT_FILE).write_text("mine")
    with pytest.raises(OutputError, match="arcgen did not write it"):
        traces.write(tmp_path / "b", logs, status)
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [traces.MAT_FILE]
    assert (tmp_path / "b" / traces.MAT_FILE).read_text() == "mine"
    with pytest.raises(OutputError, match="arcgen did not write it"):  # what `arcgen sim` checks before it runs
        traces.check(tmp_path / "b", [("tiny", "PID")])


def test_save_traces_refuses_a_foreign_file_before_it_simulates(tmp_path, capsys) -> None:
    (tmp_path / traces.MAT_FILE).write_text("mine")
    code = main(["sim", str(MODEL), "--trajectory", str(write_move_csv(tmp_path / "move.csv")), "--controllers",
                 "ARC", "--save-traces", "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("arcgen: --save-traces: ") and "traces.mat" in err[0]
    assert not (tmp_path / "metrics.json").exists() and not (tmp_path / "cache").exists()


NEW_CYLINDER = ["--bore", "63 mm", "--rod", "36 mm", "--stroke", "500 mm", "--supply", "200 bar", "--mass", "800 kg",
                "--rated-flow", "40 l/min", "--valve-bandwidth", "20 Hz"]


@pytest.mark.parametrize("friction", [False, True])
def test_the_report_of_a_users_cylinder_names_its_values_not_the_swing_arms(tmp_path, friction: bool) -> None:
    """The sim report's assumptions of the `arcgen new` cylinder (README section 3): its supply, valve, mass and
    βe ranges and its friction, none of the paper's swing arm (1500 psi, 6000 kg, 1e8 Pa, 10 Hz, b = Fc = 0 when
    the file has friction)."""
    from arcgen.sim import report
    from arcgen.sim.experiments import paper_experiments

    path = tmp_path / "my_arm.yaml"
    assert main(["new", "--out", str(path), *NEW_CYLINDER]) == 0
    if friction:
        text = path.read_text()
        text = re.sub(r"(?m)^  b: 0.*$", '  b: "1500 N*s/m"', text)
        path.write_text(re.sub(r"(?m)^  Fc: 0.*$", '  Fc: "200 N"', text))
    spec = load_model(path)
    rig = PlantConfig.realistic(spec, spec.plant.m)
    text = report.assumptions_text(spec, paper_experiments(spec, 1), rig, SensorConfig.rig(spec),
                                   {15.0: 0.01, 20.0: 0.015, 30.0: 0.02})
    assert "200 bar" in text and "2901 psi" in text and "first-order 20 Hz" in text
    assert "m ≤ 1600 kg" in text and "βe ≥ 2e+08 Pa" in text and "m ∈ [400, 1600] kg" in text
    for swing_arm in ("1500 psi", "6000 kg", "1e8 Pa", "10 Hz", "ARC_SPEC §4 (not in the paper)", "3000 psi",
                      "valve_bandwidth"):
        assert swing_arm not in text, swing_arm
    assert "15 Hz is the least" in text  # the least of the table given, not a fixed cut-off
    if friction:
        assert "b = Fc = 0" not in text and "b = 1500 N·s/m and Fc = 200 N" in text
    else:
        assert "b = Fc = 0 in the model file" in text
    velocity = report.velocity_text(None, SensorConfig.rig(spec))
    assert "No study for this rig" in velocity and "the swing arm's rig chose" in velocity
    given = report.velocity_text(None, SensorConfig.rig(spec), "controller.velocity_observer")
    assert "the estimate the model file gives (`controller.velocity_observer`)" in given
    assert "the swing arm's rig chose" not in given


def test_the_vendor_procedure_in_every_report_names_no_rigs_numbers() -> None:
    """Steps 1-6 as the report prints them for any cylinder: the swing arm's move, speed and volts per
    m/s are the module's own example, not the procedure's text."""
    from arcgen.sim.vendor_tuning import procedure_text

    text = procedure_text()
    assert text.startswith("1. Proportional gain") and "6. Acceleration feed-forward" in text
    for swing_arm in ("0.15", "0.1 m/s", "0.2 m/s²", "26.5", "18.9", "swing arm"):
        assert swing_arm not in text, swing_arm
