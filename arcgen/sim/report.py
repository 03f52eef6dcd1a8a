"""The markdown report of a comparison: results, the claims and the assumptions they depend on,
the two PID tunings, the sensitivity to the assumptions, and every assumption made. The values are
computed and formatted here (`context`), the templates templates/report/sim*.md.j2 lay them out."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from arcgen.codegen.render import render
from arcgen.hydraulics.model import ModelSpec, nominal_theta
from arcgen.sim.experiments import FINAL_WINDOW, SETTLE_DWELL, Experiment, moves
from arcgen.sim.linear import LoopMargins
from arcgen.sim.pid import GAIN_NAMES
from arcgen.hydraulics.plant import P_ATM, P_VAPOUR, PlantConfig
from arcgen.sim.sensors import PSI, SensorConfig
from arcgen.sim.trajectory import JerkProfile, SampledTrajectory, Sinusoid
from arcgen.sim.tuning import TuningResult
from arcgen.sim.vendor_tuning import VendorTuning, procedure_text as vendor_procedure_text
from arcgen.sim.velocity_choice import VelocityStudy, candidate_name
from arcgen.sim import velocity_choice

if TYPE_CHECKING:
    from arcgen.sim.loopcheck import LoopCheck


@dataclass(frozen=True)
class SensitivityResult:
    """The paper experiment's metrics on a rig that differs from the default in one assumption."""

    label: str
    change: str
    metrics: dict
    margins: LoopMargins | None = None  # the loop linearised at rest (arcgen.sim.linear)

Metrics = dict[str, dict[str, dict[str, float | None]]]
GAIN_UNITS = ("V/m", "V/(m·s)", "V/(m/s)", "V/(m/s)", "V/(m/s²)")


# The assumptions the paper's claims depend on (ids used in the claims and the report); `assumptions(spec)`
# words them with the given model's values.
ASSUMPTION_IDS = ("Ps", "valve", "bounds", "velocity", "friction", "offset", "dwell", "pid", "noise", "bulk")


def assumptions(spec: ModelSpec) -> dict[str, str]:
    """What each assumption decides, with the values of `spec` (the model file the report is of)."""
    p, c = spec.plant, spec.controller
    t1, t3 = c.theta[0], c.theta[2]
    m_hi, m_lo = spec.scaling.Sc3 * p.A1 / t1.min, spec.scaling.Sc3 * p.A1 / t1.max
    nominal3 = nominal_theta(p, spec.scaling)[2]
    beta_lo, beta_hi = p.beta_e * t3.min / nominal3, p.beta_e * t3.max / nominal3
    valve = ("none declared: the rig runs a first-order 10 Hz lag" if p.valve is None else
             f"the model file's {p.valve.describe()}")
    return {
        "Ps": f"supply pressure (the model file's {p.Ps / 1e5:.4g} bar, {p.Ps / PSI:.0f} psi, on the rig too): "
              "whether the fast move is feasible without saturating the valve through the cruise",
        "valve": f"servovalve dynamics ({valve}): the phase lag in the pressure loop, hence whether that loop is "
                 "clean or limit-cycles",
        "bounds": f"θ1min, θ3min (the model file's m ≤ {m_hi:.4g} kg and βe ≥ {beta_lo:.3g} Pa; its ranges m ∈ "
                  f"[{m_lo:.4g}, {m_hi:.4g}] kg, βe ∈ [{beta_lo:.3g}, {beta_hi:.3g}] Pa): they divide k2 and k3 and "
                  "so set the pressure loop's gain (gain-setting, ARC_SPEC §4)",
        "velocity": "the velocity estimate (observer or filtered difference): its lag in the position and "
                    "pressure loops",
        "friction": "the true friction (b, Fc, stiction): what θ̂2 must learn and what stalls the PID's integral",
        "offset": "the constant force-level disturbance (a pressure-transducer zero offset): DRC's final offset",
        "dwell": "the dwell before the final error is measured: whether θ̂2 has finished unlearning the "
                 "sliding friction",
        "pid": "how the motion controller was tuned (vendor procedure vs least-RMS search): every PID number",
        "noise": "the position noise and resolution: what 'noise level' means",
        "bulk": "the true bulk modulus and air: the true θ3, a factor of the pressure loop's gain",
    }


