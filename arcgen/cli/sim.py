"""`arcgen sim MODEL.yaml`: ARC, DRC and PID in closed loop with the simulated cylinder.

Writes into --out: metrics.json ({experiment: {controller: figures of merit}}), PNG figures,
report.md, a cache/ folder (the generated code of the model and its DRC variant) and, with
--save-traces, every run's time series (CSV and .mat). The PID gains tuned for a rig that has no
shipped tuning are kept in the user's cache (arcgen.sim.user_cache), for every output folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from arcgen.codegen.files import OutputError
from arcgen.hydraulics.model import ModelSpec, load_model
from arcgen.sim import report
from arcgen.sim.controllers import AdaptiveController, drc_variant, generated_step
from arcgen.sim.experiments import (
    CONTROLLERS,
    Case,
    Experiment,
    fast_move,
    metrics_table,
    paper_experiments,
    reference_order,
    run_experiments,
    simulate_cases,
    sine_experiments,
    slow_move,
)
from arcgen.sim import traces, tuning as pid_tuning, velocity_choice, vendor_tuning
from arcgen.sim.loopcheck import DELAY_SAMPLES, check_step, corner_rig
from arcgen.sim.linear import linearise
from arcgen.sim.linear import margins as margins_of
from arcgen.sim.pid import PIVF, PIVFGains
from arcgen.hydraulics.plant import PlantConfig
from arcgen.sim.progress import Meter
from arcgen.sim.rig import PARAMETERS, true_rig, valve_option
from arcgen.sim.sensors import CUTOFFS, SensorConfig, velocity_errors
from arcgen.sim.trajectory import from_csv
from arcgen.sim.tuning import TuningSettings, cached_or_tuned
from arcgen.sim.vendor_tuning import VendorSettings

MARGIN_SPEEDS = (0.0, 0.1, -0.1)  # m/s: the operating points of the report's linearised loop
TUNING_NOISE_SEED = 1  # the PID gains are tuned once per rig, on this noise, and frozen for every --seed


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `sim` sub-command; its `func` is `run`."""
    parser = subparsers.add_parser(
        "sim", help="simulate ARC, DRC and PID in closed loop with a nonlinear cylinder",
        description=__doc__.split("\n\n")[0])
    parser.add_argument("model", type=Path, help="the model file (YAML)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--experiment", choices=("paper", "sine"), default="paper",
                       help="paper: slow, slow with 4000 kg, fast point-to-point moves (default); "
                            "sine: sinusoids of 0.1, 0.2 and 0.4 Hz")
    which.add_argument("--trajectory", type=Path, metavar="FILE.csv",
                       help="a reference from a CSV file with columns t,x or t,x,dx,ddx,dddx (SI), or "
                            "t,x1d,dx1d,ddx1d,dddx1d as `arcgen identify --plan` writes them (the valve step's "
                            "law needs t,x: its x1d^(4), x1d^(5) come from the smoothing)")
    parser.add_argument("--backend", choices=("python", "c"), default="python",
                        help="backend of the generated controllers in the numpy loop (default: python; the "
                             "compiled loop runs their C step)")
    parser.add_argument("--loop", choices=("compiled", "numpy"), default="compiled",
                        help="the closed loop: compiled (plant, sensors and controllers in one C call; default) or "
                             "numpy (the reference, arcgen.sim.closed_loop; the same errors to 1e-9 mm with "
                             "--backend c)")
    parser.add_argument("--out", type=Path, default=Path("sim_results"),
                        help="output folder (default: sim_results)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the sensor noise (default: 1)")
    parser.add_argument("--valve", default=None, metavar="MODEL",
                        help="servovalve of the simulated rig (default: the model file's plant.valve, else "
                             "first-order 10 Hz): first-order[:HZ], second-order[:HZ[:ZETA]] (default: the model's "
                             "valve of that order, else 10 Hz and 15 Hz, ζ = 1) or ideal")
    parser.add_argument("--rig", dest="rig", metavar="NAME=VALUE", action="append", default=[],
                        help="a true-rig value of this run (a decimal is SI; or with units, Ps=150bar), as `arcgen sweep --vary` names them (m, beta_e, "
                             "valve_hz, valve_damping, b, Fc, Ps, Pr, kq_scale, load_force); repeatable; the "
                             "replay commands of a sweep's report use it. The PID gains stay those of the "
                             "nominal rig, as in the sweep")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), metavar="NAMES",
                        help=f"comma-separated controllers to simulate, of {', '.join(CONTROLLERS)} (default: all); "
                             "a PID left out is not tuned (ARC,DRC: no PID tuning at all)")
    parser.add_argument("--save-traces", action="store_true",
                        help="also write every run's time series into --out: traces_<experiment>_<controller>.csv "
                             "(columns with SI units: t_s, x1d_m, x1_m, x1_measured_m, P1_Pa, xv_V, status, "
                             "theta1_m_per_s2, ...) and traces.mat (all of them, for MATLAB)")
    parser.add_argument("--retune", action="store_true",
                        help="tune the PID gains again even if they are shipped or cached")
    parser.add_argument("--sensitivity", action="store_true",
                        help="also rerun the paper experiment with one assumption changed at a time (Ps 1200 and "
                             "2000 psi, a second-order valve, the βe ≥ 2e8 bound, the filtered-difference velocity) "
                             "and add the claims' verdicts under each to the report (minutes)")
    parser.add_argument("--velocity-study", action="store_true",
                        help="recompute the closed-loop comparison of the velocity estimates that chose the rig's "
                             "(ARC with 11 candidates, both valve models, slow, slow_loaded, fast; minutes) into "
                             "the cache folder; the report shows the table (the shipped one when not recomputed)")
    parser.add_argument("--quiet", action="store_true", help="no progress messages or bars")
    parser.set_defaults(func=run)
    return parser


