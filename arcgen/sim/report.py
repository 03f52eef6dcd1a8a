"""The markdown report of a comparison: results, the claims and the assumptions they depend on,
the two PID tunings, the sensitivity to the assumptions, and every assumption made."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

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


def write(
    path: Path,
    spec: ModelSpec,
    model_path: Path,
    experiment_name: str,
    experiments: Sequence[Experiment],
    metrics: Metrics,
    tuning: TuningResult,
    tuning_source: str,
    plant: PlantConfig,
    sensors: SensorConfig,
    velocity_table: dict[float, float],
    backend: str,
    seconds: dict[str, float],
    figures: Sequence[Path],
    vendor: VendorTuning | None = None,
    vendor_source: str = "",
    sensitivity: Sequence[SensitivityResult] = (),
    margins: Sequence[tuple[float, LoopMargins]] = (),
    velocity_study: VelocityStudy | None = None,
    check=None,
    bode: str | None = None,
) -> Path:
    """Write the report; `seconds` holds wall times by stage; `check` is the build's
    arcgen.sim.loopcheck.LoopCheck and `bode` the file name of the loop's Bode plot."""
    resolution_mm = sensors.position_resolution * 1e3
    lines = [f"# Closed-loop simulation of `{spec.name}`: experiment `{experiment_name}`", ""]
    lines += [
        f"Model file `{model_path}`. ARC and DRC are the generated step functions of `{spec.name}` and "
        f"`{spec.name}_drc` (the same model with Γ = 0), run through `arcgen.load` with the **{backend}** "
        "backend; `PID` is the PIV&F motion controller tuned by the vendor-style procedure below, `PID_best` the "
        "same controller with the gains of a least-RMS search on this rig (the upper bound of what a PID can do "
        "here, not what the paper ran). Wall time: "
        + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items()) + ".", "",
        "## Results", "",
        "Errors are those of the true position x1 − x1d (the simulator knows it), not of the noisy "
        f"measurement. Final error: |mean error| over the last {FINAL_WINDOW:g} s of the run, judged against the "
        f"position resolution {resolution_mm:.3f} mm (the position noise is σ = {sensors.position_noise * 1e3:g} mm "
        f"per sample). Cruise: max |e| while the reference moves at its peak speed. Saturated: share of the samples "
        "with the valve command at ±xv_max.", "",
        "| experiment | controller | max \\|e\\| [mm] | cruise max [mm] | RMS e [mm] | final e [mm] | saturated | "
        "θ̂1 start | θ̂1 end |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for e, row in metrics.items():
        for ctrl, v in row.items():
            lines.append(f"| {e} | {ctrl} | {_fmt(v['max_abs_error_mm'])} | {_fmt(v.get('cruise_max_error_mm'))} | "
                         f"{_fmt(v['rms_error_mm'])} | {_fmt(v['final_error_mm'], 4)} | "
                         f"{100 * float(v['saturated_fraction'] or 0.0):.1f} % | {_fmt(v['theta1_initial'], 4)} | "
                         f"{_fmt(v['theta1_final'], 4)} |")
    lines += ["", "Ratios of the errors, as they come out:", "",
              "| experiment | PID/ARC (RMS) | PID/ARC (max) | PID_best/ARC (RMS) | DRC/ARC (RMS) |",
              "|---|---|---|---|---|"]
    for e, row in metrics.items():
        if {"ARC", "DRC", "PID"} <= row.keys():
            arc, drc, pid = row["ARC"], row["DRC"], row["PID"]
            best = row.get("PID_best")
            lines.append(f"| {e} | {pid['rms_error_mm'] / arc['rms_error_mm']:.2f} | "
                         f"{pid['max_abs_error_mm'] / arc['max_abs_error_mm']:.2f} | "
                         f"{'—' if best is None else format(best['rms_error_mm'] / arc['rms_error_mm'], '.2f')} | "
                         f"{drc['rms_error_mm'] / arc['rms_error_mm']:.2f} |")
    if experiment_name == "paper":
        lines += ["", "### The paper's claims, as simulated", "",
                  "Each claim names the assumptions (listed under *Assumptions and what each decides*) its outcome "
                  "depends on.", ""]
        loaded = experiments[1].mass
        for claim in paper_claims(metrics, true_theta1(spec, loaded), resolution_mm, loaded):
            lines.append(f"- {'yes' if claim.holds else '**no**'}: {claim.text} ({claim.numbers}) — depends on: "
                         + ", ".join(f"`{a}`" for a in claim.depends_on))
    if margins:
        lines += _margin_lines(margins, check, bode)
    lines += _velocity_lines(velocity_study, sensors)
    if sensitivity:
        lines += _sensitivity_lines(sensitivity, spec, experiments, resolution_mm)
    lines += _pid_lines(tuning, tuning_source, vendor, vendor_source)
    lines += _assumption_lines(spec, experiments, plant, sensors, velocity_table)
    lines += ["", "## Figures", ""] + [f"- `{f.name}`" for f in figures] + [""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _margin_text(m: LoopMargins) -> str:
    cross = "—" if m.crossover_hz is None else f"{m.crossover_hz:.1f} Hz"
    phase = "—" if m.phase_margin_deg is None else f"{m.phase_margin_deg:+.1f}°"
    gain = "none above the crossover" if m.gain_margin_db is None else f"{m.gain_margin_db:+.1f} dB"
    return f"{cross} | {phase} | {gain} | {m.mode_hz:.1f} Hz | {m.mode_damping:+.3f}"


def _cruise(check) -> float:
    return max((abs(r.corner.speed) for r in check.rows), default=0.0)


def _margin_lines(margins: Sequence[tuple[float, LoopMargins]], check=None, bode: str | None = None) -> list[str]:
    lines = ["", "### The loop linearised (`arcgen.sim.linear`)", "",
             "The sampled loop of this rig — the sensors' velocity estimate, the generated ARC step with θ̂ = θ0, the "
             "zero-order hold, the valve and the cylinder — without noise, linearised by central differences and "
             "broken at the valve command (python-control's margins). Phase margin at the gain crossover above 3 Hz "
             "where it is least; gain margin at the first phase crossover above it; the closed-loop mode that grows, "
             "or else the one of largest modulus above 3 Hz (negative damping: it grows until the command "
             "saturates, a limit cycle).", "",
             "| operating point | crossover | phase margin | gain margin | loop mode | its damping ratio |",
             "|---|---|---|---|---|---|"]
    for speed, m in margins:
        point = "at rest, x1 = 0" if speed == 0.0 else f"cruising at {speed:+g} m/s through x1 = 0"
        lines.append(f"| {point} | {_margin_text(m)} |")
    if check is not None:
        lines += ["", "The build's own loop check (`arcgen build` prints its worst corner; `arcgen.sim.loopcheck`) is the "
                  "same linearisation with the controller's model (6) for the plant at every corner of its θ bounds, "
                  f"at rest and cruising at ±{_cruise(check):.2g} m/s (the fast move's speed), with the model file's valve and one sample of computation delay. "
                  "The rig above has one plant inside those bounds; the corners bound what any rig within them can do:",
                  "", f"- {check.summary()}"]
        warning = check.warning()
        if warning:
            lines.append(f"- {warning}")
        lines += ["", "| corner | crossover | phase margin | gain margin | loop mode | its damping ratio |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {r.corner.label()} | {_margin_text(r.margins)} |" for r in check.rows]
    if bode:
        lines += ["", f"![Bode plot of the loop at rest, the rig and the check's worst corner, margins marked]({bode})"]
    return lines


def _velocity_lines(study: VelocityStudy | None, sensors: SensorConfig) -> list[str]:
    lines = ["", "### The velocity estimate, chosen in closed loop", "",
             (velocity_choice.__doc__ or "").split("\n\n")[1].replace("\n", " "), ""]
    if study is None:
        return lines + [f"No study for this rig was shipped or computed: this run uses `{candidate_name(sensors)}`, the "
                        "estimate the study shipped for the swing arm's rig chose; `arcgen sim MODEL --velocity-study` "
                        "runs the study on this rig (its valves are the two above, whatever the model file's)."]
    valves = [v for v in velocity_choice.VALVES if v in next(iter(study.rms_mm.values()))]
    order = velocity_choice.EXPERIMENTS  # the JSON keeps its keys sorted
    lines += ["| candidate | " + " | ".join(f"{v}: ARC RMS slow / loaded / fast [mm] | fast max [mm] | slow saturated"
                                              for v in valves) + " | worst ratio to the best |",
              "|---|" + "---|---|---|" * len(valves) + "---|"]
    chosen = study.choice()
    for name in sorted(study.rms_mm, key=study.worst_ratio):
        cells = []
        for v in valves:
            cells.append(" / ".join(f"{study.rms_mm[name][v][e]:.3f}" for e in order) + f" | {study.max_mm[name][v]:.2f}"
                         f" | {100 * study.saturated[name][v]:.1f} %")
        label = f"**{name}** (chosen)" if name == chosen else name
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {study.worst_ratio(name):.2f} |")
    used = candidate_name(sensors)
    lines += ["", f"This run's estimate: {used}"
              + (" — the choice." if used == chosen else f" — **not** the study's choice ({chosen}).")]
    return lines


def _sensitivity_lines(results: Sequence[SensitivityResult], spec: ModelSpec, experiments: Sequence[Experiment],
                       resolution_mm: float) -> list[str]:
    theta1 = true_theta1(spec, experiments[1].mass)
    verdicts = [paper_claims(r.metrics, theta1, resolution_mm, experiments[1].mass) for r in results]
    lines = ["", "## Sensitivity: the claims under other assumptions", "",
             "Each column changes one assumption of the default rig (the first column) and reruns the paper "
             "experiment; the PID is retuned by the vendor procedure on that rig. `yes`/`no`: whether the claim "
             "holds.", "",
             "| claim | " + " | ".join(r.label for r in results) + " |",
             "|---|" + "---|" * len(results)]
    for k, claim in enumerate(verdicts[0]):
        lines.append(f"| {claim.text} | " + " | ".join("yes" if v[k].holds else "**no**" for v in verdicts) + " |")
    lines += ["", "| case | what changes | ARC RMS slow / loaded / fast [mm] | DRC RMS [mm] | PID RMS [mm] | "
              "ARC fast max [mm] | ARC slow final [mm] | ARC slow saturated | linearised at rest: phase margin, "
              "loop mode, damping |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        def rms(c: str, m=r.metrics) -> str:
            return " / ".join(f"{float(m[e][c]['rms_error_mm']):.3f}" for e in ("slow", "slow_loaded", "fast"))
        loop = "—"
        if r.margins is not None:
            pm = r.margins.phase_margin_deg
            loop = (f"{'—' if pm is None else format(pm, '+.1f') + '°'}, {r.margins.mode_hz:.1f} Hz, "
                    f"{r.margins.mode_damping:+.3f}")
        lines.append(f"| {r.label} | {r.change} | {rms('ARC')} | {rms('DRC')} | {rms('PID')} | "
                     f"{float(r.metrics['fast']['ARC']['max_abs_error_mm']):.2f} | "
                     f"{float(r.metrics['slow']['ARC']['final_error_mm']):.4f} | "
                     f"{100 * float(r.metrics['slow']['ARC']['saturated_fraction']):.1f} % | {loop} |")
    return lines


def _pid_lines(tuning: TuningResult, tuning_source: str, vendor: VendorTuning | None, vendor_source: str) -> list[str]:
    lines = ["", "## PID tunings", ""]
    if vendor is not None:
        lines += ["### `PID`: the vendor-style procedure", "",
                  vendor_procedure_text(), "",
                  f"What it found on this rig ({vendor_source}; key `{vendor.key}`):", ""]
        lines += [f"- {entry}" for entry in vendor.log]
        lines += ["", "| gain | value | unit |", "|---|---|---|"]
        for name, unit in zip(GAIN_NAMES, GAIN_UNITS):
            lines.append(f"| {name} | {getattr(vendor.gains, name):.5g} | {unit} |")
        lines += ["", "The paper's gains (SGP = 20, SGI = 0.5, SGV = 22, SGVF = 100, SGAF = 0.02) are in the "
                  "controller's internal units, which the paper does not give, so they cannot be compared with "
                  "these SI values.", ""]
    g = tuning.gains
    lines += ["### `PID_best`: the least-RMS search (upper bound)", "", tuning.procedure, "",
              f"Result ({tuning_source}; key `{tuning.key}`): RMS error {tuning.rms_mm:.4f} mm on "
              f"`{tuning.trajectory}` after {tuning.evaluations} simulations "
              f"({tuning.settings.generations} generations of {tuning.settings.population}, elite "
              f"{tuning.settings.elite}, seed {tuning.settings.seed}, noise seed {tuning.noise_seed}).", "",
              "| gain | value | unit | search range |", "|---|---|---|---|"]
    for name, unit, lo, hi in zip(GAIN_NAMES, GAIN_UNITS, tuning.settings.log10_lower, tuning.settings.log10_upper):
        lines.append(f"| {name} | {getattr(g, name):.5g} | {unit} | {10 ** lo:g} – {10 ** hi:g} |")
    lines += ["", "Best RMS error after each generation [mm]: "
              + ", ".join(f"{h:.4f}" for h in tuning.history_mm) + ".", "",
              "Both tunings are frozen and used unchanged in every experiment (also the loaded and fast ones); both "
              "are redone automatically when the rig changes (they are cached by a hash of the rig).", ""]
    return lines


def _least(table: dict[float, float]) -> str:
    return "—" if not table else format(min(table, key=table.get), "g")


def _valve_source(spec: ModelSpec, plant: PlantConfig) -> str:
    """Where the rig's valve comes from: the model file's `plant.valve`, `--valve`, or the default."""
    declared = spec.plant.valve
    if plant.valve_hz is None:
        return "An ideal valve (`--valve ideal`)" + (f"; the model file declares a {declared.describe()} one."
                                                      if declared is not None else ".")
    same = declared is not None and declared.order == plant.valve_order and declared.bandwidth == plant.valve_hz \
        and (declared.order == 1 or declared.damping == plant.valve_damping)
    if same:
        return "The model file's `plant.valve` (the rig has the valve its model declares)."
    if declared is not None:
        return f"Set by `--valve`; the model file declares a {declared.describe()} one."
    return ("The model file declares no `plant.valve`: the paper's \"bandwidth around 10 Hz\" as the one model that "
            "number determines, a first-order lag with its −3 dB point there.")


def _assumption_lines(spec: ModelSpec, experiments: Sequence[Experiment], plant: PlantConfig,
                      sensors: SensorConfig, velocity_table: dict[float, float]) -> list[str]:
    c, p, s = spec.controller, spec.plant, spec.scaling
    theta = nominal_theta(p, s)
    valve = ("ideal" if plant.valve_hz is None else
             f"first-order lag, −3 dB at {plant.valve_hz:g} Hz (−45° there)" if plant.valve_order == 1 else
             f"second-order, ωn = {plant.valve_hz:g} Hz, ζ = {plant.valve_damping:g}")
    off1, off2 = sensors.pressure_offset
    force = p.A1 * off1 - p.A2 * off2
    position_fs, pressure_fs = sensors.full_scales
    lines = ["## Assumptions and what each decides", "",
             "Chosen from the paper and physics first, then run (the order is in the notes of the change that "
             "introduced them); the id in brackets is the one the claims cite.", ""]
    lines += [f"- `{key}`: {text}." for key, text in assumptions(spec).items()]
    lines += ["", f"### From the model file of `{spec.name}`", "",
              f"- [`Ps`] Supply pressure Ps = {p.Ps / 1e5:.4g} bar ({p.Ps / PSI:.0f} psi, {p.Ps / 1e6:.3f} MPa) in the "
              f"model file and on the rig, return Pr = {p.Pr / 1e5:.3g} bar (gauge); absolute pressure = gauge + "
              f"{P_ATM:.0f} Pa.",
              f"- Ts = {c.Ts * 1e3:g} ms, |xv| ≤ {c.xv_max:g} V, v_c = {c.v_c:g} m/s, dp_min = {c.dp_min:.4g} Pa, "
              f"stroke [{p.stroke[0]:g}, {p.stroke[1]:g}] m.",
              f"- Controller gains kp = {c.kp:g}, k2 = {c.k2:g}, k3 = {c.k3:g} 1/s, w2 = {c.w2:g}, w3 = {c.w3:g}, "
              f"gain form `{c.gain_form}`; Γ = diag({', '.join(f'{t.gamma:g}' for t in c.theta)}); θ̂(0) = "
              f"({', '.join(f'{t.init:.5g}' for t in c.theta)}); nominal θ = "
              f"({', '.join(f'{v:.5g}' for v in theta)}).",
              "- [`bounds`] θ bounds: " + ", ".join(f"θ{i + 1} ∈ [{t.min:.5g}, {t.max:.5g}]"
                                                    for i, t in enumerate(c.theta))
              + f". θ1min and θ3min are gain-setting: the law uses k2/θ1min = {c.k2 / c.theta[0].min:.3g} and "
              f"k3/θ3min = {c.k3 / c.theta[2].min:.3g} 1/s.", "",
              "### The true rig (the simulator's own choices)", "",
              f"- Cylinder geometry and flow gains as in the model file; equivalent mass {experiments[0].mass:g} kg, "
              "or as stated per experiment below.",
              f"- [`friction`] {plant.friction}" + (
                  f" (LuGre: σ0 = {plant.sigma0:g} N/m, σ1 = {plant.sigma1:g} N·s/m)" if plant.friction == "lugre"
                  else f" (tanh width {plant.v_smooth:g} m/s)")
              + f", Coulomb Fc = {plant.Fc:g} N, breakaway Fs = {plant.Fs:g} N, Stribeck velocity "
              f"{plant.v_stribeck:g} m/s, viscous b = {plant.b:g} N·s/m. " + (
                  "The controller models none of it (b = Fc = 0 in the model file, as in the paper)."
                  if p.b == 0 and p.Fc == 0 else
                  f"The controller's model has b = {p.b:g} N·s/m and Fc = {p.Fc:g} N (smooth Coulomb, tanh at "
                  f"v_c = {c.v_c:g} m/s)."),
              f"- [`offset`] The rig's constant force-level disturbance: the head-end pressure transducer reads "
              f"{off1 / 1e3:.1f} kPa ({off1 / PSI:.1f} psi, 0.25 % of its {pressure_fs / 1e5:.4g} bar, {pressure_fs / PSI:.0f} psi, full scale) "
              f"high, the rod-end one {off2 / 1e3:.1f} kPa; to the controller a constant force error of {force:.0f} N. "
              "Chosen over a preload (the rig has no gravity load: a cylinder moving in a horizontal plane, as the "
              "paper's swing joint) because an uncalibrated zero of that size is within an industrial transducer's "
              "tolerance. A valve null bias would not do (a flow error that θ2 does not remove). External load "
              f"force on the rod: {plant.load_force:g} N.",
              f"- Leakage: internal Ctm = {plant.Ctm:g} m³/(s·Pa), external Cem1 = {plant.Cem1:g}, "
              f"Cem2 = {plant.Cem2:g} m³/(s·Pa); the controller assumes none.",
              f"- [`bulk`] Bulk modulus: {plant.beta_e:.3g} Pa for oil and hoses with {100 * plant.air_fraction:g} % "
              f"air at atmospheric pressure (polytropic, κ = 1.4), so β falls at low pressure; pressures cannot fall "
              f"below the vapour pressure {P_VAPOUR:g} Pa absolute. The controller's βe is {p.beta_e:.3g} Pa.",
              f"- Orifices (3) with a laminar region below {plant.p_laminar:g} Pa (flow ∝ ΔP/(ΔP² + p²)^¼, "
              "reverse flow when a chamber is above Ps).",
              f"- [`valve`] Servovalve: {valve}; spool travel ±{plant.xv_limit:g} V. {_valve_source(spec, plant)} "
              "`--valve first-order[:HZ]`, `second-order[:HZ[:ZETA]]` or `ideal` runs another (see the sensitivity "
              "section).",
              f"- End stops at the stroke ends ({'yes' if plant.end_stops else 'no'}).",
              f"- Integration: classical RK4, {plant.substeps} steps per sample, zero-order hold of the command.",
              "", "### Sensors", "",
              f"- [`noise`] Position: white Gaussian noise σ = {sensors.position_noise * 1e3:g} mm (the paper's noise "
              f"level of about 1 mm read as ±2σ), quantised to {sensors.position_resolution * 1e3:.4g} mm (12 bit "
              f"over {position_fs:.4g} m, the stroke).",
              ]
    if sensors.velocity == "observer":
        lines.append(f"- [`velocity`] Velocity: a pressure-aided observer, poles at {sensors.observer_hz:g} Hz "
                     "(measured piston force / the model file's mass drives a kinematic model corrected by the "
                     "position, plus an unknown-acceleration state).")
    else:
        lines.append(f"- [`velocity`] Velocity: backward difference of the measured position, 2nd-order "
                     f"Butterworth at {sensors.velocity_cutoff_hz:g} Hz.")
    lines[-1] += (" How it was chosen: *The velocity estimate, chosen in closed loop* above. Open-loop RMS error of "
                  "the filtered difference along the fast move per cut-off (the cylinder following the reference "
                  f"exactly; {_least(velocity_table)} Hz is the least, the lag of a higher cut-off costs less in the loop than its "
                  "noise): "
                  + ", ".join(f"{k:g} Hz: {v * 1e3:.2f} mm/s" for k, v in velocity_table.items()) + ".")
    lines += [f"- Pressures: σ = {sensors.pressure_noise / 1e3:g} kPa, quantised to "
              f"{sensors.pressure_resolution / 1e3:.3g} kPa (12 bit over {pressure_fs / 1e5:.4g} bar, {pressure_fs / PSI:.0f} psi, twice the "
              "supply), offsets as above.",
              "- Each experiment has its own noise seed; all controllers of an experiment see the same noise.",
              "", "### Experiments", "",
              f"- The {moves(spec).describe()}.",
              f"- [`dwell`] The slow move rests {SETTLE_DWELL:g} s after its last move before the final error is "
              "taken (after 2 s θ̂2 is still unlearning the sliding friction).", ""]
    for e in experiments:
        lines.append(f"- `{e.name}`: mass {e.mass:g} kg (true θ1 = {true_theta1(spec, e.mass):.4f}), noise seed "
                     f"{e.seed}; {_trajectory_text(e)}.")
    return lines