@dataclass(frozen=True)
class Claim:
    """One statement of the paper (ARC_SPEC §5), whether the simulation bears it out, and the
    assumptions (ASSUMPTION_IDS) its outcome depends on."""

    text: str
    holds: bool
    numbers: str
    depends_on: tuple[str, ...] = ()


def true_theta1(spec: ModelSpec, mass: float) -> float:
    """θ1 = Sc3·A1/m of (6) for the true mass."""
    return spec.scaling.Sc3 * spec.plant.A1 / mass


def paper_claims(metrics: Metrics, theta1_loaded: float, resolution_mm: float, loaded_mass: float = 4000.0
                 ) -> list[Claim]:
    """The comparison of the paper's §4 as checks on the metrics of `slow`, `slow_loaded`, `fast`;
    `PID` is the vendor-tuned motion controller."""
    def m(e: str, c: str, key: str) -> float:
        return float(metrics[e][c][key])

    experiments = ("slow", "slow_loaded", "fast")
    claims = []
    for other in ("ARC", "DRC"):
        pairs = [(e, m(e, other, "rms_error_mm"), m(e, "PID", "rms_error_mm")) for e in experiments]
        claims.append(Claim(
            f"RMS error of {other} < PID in all three experiments", all(a < p for _, a, p in pairs),
            "; ".join(f"{e}: {a:.3f} vs {p:.3f} mm" for e, a, p in pairs), ("pid", "Ps", "valve")))
    pairs = [(e, m(e, "ARC", "rms_error_mm"), m(e, "DRC", "rms_error_mm")) for e in experiments]
    claims.append(Claim("RMS error of ARC < DRC in all three experiments", all(a < d for _, a, d in pairs),
                        "; ".join(f"{e}: {a:.3f} vs {d:.3f} mm" for e, a, d in pairs),
                        ("offset", "friction", "valve", "bounds")))
    arc_f, drc_f = m("slow", "ARC", "final_error_mm"), m("slow", "DRC", "final_error_mm")
    claims.append(Claim(f"ARC's final error on the slow move is at the noise level (≤ the position resolution, "
                        f"{resolution_mm:.3f} mm) and below DRC's offset", arc_f <= resolution_mm and arc_f < drc_f,
                        f"ARC {arc_f:.4f} mm, DRC {drc_f:.4f} mm", ("offset", "dwell", "friction", "noise")))
    arc_l, drc_l = m("slow_loaded", "ARC", "rms_error_mm"), m("slow_loaded", "DRC", "rms_error_mm")
    claims.append(Claim(f"ARC beats DRC with the {loaded_mass:.4g} kg load (RMS error)", arc_l < drc_l,
                        f"{arc_l:.3f} vs {drc_l:.3f} mm", ("bounds", "offset")))
    start, end = m("slow_loaded", "ARC", "theta1_initial"), m("slow_loaded", "ARC", "theta1_final")
    share = (start - end) / (start - theta1_loaded)
    claims.append(Claim(f"θ̂1 moves towards the loaded value θ1 = {theta1_loaded:.4f} (slow_loaded)",
                        abs(end - theta1_loaded) < abs(start - theta1_loaded),
                        f"{start:.4f} → {end:.4f}, {100 * share:.1f} % of the way", ("bounds", "friction")))
    arc_max = m("fast", "ARC", "max_abs_error_mm")
    claims.append(Claim("ARC stays within 5 mm on the fast move", arc_max <= 5.0, f"max |e| = {arc_max:.2f} mm",
                        ("Ps", "velocity", "valve", "friction")))
    sat = m("fast", "ARC", "saturated_fraction")
    claims.append(Claim("the valve is at full capacity only in the short acceleration and deceleration periods "
                        "of the fast move (ARC's command saturated < 5 % of the run)", sat < 0.05,
                        f"{100 * sat:.1f} % of the samples", ("Ps", "friction")))
    cruise = metrics["fast"]["PID"].get("cruise_max_error_mm")
    pid_cruise = float(cruise) if cruise is not None else float("nan")
    claims.append(Claim("the motion controller shows 15–20 mm error at constant high speed (fast move)",
                        15.0 <= pid_cruise <= 20.0, f"max |e| while cruising = {pid_cruise:.2f} mm", ("pid", "Ps")))
    ratios = [m(e, "PID", "rms_error_mm") / m(e, "ARC", "rms_error_mm") for e in experiments]
    claims.append(Claim("more than an order of magnitude less error than the motion controller (RMS)",
                        all(r > 10.0 for r in ratios),
                        ", ".join(f"{e}: PID/ARC = {r:.1f}" for e, r in zip(experiments, ratios)), ("pid",)))
    return claims


