"""`arcgen identify` refuses what it cannot use: one line naming the file and line (or the
parameter and the motion that is missing), exit code 2, no traceback, nothing written.
`arcgen build` keeps refusing the word `identify`. The rewritten model file keeps every other
line of its input.

The logs here are synthetic (a few lines of numpy, no simulation): these checks come before any fit.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from identify_rig import write_log

from arcgen.cli import main
from arcgen.identify.logs import Log, read_logs
from arcgen.identify.rewrite import rewrite
from arcgen.identify.signals import pieces
from arcgen.hydraulics.model import IDENTIFIABLE, parse_model

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "identify" / "arm.yaml"
PS = 1000 * 6894.757293168


def synthetic(kind: str, rate: float = 500.0, duration: float = 3.0, seed: int = 0) -> dict[str, np.ndarray]:
    """A log with one kind of motion: `rest` (none), `ramp` (one constant speed, one direction,
    no start or stop inside the log)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    if kind == "rest":
        x = np.full_like(t, 0.01)
        u = np.zeros_like(t)
    else:
        x = -0.1 + 0.05 * t
        u = np.full_like(t, 1.5)
    p1 = np.full_like(t, 0.3 * PS)
    p2 = np.full_like(t, 0.5 * PS)
    return {"t": t, "u": u, "x1": x + 1e-4 * rng.standard_normal(t.size),
            "P1": p1 + 1e4 * rng.standard_normal(t.size), "P2": p2 + 1e4 * rng.standard_normal(t.size)}


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(args)
    return code, capsys.readouterr().err


def refused(tmp_path: Path, logs: list[Path], capsys: pytest.CaptureFixture[str]) -> str:
    out = tmp_path / "identified.yaml"
    code, err = run(["identify", str(MODEL), *map(str, logs), "--out", str(out), "--quiet"], capsys)
    assert code == 2
    assert not out.exists()
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_build_refuses_identify_with_one_line_saying_to_run_arcgen_identify(tmp_path, capsys):
    code, err = run(["build", str(MODEL), "--out", str(tmp_path / "gen")], capsys)
    assert code == 2
    assert err.strip() == ("arcgen: arm.yaml:12: plant.kq1: is 'identify': run `arcgen identify MODEL.yaml "
                           "LOG.csv ... --out IDENTIFIED.yaml` and build the file it writes")
    assert not (tmp_path / "gen").exists()


def test_identify_word_is_accepted_only_for_identification_and_loads_as_nan():
    spec = parse_model(MODEL.read_text(), "arm.yaml", allow_identify=True)
    assert all(math.isnan(getattr(spec.plant, k)) for k in IDENTIFIABLE)
    assert spec.plant.A1 == pytest.approx(3.1416 * 0.0254**2, rel=1e-12)


def test_identify_word_on_a_value_that_cannot_be_identified_is_refused():
    text = MODEL.read_text().replace('A1: "3.1416 in^2"', "A1: identify")
    with pytest.raises(ValueError, match=r"arm.yaml:8: plant.A1: "):
        parse_model(text, "arm.yaml", allow_identify=True)


def test_missing_column_is_named(tmp_path, capsys):
    columns = synthetic("ramp")
    del columns["P2"]
    log = write_log(tmp_path / "a.csv", columns, order=("t", "u", "x1", "P1"))
    assert refused(tmp_path, [log], capsys) == (f"arcgen: {log}:1: missing column(s) P2 "
                                                "(a log needs t,u,x1,P1,P2, in any order)")


def test_non_numeric_cell_gives_file_line_and_column(tmp_path, capsys):
    log = write_log(tmp_path / "a.csv", synthetic("ramp"))
    lines = log.read_text().splitlines()
    cells = lines[41].split(",")
    cells[3] = "12 bar"
    lines[41] = ",".join(cells)
    log.write_text("\n".join(lines) + "\n")
    assert refused(tmp_path, [log], capsys) == f"arcgen: {log}:42: column P1: '12 bar' is not a number"


def test_time_that_does_not_increase_gives_its_line(tmp_path, capsys):
    columns = synthetic("ramp")
    columns["t"][100] = columns["t"][99]
    log = write_log(tmp_path / "a.csv", columns)
    message = refused(tmp_path, [log], capsys)
    assert message.startswith(f"arcgen: {log}:102: t = ")
    assert message.endswith("s does not increase (t = 0.198 s at line 101)")


def test_sampling_below_200_hz_is_refused(tmp_path, capsys):
    log = write_log(tmp_path / "a.csv", synthetic("ramp", rate=150.0))
    assert refused(tmp_path, [log], capsys) == (f"arcgen: {log}: sampled at 150 Hz (median spacing), "
                                                "need at least 200 Hz")


