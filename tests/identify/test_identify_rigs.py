"""Identification of simulated rigs whose truth is known: the project's nonlinear plant (LuGre
friction with stiction, entrained air, laminar orifices, end stops, a first-order valve) under a
position controller, logged with noise and quantisation at a non-uniform rate (`identify_rig`).

Tolerances (the issue's): kq1, kq2 within 5 %, m within 15 %, beta_e within 25 %; and, for what
the issue does not bound, b and Fc within 50 % (the controller's friction law is not the rig's
LuGre law) and the valve's bandwidth within 30 %.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from identify_rig import random_rig, record, short_programs, truth, variant_rig, write_log

from arcgen.cli.identify import identify_files
from arcgen.identify.logs import Log
from arcgen.identify.pipeline import identify
from arcgen.hydraulics.model import load_model

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "identify" / "arm.yaml"
TOLERANCE = {"kq1": 0.05, "kq2": 0.05, "m": 0.15, "beta_e": 0.25, "b": 0.5, "Fc": 0.5}
VALVE_TOLERANCE = 0.3
# (seed, valve bandwidth Hz, position noise m, pressure noise Pa): a slow valve with little noise,
# a fast valve with the most noise the rigs are drawn with
RIGS = {"slow_valve_quiet": (1, 10.0, 0.05e-3, 5.0e3), "fast_valve_noisy": (2, 20.0, 0.3e-3, 30.0e3)}


@pytest.fixture(scope="module")
def rig_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict[str, float], list[Path]]]:
    geometry = load_model(MODEL, allow_identify=True).plant
    out = {}
    for name, (seed, hz, sx, sp) in RIGS.items():
        rig = random_rig(seed, valve_hz=hz, sigma_x=sx, sigma_p=sp)
        folder = tmp_path_factory.mktemp(name)
        programs = short_programs()
        logs = [write_log(folder / f"{p.name}.csv", columns) for p, columns in zip(programs, record(rig, geometry, programs))]
        out[name] = (truth(rig), logs)
    return out


def quiet(message: str) -> None:
    del message


@pytest.mark.parametrize("rig", sorted(RIGS))
def test_identified_parameters_are_within_tolerance_of_the_truth(rig, rig_logs, tmp_path):
    true, logs = rig_logs[rig]
    result = identify_files(MODEL, logs, tmp_path / "id.yaml", None, quiet)
    plant = load_model(tmp_path / "id.yaml").plant
    errors = {k: getattr(plant, k) / true[k] - 1.0 for k in TOLERANCE}
    for key, tolerance in TOLERANCE.items():
        assert abs(errors[key]) <= tolerance, (key, errors)
    assert abs(plant.valve_bandwidth / true["valve_hz"] - 1.0) <= VALVE_TOLERANCE, (result.valve_hz, true)
    # the order chosen from the data: these valves are first-order lags (the roundtrip's is second order)
    assert plant.valve.order == 1 == true["valve_order"], result.output_error.order_costs


def test_reordering_logs_and_their_columns_changes_no_estimate(rig_logs, tmp_path):
    _, logs = rig_logs["slow_valve_quiet"]
    first = tmp_path / "first.yaml"
    identify_files(MODEL, logs, first, None, quiet)
    orders = [("P2", "x1", "t", "P1", "u"), ("u", "P1", "P2", "t", "x1"), ("x1", "t", "u", "P2", "P1")]
    shuffled = []
    for i, log in enumerate(reversed(logs)):
        columns = read_columns(log)
        shuffled.append(write_log(tmp_path / log.name, columns, orders[i % len(orders)]))
    second = tmp_path / "second.yaml"
    identify_files(MODEL, shuffled, second, None, quiet)
    assert second.read_text() == first.read_text()


def read_columns(path: Path) -> dict[str, np.ndarray]:
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: data[:, j] for j, name in enumerate(header)}


def test_beta_e_is_widened_by_a_pressure_dependent_bulk_modulus_and_only_by_one(tmp_path):
    """Issue 17's 'plant' variant: its rig's entrained air (0.8 % at atmospheric pressure) puts the
    effective bulk modulus 2-18 % below the oil's over the logged pressures, which the model's one βe
    cannot represent, and the refined βe comes out low. The structure check (βe refitted as two
    moduli, of the chambers below and above the median pressure) finds the halves apart, the
    stiffer one above, and widens βe's interval to the truth (or refuses, naming the cause); on the
    same rig without air the halves agree and nothing is widened or refused. βe alone is identified
    here, the rest given their true values (the CPU of one refinement of five: about 11 s for both
    rigs); examples/identify/variants.py runs the full identification of the variant."""
    text = MODEL.read_text()
    for air in ("entrained", "none"):
        rig, _ = variant_rig(["plant"])
        if air == "none":
            rig = replace(rig, plant=replace(rig.plant, air_fraction=0.0))
        true = truth(rig)
        given = text.replace("  beta_e: identify", f"  valve_bandwidth: {true['valve_hz']!r}\n  beta_e: identify")
        for key in ("kq1", "kq2", "m", "b", "Fc"):
            given = given.replace(f"  {key}: identify", f"  {key}: {true[key]!r}")
        (tmp_path / "arm.yaml").write_text(given)
        spec = load_model(tmp_path / "arm.yaml", allow_identify=True)
        programs = short_programs()
        logs = [Log(name=f"{p.name}.csv", t=c["t"], u=c["u"], x1=c["x1"], P1=c["P1"], P2=c["P2"])
                for p, c in zip(programs, record(rig, spec.plant, programs))]
        result = identify(spec, logs, quiet, accept_poor_fit=True)
        assert result.wanted == ("beta_e",)
        low, high, _, _, spread, _ = result.output_error.interval_sources["pressure split"]
        written, refined = result.final["beta_e"], result.output_error.estimates["beta_e"]
        refused = [p for p in result.verdict.problems if "pressure-dependent bulk modulus" in p]
        if air == "entrained":
            assert spread > 0.0 and high > low, (low, high)
            assert refined.sigma == pytest.approx(spread * refined.value)  # the floor set βe's interval
            assert refused or abs(written.value - true["beta_e"]) <= 2.0 * written.sigma, (written, true)
        else:
            assert spread == 0.0 and not refused, (low, high, refused)