def _fmt(value: float | None, digits: int = 3) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _trajectory_text(experiment: Experiment) -> str:
    traj = experiment.trajectory
    if isinstance(traj, JerkProfile):
        peak_j = max(abs(j) for j in traj.jerks)
        ref = traj.evaluate(traj.joins)
        positions = sorted({round(float(x), 6) for x in ref[:, 0]})
        return (f"jerk-limited point-to-point between {positions[0]:g} m and {positions[-1]:g} m, "
                f"peak jerk {peak_j:g} m/s³, {traj.duration:.2f} s in all "
                f"(segments: {', '.join(f'{d:.3g} s' for d in traj.durations)})")
    if isinstance(traj, Sinusoid):
        return (f"x1d = {traj.offset:g} − {traj.amplitude:g}·cos(2π·{traj.frequency:g}·t) m, "
                f"{traj.duration:g} s")
    if isinstance(traj, SampledTrajectory):
        return f"from a CSV file, {traj.duration:.3f} s; derivatives: {traj.method}"
    return f"{traj.duration:g} s"


@dataclass(frozen=True)
class SimReport:
    """What the report of a run states: the model file and its experiments, their metrics, the two PID tunings,
    the rig and its sensors, and what else the run computed. `seconds` holds wall times by stage; `check` is the
    build's arcgen.sim.loopcheck.LoopCheck and `bode` the file name of the loop's Bode plot."""

    spec: ModelSpec
    model_path: Path
    experiment_name: str
    experiments: Sequence[Experiment]
    metrics: Metrics
    tuning: TuningResult
    tuning_source: str
    plant: PlantConfig
    sensors: SensorConfig
    velocity_table: dict[float, float]
    backend: str
    seconds: dict[str, float]
    figures: Sequence[Path]
    vendor: VendorTuning | None = None
    vendor_source: str = ""
    sensitivity: Sequence[SensitivityResult] = ()
    margins: Sequence[tuple[float, LoopMargins]] = ()
    velocity_study: VelocityStudy | None = None
    check: LoopCheck | None = None
    bode: str | None = None


TEMPLATE = "report/sim.md.j2"
ASSUMPTIONS_TEMPLATE = "report/sim_assumptions.md.j2"
VELOCITY_TEMPLATE = "report/sim_velocity.md.j2"


def write(path: Path, report: SimReport) -> Path:
    """Write the report (templates/report/sim.md.j2)."""
    path.write_text(render(TEMPLATE, context(report)), encoding="utf-8")
    return path


