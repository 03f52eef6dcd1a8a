"""The markdown report of a comparison: results, the PID tuning, and every assumption made."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from arcgen.model import ModelSpec, nominal_theta
from arcgen.sim.experiments import FINAL_WINDOW, Experiment
from arcgen.sim.pid import GAIN_NAMES
from arcgen.sim.plant import P_ATM, P_VAPOUR, PlantConfig
from arcgen.sim.sensors import PSI, SensorConfig
from arcgen.sim.trajectory import JerkProfile, SampledTrajectory, Sinusoid
from arcgen.sim.tuning import TuningResult

Metrics = dict[str, dict[str, dict[str, float | None]]]
GAIN_UNITS = ("V/m", "V/(m·s)", "V/(m/s)", "V/(m/s)", "V/(m/s²)")


@dataclass(frozen=True)
class Claim:
    """One statement of the paper (ARC_SPEC §5) and whether the simulation bears it out."""

    text: str
    holds: bool
    numbers: str


def true_theta1(spec: ModelSpec, mass: float) -> float:
    """θ1 = Sc3·A1/m of (6) for the true mass."""
    return spec.scaling.Sc3 * spec.plant.A1 / mass


def paper_claims(metrics: Metrics, theta1_loaded: float) -> list[Claim]:
    """The comparison of the paper's §4 as checks on the metrics of `slow`, `slow_loaded`, `fast`."""
    def m(e: str, c: str, key: str) -> float:
        return float(metrics[e][c][key])

    experiments = ("slow", "slow_loaded", "fast")
    claims = []
    for other in ("ARC", "DRC"):
        pairs = [(e, m(e, other, "rms_error_mm"), m(e, "PID", "rms_error_mm")) for e in experiments]
        claims.append(Claim(
            f"RMS error of {other} < PID in all three experiments", all(a < p for _, a, p in pairs),
            "; ".join(f"{e}: {a:.3f} vs {p:.3f} mm" for e, a, p in pairs)))
    arc_f, drc_f = m("slow", "ARC", "final_error_mm"), m("slow", "DRC", "final_error_mm")
    claims.append(Claim("final error of ARC ≤ DRC on the slow move", arc_f <= drc_f,
                        f"{arc_f:.4f} vs {drc_f:.4f} mm"))
    arc_l, drc_l = m("slow_loaded", "ARC", "rms_error_mm"), m("slow_loaded", "DRC", "rms_error_mm")
    claims.append(Claim("ARC beats DRC with the 4000 kg load (RMS error)", arc_l < drc_l,
                        f"{arc_l:.3f} vs {drc_l:.3f} mm"))
    arc_max = m("fast", "ARC", "max_abs_error_mm")
    claims.append(Claim("ARC stays within 5 mm on the fast move", arc_max <= 5.0, f"max |e| = {arc_max:.2f} mm"))
    start, end = m("slow_loaded", "ARC", "theta1_initial"), m("slow_loaded", "ARC", "theta1_final")
    share = (start - end) / (start - theta1_loaded)
    claims.append(Claim(f"θ̂1 moves towards the loaded value θ1 = {theta1_loaded:.4f} (slow_loaded)",
                        abs(end - theta1_loaded) < abs(start - theta1_loaded),
                        f"{start:.4f} → {end:.4f}, {100 * share:.1f} % of the way"))
    pid_max = m("fast", "PID", "max_abs_error_mm")
    claims.append(Claim("the motion controller shows 15–20 mm error on the fast move", 15.0 <= pid_max <= 20.0,
                        f"max |e| = {pid_max:.2f} mm"))
    ratios = [m(e, "PID", "rms_error_mm") / m(e, "ARC", "rms_error_mm") for e in experiments]
    claims.append(Claim("more than an order of magnitude less error than the motion controller (RMS)",
                        all(r > 10.0 for r in ratios),
                        ", ".join(f"{e}: PID/ARC = {r:.1f}" for e, r in zip(experiments, ratios))))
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
) -> Path:
    """Write the report; `seconds` holds wall times by stage."""
    c, p, s = spec.controller, spec.plant, spec.scaling
    lines = [f"# Closed-loop simulation of `{spec.name}`: experiment `{experiment_name}`", ""]
    lines += [
        f"Model file `{model_path}`. ARC and DRC are the generated step functions of `{spec.name}` and "
        f"`{spec.name}_drc` (the same model with Γ = 0), run through `arcgen.load` with the **{backend}** "
        f"backend; the PID is the PIV&F motion controller. Wall time: "
        + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items()) + ".", "",
        "## Results", "",
        "Errors are those of the true position x1 − x1d (the simulator knows it), not of the noisy "
        f"measurement. Final error: |mean error| over the last {FINAL_WINDOW:g} s of the run.", "",
        "| experiment | controller | max \\|e\\| [mm] | RMS e [mm] | final e [mm] | θ̂1 start | θ̂1 end |",
        "|---|---|---|---|---|---|---|",
    ]
    for e, row in metrics.items():
        for ctrl, v in row.items():
            lines.append(f"| {e} | {ctrl} | {_fmt(v['max_abs_error_mm'])} | {_fmt(v['rms_error_mm'])} | "
                         f"{_fmt(v['final_error_mm'], 4)} | {_fmt(v['theta1_initial'], 4)} | "
                         f"{_fmt(v['theta1_final'], 4)} |")
    lines += ["", "Ratios of the errors, as they come out:", "",
              "| experiment | PID/ARC (RMS) | PID/ARC (max) | DRC/ARC (RMS) |", "|---|---|---|---|"]
    for e, row in metrics.items():
        if {"ARC", "DRC", "PID"} <= row.keys():
            arc, drc, pid = row["ARC"], row["DRC"], row["PID"]
            lines.append(f"| {e} | {pid['rms_error_mm'] / arc['rms_error_mm']:.2f} | "
                         f"{pid['max_abs_error_mm'] / arc['max_abs_error_mm']:.2f} | "
                         f"{drc['rms_error_mm'] / arc['rms_error_mm']:.2f} |")
    if experiment_name == "paper":
        lines += ["", "### The paper's claims, as simulated", ""]
        for claim in paper_claims(metrics, true_theta1(spec, experiments[1].mass)):
            lines.append(f"- {'yes' if claim.holds else '**no**'}: {claim.text} ({claim.numbers})")

    g = tuning.gains
    lines += ["", "## PID tuning", "", tuning.procedure, "",
              f"Result ({tuning_source}; key `{tuning.key}`): RMS error {tuning.rms_mm:.4f} mm on "
              f"`{tuning.trajectory}` after {tuning.evaluations} simulations "
              f"({tuning.settings.generations} generations of {tuning.settings.population}, elite "
              f"{tuning.settings.elite}, seed {tuning.settings.seed}, noise seed {tuning.noise_seed}).", "",
              "| gain | value | unit | search range |", "|---|---|---|---|"]
    for name, unit, lo, hi in zip(GAIN_NAMES, GAIN_UNITS, tuning.settings.log10_lower, tuning.settings.log10_upper):
        lines.append(f"| {name} | {getattr(g, name):.5g} | {unit} | {10 ** lo:g} – {10 ** hi:g} |")
    lines += ["", "Best RMS error after each generation [mm]: "
              + ", ".join(f"{h:.4f}" for h in tuning.history_mm) + ".", "",
              "The gains are frozen and used unchanged in every experiment (also the loaded and fast ones). "
              "The search has no explicit stability margin: gains that are best on one move can leave the "
              "loop poorly damped where the plant is less damped (a heavier load, slower motion, smaller "
              "valve openings).", ""]

    theta = nominal_theta(p, s)
    lines += ["## Assumptions", "",
              "### From ARC_SPEC §4 (not in the paper)", "",
              f"- Supply pressure Ps = {p.Ps / PSI:.0f} psi ({p.Ps / 1e6:.3f} MPa), return Pr = {p.Pr / PSI:g} psi "
              f"(gauge); absolute pressure = gauge + {P_ATM:.0f} Pa.",
              f"- Ts = {c.Ts * 1e3:g} ms, |xv| ≤ {c.xv_max:g} V, v_c = {c.v_c:g} m/s, dp_min = {c.dp_min:.4g} Pa, "
              f"stroke [{p.stroke[0]:g}, {p.stroke[1]:g}] m.",
              f"- Controller gains kp = {c.kp:g}, k2 = {c.k2:g}, k3 = {c.k3:g} 1/s, w2 = {c.w2:g}, w3 = {c.w3:g}, "
              f"gain form `{c.gain_form}`; Γ = diag({', '.join(f'{t.gamma:g}' for t in c.theta)}); θ̂(0) = "
              f"({', '.join(f'{t.init:.5g}' for t in c.theta)}); nominal θ = "
              f"({', '.join(f'{v:.5g}' for v in theta)}).",
              "- θ bounds: " + ", ".join(f"θ{i + 1} ∈ [{t.min:.5g}, {t.max:.5g}]" for i, t in enumerate(c.theta))
              + ".", "",
              "### The true plant (the simulator's own choices)", "",
              f"- Cylinder geometry and flow gains as in the model file; equivalent mass {experiments[0].mass:g} kg, "
              "or as stated per experiment below.",
              f"- Friction: {plant.friction}" + (
                  f" (LuGre: σ0 = {plant.sigma0:g} N/m, σ1 = {plant.sigma1:g} N·s/m)" if plant.friction == "lugre"
                  else f" (tanh width {plant.v_smooth:g} m/s)")
              + f", Coulomb Fc = {plant.Fc:g} N, static Fs = {plant.Fs:g} N, Stribeck velocity "
              f"{plant.v_stribeck:g} m/s, viscous b = {plant.b:g} N·s/m. The controller models none of it "
              "(b = Fc = 0 in the model file, as in the paper).",
              f"- Leakage: internal Ctm = {plant.Ctm:g} m³/(s·Pa), external Cem1 = {plant.Cem1:g}, "
              f"Cem2 = {plant.Cem2:g} m³/(s·Pa); the controller assumes none.",
              f"- Bulk modulus: {plant.beta_e:.3g} Pa for oil and hoses with {100 * plant.air_fraction:g} % air at "
              f"atmospheric pressure (polytropic, κ = 1.4), so β falls at low pressure; pressures cannot fall "
              f"below the vapour pressure {P_VAPOUR:g} Pa absolute. The controller's βe is {p.beta_e:.3g} Pa.",
              f"- Orifices (3) with a laminar region below {plant.p_laminar:g} Pa (flow ∝ ΔP/(ΔP² + p²)^¼, "
              "reverse flow when a chamber is above Ps).",
              f"- Servovalve: {'ideal' if plant.valve_hz is None else f'order-{plant.valve_order} lag, {plant.valve_hz:g} Hz'}"
              + (f", ζ = {plant.valve_damping:g}" if plant.valve_order == 2 else "")
              + f"; spool travel ±{plant.xv_limit:g} V.",
              f"- End stops at the stroke ends ({'yes' if plant.end_stops else 'no'}); no external load force.",
              f"- Integration: classical RK4, {plant.substeps} steps per sample, zero-order hold of the command.",
              "", "### Sensors", "",
              f"- Position: white Gaussian noise σ = {sensors.position_noise * 1e3:g} mm (the paper's noise level "
              f"of about 1 mm read as ±2σ), quantised to {sensors.position_resolution * 1e3:.4g} mm (12 bit over 0.4 m).",
              f"- Velocity: backward difference of the measured position, 2nd-order Butterworth at "
              f"{sensors.velocity_cutoff_hz:g} Hz. RMS velocity error along the fast move per cut-off: "
              + ", ".join(f"{k:g} Hz: {v * 1e3:.2f} mm/s" for k, v in velocity_table.items()) + ".",
              f"- Pressures: σ = {sensors.pressure_noise / 1e3:g} kPa, quantised to "
              f"{sensors.pressure_resolution / 1e3:.3g} kPa (12 bit over 3000 psi).",
              "- Each experiment has its own noise seed; the three controllers of an experiment see the same noise.",
              "", "### Experiments", ""]
    for e in experiments:
        lines.append(f"- `{e.name}`: mass {e.mass:g} kg (true θ1 = {true_theta1(spec, e.mass):.4f}), noise seed "
                     f"{e.seed}; {_trajectory_text(e)}.")
    lines += ["", "## Figures", ""] + [f"- `{f.name}`" for f in figures] + [""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path

