"""`arcgen identify` writes nothing its own logs contradict, as a user with a bad rig meets it.

A rig the model cannot explain (an internal leakage the model file does not give, which the
refinement estimates and names with its value; a P2 sensor that reads 20 % low: the log, the
channel and the likely cause) is refused with exit code 2 and one line, and nothing is written; `--accept-poor-fit` writes the file and its first line says so. The
same rig without the fault is identified (the check can pass). Supply and return columns that
contradict the chambers are refused in one line before any fit. Every test runs with numpy and
Python warnings as errors: no warning reaches the user.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from identify_rig import random_rig, record, short_programs, write_log

from arcgen.cli import main
from arcgen.identify.equation_error import Estimate, Fit, WindowResidual
from arcgen.identify.logs import IdentifyError
from arcgen.identify.output_error import VALVE_HZ, fences
from arcgen.identify.pipeline import check_finite
from arcgen.identify.trust import verdict
from arcgen.hydraulics.model import load_model

pytestmark = pytest.mark.filterwarnings("error")

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "identify" / "arm.yaml"
SEED = 9173  # the roundtrip test's held-out rig, here with three short logs
PROGRAMS = ("medium", "chirp", "pulses")
LEAKAGE = 1.0e-11  # m³/(s·Pa): internal leakage the model file (Ctm: 0) does not give


@pytest.fixture(scope="module")
def rigs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    geometry = load_model(MODEL, allow_identify=True).plant
    programs = [p for p in short_programs() if p.name in PROGRAMS]
    good = random_rig(SEED)
    leaky = dataclasses.replace(good, plant=dataclasses.replace(good.plant, Ctm=LEAKAGE))
    runs = {"good": record(good, geometry, programs), "leak": record(leaky, geometry, programs)}
    runs["p2_low"] = [dict(columns, P2=0.8 * columns["P2"]) for columns in runs["good"]]
    out = {}
    for name, logs in runs.items():
        folder = tmp_path_factory.mktemp(name)
        out[name] = [write_log(folder / f"{p.name}.csv", c) for p, c in zip(programs, logs)]
    return out


def identify(logs: list[Path], out: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str]:
    code = main(["identify", str(MODEL), *map(str, logs), "--out", str(out), "--quiet", *extra])
    return code, capsys.readouterr().err


def one_line(err: str) -> str:
    assert "Traceback" not in err and "Warning" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_the_rig_without_a_fault_is_identified_and_says_nothing_of_a_poor_fit(rigs, tmp_path, capsys):
    out = tmp_path / "id.yaml"
    code, err = identify(rigs["good"], out, capsys)
    assert code == 0, err
    text = out.read_text()
    assert "POOR FIT" not in text
    load_model(out)


def test_a_leakage_the_model_file_does_not_give_is_refused_in_one_line_and_nothing_written(rigs, tmp_path, capsys):
    out = tmp_path / "id.yaml"
    code, err = identify(rigs["leak"], out, capsys)
    assert code == 2
    assert not out.exists()
    line = one_line(err)
    assert line.startswith("arcgen: the identified values do not explain the logs, nothing written"), line
    # the refinement finds the leakage itself (a nuisance parameter): named, with its value and the fix
    found = re.search(r"Ctm: the logs show an internal leakage of ([0-9.e+-]+) ± ", line)
    assert found and "give plant.Ctm: " in line, line
    assert float(found.group(1)) == pytest.approx(LEAKAGE, rel=0.2), line


def test_accept_poor_fit_writes_the_file_and_its_first_line_says_so(rigs, tmp_path, capsys):
    out = tmp_path / "id.yaml"
    code, err = identify(rigs["leak"], out, capsys, "--accept-poor-fit")
    assert code == 0, err
    first = out.read_text().splitlines()[0]
    assert first.startswith("# POOR FIT, written with arcgen identify --accept-poor-fit: residual "), first
    assert " σ " in first and "above 3 σ" in first, first
    load_model(out)  # still a model file that builds


def test_a_pressure_sensor_reading_low_is_refused_naming_the_channel(rigs, tmp_path, capsys):
    out = tmp_path / "id.yaml"
    code, err = identify(rigs["p2_low"], out, capsys)
    assert code == 2
    assert not out.exists()
    line = one_line(err)
    assert "worst in P2" in line, line


@pytest.mark.parametrize("supply, ret, says", [
    (0.0, 0.0, "column Ps (0 Pa) is not above column Pr (0 Pa)"),
    (1.5e6, 0.0, "column Ps is below the chamber pressure"),
])
def test_supply_and_return_columns_the_chambers_contradict_are_refused(rigs, tmp_path, capsys, supply, ret, says):
    logs = []
    for path in rigs["good"]:
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        columns = dict(zip(("t", "u", "x1", "P1", "P2"), data.T))
        columns["Ps"] = np.full_like(columns["t"], supply)
        columns["Pr"] = np.full_like(columns["t"], ret)
        logs.append(write_log(tmp_path / path.name, columns, ("t", "u", "x1", "P1", "P2", "Ps", "Pr")))
    out = tmp_path / "id.yaml"
    code, err = identify(logs, out, capsys)
    assert code == 2
    assert not out.exists()
    line = one_line(err)
    assert says in line and ".csv: " in line, line


def windows(residual: float) -> list[WindowResidual]:
    return [WindowResidual(f"log{i % 3}.csv", 0.25 * i, residual, residual, residual, 1e-4, 1e5) for i in range(30)]


def test_two_stages_that_disagree_beyond_their_intervals_are_named():
    first = {"m": Estimate("m", 4309.0, 33.0, "equation error", ""), "tau": Estimate("tau", 0.01, math.nan, "", "")}
    refined = {"m": Estimate("m", 2660.0, 3.7, "output error", ""), "tau": Estimate("tau", 0.01, 1e-4, "output error", "")}
    found = verdict(Fit("oe", refined, 1.0, 1, 1.0, 1.0, "σ", [], windows(1.0)), first, ["m"], 6.9e6)
    assert found.problems == [
        "m: equation error 4309 ± 33, refinement 2660 ± 3.7 kg (-38 %): the stages disagree beyond their intervals; "
        "likely valve dynamics or friction the force balance does not model"]
    agreeing = {"m": Estimate("m", 4200.0, 3.7, "output error", ""), "tau": refined["tau"]}
    assert verdict(Fit("oe", agreeing, 1.0, 1, 1.0, 1.0, "σ", [], windows(1.0)), first, ["m"], 6.9e6).problems == []
    noisy = verdict(Fit("oe", agreeing, 1.0, 1, 1.0, 1.0, "σ", [], windows(4.0)), first, ["m"], 6.9e6)
    assert len(noisy.problems) == 1 and noisy.problems[0].startswith("the refined model leaves a residual of 4 σ")


def test_a_bulk_modulus_that_differs_far_between_low_and_high_pressure_is_refused_in_one_line():
    first = {"beta_e": Estimate("beta_e", 3.0e8, 1.0e7, "equation error", "")}
    refined = {"beta_e": Estimate("beta_e", 2.9e8, 2.0e7, "output error", "")}

    def fit(low: float, high: float, spread: float) -> Fit:
        return Fit("oe", refined, 1.0, 1, 1.0, 1.0, "σ", [], windows(1.0),
                   interval_sources={"pressure split": np.array([low, high, 0.01, 0.01, spread, 2.8e6])})

    found = verdict(fit(-0.2, 0.1, 0.3), first, ["beta_e"], 6.9e6)
    assert found.problems == [
        "beta_e: fitted separately on the chambers below and above 2.8 MPa, the two differ by +35 %, more than a "
        "constant βe can stand for: likely a pressure-dependent bulk modulus (entrained air?)"]
    # a spread within the allowance only widens the interval (output_error); halves within their noise pass
    assert verdict(fit(-0.05, 0.04, 0.09), first, ["beta_e"], 6.9e6).problems == []
    assert verdict(fit(-0.2, 0.1, 0.0), first, ["beta_e"], 6.9e6).problems == []


def test_the_valve_cannot_run_to_a_bandwidth_no_valve_has():
    for tau in (0.36e-3, 1.0e-3, 0.01, 0.5):
        lower, upper = fences(["tau"], np.array([math.log(tau)]))
        fastest, slowest = 1.0 / (2.0 * math.pi * math.exp(lower[0])), 1.0 / (2.0 * math.pi * math.exp(upper[0]))
        assert VALVE_HZ[0] - 1e-9 <= slowest < fastest <= VALVE_HZ[1] + 1e-9, (tau, slowest, fastest)
    lower, upper = fences(["m"], np.array([math.log(4309.0)]))
    assert math.exp(lower[0]) == pytest.approx(4309.0 / 2.5) and math.exp(upper[0]) == pytest.approx(4309.0 * 2.5)


@pytest.mark.parametrize("value, sigma", [(2.703e-08, 0.0), (math.nan, 1.0), (1.0, math.nan)])
def test_a_nan_or_an_interval_of_zero_width_in_a_stage_is_an_error(value, sigma):
    fit = Fit("pressure dynamics", {"beta_e": Estimate("beta_e", value, sigma, "equation error", "")}, 1.0, 1, 1.0,
              1.0, "Pa")
    with pytest.raises(IdentifyError, match=r"^plant\.beta_e: the pressure dynamics stage gave"):
        check_finite(fit, ["beta_e"])