def test_logs_without_motion_cannot_identify_the_flow_gains(tmp_path, capsys):
    log = write_log(tmp_path / "rest.csv", synthetic("rest"))
    message = refused(tmp_path, [log], capsys)
    assert message.startswith("arcgen: the logs cannot identify plant.kq1: no motion with the valve open")
    assert "plant.kq2: no motion with the valve open" in message
    assert "plant.m: no acceleration above the noise" in message


def test_one_steady_move_cannot_identify_mass_bulk_modulus_or_friction(tmp_path, capsys):
    log = write_log(tmp_path / "ramp.csv", synthetic("ramp"))
    message = refused(tmp_path, [log], capsys)
    assert "kq1" not in message and "kq2" not in message  # constant-speed motion is there
    assert "plant.m: no acceleration above the noise" in message
    assert "record brisk starts and stops" in message
    assert "plant.beta_e: no pressure transients above the noise" in message
    assert "plant.Fc: motion in one direction only" in message
    assert "plant.b: motion at one speed only" in message


def flow_gains_only() -> str:
    """The identify model file with m, βe, b and Fc given: only the flow gains asked of the logs."""
    text = MODEL.read_text()
    for key, value in (("m", "2200"), ("beta_e", "2.7e8"), ("b", "0"), ("Fc", "0")):
        text = text.replace(f"  {key}: identify", f"  {key}: {value}", 1)
    return text


def test_a_given_value_is_not_asked_of_the_logs(tmp_path, capsys):
    text = flow_gains_only()
    model = tmp_path / "model.yaml"
    model.write_text(text)
    log = write_log(tmp_path / "ramp.csv", synthetic("ramp"))
    code, err = run(["identify", str(model), str(log), "--out", str(tmp_path / "o.yaml"), "--quiet"], capsys)
    # the ramp is enough for kq1, kq2; nothing else is asked
    assert code == 0, err
    assert parse_model((tmp_path / "o.yaml").read_text()).plant.kq1 > 0


def test_a_command_of_the_wrong_sign_is_refused_with_the_convention(tmp_path, capsys):
    text = flow_gains_only()
    model = tmp_path / "model.yaml"
    model.write_text(text)
    columns = synthetic("ramp")
    columns["u"] = -columns["u"]  # a rig whose positive command retracts
    log = write_log(tmp_path / "inverted.csv", columns)
    message = refused_model(tmp_path, model, [log], capsys)
    assert message.startswith("arcgen: the logs cannot identify plant.kq1: the flow through the valve and the "
                              "motion disagree in sign")
    assert "u > 0 must extend the rod" in message


def test_a_valve_bandwidth_the_model_file_gives_is_kept_and_not_written_again(tmp_path, capsys):
    text = flow_gains_only()
    text = text.replace("  Ctm: 0 ", '  valve_bandwidth: "15 Hz"\n  Ctm: 0 ', 1)
    model = tmp_path / "model.yaml"
    model.write_text(text)
    log = write_log(tmp_path / "ramp.csv", synthetic("ramp"))
    code, err = run(["identify", str(model), str(log), "--out", str(tmp_path / "o.yaml"), "--quiet"], capsys)
    assert code == 0, err
    out = (tmp_path / "o.yaml").read_text()
    assert out.count("valve_bandwidth") == 1 and '  valve_bandwidth: "15 Hz"\n' in out
    assert parse_model(out).plant.valve_bandwidth == pytest.approx(15.0)


COLUMNS = ("t", "u", "x1", "P1", "P2")
THREE_LOGS = [synthetic(kind, duration=0.5, seed=i) for i, kind in enumerate(("ramp", "rest", "ramp"))]


