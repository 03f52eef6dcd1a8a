"""`arcgen identify MODEL.yaml LOG.csv [LOG.csv ...] --out IDENTIFIED.yaml [--report DIR]`.

MODEL.yaml is a model file in which any of kq1 kq2 beta_e m b Fc is the word `identify`; each
LOG.csv holds t,u,x1,P1,P2 (SI, any column order). Writes IDENTIFIED.yaml, the model file with the
estimates in place, and with --report a report.md and figures. `arcgen identify --plan MODEL.yaml
--out DIR` writes reference trajectories to record such logs with.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from arcgen.identify.logs import IdentifyError, read_logs
from arcgen.hydraulics.model import load_model

if TYPE_CHECKING:
    from arcgen.identify.pipeline import Identification


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `identify` sub-command; its `func` is `run`."""
    parser = subparsers.add_parser(
        "identify", help="estimate kq1, kq2, beta_e, m, b, Fc of a model file from rig logs",
        description=__doc__.split("\n\n")[0])
    parser.add_argument("model", type=Path, help="the model file (YAML) with values to identify")
    parser.add_argument("logs", type=Path, nargs="*", metavar="LOG.csv",
                        help="rig logs with columns t,u,x1,P1,P2 (SI; optional x2, Ps, Pr)")
    parser.add_argument("--out", type=Path, required=True,
                        help="the identified model file to write (with --plan: a folder)")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write report.md and figures here")
    parser.add_argument("--plan", action="store_true",
                        help="write reference trajectories that excite every parameter, and how to record")
    parser.add_argument("--quiet", action="store_true", help="no progress messages")
    parser.add_argument("--accept-poor-fit", action="store_true",
                        help="write the values even when they do not explain the logs (the file's first line says so)")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """The command; returns its exit code (2 for input the identification refuses)."""
    try:
        return _run(args)
    except IdentifyError as exc:
        print(f"arcgen: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    started = time.perf_counter()

    def say(message: str) -> None:
        if not args.quiet:
            print(f"identify: {message}", file=sys.stderr, flush=True)

    if args.plan:
        from arcgen.identify.plan import write_plan

        if args.logs:
            raise IdentifyError("--plan takes the model file only, not logs")
        spec = load_model(args.model, allow_identify=True)
        written = write_plan(spec, args.out, args.model.name)
        say(f"wrote {len(written)} files into {args.out}")
        return 0
    if not args.logs:
        raise IdentifyError("no logs given: arcgen identify MODEL.yaml LOG.csv [LOG.csv ...] --out IDENTIFIED.yaml")
    identify_files(args.model, args.logs, args.out, args.report, say, accept_poor_fit=args.accept_poor_fit)
    say(f"done in {time.perf_counter() - started:.1f} s")
    return 0


def identify_files(model: Path, log_paths: Sequence[Path], out: Path, report: Path | None,
                   say: Callable[[str], None], accept_poor_fit: bool = False) -> Identification:
    """Identify from the logs, write the identified model file (and the report); the result.

    Every output path is checked before anything is read or computed (arcgen.codegen.files: not a link, not a
    folder or FIFO, in the report folder nothing arcgen did not write), and all files are written
    together at the end: a refused command writes nothing. Values that do not explain the logs
    (`trust`) are refused unless `accept_poor_fit`; then the file's first line says what failed."""
    from arcgen.codegen.files import check, write
    from arcgen.identify.pipeline import identify, wanted_parameters
    from arcgen.identify.report import FILES, IdentifyReport, report_files
    from arcgen.identify.rewrite import number, rewrite

    for source in (model, *log_paths):
        if out.resolve() == source.resolve() or _same_file(out, source):
            what = "the model file itself" if source == model else f"the log {source}"
            raise IdentifyError(f"{out}: --out is {what}; write the identified model to another file")
    check([out], {report: FILES} if report is not None else None)
    spec = load_model(model, allow_identify=True)
    text = model.read_text(encoding="utf-8")  # load_model has read it: it is UTF-8 text
    if not wanted_parameters(spec):
        raise IdentifyError(f"{model}: no plant value is the word 'identify'; nothing to identify")
    logs = read_logs(list(log_paths))
    samples = sum(len(log.t) for log in logs)
    say(f"read {len(logs)} log(s), {samples} samples, {sum(log.duration for log in logs):.1f} s")
    result = identify(spec, logs, say, accept_poor_fit=accept_poor_fit)
    values = {n: e.value for n, e in result.final.items()}
    notes = {n: f"identified: ±2σ [{e.value - 2 * e.sigma:.4g}, {e.value + 2 * e.sigma:.4g}], {e.stage} on {e.data}"
             for n, e in result.final.items()}
    identified = rewrite(text, values, notes, model.name, result.valve_hz, valve_note(result), result.valve_order,
                         result.zeta.value if result.zeta is not None else None)
    found = result.verdict
    if found is not None and found.problems:
        say("accepted a poor fit: " + "; ".join(found.problems))
        identified = (f"# POOR FIT, written with arcgen identify --accept-poor-fit: {found.summary}; "
                      + "; ".join(found.problems) + "\n" + identified)
    folders = None
    if report is not None:
        mark = time.perf_counter()
        folders = {report: report_files(IdentifyReport(result, spec, model, identified))}
        say(f"report: {report / 'report.md'} ({time.perf_counter() - mark:.1f} s)")
    write({out: identified}, folders)
    say(f"wrote {out}: " + ", ".join(f"{n} = {number(v)}" for n, v in values.items())
        + f"; valve {result.valve_hz:.3g} Hz")
    return result


def valve_note(result: Identification) -> str:
    """The comment of the identified `plant.valve`: its order, why, and its intervals."""
    tau = result.tau
    spread = 2.0 * tau.sigma / tau.value if tau.value > 0 else float("nan")
    oe = result.output_error
    costs = oe.order_costs if oe is not None else {}
    if result.valve_order == 2:
        zeta = result.zeta
        why = (f"second order: residual {100 * (1 - costs[2] / costs[1]):.1f} % below the first order's"
               if 1 in costs and 2 in costs else "second order")
        intervals = f"±2σ {100 * spread:.0f} % (bandwidth), ±{2 * zeta.sigma:.2g} (damping)"
    else:
        why = (f"first order: a second-order valve lowers the residual by {100 * (1 - costs[2] / costs[1]):.1f} % only"
               if 1 in costs and 2 in costs else "first order")
        intervals = f"±2σ {100 * spread:.0f} %"
    return f"identified valve, {why}; {intervals}, {tau.stage} on {tau.data}"


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