def controller_names(text: str) -> tuple[str, ...]:
    """The controllers a --controllers value names, in the order of CONTROLLERS; ValueError with a
    one-line message for an unknown or missing name."""
    names = [n.strip() for n in text.split(",")]
    if not any(names):
        raise ValueError(f"{text!r}: name at least one of {', '.join(CONTROLLERS)}")
    for name in names:
        if name not in CONTROLLERS:
            raise ValueError(f"{name!r} is not a controller; choose from {', '.join(CONTROLLERS)}")
    return tuple(c for c in CONTROLLERS if c in names)


def _pid_tunings(spec: ModelSpec, plant: PlantConfig, sensors: SensorConfig, selected: tuple[str, ...],
                 retune: bool, meter: Meter):
    """(vendor tuning or None, its source, PID_best tuning, its source) of the rig: tuned only for a
    PID that is simulated; for one left out, what is shipped or cached (else None or a stand-in)."""
    ts, xv_max = spec.controller.Ts, spec.controller.xv_max
    vendor_args = (None, spec.plant, plant, sensors, ts, xv_max, VendorSettings())
    if "PID" in selected:
        vendor, vendor_source = vendor_tuning.cached_or_tuned(*vendor_args, retune=retune, progress=meter)
        meter.say(f"PID gains, vendor procedure ({vendor_source}): " + _gains_text(vendor.gains))
    else:
        found = vendor_tuning.known(*vendor_args, say=meter.say)
        vendor, vendor_source = (None, "") if found is None else (found[0], f"{found[1]}; not simulated in this run")
    move = slow_move(spec)
    best_args = (None, spec.plant, plant, sensors, move, ts, xv_max, TuningSettings(), TUNING_NOISE_SEED)
    if "PID_best" in selected:
        tuning, source = cached_or_tuned(*best_args, retune=retune, progress=meter)
        meter.say(f"PID_best gains, least-RMS search ({source}): " + _gains_text(tuning.gains))
    else:
        found = pid_tuning.known(*best_args, say=meter.say)
        tuning, source = ((pid_tuning.not_run(move, TUNING_NOISE_SEED), "not tuned") if found is None
                          else (found[0], f"{found[1]}; not simulated in this run"))
    return vendor, vendor_source, tuning, source


def _gains_text(gains: PIVFGains) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in dataclasses.asdict(gains).items())


def rig_values(settings: list[str]) -> dict[str, float]:
    """NAME=VALUE texts of --rig as {NAME: value}; ValueError with a one-line message."""
    values: dict[str, float] = {}
    for text in settings:
        name, sep, number = text.partition("=")
        name = name.strip()
        if not sep or name not in PARAMETERS:
            raise ValueError(f"{text!r}: expected NAME=VALUE with NAME one of {', '.join(PARAMETERS)}")
        if name in values:
            raise ValueError(f"{name} given more than once")
        try:
            value = PARAMETERS[name].value(number)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
        if not PARAMETERS[name].valid(value):
            raise ValueError(f"{name} = {value:g} is outside its range ({PARAMETERS[name].range_text()})")
        values[name] = value
    return values