@settings(max_examples=15, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(log_order=st.permutations(range(3)), column_orders=st.lists(st.permutations(COLUMNS), min_size=3, max_size=3))
def test_log_order_and_column_order_do_not_change_what_is_read(tmp_path, log_order, column_orders):
    reference = read_logs([write_log(tmp_path / f"r{i}.csv", c) for i, c in enumerate(THREE_LOGS)])
    paths = [write_log(tmp_path / f"p{i}.csv", THREE_LOGS[i], order=tuple(column_orders[k]))
             for k, i in enumerate(log_order)]
    shuffled = read_logs(paths)
    assert [log.digest() for log in shuffled] == [log.digest() for log in reference]
    for a, b in zip(reference, shuffled):
        for column in COLUMNS:
            assert np.array_equal(getattr(a, column), getattr(b, column))


def test_measured_supply_pressure_replaces_the_model_files(tmp_path, capsys):
    text = flow_gains_only()
    model = tmp_path / "model.yaml"
    model.write_text(text)
    columns = synthetic("ramp")
    plain = write_log(tmp_path / "plain.csv", columns)
    columns["Ps"] = np.full_like(columns["t"], 0.8 * PS)
    measured = write_log(tmp_path / "measured.csv", columns, order=("t", "u", "x1", "P1", "P2", "Ps"))
    kq = []
    for log in (plain, measured):
        out = tmp_path / f"{log.stem}.yaml"
        assert main(["identify", str(model), str(log), "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
        kq.append(parse_model(out.read_text()).plant.kq1)
    # extending (u > 0): the head end sees Ps - P1 = 0.7 Ps from the model file, 0.5 Ps measured
    assert kq[1] / kq[0] == pytest.approx(math.sqrt(0.7 / 0.5), rel=0.01)


def test_a_gap_in_a_log_splits_it_into_pieces():
    columns = synthetic("ramp", duration=3.0)
    keep = (columns["t"] < 1.0) | (columns["t"] > 1.5)
    log = Log(name="gap.csv", **{k: v[keep] for k, v in columns.items()})
    parts = pieces(log, PS, 0.0)
    assert [p.name for p in parts] == ["gap.csv[1]", "gap.csv[2]"]
    assert parts[0].t[-1] < 1.0 < 1.5 < parts[1].t[0]
    assert all(np.allclose(np.diff(p.t), p.dt) for p in parts)


def test_rewrite_changes_only_the_identify_values_and_adds_a_comment():
    text = MODEL.read_text()
    values = {"kq1": 3.6e-8, "kq2": 3.7e-8, "beta_e": 3.1e8, "m": 2100.0, "b": 1000.0, "Fc": 200.0}
    out = rewrite(text, values, {k: f"note of {k}" for k in values}, "arm.yaml")
    before, after = text.splitlines(), out.splitlines()
    assert len(before) == len(after)
    for old, new in zip(before, after):
        if ": identify" not in old:
            assert new == old
            continue
        key = old.split(":")[0].strip()
        assert new.startswith(f"  {key}: ")
        assert new.endswith(f"note of {key}")
        if "#" in old:  # the user's comment is kept, ours follows it
            assert old.split("#", 1)[1].strip() + " | note of " + key in new
    spec = parse_model(out, "out.yaml")
    for key, value in values.items():
        assert getattr(spec.plant, key) == pytest.approx(value, rel=1e-6)


def test_rewrite_replaces_a_quoted_identify_and_keeps_a_line_without_comment():
    text = MODEL.read_text().replace("  kq2: identify\n", '  kq2: "identify"\n', 1)
    values = {"kq1": 3.6e-8, "kq2": 3.7e-8, "beta_e": 3.1e8, "m": 2100.0, "b": 1000.0, "Fc": 200.0}
    out = rewrite(text, values, {k: "n" for k in values}, "arm.yaml")
    assert "  kq2: 3.7e-08  # n\n" in out
    assert parse_model(out, "out.yaml").plant.kq2 == pytest.approx(3.7e-8)


def test_nothing_to_identify_is_refused(tmp_path, capsys):
    shutil.copy(ROOT / "examples" / "swing_arm.yaml", tmp_path / "swing_arm.yaml")
    log = write_log(tmp_path / "ramp.csv", synthetic("ramp"))
    message = refused_model(tmp_path, tmp_path / "swing_arm.yaml", [log], capsys)
    assert message == (f"arcgen: {tmp_path / 'swing_arm.yaml'}: no plant value is the word 'identify'; "
                       "nothing to identify")


def refused_model(tmp_path: Path, model: Path, logs: list, capsys: pytest.CaptureFixture[str]) -> str:
    out = tmp_path / "identified.yaml"
    code, err = run(["identify", str(model), *map(str, logs), "--out", str(out), "--quiet"], capsys)
    assert code == 2 and not out.exists()
    return err.strip()


def test_plan_writes_trajectories_inside_the_stroke_with_consistent_derivatives(tmp_path, capsys):
    code, err = run(["identify", "--plan", str(MODEL), "--out", str(tmp_path / "plan"), "--quiet"], capsys)
    assert code == 0, err
    files = sorted(p.name for p in (tmp_path / "plan").iterdir())
    assert files == [".arcgen-files.json", "README.md", "chirp.csv", "moves_fast.csv", "moves_medium.csv",
                     "moves_slow.csv"]  # the record of what arcgen wrote there (arcgen.codegen.files), then the plan
    files = files[1:]
    lo, hi = -0.2, 0.2
    speeds = []
    for name in files[1:]:
        path = tmp_path / "plan" / name
        assert path.read_text().splitlines()[0] == "t,x1d,dx1d,ddx1d,dddx1d"
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        t, x, v, a = data[:, 0], data[:, 1], data[:, 2], data[:, 3]
        assert np.all(np.diff(t) > 0)
        assert lo < x.min() and x.max() < hi
        assert x.max() - x.min() > 0.08 * (hi - lo)
        assert np.all(data[0, 2:4] == 0.0) and np.allclose(data[-1, 2:4], 0.0, atol=1e-9)  # rest to rest
        # the derivative columns are the derivatives of x1d (trapezoidal integration back to x, v)
        assert np.max(np.abs(x[0] + np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))) - x)) < 1e-5
        assert np.max(np.abs(v[0] + np.concatenate(([0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(t)))) - v)) < 1e-4
        speeds.append(np.max(np.abs(v)))
    assert speeds[3] < speeds[2] < speeds[1]  # moves at several speeds: slow < medium < fast
    readme = (tmp_path / "plan" / "README.md").read_text()
    assert "t,u,x1,P1,P2" in readme and "arcgen identify arm.yaml" in readme