def context(report: SimReport) -> dict[str, Any]:
    """The report's values, formatted, by section: what the template lays out (a section left out is None)."""
    r = report
    resolution_mm = r.sensors.position_resolution * 1e3
    claims = None
    if r.experiment_name == "paper":
        loaded = r.experiments[1].mass
        claims = [_claim_row(c) for c in paper_claims(r.metrics, true_theta1(r.spec, loaded), resolution_mm, loaded)]
    return {
        "name": r.spec.name,
        "experiment": r.experiment_name,
        "model_path": str(r.model_path),
        "backend": r.backend,
        "wall_time": ", ".join(f"{k} {v:.1f} s" for k, v in r.seconds.items()),
        "final_window": f"{FINAL_WINDOW:g}",
        "resolution_mm": f"{resolution_mm:.3f}",
        "noise_mm": f"{r.sensors.position_noise * 1e3:g}",
        "results": _result_rows(r.metrics),
        "ratios": _ratio_rows(r.metrics),
        "claims": claims,
        "margins": _margin_section(r.margins, r.check, r.bode) if r.margins else None,
        "velocity": velocity_section(r.velocity_study, r.sensors, given_estimate(r.spec)),
        "sensitivity": (_sensitivity_section(r.sensitivity, r.spec, r.experiments, resolution_mm)
                        if r.sensitivity else None),
        "pid": _pid_section(r.tuning, r.tuning_source, r.vendor, r.vendor_source),
        "assumptions": assumption_section(r.spec, r.experiments, r.plant, r.sensors, r.velocity_table),
        "figures": [f.name for f in r.figures],
    }


def _result_rows(metrics: Metrics) -> list[list[str]]:
    """A row a run; a run whose plant diverged (its errors those of a frozen, overflowing state) says so
    in its error columns instead."""
    def errors(v: dict) -> list[str]:
        if v.get("diverged"):
            return ["diverged"] * 4
        return [_fmt(v["max_abs_error_mm"]), _fmt(v.get("cruise_max_error_mm")), _fmt(v["rms_error_mm"]),
                _fmt(v["final_error_mm"], 4)]

    return [[e, ctrl, *errors(v), f"{100 * float(v['saturated_fraction'] or 0.0):.1f} %",
             _fmt(v["theta1_initial"], 4), _fmt(v["theta1_final"], 4)]
            for e, row in metrics.items() for ctrl, v in row.items()]


def _ratio_rows(metrics: Metrics) -> list[list[str]]:
    rows = []
    for e, row in metrics.items():
        if {"ARC", "DRC", "PID"} <= row.keys():
            arc, drc, pid = row["ARC"], row["DRC"], row["PID"]
            best = row.get("PID_best")
            rows.append([e, f"{pid['rms_error_mm'] / arc['rms_error_mm']:.2f}",
                         f"{pid['max_abs_error_mm'] / arc['max_abs_error_mm']:.2f}",
                         "—" if best is None else f"{best['rms_error_mm'] / arc['rms_error_mm']:.2f}",
                         f"{drc['rms_error_mm'] / arc['rms_error_mm']:.2f}"])
    return rows


def _verdict(holds: bool) -> str:
    return "yes" if holds else "**no**"


def _claim_row(claim: Claim) -> dict[str, str]:
    return {"verdict": _verdict(claim.holds), "text": claim.text, "numbers": claim.numbers,
            "depends_on": ", ".join(f"`{a}`" for a in claim.depends_on)}


def _margin_cells(m: LoopMargins) -> list[str]:
    """Crossover, phase margin, gain margin, loop mode, its damping ratio."""
    return ["—" if m.crossover_hz is None else f"{m.crossover_hz:.1f} Hz",
            "—" if m.phase_margin_deg is None else f"{m.phase_margin_deg:+.1f}°",
            "none above the crossover" if m.gain_margin_db is None else f"{m.gain_margin_db:+.1f} dB",
            f"{m.mode_hz:.1f} Hz", f"{m.mode_damping:+.3f}"]


def _cruise(check: LoopCheck) -> float:
    return max((abs(r.corner.speed) for r in check.rows), default=0.0)


