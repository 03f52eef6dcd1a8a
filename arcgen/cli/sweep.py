"""`arcgen sweep` and `arcgen tune`: Monte-Carlo robustness of the simulated rig on Dask."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from arcgen.codegen.files import check, write, write_into
from arcgen.hydraulics.model import load_model
from arcgen.sweep.distributions import KINDS
from arcgen.sweep.draws import VaryError, draw, parse_varies
from arcgen.sweep.execute import SCHEDULERS, Executor, SchedulerError, check_scheduler
from arcgen.sweep.plan import SetupError, parse_controllers, pid_gains, sweep_spec
from arcgen.sim.rig import help_table
from arcgen.sweep.robustness import SURVIVAL_LIMIT_MM, ranges_of
from arcgen.sweep.sweep import SweepResult, SweepSpec, run_sweep

SWEEP_ERRORS = (VaryError, SchedulerError, SetupError)
OUTPUTS = ("runs.csv", "summary.json", "report.md")  # with the figures, into --out
DEFAULT_LIMIT_MM = SURVIVAL_LIMIT_MM


def _common(parser: argparse.ArgumentParser) -> None:
    """The arguments `sweep` and `tune` share."""
    parser.add_argument("model", type=Path, help="the model file (YAML)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--experiment", choices=("paper", "sine"), default="paper",
                       help="the experiments of `arcgen sim` (default: paper)")
    which.add_argument("--trajectory", type=Path, metavar="FILE.csv",
                       help="a reference from a CSV file with columns t,x or t,x,dx,ddx,dddx (SI; the valve "
                            "step's law needs t,x: its x1d^(4), x1d^(5) come from the smoothing)")
    parser.add_argument("--draws", type=int, required=True, metavar="N", help="number of draws of the rig")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                        help=f"a rig parameter and its distribution (repeat for more); DIST: "
                             f"{', '.join(k + '(...)' for k in KINDS)} or a number, each a decimal (SI) or with units (m=uniform(1.5 t, 5 t))")
    parser.add_argument("--seed", type=int, default=1, help="seed of the draws and their noise (default: 1)")
    parser.add_argument("--backend", choices=("python", "c"), default="c",
                        help="backend of the generated controllers in the numpy loop (default: c; the compiled "
                             "loop runs the C step)")
    parser.add_argument("--loop", choices=("compiled", "numpy"), default="compiled",
                        help="the closed loop: compiled (plant, sensors and controllers in one C call per batch; "
                             "default) or numpy (the reference, arcgen.sim.closed_loop)")
    parser.add_argument("--valve", default=None, metavar="MODEL",
                        help="servovalve of the true rig, as `arcgen sim --valve` takes it (default: its default)")
    parser.add_argument("--scheduler", default="local", metavar="|".join(SCHEDULERS) + "|tcp://HOST:PORT",
                        help="where batches run (default: local, a distributed.LocalCluster in this process, one "
                             "worker thread per core); tcp://HOST:PORT: a running `dask scheduler`")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="worker threads of local and threads, processes of processes (default: one per "
                             "core)")
    parser.add_argument("--batch-size", type=int, metavar="DRAWS",
                        help="draws per batch (default: as many as memory allows with every worker busy)")
    parser.add_argument("--limit-mm", type=float, default=DEFAULT_LIMIT_MM,
                        help=f"a draw survives if its worst RMS error is at most this (default: {DEFAULT_LIMIT_MM})")
    parser.add_argument("--quiet", action="store_true", help="no progress")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add `sweep` (and `tune`, from arcgen.sweep.tune) sub-commands; `sweep`'s `func` is `run`."""
    parser = subparsers.add_parser(
        "sweep", help="Monte-Carlo robustness sweep of ARC, DRC and PID over the true rig's parameters",
        description="Draw the true rig's parameters N times and simulate every draw × experiment × controller "
                    "in batches on Dask. Writes runs.csv, summary.json, figures, report.md into --out.",
        epilog="rig parameters (NAME of --vary), SI:\n" + help_table(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(parser)
    parser.add_argument("--controllers", default="ARC,DRC,PID", help="comma-separated (default: ARC,DRC,PID)")
    parser.add_argument("--out", type=Path, default=Path("sweep_results"), help="output folder (default: sweep_results)")
    parser.set_defaults(func=run)
    return parser


def say_to_stderr(quiet: bool) -> Callable[[str], None]:
    def say(message: str) -> None:
        if not quiet:
            print(message, file=sys.stderr, flush=True)
    return say


def prepare(args: argparse.Namespace, controllers: tuple[str, ...], cache: Path) -> SweepSpec:
    """The sweep of the arguments; raises one of SWEEP_ERRORS (or ModelError) before anything
    is written, except the PID gains' cache when they had to be tuned."""
    varies = parse_varies(args.vary)
    check_scheduler(args.scheduler)
    if args.workers is not None and args.workers < 1:
        raise SetupError(f"--workers {args.workers}: need at least 1")
    if not args.limit_mm > 0:
        raise SetupError(f"--limit-mm {args.limit_mm}: must be positive")
    spec = load_model(args.model)
    sweep = sweep_spec(spec, args.experiment, args.trajectory, varies, args.draws, args.seed, controllers,
                       args.backend, args.valve, args.batch_size, None, args.loop)
    if "PID" in controllers:
        gains = pid_gains(spec, sweep.base_plant, sweep.sensors, cache, say_to_stderr(args.quiet))
        sweep = dataclasses.replace(sweep, pid_gains=gains)
    return sweep


def write_outputs(out: Path, files: dict[str, str], draw_figures: Callable[[Path], list[Path]]) -> list[Path]:
    """Draw the figures (and the report) into a private temporary folder, then write them with the text
    files into the output folder `out` through arcgen.codegen.files: all checked before any is written, no link
    followed, no file replaced that arcgen did not write there."""
    with tempfile.TemporaryDirectory(prefix="arcgen-sweep-") as tmp:  # mkdtemp: private to this process
        staging = Path(tmp)
        draw_figures(staging)
        contents: dict[str, str | bytes] = dict(files)
        for item in sorted(staging.iterdir()):
            contents[item.name] = item.read_bytes()
    return write_into(out, contents)


def run(args: argparse.Namespace) -> int:
    """`arcgen sweep`; returns the exit code."""
    import gc

    from arcgen.sweep import figures, report
    from arcgen.sweep.outputs import runs_csv, summary_json

    # What the imports made lives as long as the command: out of the collector's full passes (two a
    # sweep, each scanning every module's objects again).
    gc.freeze()

    say = say_to_stderr(args.quiet)
    try:
        controllers = parse_controllers(args.controllers)
        check(folders={args.out: OUTPUTS})  # before anything is computed or cached
        sweep = prepare(args, controllers, args.out / "cache")
        with Executor(args.scheduler, progress=not args.quiet, workers=args.workers) as executor:
            say(f"sweep: {args.draws} draws × {len(sweep.experiments)} experiments × {len(controllers)} "
                f"controllers on {executor.describe()}")
            result = run_sweep(sweep, executor)
    except SWEEP_ERRORS as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 2
    varied = [v.name for v in sweep.varies]
    noise = {t.record.draw: draw(sweep.seed, t.record.draw, sweep.varies).noise_seed for t in result.traces}

    def draw_all(folder: Path) -> list[Path]:
        written = figures.write_all(result.records, result.traces, varied, args.limit_mm, folder,
                                    ranges_of(sweep.varies))
        report.write(folder / "report.md", report.SweepReport(sweep, result, args.model, args.trajectory, args.valve,
                                                              args.limit_mm, written, noise))
        return written

    write_outputs(args.out, {"runs.csv": runs_csv(result.records, varied),
                             "summary.json": summary_json(result.records)}, draw_all)
    say(summary_line(result))
    say(f"wrote {args.out / 'runs.csv'}, summary.json, report.md and figures")
    return 0


def summary_line(result: SweepResult) -> str:
    return (f"{len(result.records)} runs in {result.seconds:.1f} s on {result.where} "
            f"({result.batches} batches of up to {result.batch_size} draws): "
            f"{result.run_steps_per_second:,.0f} run-steps/s")


def add_tune_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `tune` sub-command; its `func` is `run_tune`."""
    from arcgen.sweep.tune import (DEFAULT_BUDGET, DEFAULT_POOL, DEFAULT_TUNE, FTOL_MM, METHODS, OBJECTIVES, TUNABLE,
                                   XTOL)

    parser = subparsers.add_parser(
        "tune", help="choose ARC gains that minimise the p95 RMS error over a robustness sweep",
        description="Search the ARC gains (log-gains, scipy.optimize) for the least p95 RMS tracking error over "
                    "a sweep with no diverged draw and a bounded valve saturation; every candidate is a sweep on "
                    "the same scheduler of the --draws N draws that cover the sweep's first --pick-from P (its "
                    "corners first), validated on the first --validate-draws. Writes the model file with the chosen gains (every other line kept) and "
                    "TUNED.tune.json with the before/after summaries.",
        epilog="rig parameters (NAME of --vary), SI:\n" + help_table(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(parser)
    parser.add_argument("--tune", default=",".join(DEFAULT_TUNE),
                        help=f"comma-separated gains from {', '.join(TUNABLE)} (default: {','.join(DEFAULT_TUNE)})")
    parser.add_argument("--method", choices=METHODS, default=METHODS[0], help="optimiser (default: nelder-mead)")
    parser.add_argument("--objective", choices=OBJECTIVES, default=OBJECTIVES[0],
                        help="p95: the least p95 RMS error of the worst experiment (the default); survival: the "
                             "least the draws miss of surviving (their worst RMS beyond --limit-mm, each capped at "
                             "the limit), the p95 breaking ties")
    parser.add_argument("--budget", type=int, default=DEFAULT_BUDGET,
                        help=f"most candidate sweeps, the start included (default: {DEFAULT_BUDGET}); Nelder-Mead "
                             f"stops before it once converged (simplex within {XTOL:g} in every log-gain, costs "
                             f"within {FTOL_MM:g} mm)")
    parser.add_argument("--pick-from", type=int, default=DEFAULT_POOL, metavar="P",
                        help=f"score every candidate on the --draws N draws that cover the box of the sweep's first "
                             f"P draws (the draw nearest each corner, the centre's, then the farthest from those "
                             f"taken; default: {DEFAULT_POOL}); P = N: the first N draws")
    parser.add_argument("--validate-draws", type=int, default=256, metavar="N",
                        help="score the chosen gains over the first N draws too (the tuned ones among them when N "
                             ">= P) and say whether the result holds there (default: 256; 0: not)")
    parser.add_argument("--max-saturation", type=float, default=0.05,
                        help="most p95 fraction of samples with the valve command at its limit (default: 0.05)")
    parser.add_argument("--phase-margin", type=float, default=None, metavar="DEG",
                        help="keep only gains that hold this phase margin at every corner of arcgen design's check "
                             "(the θ bounds, speeds and the model file's valve; default: no such limit)")
    parser.add_argument("--out", type=Path, required=True, metavar="TUNED.yaml", help="the tuned model file")
    parser.set_defaults(func=run_tune)
    return parser


def run_tune(args: argparse.Namespace) -> int:
    """`arcgen tune`; returns the exit code."""
    import json

    from arcgen.hydraulics.model import parse_model
    from arcgen.sweep.outputs import summary
    from arcgen.hydraulics.gains import path as gain_path
    from arcgen.hydraulics.gains import value as gain_value
    from arcgen.hydraulics.gains import with_values
    from arcgen.sweep.tune import MarginCheck, TuneError, parse_gains, tune, validate
    from arcgen.hydraulics.model_text import EditError, replace

    say = say_to_stderr(args.quiet)
    try:
        if args.budget < 2:
            raise SetupError(f"--budget {args.budget}: need at least 2 candidates (the start and one more)")
        if args.validate_draws < 0:
            raise SetupError(f"--validate-draws {args.validate_draws}: must not be negative")
        if not 0.0 <= args.max_saturation <= 1.0:
            raise SetupError(f"--max-saturation {args.max_saturation}: must be within [0, 1]")
        if args.draws < 1:  # the sweep below is of the --pick-from draws: its check would not see these
            raise SetupError(f"--draws {args.draws}: need at least 1 draw")
        if args.pick_from < 1:
            raise SetupError(f"--pick-from {args.pick_from}: need at least 1 draw")
        if args.phase_margin is not None and not 0.0 < args.phase_margin < 90.0:
            raise SetupError(f"--phase-margin {args.phase_margin:g}: must be between 0 and 90 degrees")
        check([args.out, tune_json(args.out)])  # before anything is computed or cached
        pool = max(args.pick_from, args.draws)  # the sweep of the draws the tuned ones are chosen among
        sweep = prepare(argparse.Namespace(**{**vars(args), "draws": pool}), ("ARC",), args.out.parent / "cache")
        text = args.model.read_text(encoding="utf-8")
        names = parse_gains(args.tune, sweep.spec)
        margin = None if args.phase_margin is None else MarginCheck(sweep.spec, args.phase_margin, names)
        with Executor(args.scheduler, progress=not args.quiet, workers=args.workers) as executor:
            say(f"tune {', '.join(names)} ({args.method}, at most {args.budget} sweeps of {args.draws} draws "
                f"of the first {pool}) on {executor.describe()}")
            result = tune(sweep, names, executor, args.method, args.budget, args.max_saturation, args.limit_mm, say,
                          args.draws, margin, args.objective)
            held = (validate(sweep, result.after.gains, args.validate_draws, executor, args.limit_mm)
                    if args.validate_draws > args.draws else None)
        chosen, before, after = result.after.gains, result.before.score, result.after.score
        margins = None
        if margin is not None:
            margins = {"target_deg": args.phase_margin,
                       "before_deg": margin.worst_margin(sweep.spec),
                       "after_deg": margin.worst_margin(with_values(sweep.spec, chosen))}
        if held is None:
            validation = ""
        else:
            verdict = ("it holds there" if held.diverged == 0 and held.p95_saturated <= args.max_saturation
                       else "the limits do not hold there: tune on more draws")
            among = ("tuned on among them" if pool <= args.validate_draws
                     else f"tuned on chosen among the first {pool}, some beyond them")
            validation = (f"\nOver the first {args.validate_draws} draws (the {args.draws} {among}): p95 RMS "
                          f"{held.p95_rms_mm:.4g} mm, {held.diverged} diverged, p95 saturated {held.p95_saturated:.3g}, "
                          f"survived {held.survived:.0%}; {verdict}.")
        header = (
            f"Gains {', '.join(names)} chosen by `arcgen tune` ({args.method} over log-gains, "
            f"{result.evaluations} candidate sweeps, "
            f"{'converged' if result.converged else 'ended by the budget, not converged'}):\n"
            + ("least p95 RMS tracking error of ARC" if args.objective == "p95" else
               f"least miss of survival (the worst RMS beyond {args.limit_mm:g} mm, capped) of ARC")
            + f" over {picked_text(result.draws, pool, args.seed)} of the "
            f"{sweep.experiment_set} experiments with {' '.join('--vary ' + v.text for v in sweep.varies) or 'no --vary'}"
            f" (valve {args.valve or 'as arcgen sim by default'}),\n"
            f"no diverged draw and p95 saturated fraction <= {args.max_saturation:g}"
            + ("" if margins is None else
               f", phase margin >= {args.phase_margin:g}° at every corner of arcgen design's check (worst "
               f"{_degrees(margins['before_deg'])} before, {_degrees(margins['after_deg'])} after)") + ".\n"
            f"Before: p95 RMS {before.p95_rms_mm:.4g} mm, {before.diverged} diverged, survived {before.survived:.0%}"
            f" (<= {args.limit_mm:g} mm); after: p95 RMS {after.p95_rms_mm:.4g} mm, {after.diverged} diverged, "
            f"survived {after.survived:.0%}.{validation}\n"
            "Was: " + ", ".join(f"{n} = {gain_value(sweep.spec, n):.6g}" for n in names) + ".")
        # each value to 4 significant digits (what the sweeps resolve), a gain with its unit
        written = {gain_path(n): (f'"{v:.4g} 1/s"' if not n.startswith("gamma") else f"{v:.4g}", "arcgen tune")
                   for n, v in chosen.items()}
        tuned = replace(text, written, header, args.model.name)
        parse_model(tuned, source=args.out.name)
    except (*SWEEP_ERRORS, TuneError, EditError) as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 2
    report = {"method": args.method, "objective": args.objective, "evaluations": result.evaluations,
              "converged": result.converged,
              "pick_from": pool, "draws": list(result.draws), "phase_margin": margins,
              "validation": None if held is None else {"draws": args.validate_draws, **dataclasses.asdict(held)},
              "gains_before": result.before.gains,
              "gains_after": chosen, "cost_history": list(result.history),
              "before": {"score": dataclasses.asdict(before), "summary": summary(result.before.records)},
              "after": {"score": dataclasses.asdict(after), "summary": summary(result.after.records)}}
    write({args.out: tuned, tune_json(args.out): json.dumps(report, indent=2) + "\n"})
    say(f"before: p95 RMS {before.p95_rms_mm:.4g} mm, {before.diverged} diverged, survived {before.survived:.0%}; "
        f"after: p95 RMS {after.p95_rms_mm:.4g} mm, {after.diverged} diverged, survived {after.survived:.0%}")
    say(f"{result.evaluations} candidate sweeps, " + ("converged" if result.converged else "ended by the budget")
        + validation.replace("\n", "; "))
    say(f"wrote {args.out} and {tune_json(args.out)}")
    return 0


def _degrees(value: float | None) -> str:
    return "a growing mode" if value is None else f"{value:.1f}°"


def picked_text(picked: tuple[int, ...], pool: int, seed: int) -> str:
    """The draws a tune scored its candidates on, as its header names them."""
    if len(picked) == pool:
        return f"the first {pool} draws (seed {seed})"
    return f"{len(picked)} draws covering the first {pool} (seed {seed}; draws {', '.join(map(str, picked))})"


def tune_json(out: Path) -> Path:
    """TUNED.tune.json beside TUNED.yaml: the before/after summaries of `arcgen tune`."""
    return out.with_suffix(".tune.json")