def test_plan_refuses_logs(tmp_path, capsys):
    log = write_log(tmp_path / "ramp.csv", synthetic("ramp"))
    message = refused_model(tmp_path, MODEL, [log, "--plan"], capsys)
    assert message == "arcgen: --plan takes the model file only, not logs"


def test_the_model_file_itself_is_not_overwritten(tmp_path, capsys):
    model = tmp_path / "arm.yaml"
    shutil.copy(MODEL, model)
    log = write_log(tmp_path / "ramp.csv", synthetic("ramp"))
    code, err = run(["identify", str(model), str(log), "--out", str(model), "--quiet"], capsys)
    assert code == 2
    assert err.strip() == f"arcgen: {model}: --out is the model file itself; write the identified model to another file"
    assert model.read_text() == MODEL.read_text()


@pytest.mark.parametrize(("column", "factor", "says"), [
    ("P1", 1e-5, "column P1 stays within"), ("x1", 1e3, "column x1 is outside the stroke")])
def test_a_log_in_other_units_is_refused_naming_the_column(tmp_path, capsys, column, factor, says):
    columns = synthetic("ramp")
    columns[column] = columns[column] * factor  # bar instead of Pa; mm instead of m
    log = write_log(tmp_path / "units.csv", columns)
    message = refused(tmp_path, [log], capsys)
    assert message.startswith(f"arcgen: units.csv: {says}")


def test_noise_is_estimated_as_logged_on_a_jittered_log_with_lost_samples():
    """Interpolating a jittered log onto a grid averages its noise away (by 0.63-0.8 at 35 % jitter):
    the noise is estimated on the samples as logged; lost samples are bridged, marked, not data."""
    rng = np.random.default_rng(3)
    steps = 1e-3 * (1.0 + 0.35 * rng.uniform(-1.0, 1.0, 4000))
    t = np.concatenate(([0.0], np.cumsum(steps)))[:4000]
    keep = np.ones(t.size, dtype=bool)
    keep[rng.choice(t.size - 2, 40, replace=False) + 1] = False  # single samples lost
    keep[2000:2006] = False  # and a burst
    smooth = 0.1 * np.sin(2.0 * math.pi * 0.7 * t)
    sx, sp = 2e-4, 3e4
    columns = {"t": t, "u": np.sin(t), "x1": smooth + sx * rng.standard_normal(t.size),
               "P1": 0.4 * PS + 1e5 * np.sin(3 * t) + sp * rng.standard_normal(t.size),
               "P2": 0.5 * PS + sp * rng.standard_normal(t.size)}
    log = Log(name="jitter.csv", **{k: v[keep] for k, v in columns.items()})
    (piece,) = pieces(log, PS, 0.0)
    assert piece.sigma_x == pytest.approx(sx, rel=0.08) and piece.sigma_p == pytest.approx(sp, rel=0.08)
    assert 40 <= np.count_nonzero(piece.bridged) <= 130  # 1-2 grid samples a lost sample, 6-7 the burst
    # the grid's own noise is the logged σ times noise_scale (below 1 between two samples)
    truth = 0.1 * np.sin(2.0 * math.pi * 0.7 * piece.t)
    scaled = ((piece.x1 - truth) / (sx * piece.noise_scale))[~piece.bridged]
    assert float(np.std(scaled)) == pytest.approx(1.0, abs=0.08)
    assert float(np.std((piece.x1 - truth)[~piece.bridged])) < 0.9 * sx