def _margin_section(margins: Sequence[tuple[float, LoopMargins]], check: LoopCheck | None = None,
                    bode: str | None = None) -> dict[str, Any]:
    rows = [["at rest, x1 = 0" if speed == 0.0 else f"cruising at {speed:+g} m/s through x1 = 0", *_margin_cells(m)]
            for speed, m in margins]
    loop_check = None
    if check is not None:
        loop_check = {"cruise": f"{_cruise(check):.2g}", "summary": check.summary(), "warning": check.warning(),
                      "rows": [[r.corner.label(), *_margin_cells(r.margins)] for r in check.rows]}
    return {"rows": rows, "check": loop_check, "bode": bode or None}


def given_estimate(spec: ModelSpec) -> str | None:
    """The model file's key that sets the velocity estimate (controller.velocity_cutoff or
    controller.velocity_observer), or None: the simulated rig's own."""
    c = spec.controller
    if c.velocity_observer is not None:
        return "controller.velocity_observer"
    return None if c.velocity_cutoff is None else "controller.velocity_cutoff"


def velocity_section(study: VelocityStudy | None, sensors: SensorConfig, given: str | None = None) -> dict[str, Any]:
    """The velocity estimate's study: its table (None without a study), the estimate this run uses and
    the model file's key that set it (`given_estimate`; None: the rig's own)."""
    intro = (velocity_choice.__doc__ or "").split("\n\n")[1].replace("\n", " ")
    used = candidate_name(sensors)
    if study is None:
        return {"intro": intro, "used": used, "given": given, "study": None}
    valves = [v for v in velocity_choice.VALVES if v in next(iter(study.rms_mm.values()))]
    order = velocity_choice.EXPERIMENTS  # the JSON keeps its keys sorted
    chosen = study.choice()
    rows = []
    for name in sorted(study.rms_mm, key=study.worst_ratio):
        cells = [f"**{name}** (chosen)" if name == chosen else name]
        for v in valves:
            cells += [" / ".join(f"{study.rms_mm[name][v][e]:.3f}" for e in order), f"{study.max_mm[name][v]:.2f}",
                      f"{100 * study.saturated[name][v]:.1f} %"]
        rows.append([*cells, f"{study.worst_ratio(name):.2f}"])
    return {"intro": intro, "used": used, "given": given,
            "study": {"valves": valves, "rows": rows, "chosen": chosen}}


def velocity_text(study: VelocityStudy | None, sensors: SensorConfig, given: str | None = None) -> str:
    """The report's section on the velocity estimate alone (templates/report/sim_velocity.md.j2)."""
    return render(VELOCITY_TEMPLATE, {"velocity": velocity_section(study, sensors, given)})


def _sensitivity_section(results: Sequence[SensitivityResult], spec: ModelSpec, experiments: Sequence[Experiment],
                         resolution_mm: float) -> dict[str, Any]:
    theta1 = true_theta1(spec, experiments[1].mass)
    verdicts = [paper_claims(r.metrics, theta1, resolution_mm, experiments[1].mass) for r in results]
    claims = [[claim.text, *(_verdict(v[k].holds) for v in verdicts)] for k, claim in enumerate(verdicts[0])]
    cases = []
    for r in results:
        def rms(c: str, m=r.metrics) -> str:
            return " / ".join(f"{float(m[e][c]['rms_error_mm']):.3f}" for e in ("slow", "slow_loaded", "fast"))
        loop = "—"
        if r.margins is not None:
            pm = r.margins.phase_margin_deg
            loop = (f"{'—' if pm is None else format(pm, '+.1f') + '°'}, {r.margins.mode_hz:.1f} Hz, "
                    f"{r.margins.mode_damping:+.3f}")
        cases.append([r.label, r.change, rms("ARC"), rms("DRC"), rms("PID"),
                      f"{float(r.metrics['fast']['ARC']['max_abs_error_mm']):.2f}",
                      f"{float(r.metrics['slow']['ARC']['final_error_mm']):.4f}",
                      f"{100 * float(r.metrics['slow']['ARC']['saturated_fraction']):.1f} %", loop])
    return {"labels": [r.label for r in results], "claims": claims, "cases": cases}


