"""`arcgen tune`: on a rig where the paper's gains limit-cycle (a slow 7 Hz second-order valve, ζ 0.7,
with a light arm),
the gains it writes have a lower p95 RMS error over the same sweep; the model file keeps every
other line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from short_move import write_move_csv

from arcgen.cli import main
from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.model_text import EditError, replace

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"


def short_tune(tmp_path: Path, out: Path, *extra: str) -> dict:
    """`arcgen tune` of the swing arm on a short move over 2 draws of the mass, in this process, unvalidated,
    into `out`, with `extra` options; its tune.json."""
    args = ["tune", str(MODEL), "--trajectory", str(write_move_csv(tmp_path / "move.csv")), "--draws", "2",
            "--vary", "m=uniform(1500,2500)", "--validate-draws", "0", "--scheduler", "synchronous",
            "--out", str(out), "--quiet", *extra]
    assert main(args) == 0
    return json.loads(out.with_suffix(".tune.json").read_text())


def test_tune_lowers_the_p95_rms_error_where_the_paper_gains_limit_cycle(tmp_path: Path) -> None:
    out = tmp_path / "tuned.yaml"
    args = ["tune", str(MODEL), "--trajectory", str(write_move_csv(tmp_path / "move.csv")), "--draws", "2",
            "--vary", "m=uniform(1500,2500)", "--vary", "valve_hz=7", "--vary", "valve_order=2",
            "--vary", "valve_damping=0.7", "--tune", "kp,k2,k3", "--budget", "10",
            "--scheduler", "synchronous", "--out", str(out), "--quiet"]
    assert main(args) == 0
    result = json.loads(out.with_suffix(".tune.json").read_text())
    before, after = result["before"]["score"], result["after"]["score"]
    assert before["p95_saturated"] > 0.05  # the untuned gains are poor here: the valve command sits at its limit
    assert after["p95_rms_mm"] < 0.5 * before["p95_rms_mm"]
    assert after["diverged"] == 0 and after["p95_saturated"] <= 0.05
    assert isinstance(result["converged"], bool) and result["evaluations"] <= 10
    # scored on the 2 draws covering the first 256 (of the mass range: the centre's and the farthest from it)
    assert result["pick_from"] == 256 and len(result["draws"]) == 2 and "2 draws covering the first 256" in out.read_text()
    held = result["validation"]  # the chosen gains scored over the first 256 draws as well
    assert held["draws"] == 256 and held["p95_rms_mm"] > 0 and "Over the first 256 draws" in out.read_text()
    tuned = load_model(out)
    # written to 4 significant digits with their unit
    assert {n: getattr(tuned.controller, n) for n in ("kp", "k2", "k3")} == pytest.approx(result["gains_after"], rel=1e-3)
    old, new = MODEL.read_text().splitlines(), out.read_text().splitlines()
    header = [line for line in new if line not in old]
    assert all(line.startswith("#") or line.split(":")[0].strip() in ("kp", "k2", "k3") for line in header)
    assert [line for line in old if line not in new] == ['  kp: "19 1/s"', '  k2: "19 1/s"', '  k3: "19 1/s"']
    assert "arcgen tune" in new[0] and "Was: kp = 19" in out.read_text()


def test_a_flow_mapping_value_is_replaced_in_place_with_its_comment_kept() -> None:
    text = "a:\n  b: {min: 1, gamma: 0.01}   # keep me\n  c: 2\n"
    edited = replace(text, {("a", "b", "gamma"): ("0.5", "")}, "tuned", "x.yaml")
    assert edited == "# tuned\na:\n  b: {min: 1, gamma: 0.5}   # keep me\n  c: 2\n"


def test_a_missing_key_cannot_be_edited() -> None:
    with pytest.raises(EditError, match="no key a.z"):
        replace("a:\n  b: 1\n", {("a", "z"): ("1.0", "")}, "", "x.yaml")


@pytest.mark.parametrize(("extra", "problem"), [
    (["--tune", "kp,zeta"], "unknown gain 'zeta'"),
    (["--tune", "gamma3"], "needs a positive start"),
    (["--tune", "kp,k4"], "--tune k4: a gain of the valve step's (controller.valve_step), which this model file has off"),
    (["--budget", "1"], "--budget 1"),
    (["--pick-from", "0"], "--pick-from 0"),
    (["--draws", "0"], "--draws 0"),
    (["--vary", "valve_hz=uniform(25,8)"], "lower bound"),
    (["--phase-margin", "95"], "--phase-margin 95"),
])
def test_tune_refusals_are_one_line_and_write_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture, extra: list[str], problem: str) -> None:
    out = tmp_path / "tuned.yaml"
    code = main(["tune", str(MODEL), "--draws", "2", "--scheduler", "synchronous", "--out", str(out),
                 "--quiet", "--vary", "m=uniform(1500,2500)", *extra])
    err = capsys.readouterr().err
    assert code != 0 and len(err.strip().splitlines()) == 1 and problem in err
    assert list(tmp_path.iterdir()) == []


def test_with_a_phase_margin_a_candidate_short_of_it_is_not_swept_and_the_result_holds_it(tmp_path: Path) -> None:
    """The swing arm's paper gains (kp = k2 = k3 = 19) miss 10° at the first-order 10 Hz valve's worst
    corner of arcgen design's check (a mode grows there); a tune that must hold 10° starts there, sweeps only candidates that
    hold it, and writes gains that do."""
    import dataclasses

    from arcgen.hydraulics.gains import with_values
    from arcgen.sweep.tune import INFEASIBLE, MarginCheck

    spec = load_model(MODEL)
    check = MarginCheck(spec, 10.0)
    assert check.shortfall(spec) > 0.0 and check.shortfall(with_values(spec, dict.fromkeys(("kp", "k2", "k3"), 4.0))) == 0
    out = tmp_path / "tuned.yaml"
    result = short_tune(tmp_path, out, "--tune", "kp,k2,k3", "--budget", "40", "--phase-margin", "10")
    margins = result["phase_margin"]
    assert margins["target_deg"] == 10.0 and margins["after_deg"] >= 10.0
    assert margins["before_deg"] is None or margins["before_deg"] < 10.0  # None: a mode grows at a corner
    costs = result["cost_history"]
    assert costs[0] >= 2 * INFEASIBLE and min(costs) < INFEASIBLE  # the start short of the margin, then gains that hold it
    tuned = load_model(out)
    assert check.shortfall(tuned) == 0.0
    assert "phase margin >= 10° at every corner" in out.read_text()
    assert dataclasses.asdict(tuned.controller) != dataclasses.asdict(spec.controller)


def test_the_valve_steps_gains_are_tunable_where_the_law_has_them() -> None:
    """k4 with the valve step on; k5 only with a second-order valve (its step 4); each read where the model
    file keeps it (controller.valve_step)."""
    from arcgen.hydraulics.model import parse_model
    from arcgen.sweep.tune import TuneError, parse_gains

    text = MODEL.read_text(encoding="utf-8")
    first = parse_model(text.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1), "arm.yaml")
    assert parse_gains("kp,k4", first) == ("kp", "k4")
    with pytest.raises(TuneError, match="step 4, which only a second-order valve has"):
        parse_gains("k5", first)
    line = next(x for x in text.splitlines() if x.lstrip().startswith("valve:"))
    second = parse_model(text.replace(line, line.split("valve:")[0] + 'valve: {order: 2, bandwidth: "15 Hz", damping: 1}')
                         .replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s", k5: "150 1/s"}\n', 1),
                         "arm.yaml")
    assert parse_gains("k4,k5,gamma1", second) == ("k4", "k5", "gamma1")


def test_the_survival_cost_counts_what_the_draws_miss_of_the_limit_each_capped_at_one_limit() -> None:
    """--objective survival: a draw within the limit costs nothing, one beyond it its excess up to one
    limit (a diverged one, or one far off, as much as one that just fails), the p95 breaking ties."""
    import numpy as np

    from arcgen.sweep.batch import METRICS, RunRecord
    from arcgen.sweep.tune import SURVIVAL_TIE, score

    def record(draw: int, experiment: str, rms: float, diverged: bool = False) -> RunRecord:
        metrics = dict.fromkeys(METRICS, 0.0)
        metrics.update(rms_error_mm=rms, diverged=float(diverged))
        return RunRecord(draw, experiment, "ARC", (), tuple(metrics.items()))

    worst = [0.5, 1.25, 3.0, 40.0]  # mm: the worst experiment of each draw
    records = [r for d, w in enumerate(worst) for r in (record(d, "slow", 0.1), record(d, "fast", w))]
    s = score(records, 1.0)
    assert s.survived == 0.25 and s.excess_mm == pytest.approx((0.0 + 0.25 + 1.0 + 1.0) / 4)
    assert s.cost(1.0, "survival") == pytest.approx(s.excess_mm + SURVIVAL_TIE * s.p95_rms_mm)
    assert s.cost(1.0) == s.p95_rms_mm  # the default objective
    assert score([record(0, "fast", 0.2), record(1, "fast", 0.9)], 1.0).cost(1.0, "survival") == pytest.approx(
        SURVIVAL_TIE * float(np.percentile([0.2, 0.9], 95)))
    diverged = score([record(0, "fast", 50.0, diverged=True), record(1, "fast", 0.2)], 1.0)
    assert diverged.excess_mm == pytest.approx(0.5) and diverged.cost(1.0, "survival") > 1.0e3  # still infeasible


def test_tune_with_the_survival_objective_says_so(tmp_path: Path) -> None:
    out = tmp_path / "tuned.yaml"
    result = short_tune(tmp_path, out, "--tune", "kp", "--budget", "4", "--objective", "survival")
    from arcgen.sweep.tune import SURVIVAL_TIE

    assert result["objective"] == "survival" and result["evaluations"] <= 4
    assert "least miss of survival (the worst RMS beyond 1 mm, capped) of ARC over 2 draws" in out.read_text()
    before = result["before"]["score"]  # the search's cost is the survival cost, not the p95
    assert result["cost_history"][0] == pytest.approx(before["excess_mm"] + SURVIVAL_TIE * before["p95_rms_mm"],
                                                      rel=1e-12)
    assert min(result["cost_history"]) <= result["cost_history"][0]


def test_the_margin_check_of_a_valve_step_tune_sees_each_candidates_adaptation_rates() -> None:
    """The valve step's command takes θ̂'s unprojected rate Γ·τ (docs/valve_step.md), so its loop depends
    on Γ: a margin check built once at the start must evaluate a candidate's γ1, γ2 when they are tuned,
    and then equals a check built on the candidate itself (here 12.0°; with the start's Γ it said 4.4°)."""
    from arcgen.hydraulics.gains import with_values
    from arcgen.hydraulics.model import parse_model
    from arcgen.sweep.tune import MarginCheck

    text = MODEL.read_text(encoding="utf-8")
    base = parse_model(text.replace("controller:\n", 'controller:\n  valve_step: {k4: "60 1/s"}\n', 1), "arm.yaml")
    start = with_values(base, {"kp": 24.0, "k2": 33.4, "k3": 64.1, "k4": 28.2})
    candidate = with_values(start, {"gamma1": 0.0184, "gamma2": 0.0127})
    own = MarginCheck(candidate, 30.0).worst_margin(candidate)
    tuned = MarginCheck(start, 30.0, ("kp", "k2", "k3", "gamma1", "gamma2"))
    assert own is not None and tuned.worst_margin(candidate) == pytest.approx(own, rel=1e-9)
    assert tuned.shortfall(candidate) == pytest.approx(30.0 - own, rel=1e-9)
    blind = MarginCheck(start, 30.0).worst_margin(candidate)  # Γ held at the start's
    assert blind is None or abs(blind - own) > 1.0