def run(args: argparse.Namespace) -> int:
    """Run the simulation study the arguments ask for; returns the exit code."""
    def say(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    started = time.perf_counter()
    seconds: dict[str, float] = {}
    meter = Meter(enabled=not args.quiet)
    try:
        selected = controller_names(args.controllers)
    except ValueError as exc:
        print(f"arcgen: --controllers: {exc}", file=sys.stderr)
        return 2
    if args.sensitivity and not {"ARC", "DRC", "PID"} <= set(selected):
        print("arcgen: --sensitivity compares ARC, DRC and PID: --controllers must name all three", file=sys.stderr)
        return 2
    spec = load_model(args.model)
    ts, xv_max = spec.controller.Ts, spec.controller.xv_max
    try:
        plant = dataclasses.replace(PlantConfig.realistic(spec, spec.plant.m), **valve_option(args.valve, spec))
    except ValueError as exc:
        print(f"arcgen: --valve: {exc}", file=sys.stderr)
        return 2
    try:
        rig = rig_values(args.rig)
    except ValueError as exc:
        print(f"arcgen: --rig: {exc}", file=sys.stderr)
        return 2
    ps, pr = rig.get("Ps", spec.plant.Ps), rig.get("Pr", spec.plant.Pr)
    if not ps > pr:
        print(f"arcgen: --rig: supply pressure Ps = {ps:g} Pa is not above the return pressure Pr = {pr:g} Pa",
              file=sys.stderr)
        return 2
    if args.trajectory is not None:
        try:
            trajectory = from_csv(args.trajectory, ts, order=reference_order(spec))
        except (OSError, ValueError) as exc:
            print(f"arcgen: {exc}", file=sys.stderr)
            return 2
        experiments = [Experiment(trajectory.name, trajectory, spec.plant.m, args.seed)]
        name = "trajectory"
    elif args.experiment == "sine":
        experiments, name = sine_experiments(spec, args.seed), "sine"
    else:
        experiments, name = paper_experiments(spec, args.seed), "paper"

    out: Path = args.out
    cache = out / "cache"
    from arcgen.codegen.files import check as check_outputs

    check_outputs(folders={out: ["metrics.json", "report.md"]})  # refused before any work, nothing written
    out.mkdir(parents=True, exist_ok=True)
    if args.save_traces:
        try:  # refused now rather than after the tunings and the simulation
            traces.check(out, [(e.name, c) for e in experiments for c in selected])
        except OutputError as exc:
            print(f"arcgen: --save-traces: {exc}", file=sys.stderr)
            return 2
    meter.say(f"building the controllers of {spec.name} ({args.backend} backend)")
    with meter.bar("building ARC and DRC" if "DRC" in selected else "building ARC", 2) as bar:
        arc_step = generated_step(spec, cache / "build", args.backend)  # the report's loop check needs it
        bar.advance(1)
        drc_step = generated_step(drc_variant(spec), cache / "build", args.backend) if "DRC" in selected else None
        bar.advance(1)
    seconds["build"] = time.perf_counter() - started

    sensors = SensorConfig.rig(spec)
    mark = time.perf_counter()
    vendor, vendor_source, tuning, source = _pid_tunings(spec, plant, sensors, selected, args.retune, meter)
    seconds["PID gains"] = time.perf_counter() - mark

    recorders: dict[str, traces.RecordingController] = {}

    def adaptive(name: str, step: object) -> AdaptiveController:
        if not args.save_traces:
            return AdaptiveController(step)
        recorders[name] = traces.RecordingController(step)
        return recorders[name]

    factories = {
        "ARC": lambda n: adaptive("ARC", arc_step),
        "DRC": lambda n: adaptive("DRC", drc_step),
        "PID": lambda n: PIVF([vendor.gains] * n, ts, xv_max),
        "PID_best": lambda n: PIVF([tuning.gains] * n, ts, xv_max),
    }
    factories = {c: factories[c] for c in selected}
    longest = max(e.trajectory.duration for e in experiments)
    meter.say(f"simulating {len(experiments) * len(factories)} runs ({', '.join(e.name for e in experiments)} "
              f"× {', '.join(factories)}; {longest:.1f} s of plant time)")
    mark = time.perf_counter()
    with meter.bar("simulation", 1.0) as bar:
        if rig:
            cases = [Case(e, c, true_rig(plant, spec.plant, rig, e.mass)) for e in experiments for c in factories]
            logs = simulate_cases(spec, cases, factories, sensors, bar.part(1.0), loop=args.loop)
        else:
            logs = run_experiments(spec, experiments, factories, plant, sensors, bar.part(1.0), loop=args.loop)
    seconds["simulation"] = time.perf_counter() - mark
    if args.save_traces:
        mark = time.perf_counter()
        with meter.bar("writing the traces", 1.0):
            try:
                steps = ([log.step_status for log in logs] if args.loop == "compiled"
                         else traces.statuses(logs, recorders))
                saved = traces.write(out, logs, steps)
            except OutputError as exc:
                print(f"arcgen: --save-traces: {exc}", file=sys.stderr)
                return 2
        meter.say(f"wrote {len(saved) - 1} trace files traces_*.csv and {out / traces.MAT_FILE}")
        seconds["traces"] = time.perf_counter() - mark
    if not {"ARC", "DRC", "PID"} <= set(selected):  # the paper's claims compare all three: not for a subset
        name = f"{name} ({', '.join(selected)})"

    mark = time.perf_counter()
    metrics = metrics_table(logs, xv_max)
    # metrics, figures and report are made in a private folder, then written into --out by arcgen.codegen.files
    # (atomically, never through a link planted at a name, replacing only what arcgen wrote there)
    stage = Path(tempfile.mkdtemp(prefix=".arcgen-sim-"))
    try:
        return _finish(args, spec, out, stage, cache, name, experiments, logs, metrics, tuning, source, plant,
                       sensors, ts, arc_step, seconds, vendor, vendor_source, mark, started, say)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _finish(args, spec, out, stage, cache, name, experiments, logs, metrics, tuning, source, plant, sensors, ts,
            arc_step, seconds, vendor, vendor_source, mark, started, say) -> int:
    """The figures, the loop's margins and the report of a finished simulation, written into --out."""
    from arcgen.codegen.files import write_into

    final_out, out = out, stage
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    theta1 = {e.name: report.true_theta1(spec, e.mass) for e in experiments}
    from arcgen.sim import figures  # matplotlib: loaded only when figures are drawn

    written = figures.write_all(logs, spec, theta1, sensors.position_noise * 1e3, out)
    table = velocity_errors(fast_move(spec), sensors, ts, args.seed, CUTOFFS)
    linearised = {speed: linearise(arc_step, spec.plant, plant, sensors, ts, speed) for speed in MARGIN_SPEEDS}
    margins = [(speed, margins_of(*abc, ts)) for speed, abc in linearised.items()]
    check = check_step(spec, arc_step)  # the build's own loop check, the same as `arcgen build` prints
    worst = check.worst.corner
    bode = "loop_bode.png"
    loops = [("this rig at rest", linearised[0.0]),
             (f"worst corner: {worst.label()}",
              linearise(arc_step, spec.plant, corner_rig(spec, worst), SensorConfig.rig(spec), ts, worst.speed,
                        DELAY_SAMPLES))]
    figures.loop_bode(loops, ts, out / bode, f"{spec.name}: return ratio at the valve command")
    written = [*written, out / bode]
    seconds["figures and report"] = time.perf_counter() - mark
    if args.velocity_study:
        mark = time.perf_counter()
        study = velocity_choice.compare(spec, plant, sensors, cache, args.backend, say)
        velocity_choice.write_cache(study, cache)
        say(f"velocity study: the rule chooses {study.choice()}")
        seconds["velocity study"] = time.perf_counter() - mark
    else:
        study = velocity_choice.committed_or_cached(spec, plant, sensors, cache)
    results = []
    if args.sensitivity and name == "paper":
        from arcgen.sim import sensitivity

        mark = time.perf_counter()
        default, *changed = sensitivity.cases(spec, plant, sensors)
        results = [report.SensitivityResult(default.label, default.change, metrics, margins[0][1])]
        results += [sensitivity.run_case(case, args.backend, cache, args.seed, say) for case in changed]
        seconds["sensitivity"] = time.perf_counter() - mark
    report.write(out / "report.md", report.SimReport(
        spec=spec, model_path=args.model, experiment_name=name, experiments=experiments, metrics=metrics,
        tuning=tuning, tuning_source=source, plant=plant, sensors=sensors, velocity_table=table,
        backend=args.backend, seconds=seconds, figures=written, vendor=vendor, vendor_source=vendor_source,
        sensitivity=results, margins=margins, velocity_study=study, check=check, bode=bode))
    write_into(final_out, {p.name: p.read_bytes() for p in sorted(stage.iterdir()) if p.is_file()})
    for experiment, row in metrics.items():
        say(f"{experiment}: " + "; ".join(
            f"{c} diverged" if v["diverged"] else f"{c} RMS {v['rms_error_mm']:.3f} mm, max {v['max_abs_error_mm']:.2f} mm"
            for c, v in row.items()))
    say(f"wrote {final_out / 'metrics.json'}, {final_out / 'report.md'} and {len(written)} figures "
        f"in {time.perf_counter() - started:.1f} s")
    return 0