def _pid_section(tuning: TuningResult, tuning_source: str, vendor: VendorTuning | None,
                 vendor_source: str) -> dict[str, Any]:
    by_vendor = None
    if vendor is not None:
        by_vendor = {"procedure": vendor_procedure_text(), "source": vendor_source, "key": vendor.key,
                     "log": list(vendor.log),
                     "gains": [[name, f"{getattr(vendor.gains, name):.5g}", unit]
                               for name, unit in zip(GAIN_NAMES, GAIN_UNITS)]}
    s, g = tuning.settings, tuning.gains
    best = {"procedure": tuning.procedure, "source": tuning_source, "key": tuning.key, "rms_mm": f"{tuning.rms_mm:.4f}",
            "trajectory": tuning.trajectory, "evaluations": tuning.evaluations, "generations": s.generations,
            "population": s.population, "elite": s.elite, "seed": s.seed, "noise_seed": tuning.noise_seed,
            "gains": [[name, f"{getattr(g, name):.5g}", unit, f"{10 ** lo:g} – {10 ** hi:g}"]
                      for name, unit, lo, hi in zip(GAIN_NAMES, GAIN_UNITS, s.log10_lower, s.log10_upper)],
            "history": ", ".join(f"{h:.4f}" for h in tuning.history_mm)}
    return {"vendor": by_vendor, "best": best}


def _least(table: dict[float, float]) -> str:
    return "—" if not table else format(min(table, key=table.get), "g")


def _valve_source(spec: ModelSpec, plant: PlantConfig) -> str:
    """Where the rig's valve comes from: `ideal` (`--valve ideal`), `declared` (the model file's `plant.valve`),
    `set` (`--valve`, another than the model file's) or `default` (no valve in the model file)."""
    declared = spec.plant.valve
    if plant.valve_hz is None:
        return "ideal"
    same = declared is not None and declared.order == plant.valve_order and declared.bandwidth == plant.valve_hz \
        and (declared.order == 1 or declared.damping == plant.valve_damping)
    return "declared" if same else "set" if declared is not None else "default"


def assumption_section(spec: ModelSpec, experiments: Sequence[Experiment], plant: PlantConfig,
                       sensors: SensorConfig, velocity_table: dict[float, float]) -> dict[str, Any]:
    """Every assumption of the report's last section, its values formatted."""
    c, p, s = spec.controller, spec.plant, spec.scaling
    theta = nominal_theta(p, s)
    off1, off2 = sensors.pressure_offset
    position_fs, pressure_fs = sensors.full_scales
    return {
        "ids": list(assumptions(spec).items()),
        "name": spec.name,
        "Ps_bar": f"{p.Ps / 1e5:.4g}", "Ps_psi": f"{p.Ps / PSI:.0f}", "Ps_MPa": f"{p.Ps / 1e6:.3f}",
        "Pr_bar": f"{p.Pr / 1e5:.3g}", "P_atm": f"{P_ATM:.0f}",
        "Ts_ms": f"{c.Ts * 1e3:g}", "xv_max": f"{c.xv_max:g}", "v_c": f"{c.v_c:g}", "dp_min": f"{c.dp_min:.4g}",
        "stroke": [f"{x:g}" for x in p.stroke],
        "kp": f"{c.kp:g}", "k2": f"{c.k2:g}", "k3": f"{c.k3:g}", "w2": f"{c.w2:g}", "w3": f"{c.w3:g}",
        "gain_form": c.gain_form,
        "gammas": ", ".join(f"{t.gamma:g}" for t in c.theta),
        "theta_init": ", ".join(f"{t.init:.5g}" for t in c.theta),
        "theta_nominal": ", ".join(f"{v:.5g}" for v in theta),
        "bounds": ", ".join(f"θ{i + 1} ∈ [{t.min:.5g}, {t.max:.5g}]" for i, t in enumerate(c.theta)),
        "k2_theta1": f"{c.k2 / c.theta[0].min:.3g}", "k3_theta3": f"{c.k3 / c.theta[2].min:.3g}",
        "mass": f"{experiments[0].mass:g}",
        "friction": plant.friction, "lugre": plant.friction == "lugre",
        "sigma0": f"{plant.sigma0:g}", "sigma1": f"{plant.sigma1:g}", "v_smooth": f"{plant.v_smooth:g}",
        "Fc": f"{plant.Fc:g}", "Fs": f"{plant.Fs:g}", "v_stribeck": f"{plant.v_stribeck:g}", "b": f"{plant.b:g}",
        "model_friction": not (p.b == 0 and p.Fc == 0), "model_b": f"{p.b:g}", "model_Fc": f"{p.Fc:g}",
        "offset1_kPa": f"{off1 / 1e3:.1f}", "offset1_psi": f"{off1 / PSI:.1f}", "offset2_kPa": f"{off2 / 1e3:.1f}",
        "pressure_fs_bar": f"{pressure_fs / 1e5:.4g}", "pressure_fs_psi": f"{pressure_fs / PSI:.0f}",
        "offset_force": f"{p.A1 * off1 - p.A2 * off2:.0f}", "load_force": f"{plant.load_force:g}",
        "Ctm": f"{plant.Ctm:g}", "Cem1": f"{plant.Cem1:g}", "Cem2": f"{plant.Cem2:g}",
        "beta_e": f"{plant.beta_e:.3g}", "air_percent": f"{100 * plant.air_fraction:g}", "P_vapour": f"{P_VAPOUR:g}",
        "model_beta_e": f"{p.beta_e:.3g}", "p_laminar": f"{plant.p_laminar:g}",
        "valve_order": plant.valve_order,
        "valve_hz": f"{plant.valve_hz:g}" if plant.valve_hz is not None else None,
        "valve_damping": f"{plant.valve_damping:g}",
        "xv_limit": f"{plant.xv_limit:g}",
        "valve_source": _valve_source(spec, plant),
        "declared_valve": spec.plant.valve.describe() if spec.plant.valve is not None else None,
        "end_stops": "yes" if plant.end_stops else "no", "substeps": plant.substeps,
        "position_noise_mm": f"{sensors.position_noise * 1e3:g}",
        "position_resolution_mm": f"{sensors.position_resolution * 1e3:.4g}", "position_fs": f"{position_fs:.4g}",
        "observer": sensors.velocity == "observer", "observer_hz": f"{sensors.observer_hz:g}",
        "cutoff_hz": f"{sensors.velocity_cutoff_hz:g}",
        "least_cutoff": _least(velocity_table),
        "velocity_errors": ", ".join(f"{k:g} Hz: {v * 1e3:.2f} mm/s" for k, v in velocity_table.items()),
        "pressure_noise_kPa": f"{sensors.pressure_noise / 1e3:g}",
        "pressure_resolution_kPa": f"{sensors.pressure_resolution / 1e3:.3g}",
        "moves": moves(spec).describe(), "dwell": f"{SETTLE_DWELL:g}",
        "experiments": [{"name": e.name, "mass": f"{e.mass:g}", "theta1": f"{true_theta1(spec, e.mass):.4f}",
                         "seed": e.seed, "trajectory": _trajectory_text(e)} for e in experiments],
    }


def assumptions_text(spec: ModelSpec, experiments: Sequence[Experiment], plant: PlantConfig, sensors: SensorConfig,
                     velocity_table: dict[float, float]) -> str:
    """The report's section on the assumptions alone (templates/report/sim_assumptions.md.j2)."""
    return render(ASSUMPTIONS_TEMPLATE,
                  {"assumptions": assumption_section(spec, experiments, plant, sensors, velocity_table)})
